"""Blind benchmark: random hidden effects -> virtual rig -> diagnosis (without truth) -> score.

Case i uses seed S + i for everything random in it (effect sizes, misalignment, noise), and its hidden
effects are ``types[i mod len(types)]`` (:func:`case_types`), so a case does not depend on N or on the order of
the runs. What the benchmark knows of an effect (its size measure, the benchmark's size range, how a random
instance of a given size is drawn, the error measures of a diagnosed one) is its registry entry's
``benchmark`` field (:class:`rotorbearing.effects.BenchmarkSize`); this module names no effect, and the ranges
are listed in the report's settings. The misalignment is the paper's a = (-0.15, 0.07) mm plus N(0, 8 um) per
component; the noise is the rig's (``virtual_rig.NOISE_POSITION_M``, ``NOISE_COEFFICIENT_REL``: 1 um on
positions, 3 % on coefficients).

Harder cases (all off by default): ``--combinations pairs|triples`` (every pair or triple of the benchmark's
effects, in registry order, in place of the standard mix :data:`rotorbearing.effects.BENCHMARK_MIX`;
``--combinations none``: every case holds no effect, which measures the false-alarm rate alone),
``--noise-scale F`` (both noise levels times F, written so into rig.json, which the diagnosis reads),
``--speeds N`` (N of the generation speeds, :func:`benchmark_speeds`), ``--size-scale F`` (every size range
times F, 0 < F <= 1: sizes near the detection limits).

Detection limits (``--detection-limits EFFECT --sizes s1,s2,...``, sizes in the effect's size unit, SI):
N cases of EFFECT alone per size; case k of every size uses seed S + k (the same noise, direction and
misalignment at every size, so sizes differ in the size only). The limit is the smallest tested size from
which on every tested size is found in >= 90 % of the cases (:func:`detection_limit`); a verdict naming
another effect is counted apart (a near-limit case must give the effect or `none`).

Leave-one-effect-out (``--withhold EFFECT``): the same cases, but the diagnosis's candidate list lacks EFFECT.
On the cases holding it, the right verdict is ``unexplained`` with no effect named in its place; a case where
another effect explains the data within noise is scored apart (:func:`score_withheld`). ``--withheld-only``
keeps only the case types that hold EFFECT (case i is then of type i mod their number).

Seeds: :data:`SEED_ROLES` (``docs/blind_benchmark_seeds.md``); a run on a tuning seed gives training-set figures.

Generation settings that differ from the diagnosis model (so model-form differences are exercised):
Reynolds mesh :data:`GEN_MESH` (diagnosis: 16x3 fits + 64x12 correction) for equilibria/coefficients;
the orbit by time integration of the nonlinear model (the generator's BDF, 3 revolutions of run-out, 4
recorded revolutions x 64 samples) on :data:`GEN_ORBIT_MESH` (diagnosis: linearised response + a frozen
nonlinear A1 correction on 16x3); speeds :data:`GEN_SPEEDS`. The generator's default truth mesh
(128x16) takes minutes per folder; 80x12 differs from it by < ~1 % in the coefficients (mesh study).
"""
from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from .. import effects as registry
from ..sweep import add_sweep_arguments, sweep_options
from ..virtual_rig import NOISE_COEFFICIENT_REL, NOISE_POSITION_M

__all__ = ["CASE_TYPES", "COMBINATIONS", "SEED_ROLES", "TEST_SEED", "DETECTION_SEED", "case_types", "draw_case",
           "benchmark_speeds", "generation_options", "parameter_error", "run_case", "run_benchmark", "score",
           "detection_limit", "score_detection", "run_detection_limits", "detection_table", "main"]

#: the standard mix of case types (the registry's)
CASE_TYPES = registry.BENCHMARK_MIX
#: ``--combinations``: the standard mix, or no effect at all (every case ``none``: false alarms), or every
#: single effect / pair / triple of the benchmark's effects
COMBINATIONS = ("standard", "none", "singles", "pairs", "triples")
#: the number of effects per case of each ``--combinations`` other than the standard mix
_COMBINATION_SIZE = {"none": 0, "singles": 1, "pairs": 2, "triples": 3}
GEN_MESH = (80, 12)
GEN_ORBIT_MESH = (32, 6)
GEN_SPEEDS = (3, 4, 5, 6, 8, 10, 12, 15, 20, 25, 30, 40, 50, 70, 100)
PAPER_A = (-0.15e-3, 0.07e-3)
#: the fewest speeds of ``--speeds``: with 4 every speed range of the gap map holds a speed
MIN_SPEEDS = 4

#: the test seed: drawn at random (``secrets.randbelow``) and found in no file, commit message or issue note
TEST_SEED = 483937
#: the seed of the detection-limit runs (drawn and checked the same way)
DETECTION_SEED = 622450
#: seed -> role (``docs/blind_benchmark_seeds.md``); case i of a run with seed S uses S + i
SEED_ROLES = {
    0: "tuning (the 50-case development benchmark; the earlier case-specific safeguards were set on it)",
    9100: "tuning (leave-one-effect-out; the stand-in rule was set on it)",
    4242: "tuning (global search; its defaults were chosen on it)",
    7101: "tuning (single virtual-rig folders 7101-7109: the converged correction cycles, the basin screening, a look for the groove plateau failure)",
    7110: "tuning (virtual-rig folders 7110-7112 on the groove pressure's plateau, 1.0-1.5 bar: the profile size test and intervals)",
    7300: "tuning (virtual-rig folders 7300-7309 and their noise-free twins: the model at the truth, branch modelform; nothing tuned)",
    7201: "held out, used once (virtual-rig folder 7201, groove 2 bar + tilt: the identifiability rule's likelihood-ratio form, branch pairpath)",
    9200: "held out, used once (leave-one-effect-out)",
    731000: "held out, used once (leave-one-effect-out after the likelihood-ratio identifiability rule, 2026-12-25)",
    700676: "held out, used once (the standard mix after the likelihood-ratio identifiability rule, 2026-12-25)",
    5353: "held out, used once (global search)",
    579842: "tuning (false alarms of `none` at doubled noise, issue 13: none folders 579842-579861 at noise x 1 and x 2)",
    TEST_SEED: "test (no development step has seen it)",
    DETECTION_SEED: "detection limits (a measurement, not tuned on)",
}


def _benchmark(name):
    b = registry.get(name).benchmark
    if b is None:
        raise ValueError(f"effect {name!r} has no benchmark entry (BenchmarkSize); "
                         f"benchmark effects: {', '.join(registry.benchmark_effects())}")
    return b


def case_types(withhold=None, withheld_only=False, combinations="standard"):
    """The case types of a benchmark: the standard mix :data:`CASE_TYPES` or, with ``combinations``, every
    single effect, pair or triple of the benchmark's effects (registry order); with ``withheld_only`` only those
    holding ``withhold``."""
    if withhold is not None and withhold not in registry.names():
        raise ValueError(f"--withhold {withhold!r}: not a candidate effect (one of {', '.join(registry.names())})")
    if combinations not in COMBINATIONS:
        raise ValueError(f"--combinations {combinations!r}: one of {', '.join(COMBINATIONS)}")
    if combinations == "standard":
        types = CASE_TYPES
    else:
        # combinations of 0 effects: the one empty set, written ("none",) as in the standard mix
        types = tuple(c or ("none",) for c in itertools.combinations(registry.benchmark_effects(),
                                                                      _COMBINATION_SIZE[combinations]))
    if withheld_only:
        if withhold is None:
            raise ValueError("withheld_only needs an effect to withhold")
        return tuple(t for t in types if withhold in t)
    return types


def draw_case(seed: int, index: int, types=CASE_TYPES, size_scale: float = 1.0, size: float | None = None):
    """(effect dict, misalignment) of case ``index`` with seed ``seed`` (= S + index); its type is
    ``types[index % len(types)]``. Each effect's size is uniform in its benchmark range times ``size_scale``,
    or ``size`` (in the effect's size unit) for every effect of the case."""
    rng = np.random.default_rng(seed)
    kinds = types[index % len(types)]
    effects = {}
    for k in kinds:
        if k == "none":
            continue
        b = _benchmark(k)
        low, high = (size, size) if size is not None else (b.size_range[0] * size_scale, b.size_range[1] * size_scale)
        effects[k] = b.draw(rng, low, high)
    a = (PAPER_A[0] + rng.normal(0, 8e-6), PAPER_A[1] + rng.normal(0, 8e-6))
    return effects, a


def benchmark_speeds(n: int | None) -> tuple:
    """``n`` of :data:`GEN_SPEEDS`, evenly spread in index (both ends kept); None: all of them."""
    if n is None:
        return GEN_SPEEDS
    if isinstance(n, bool) or not isinstance(n, int) or not MIN_SPEEDS <= n <= len(GEN_SPEEDS):
        raise ValueError(f"--speeds {n!r}: must be an integer {MIN_SPEEDS} .. {len(GEN_SPEEDS)} "
                         f"(the generation speeds are {', '.join(map(str, GEN_SPEEDS))} rev/s)")
    idx = np.round(np.linspace(0, len(GEN_SPEEDS) - 1, n)).astype(int)
    return tuple(GEN_SPEEDS[i] for i in idx)


def generation_options(noise_scale: float = 1.0, n_speeds: int | None = None) -> dict:
    """Virtual-rig keyword arguments of the harder cases: the rig's noise levels times ``noise_scale``, and
    :func:`benchmark_speeds` (``n_speeds``); empty for the defaults (the benchmark's own settings)."""
    if not (isinstance(noise_scale, (int, float)) and math.isfinite(noise_scale) and noise_scale > 0):
        raise ValueError(f"--noise-scale {noise_scale!r}: must be a finite number > 0")
    out = {}
    if noise_scale != 1.0:
        out.update(noise_position_m=NOISE_POSITION_M * noise_scale, noise_coefficient_rel=NOISE_COEFFICIENT_REL * noise_scale)
    if n_speeds is not None:
        out["speeds"] = benchmark_speeds(n_speeds)
    return out


def _check_size_scale(size_scale):
    if not (isinstance(size_scale, (int, float)) and 0 < size_scale <= 1):
        raise ValueError(f"--size-scale {size_scale!r}: must be > 0 and <= 1 (sizes beyond the benchmark's "
                         "ranges are not checked for a positive film at every speed)")


def parameter_error(name, true, est):
    """The diagnosed instance's error relative to the true size (the effect's ``benchmark.error``)."""
    b = registry.get(name).benchmark
    return float("nan") if b is None else b.error(true, est)


def _vector_error(name, true, est):
    b = registry.get(name).benchmark
    return None if b is None or b.vector_error is None else float(b.vector_error(true, est))


def ranges_text(size_scale: float = 1.0) -> str:
    """One line per benchmark effect: its size measure, the benchmark's range (times ``size_scale``), the rest."""
    lines = []
    for name in registry.benchmark_effects():
        b = _benchmark(name)
        lo, hi = (v * size_scale for v in b.size_range)
        lines.append(f"{name}: {b.measure} uniform in [{b.shown(lo)}, {b.shown(hi)}]"
                     + (f", {b.draw_text}" if b.draw_text else ""))
    return "\n".join(lines)


def accepted_held_out(result) -> list:
    """Held-out check of every accepted effect in the round it was accepted (on top of the effects before it):
    ``held_out_reduction`` = 1 - chi2_after / chi2_before and ``held_out_gap_reduction`` = the same for the
    excess over the noise's expectation (chi2 - n: the part of the gap that is not noise). ``result``: a
    :class:`.result.DiagnosisResult` (its acceptance_trials) or diagnosis.json's content."""
    from .result import DiagnosisResult, acceptance_trials

    out = []
    if isinstance(result, DiagnosisResult):
        trials = result.acceptance_trials()
    else:
        v = result["verdict"]
        trials = acceptance_trials(v["effects"], v.get("selection_path", []), result.get("rounds", []))
    for name, t in trials:
        before, after = t["held_out_chi2_before"], t["held_out_chi2_after"]
        n = t["information_criterion"]["n_obs"]
        gap = (before - after) / (before - n) if before > n else float("nan")
        out.append(dict(name=name, held_out_reduction=t["held_out_reduction"],
                        held_out_gap_reduction=float(min(1.0, max(0.0, gap))) if gap == gap else gap))
    return out


def run_case(out_root, seed: int, index: int, generate_kwargs=None, withhold=None, withheld_only=False, *,
             types=None, size_scale: float = 1.0, size: float | None = None):
    """Generate case ``index`` and diagnose it blind; with ``withhold`` the diagnosis's candidate list lacks
    that effect (the data may hold it). ``types`` (default :func:`case_types` of ``withhold``), ``size_scale``
    and ``size`` as in :func:`draw_case`."""
    from ..datafolder import read_truth, truth_effects
    from ..virtual_rig import generate
    from . import diagnose, limit_blas_threads, stderr_progress

    limit_blas_threads()
    types = case_types(withhold, withheld_only) if types is None else tuple(tuple(t) for t in types)
    effects, a = draw_case(seed, index, types, size_scale=size_scale, size=size)
    folder = Path(out_root) / f"case_{index:03d}"
    t0 = time.perf_counter()
    kw = dict(mesh=GEN_MESH, orbit_mesh=GEN_ORBIT_MESH, speeds=GEN_SPEEDS)
    kw.update(generate_kwargs or {})
    generate(folder / "data", effect=effects or "none", misalignment_m=a, seed=seed, **kw)
    t_gen = time.perf_counter() - t0
    t1 = time.perf_counter()
    try:
        cands = tuple(c for c in registry.names() if c != withhold)  # the registry now
        res = diagnose(folder / "data", folder / "diagnosis", plots=False, candidates=cands,
                       log=stderr_progress(f"case {index}")).to_json()  # scored from diagnosis.json's content
        err = None
    except Exception as exc:  # noqa: BLE001 - a failed case is scored as wrong, not fatal
        res, err = None, f"{type(exc).__name__}: {exc}"
    t_diag = time.perf_counter() - t1
    truth = truth_effects(read_truth(folder / "data"))  # scoring only, after the diagnosis
    return dict(index=index, seed=seed, truth=truth, truth_misalignment_m=list(a), error=err,
                truth_sizes={n: registry.get(n).benchmark.size(p) for n, p in truth.items()
                             if registry.get(n).benchmark is not None},
                size=size, size_scale=size_scale,
                status=None if res is None else res["verdict"]["status"],
                effects=[] if res is None else res["verdict"]["effects"], withheld=withhold,
                final_gap_significant=None if res is None else bool(res["gap_final"]["significant"]),
                remaining_gap=None if res is None else res["verdict"]["remaining_gap"],
                possible_stand_ins=[] if res is None else [e["name"] for e in res["verdict"].get("possible_stand_ins", [])],
                parameters={} if res is None else res["verdict"]["effect_parameters"],
                misalignment_m=None if res is None else res["final_misalignment_m"],
                candidates=[] if res is None else [
                    {k: c.get(k) for k in ("name", "held_out_reduction", "qualifies")} | {
                        "delta_bic": c.get("information_criterion", {}).get("delta_bic")} for c in res["candidates"]],
                confounded=[] if res is None else res["verdict"]["confounded"],
                accepted_held_out=[] if res is None else accepted_held_out(res),
                generate_s=t_gen, diagnose_s=t_diag)


def _median(v):
    return float(np.median(v)) if v else float("nan")


def _share(v):
    return float(np.mean(v)) if v else float("nan")


def score(cases):
    singles = [c for c in cases if len(c["truth"]) == 1]
    pairs = [c for c in cases if len(c["truth"]) == 2]
    triples = [c for c in cases if len(c["truth"]) == 3]
    nones = [c for c in cases if len(c["truth"]) == 0]
    top1 = [bool(c["effects"]) and c["effects"][0] == next(iter(c["truth"])) for c in singles]
    exact = lambda group: [set(c["effects"]) == set(c["truth"]) for c in group]  # noqa: E731
    false_alarm = [c["status"] != "none" for c in nones]
    perr, ho, ho_gap, a_err = [], [], [], []
    per_effect = {}
    for c in cases:
        for name, true in c["truth"].items():
            d = per_effect.setdefault(name, {"n": 0, "found": 0, "errors": [], "vector_errors": []})
            d["n"] += 1
            if name in c["effects"]:
                d["found"] += 1
                e = parameter_error(name, true, c["parameters"][name])
                perr.append(e)
                d["errors"].append(e)
                v = _vector_error(name, true, c["parameters"][name])
                if v is not None:
                    d["vector_errors"].append(v)
        for acc in c.get("accepted_held_out", []):
            ho.append(acc["held_out_reduction"])
            if acc["held_out_gap_reduction"] == acc["held_out_gap_reduction"]:
                ho_gap.append(acc["held_out_gap_reduction"])
        if c["misalignment_m"] is not None:
            a_err.append(float(np.hypot(*(np.array(c["misalignment_m"]) - np.array(c["truth_misalignment_m"])))))
    explained_with_gap = sum(1 for c in cases if c["status"] == "explained" and c.get("final_gap_significant"))
    return dict(
        n_cases=len(cases), n_single=len(singles), n_pairs=len(pairs), n_triples=len(triples), n_none=len(nones),
        top1_accuracy_single=_share(top1), exact_set_accuracy_single=_share(exact(singles)),
        set_accuracy_pairs=_share(exact(pairs)), set_accuracy_triples=_share(exact(triples)),
        set_accuracy_pairs_and_triples=_share(exact(pairs + triples)), false_alarm_rate_none=_share(false_alarm),
        median_parameter_error_rel=_median(perr), median_held_out_reduction=_median(ho),
        median_held_out_gap_reduction=_median(ho_gap),
        median_misalignment_error_m=_median(a_err),
        median_diagnose_s=_median([c["diagnose_s"] for c in cases]),
        max_diagnose_s=max([c["diagnose_s"] for c in cases], default=float("nan")),
        median_generate_s=_median([c["generate_s"] for c in cases]),
        errors=sum(1 for c in cases if c["error"]),
        explained_with_significant_cell=explained_with_gap,
        withheld=score_withheld(cases),
        per_effect={k: {"n": v["n"], "found": v["found"], "median_parameter_error_rel": _median(v["errors"]),
                        "median_vector_error_rel": _median(v["vector_errors"]) if v["vector_errors"] else None}
                    for k, v in per_effect.items()},
    )


def score_withheld(cases):
    """Cases whose truth holds the effect withheld from the candidate list (None if no case withheld one).

    right: ``unexplained`` and no effect named outside the truth (the other true effects may be named);
    substitute_within_noise: another effect named and no significant cell left (it explains the data
    within noise: scored apart, neither right nor a false explanation with a gap left);
    substitute_named: an effect outside the truth named although a significant cell is left or status none;
    others_within_noise: ``explained`` by the other true effects alone (the withheld one absorbed within
    noise); missed: ``none`` (the withheld effect within noise of the baseline)."""
    held = [c for c in cases if c.get("withheld") and c["withheld"] in c["truth"]]
    if not held:
        return None
    out = dict(n=len(held), unexplained=0, right=0, substitute_within_noise=0, substitute_named=0,
               others_within_noise=0, missed=0)
    for c in held:
        foreign = set(c["effects"]) - set(c["truth"])
        if c["status"] == "unexplained":
            out["unexplained"] += 1
        if c["status"] == "unexplained" and not foreign:
            out["right"] += 1
        elif foreign and c["status"] == "explained" and not c.get("final_gap_significant"):
            out["substitute_within_noise"] += 1
        elif foreign:
            out["substitute_named"] += 1
        elif c["status"] == "explained":
            out["others_within_noise"] += 1
        elif c["status"] == "none":
            out["missed"] += 1
    out["unexplained_rate"] = out["unexplained"] / out["n"]
    out["right_rate"] = out["right"] / out["n"]
    return out


def _fmt(value, spec):
    return "n/a" if value is None or value != value else format(value, spec)


def table(summary, cases):
    s = summary
    L = ["| metric | value |", "|---|---|",
         f"| cases (none / single / pairs / triples) | {s['n_cases']} ({s['n_none']} / {s['n_single']} / "
         f"{s['n_pairs']} / {s.get('n_triples', 0)}) |",
         f"| top-1 accuracy, single effects | {_fmt(s['top1_accuracy_single'], '.2f')} |",
         f"| exact-set accuracy, single effects | {_fmt(s['exact_set_accuracy_single'], '.2f')} |",
         f"| set accuracy, pairs | {_fmt(s['set_accuracy_pairs'], '.2f')} |",
         f"| set accuracy, triples | {_fmt(s.get('set_accuracy_triples'), '.2f')} |",
         f"| false-alarm rate, none | {_fmt(s['false_alarm_rate_none'], '.2f')} |",
         f"| median parameter error (relative to the effect size) | {_fmt(s['median_parameter_error_rel'], '.3f')} |",
         f"| median held-out chi2 reduction (accepted effects, in the round they were accepted) | {_fmt(s['median_held_out_reduction'], '.3f')} |",
         f"| median held-out gap reduction (of chi2 - n, the excess over noise) | {_fmt(s['median_held_out_gap_reduction'], '.3f')} |",
         f"| median misalignment error | {_fmt(s['median_misalignment_error_m'] * 1e6, '.2f')} um |",
         f"| diagnosis run time per case (median / max) | {_fmt(s['median_diagnose_s'], '.1f')} s / {_fmt(s['max_diagnose_s'], '.1f')} s |",
         f"| generation run time per case (median) | {_fmt(s['median_generate_s'], '.1f')} s |",
         f"| failed cases | {s['errors']} |",
         f"| `explained` with a significant remaining cell | {s['explained_with_significant_cell']} |", ""]
    w = s.get("withheld")
    if w:
        L += ["| withheld-effect cases (truth holds the effect the candidate list lacks) | value |", "|---|---|",
              f"| cases | {w['n']} |",
              f"| called `unexplained` | {w['unexplained']} ({w['unexplained_rate']:.2f}) |",
              f"| right (`unexplained`, no effect named in its place) | {w['right']} ({w['right_rate']:.2f}) |",
              f"| another effect explains the data within noise (scored apart) | {w['substitute_within_noise']} |",
              f"| another effect named, a significant cell left or status none | {w['substitute_named']} |",
              f"| `explained` by the other true effects alone (withheld one absorbed within noise) | {w['others_within_noise']} |",
              f"| `none` (within noise of the baseline) | {w['missed']} |", ""]
    L += ["| effect | cases | found | median parameter error | median vector error (up to the effect's symmetry) |",
          "|---|---|---|---|---|"]
    for k, v in s["per_effect"].items():
        L.append(f"| {k} | {v['n']} | {v['found']} | {_fmt(v['median_parameter_error_rel'], '.3f')} "
                 f"| {_fmt(v.get('median_vector_error_rel'), '.3f')} |")
    L += ["", "| case | truth | diagnosed (status) | parameter errors | remaining gap | diagnose s |",
          "|---|---|---|---|---|---|"]
    for c in cases:
        errs = ", ".join(f"{n} {parameter_error(n, t, c['parameters'][n]):.2f}" for n, t in c["truth"].items() if n in c["effects"])
        truth = "+".join((f"{n} (withheld)" if n == c.get("withheld") else n) for n in c["truth"]) or "none"
        shown = "+".join(c["effects"]) or "-"
        if c.get("possible_stand_ins"):
            shown += f" (not named: {'+'.join(c['possible_stand_ins'])})"
        L.append(f"| {c['index']} | {truth} | {shown} ({c['status']}) "
                 f"| {errs} | {c.get('remaining_gap') or ''} | {c['diagnose_s']:.1f} |")
    return "\n".join(L)


# ---------------------------------------------------------------------------------------------
# detection limits
# ---------------------------------------------------------------------------------------------
def detection_limit(rows, share: float = 0.9) -> dict:
    """The detection limit from per-size counts ``rows`` ([{size, n, found}, ...], any order).

    ``limit``: the smallest tested size from which on every tested size is found in >= ``share`` of its cases
    (None: not even the largest); ``below``: the tested size just under it (None: the limit is the smallest
    size tested, so the true limit may lie lower); ``wrong_effect_cases``: cases naming an effect outside the
    truth, over all sizes (near the limit the right verdicts are the effect or `none`)."""
    rows = sorted(rows, key=lambda r: r["size"])
    ok = [r["n"] > 0 and r["found"] >= share * r["n"] for r in rows]
    first = len(rows)
    while first > 0 and ok[first - 1]:
        first -= 1
    limit = rows[first]["size"] if first < len(rows) else None
    below = rows[first - 1]["size"] if limit is not None and first > 0 else None
    if limit is None and rows:
        below = rows[-1]["size"]
    return dict(limit=limit, below=below, share=share,
                wrong_effect_cases=int(sum(r.get("wrong_effect", 0) for r in rows)))


def score_detection(cases, effect: str, share: float = 0.9) -> dict:
    """Per tested size: cases, found (the effect named), wrong effect (another effect named: counted apart,
    also when the effect is named beside it), `none`, `unexplained` with no effect named, failed; and the limit."""
    rows = {}
    for c in cases:
        r = rows.setdefault(c["size"], dict(size=c["size"], n=0, found=0, wrong_effect=0, none=0,
                                             unexplained_nothing_named=0, failed=0, errors=[]))
        r["n"] += 1
        named = set(c["effects"])
        if c["error"]:
            r["failed"] += 1
        if effect in named:
            r["found"] += 1
            r["errors"].append(parameter_error(effect, c["truth"][effect], c["parameters"][effect]))
        if named - {effect}:
            r["wrong_effect"] += 1
        if c["status"] == "none":
            r["none"] += 1
        elif not named and not c["error"]:
            r["unexplained_nothing_named"] += 1
    out_rows = []
    for r in sorted(rows.values(), key=lambda r: r["size"]):
        errors = r.pop("errors")
        out_rows.append(dict(r, found_share=r["found"] / r["n"], median_parameter_error_rel=_median(errors)))
    return dict(effect=effect, rows=out_rows, **detection_limit(out_rows, share))


def detection_table(det: dict) -> str:
    """The detection-limit table in markdown, with the limit in words under it."""
    b = _benchmark(det["effect"])
    measure = b.measure.replace("|", "\\|")  # a measure such as |tilt| must not split the header's cells
    L = [f"| {measure} | cases | found | share | wrong effect named | `none` | `unexplained`, none named | failed "
         "| median parameter error |", "|---|---|---|---|---|---|---|---|---|"]
    for r in det["rows"]:
        L.append(f"| {b.shown(r['size'])} | {r['n']} | {r['found']} | {r['found_share']:.2f} | {r['wrong_effect']} "
                 f"| {r['none']} | {r['unexplained_nothing_named']} | {r['failed']} | {_fmt(r['median_parameter_error_rel'], '.3f')} |")
    pct = f"{det['share'] * 100:.0f} %"
    if not det["rows"]:
        words = "no finished case (every task failed or none has run yet)"
    elif det["limit"] is None:
        words = f"not found in >= {pct} of the cases at any tested size: the limit is above {b.shown(det['below'])}"
    elif det["below"] is None:
        words = (f"<= {b.shown(det['limit'])} (found in >= {pct} of the cases at every tested size; "
                 "the smallest size tested is an upper bound only)")
    else:
        words = f"between {b.shown(det['below'])} and {b.shown(det['limit'])} (found in >= {pct} from {b.shown(det['limit'])} on)"
    L += ["", f"Detection limit of {det['effect']} ({b.measure}): {words}. "
              f"Cases naming a wrong effect: {det['wrong_effect_cases']}."]
    return "\n".join(L)


def _parse_sizes(text, effect):
    """Sizes of ``--sizes`` (comma-separated text or numbers; > 0, distinct), each checked against the effect's
    bounds; sorted."""
    try:
        values = str(text).split(",") if isinstance(text, str) else list(text)
        sizes = [float(v) for v in values if not isinstance(v, str) or v.strip()]
    except (TypeError, ValueError):
        raise ValueError(f"--sizes {text!r}: comma-separated numbers in the size unit of {effect} expected") from None
    b = _benchmark(effect)
    if not sizes:
        raise ValueError(f"--sizes {text!r}: give at least one size ({b.measure}, {b.unit})")
    bad = [v for v in sizes if not (math.isfinite(v) and v > 0)]
    if bad:
        raise ValueError(f"--sizes: every size must be a finite number > 0 ({b.measure}, {b.unit}), got {bad[0]!r}")
    if len(set(sizes)) != len(sizes):
        raise ValueError(f"--sizes {text!r}: sizes must be distinct")
    for v in sizes:  # an impossible instance fails here, naming the value and the bound, before any work
        for draw_seed in range(8):  # the draws of the other parameters (a sign, a direction) vary with the seed
            try:
                registry.check_parameters(effect, b.draw(np.random.default_rng(draw_seed), v, v))
            except registry.EffectError as exc:
                raise ValueError(f"--sizes {v:g} ({b.measure}): {exc}") from None
    return sorted(sizes)


def _generation_flags(generate_kwargs) -> str:
    """The command-line flags (``--noise-scale``, ``--speeds``) that :func:`generation_options` turned into
    ``generate_kwargs`` ('' for the defaults)."""
    gk = generate_kwargs or {}
    flags = ""
    if "noise_position_m" in gk:
        flags += f" --noise-scale {gk['noise_position_m'] / NOISE_POSITION_M:g}"
    if "speeds" in gk:
        flags += f" --speeds {len(gk['speeds'])}"
    return flags


def _generation_text(generate_kwargs) -> str:
    """The noise levels and speeds a run's folders were generated with, in words."""
    gk = generate_kwargs or {}
    pos, rel = gk.get("noise_position_m", NOISE_POSITION_M), gk.get("noise_coefficient_rel", NOISE_COEFFICIENT_REL)
    return (f"Noise {pos * 1e6:g} um on positions, {rel * 100:g} % on coefficients; speeds "
            f"{', '.join(map(str, gk.get('speeds', GEN_SPEEDS)))} rev/s.")


def run_detection_limits(effect: str, sizes, n_cases: int, seed: int, out_dir, log=print, generate_kwargs=None,
                         workers=None, scheduler=None, share: float = 0.9):
    """``n_cases`` cases of ``effect`` alone at every size of ``sizes`` (case k of every size: seed S + k), diagnosed
    blind through the sweep layer; writes ``detection.json`` and ``detection_limits.md`` into ``out_dir``."""
    from ..sweep import run_sweep

    sizes = _parse_sizes(sizes, effect)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    # ids (the sweep's order) put case k of every size before case k + 1 of any: an interrupted run has as
    # many cases at every size
    m = len(sizes)
    tasks = [dict(id=k * m + j, out_root=str(out / "cases"), seed=seed + k, index=k * m + j,
                  generate_kwargs=generate_kwargs, types=[[effect]], size=s)
             for k in range(n_cases) for j, s in enumerate(sizes)]
    t0 = time.perf_counter()
    sweep = run_sweep(_case_task, tasks, workers=workers, scheduler=scheduler, out=out / "cases.jsonl", seed=seed,
                      desc=f"detection limits of {effect}")
    cases = sorted(sweep.values(), key=lambda c: c["index"])
    for c in cases:
        _progress(log, c, t0)
    for f in sweep.failures:
        log(f"case {f.task.get('index')}: FAILED in the worker: {f.error}")
    det = score_detection(cases, effect, share)
    det["settings"] = dict(seed=seed, n_cases=n_cases, sizes=sizes, generate_kwargs=generate_kwargs or {},
                           gen_mesh=GEN_MESH, gen_orbit_mesh=GEN_ORBIT_MESH, failed_tasks=len(sweep.failures),
                           wall_s=sweep.wall_s, n_workers=sweep.n_workers)
    (out / "detection.json").write_text(json.dumps({"detection": det, "cases": cases}, indent=2, default=float) + "\n")
    cmd = (f"rotorbearing blind-benchmark --detection-limits {effect} --sizes {','.join(map(repr, sizes))} "
           f"--cases {n_cases} --seed {seed}" + _generation_flags(generate_kwargs))
    (out / "detection_limits.md").write_text(f"# Detection limit of {effect}\n\n`{cmd}`\n\n"
                                             f"{_generation_text(generate_kwargs)}\n\n" + detection_table(det) + "\n")
    return det, cases


# ---------------------------------------------------------------------------------------------
# the runs
# ---------------------------------------------------------------------------------------------
def _case_task(task, rng):
    """One blind case in a sweep worker (generation and diagnosis both happen inside the worker)."""
    return run_case(task["out_root"], task["seed"], task["index"], task.get("generate_kwargs"), task.get("withhold"),
                    task.get("withheld_only", False), types=task.get("types"), size_scale=task.get("size_scale", 1.0),
                    size=task.get("size"))


def run_benchmark(n_cases: int, seed: int, out_dir, log=print, generate_kwargs=None, start: int = 0,
                  workers=None, scheduler=None, withhold=None, withheld_only=False, combinations="standard",
                  size_scale: float = 1.0):
    """Run cases ``start .. start + n_cases - 1`` through the sweep layer (:func:`rotorbearing.sweep.run_sweep`).

    Finished cases are stored in ``out_dir/cases.jsonl`` as they complete, so an interrupted benchmark
    resumes; ``workers``/``scheduler`` as in the sweep layer (1: plain loop; default: local Dask cluster).
    ``combinations``, ``size_scale`` and ``generate_kwargs`` (e.g. :func:`generation_options`): the harder cases.
    """
    from ..sweep import run_sweep

    types = case_types(withhold, withheld_only, combinations)  # a bad option fails here, before any work
    _check_size_scale(size_scale)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tasks = [dict(id=i, out_root=str(out / "cases"), seed=seed + i, index=i, generate_kwargs=generate_kwargs,
                  withhold=withhold, withheld_only=withheld_only, types=[list(t) for t in types], size_scale=size_scale)
             for i in range(start, start + n_cases)]
    t0 = time.perf_counter()
    sweep = run_sweep(_case_task, tasks, workers=workers, scheduler=scheduler, out=out / "cases.jsonl", seed=seed,
                      desc="blind benchmark")
    cases = sweep.values()
    for c in cases:
        _progress(log, c, t0)
    for f in sweep.failures:
        log(f"case {f.task.get('index')}: FAILED in the worker: {f.error}")
    summary = _write(out, cases, dict(seed=seed, withhold=withhold, withheld_only=withheld_only,
                                      combinations=combinations, size_scale=size_scale,
                                      generate_kwargs=generate_kwargs or {}))
    summary["sweep"] = dict(backend=sweep.backend, n_workers=sweep.n_workers, wall_s=sweep.wall_s,
                            startup_s=sweep.startup_s, failed_tasks=len(sweep.failures))
    return summary, cases


def _progress(log, c, t0):
    log(f"case {c['index']:3d}: truth {'+'.join(c['truth']) or 'none'} -> {'+'.join(c['effects']) or '-'} ({c['status']})"
        f"{' ERROR ' + c['error'] if c['error'] else ''}  gen {c['generate_s']:.0f} s, diag {c['diagnose_s']:.0f} s "
        f"[{time.perf_counter() - t0:.0f} s]")


#: the run settings stored in benchmark.json (and read back by :func:`rescore`)
_RUN_KEYS = ("seed", "withhold", "withheld_only", "combinations", "size_scale", "generate_kwargs")


def _write(out, cases, run=None):
    cases = sorted(cases, key=lambda c: c["index"])
    summary = score(cases)
    run = run or {}
    types = case_types(run.get("withhold"), run.get("withheld_only", False), run.get("combinations", "standard"))
    gen = dict(mesh=GEN_MESH, orbit_mesh=GEN_ORBIT_MESH, speeds=GEN_SPEEDS, noise_position_m=NOISE_POSITION_M,
               noise_coefficient_rel=NOISE_COEFFICIENT_REL) | dict(run.get("generate_kwargs") or {})
    role = SEED_ROLES.get(run.get("seed"), "not recorded in SEED_ROLES")
    (out / "benchmark.json").write_text(json.dumps({"summary": summary, "cases": cases, "settings": dict(
        case_types=[list(t) for t in types], gen_mesh=gen["mesh"], gen_orbit_mesh=gen["orbit_mesh"],
        gen_speeds=gen["speeds"], noise_position_m=gen["noise_position_m"],
        noise_coefficient_rel=gen["noise_coefficient_rel"], seed_role=role, **run)}, indent=2, default=float) + "\n")
    doc = (__doc__ or "").strip()
    settings = (f"seed {run.get('seed')} ({role}); case types: {', '.join('+'.join(t) for t in types)}\n"
                f"sizes (size scale {run.get('size_scale', 1.0):g}):\n{ranges_text(run.get('size_scale', 1.0))}\n"
                f"noise {gen['noise_position_m'] * 1e6:g} um on positions, {gen['noise_coefficient_rel'] * 100:g} % on "
                f"coefficients; speeds {', '.join(map(str, gen['speeds']))} rev/s")
    (out / "benchmark.md").write_text("# Blind benchmark of `rotorbearing diagnose`\n\n" + table(summary, cases) +
                                      "\n\n## Settings\n\n```\n" + settings + "\n\n" + doc + "\n```\n")
    return summary


def rescore(out_dir):
    """Score a finished benchmark folder again (e.g. after a change of the metrics) from its cases.jsonl and the
    cases' diagnosis.json, without running anything; rewrites benchmark.json/.md."""
    out = Path(out_dir)
    cases = []
    for line in (out / "cases.jsonl").read_text().splitlines():
        rec = json.loads(line)
        c = rec.get("result")
        if not c:
            continue
        diag = out / "cases" / f"case_{c['index']:03d}" / "diagnosis" / "diagnosis.json"
        if diag.exists():
            c["accepted_held_out"] = accepted_held_out(json.loads(diag.read_text()))
        cases.append(c)
    old = json.loads((out / "benchmark.json").read_text()).get("settings", {}) if (out / "benchmark.json").exists() else {}
    summary = _write(out, cases, {k: old[k] for k in _RUN_KEYS if k in old})
    return summary, sorted(cases, key=lambda c: c["index"])


def parser() -> argparse.ArgumentParser:
    """The parser of `rotorbearing blind-benchmark`."""
    p = argparse.ArgumentParser(prog="rotorbearing blind-benchmark", formatter_class=argparse.ArgumentDefaultsHelpFormatter,
                                description="Random hidden effects through the virtual rig, diagnosed blind, scored.")
    p.add_argument("--cases", type=int, default=10,
                   help="number of generated folders (each one diagnosis); with --detection-limits: per size")
    tuning = ", ".join(str(k) for k, v in SEED_ROLES.items() if v.startswith("tuning"))
    p.add_argument("--seed", type=int, default=0,
                   help=f"benchmark seed (effects, sizes, noise; case i uses seed + i); tuning seeds {tuning}, "
                        f"test seed {TEST_SEED}, detection-limit seed {DETECTION_SEED} (docs/blind_benchmark_seeds.md)")
    p.add_argument("--out", required=True, help="output folder: the cases, cases.jsonl (resumable), the table")
    p.add_argument("--start", type=int, default=0, help="first case index (to split a benchmark over runs)")
    p.add_argument("--rescore", action="store_true", help="only score the finished cases in --out again")
    p.add_argument("--withhold", choices=registry.names(), default=None,
                   help="leave-one-effect-out: the diagnosis's candidate list lacks this effect (the cases may hold "
                        "it; the right verdict on those is `unexplained` with no effect named in its place)")
    p.add_argument("--withheld-only", action="store_true",
                   help="with --withhold: only case types that hold the withheld effect (default: every case type)")
    g = p.add_argument_group("harder cases")
    g.add_argument("--combinations", choices=COMBINATIONS, default="standard",
                   help="case types: the standard mix (none, singles, three pairs), no effect in any case (the "
                        "false-alarm rate), or every single effect, pair or triple of the benchmark's effects")
    g.add_argument("--noise-scale", type=float, default=1.0,
                   help="the rig's noise levels (1 um on positions, 3 %% on coefficients) times this factor")
    g.add_argument("--speeds", type=int, default=None, metavar="N",
                   help=f"N of the {len(GEN_SPEEDS)} generation speeds, evenly spread, both ends kept "
                        f"({MIN_SPEEDS} .. {len(GEN_SPEEDS)}; default: all)")
    g.add_argument("--size-scale", type=float, default=1.0,
                   help="every effect's size range times this factor (0 < F <= 1: sizes near the detection limits)")
    d = p.add_argument_group("detection limits")
    d.add_argument("--detection-limits", choices=registry.benchmark_effects(), default=None, metavar="EFFECT",
                   help="N (--cases) cases of EFFECT alone per size of --sizes; prints the table and the limit "
                        f"(the smallest size found in >= 90 %% of the cases); one of {', '.join(registry.benchmark_effects())}")
    d.add_argument("--sizes", default=None, metavar="S1,S2,...",
                   help="with --detection-limits: sizes in the effect's size unit, SI (" + "; ".join(
                       f"{n}: {registry.get(n).benchmark.measure} in {registry.get(n).benchmark.unit}"
                       for n in registry.benchmark_effects()) + ")")
    add_sweep_arguments(p)
    return p


def _check_options(p, ns):
    """Every option checked before any work (exit 2 with the value and the limit)."""
    if ns.cases < 1:
        p.error(f"--cases {ns.cases}: must be >= 1")
    if ns.withheld_only and not ns.withhold:
        p.error("--withheld-only needs --withhold EFFECT")
    try:
        _check_size_scale(ns.size_scale)
        ns.generate_kwargs = generation_options(ns.noise_scale, ns.speeds)
        if ns.detection_limits:
            if ns.sizes is None:
                p.error("--detection-limits needs --sizes S1,S2,...")
            clash = [flag for flag, on in (("--withhold", ns.withhold), ("--combinations", ns.combinations != "standard"),
                                           ("--size-scale", ns.size_scale != 1.0), ("--start", ns.start)) if on]
            if clash:
                p.error(f"--detection-limits draws EFFECT alone at the given sizes: {', '.join(clash)} do not apply")
            ns.sizes = _parse_sizes(ns.sizes, ns.detection_limits)
        elif ns.sizes is not None:
            p.error("--sizes needs --detection-limits EFFECT")
    except (ValueError, registry.EffectError) as exc:
        p.error(str(exc))


def main(argv=None) -> int:
    p = parser()
    ns = p.parse_args(argv)
    if ns.rescore:
        summary, cases = rescore(ns.out)
        print(table(summary, cases))
        return 0
    _check_options(p, ns)
    role = SEED_ROLES.get(ns.seed)
    print(f"seed {ns.seed}: {role or 'not a recorded seed: record its role in docs/blind_benchmark_seeds.md'}"
          + (" -- figures of this run are training-set figures" if role and role.startswith("tuning") else ""),
          file=sys.stderr)
    if ns.detection_limits:
        det, _ = run_detection_limits(ns.detection_limits, ns.sizes, ns.cases, ns.seed, ns.out,
                                      generate_kwargs=ns.generate_kwargs or None, **sweep_options(ns))
        print(detection_table(det))
        print(f"wrote {Path(ns.out) / 'detection.json'} and detection_limits.md")
        return 0
    summary, cases = run_benchmark(ns.cases, ns.seed, ns.out, start=ns.start, withhold=ns.withhold,
                                   withheld_only=ns.withheld_only, combinations=ns.combinations,
                                   size_scale=ns.size_scale, generate_kwargs=ns.generate_kwargs or None,
                                   **sweep_options(ns))
    w = summary.get("withheld")
    if w:
        print(f"withheld {ns.withhold}: {w['unexplained']} of {w['n']} cases holding it called unexplained "
              f"({w['unexplained_rate']:.2f}); right (no effect named in its place) {w['right']} of {w['n']}")
    print(table(summary, cases))
    print(f"wrote {Path(ns.out) / 'benchmark.json'} and benchmark.md")
    return 0


#: cheap generation settings of the blind-benchmark timing (the sweep layer is timed, not the diagnosis)
_BLIND_BENCH_GENERATION = dict(mesh=(32, 6), orbit_mesh=(16, 3), speeds=(3, 5, 8, 12, 20, 40, 100))


def bench_blind(n_cases: int, seed: int = 7) -> None:
    """The blind benchmark's wall time with 2 and with 1 worker(s), side by side in one run."""
    import tempfile

    walls, verdicts = {}, {}
    with tempfile.TemporaryDirectory(prefix="blind_bench_") as tmp:
        for w in (2, 1):
            t0 = time.perf_counter()
            _, cases = run_benchmark(n_cases, seed, Path(tmp) / f"workers{w}", log=lambda *_: None,
                                     generate_kwargs=_BLIND_BENCH_GENERATION, workers=w)
            walls[w] = time.perf_counter() - t0
            verdicts[w] = [c["effects"] for c in cases]
            print(f"blind benchmark {n_cases} cases (cheap generation {_BLIND_BENCH_GENERATION['mesh']}, "
                  f"{len(_BLIND_BENCH_GENERATION['speeds'])} speeds), workers={w}: wall {walls[w]:.1f} s; "
                  f"per-case diagnosis {[round(c['diagnose_s'], 1) for c in cases]} s", flush=True)
    print(f"blind benchmark speed-up with 2 workers: {walls[1] / walls[2]:.2f} x; verdicts identical: "
          f"{verdicts[1] == verdicts[2]}; load average now {os.getloadavg()[0]:.2f}")
