"""Blind benchmark: random hidden effects -> virtual rig -> diagnosis (without truth) -> score.

Case i uses seed S + i for everything random in it (effect sizes, misalignment, noise), and its hidden
effect is :data:`CASE_TYPES` [i mod len], so a case does not depend on N or on the order of the runs.

Ranges (uniform unless said; stated in the report):
  misalignment     the paper's a = (-0.15, 0.07) mm plus N(0, 8 um) per component
  angular          |tilt| in [1.0, 2.0] mrad, direction uniform (its effect on equilibria and coefficients
                   grows as tilt^2: below ~0.8 mrad it is within the rig's noise, and `none` is then right)
  third harmonic   backward amplitude [4, 12] N, forward amplitude [0, 0.3] x backward, phases uniform
  viscosity        factor 1 +- [0.10, 0.25] (sign random)
  groove pressure  [0.2, 0.6] bar
  noise            rig.json's: 1 um on positions, 3 % on coefficients (the virtual rig's defaults)

Leave-one-effect-out (``--withhold EFFECT``): the same cases, but the diagnosis's candidate list lacks EFFECT.
On the cases holding it, the right verdict is ``unexplained`` with no effect named in its place; a case where
another effect explains the data within noise is scored apart (:func:`score_withheld`). ``--withheld-only``
keeps only the case types that hold EFFECT (case i is then of type i mod their number).

Generation settings that differ from the diagnosis model (so model-form differences are exercised):
Reynolds mesh :data:`GEN_MESH` (diagnosis: 16x3 fits + 64x12 correction) for equilibria/coefficients;
the orbit by time integration of the nonlinear model (the generator's BDF, 3 revolutions of run-out, 4
recorded revolutions x 64 samples) on :data:`GEN_ORBIT_MESH` (diagnosis: linearised response + a frozen
nonlinear A1 correction on 16x3); speeds :data:`GEN_SPEEDS`. The generator's default truth mesh
(128x16) takes minutes per folder; 80x12 differs from it by < ~1 % in the coefficients (mesh study).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path

import numpy as np

from ..sweep import add_sweep_arguments, sweep_options
from .effects import CANDIDATES

__all__ = ["CASE_TYPES", "case_types", "draw_case", "run_case", "run_benchmark", "score", "main"]

CASE_TYPES = (
    ("none",), ("angular_misalignment",), ("third_harmonic_excitation",), ("viscosity_change",), ("groove_pressure",),
    ("none",), ("angular_misalignment", "third_harmonic_excitation"), ("viscosity_change", "angular_misalignment"),
    ("groove_pressure", "third_harmonic_excitation"), ("angular_misalignment",),
)
GEN_MESH = (80, 12)
GEN_ORBIT_MESH = (32, 6)
GEN_SPEEDS = (3, 4, 5, 6, 8, 10, 12, 15, 20, 25, 30, 40, 50, 70, 100)
PAPER_A = (-0.15e-3, 0.07e-3)


def case_types(withhold=None, withheld_only=False):
    """The case types of a benchmark: :data:`CASE_TYPES`, or with ``withheld_only`` those holding ``withhold``."""
    if withhold is not None and withhold not in CANDIDATES:
        raise ValueError(f"--withhold {withhold!r}: not a candidate effect (one of {', '.join(CANDIDATES)})")
    if withheld_only:
        if withhold is None:
            raise ValueError("withheld_only needs an effect to withhold")
        return tuple(t for t in CASE_TYPES if withhold in t)
    return CASE_TYPES


def draw_case(seed: int, index: int, types=CASE_TYPES):
    """(effect dict, misalignment) of case ``index`` with seed ``seed`` (= S + index); its type is
    ``types[index % len(types)]``."""
    rng = np.random.default_rng(seed)
    kinds = types[index % len(types)]
    effects = {}
    for k in kinds:
        if k == "angular_misalignment":
            m, phi = rng.uniform(1.0e-3, 2.0e-3), rng.uniform(0, 2 * math.pi)
            effects[k] = {"tilt_x_rad": m * math.cos(phi), "tilt_y_rad": m * math.sin(phi)}
        elif k == "third_harmonic_excitation":
            fb = rng.uniform(4.0, 12.0)
            effects[k] = {"backward_amplitude_N": fb, "backward_phase_rad": rng.uniform(-math.pi, math.pi),
                          "forward_amplitude_N": fb * rng.uniform(0, 0.3), "forward_phase_rad": rng.uniform(-math.pi, math.pi)}
        elif k == "viscosity_change":
            effects[k] = {"factor": 1.0 + rng.choice([-1, 1]) * rng.uniform(0.10, 0.25)}
        elif k == "groove_pressure":
            effects[k] = {"pressure_Pa": rng.uniform(0.2e5, 0.6e5)}
    a = (PAPER_A[0] + rng.normal(0, 8e-6), PAPER_A[1] + rng.normal(0, 8e-6))
    return effects, a


def _param_error(name, true, est):
    """Relative error of the effect's size (tilt magnitude; viscosity: of factor - 1; groove pressure; 3X: backward amplitude)."""
    if name == "angular_misalignment":  # of the tilt magnitude (the direction: _tilt_vector_error)
        t = np.hypot(true.get("tilt_x_rad", 0), true.get("tilt_y_rad", 0))
        return float(abs(np.hypot(est["tilt_x_rad"], est["tilt_y_rad"]) - t) / max(t, 1e-12))
    if name == "viscosity_change":
        return float(abs(est["factor"] - true["factor"]) / max(abs(true["factor"] - 1), 1e-12))
    if name == "groove_pressure":
        return float(abs(est["pressure_Pa"] - true["pressure_Pa"]) / max(true["pressure_Pa"], 1e-12))
    if name == "third_harmonic_excitation":
        return float(abs(est["backward_amplitude_N"] - true["backward_amplitude_N"]) / max(true["backward_amplitude_N"], 1e-12))
    return float("nan")


def _tilt_vector_error(true, est):
    """|tilt_est -+ tilt_true| / |tilt_true| (the sign is not identifiable)."""
    t = np.array([true.get("tilt_x_rad", 0), true.get("tilt_y_rad", 0)])
    e = np.array([est["tilt_x_rad"], est["tilt_y_rad"]])
    return float(min(np.linalg.norm(e - t), np.linalg.norm(e + t)) / max(np.linalg.norm(t), 1e-12))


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


def run_case(out_root, seed: int, index: int, generate_kwargs=None, withhold=None, withheld_only=False):
    """Generate case ``index`` and diagnose it blind; with ``withhold`` the diagnosis's candidate list lacks
    that effect (the data may hold it)."""
    from ..datafolder import read_truth, truth_effects
    from ..virtual_rig import generate
    from . import diagnose, limit_blas_threads, stderr_progress

    limit_blas_threads()
    effects, a = draw_case(seed, index, case_types(withhold, withheld_only))
    folder = Path(out_root) / f"case_{index:03d}"
    t0 = time.perf_counter()
    kw = dict(mesh=GEN_MESH, orbit_mesh=GEN_ORBIT_MESH, speeds=GEN_SPEEDS)
    kw.update(generate_kwargs or {})
    generate(folder / "data", effect=effects or "none", misalignment_m=a, seed=seed, **kw)
    t_gen = time.perf_counter() - t0
    t1 = time.perf_counter()
    try:
        cands = tuple(c for c in CANDIDATES if c != withhold)
        res = diagnose(folder / "data", folder / "diagnosis", plots=False, candidates=cands,
                       log=stderr_progress(f"case {index}")).to_json()  # scored from diagnosis.json's content
        err = None
    except Exception as exc:  # noqa: BLE001 - a failed case is scored as wrong, not fatal
        res, err = None, f"{type(exc).__name__}: {exc}"
    t_diag = time.perf_counter() - t1
    truth = truth_effects(read_truth(folder / "data"))  # scoring only, after the diagnosis
    return dict(index=index, seed=seed, truth=truth, truth_misalignment_m=list(a), error=err,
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


def score(cases):
    singles = [c for c in cases if len(c["truth"]) == 1]
    pairs = [c for c in cases if len(c["truth"]) == 2]
    nones = [c for c in cases if len(c["truth"]) == 0]
    top1 = [bool(c["effects"]) and c["effects"][0] == next(iter(c["truth"])) for c in singles]
    exact_single = [set(c["effects"]) == set(c["truth"]) for c in singles]
    set_acc = [set(c["effects"]) == set(c["truth"]) for c in pairs]
    false_alarm = [c["status"] != "none" for c in nones]
    perr, ho, ho_gap, a_err = [], [], [], []
    per_effect = {}
    for c in cases:
        for name, true in c["truth"].items():
            d = per_effect.setdefault(name, {"n": 0, "found": 0, "errors": []})
            d["n"] += 1
            if name in c["effects"]:
                d["found"] += 1
                e = _param_error(name, true, c["parameters"][name])
                perr.append(e)
                d["errors"].append(e)
        for acc in c.get("accepted_held_out", []):
            ho.append(acc["held_out_reduction"])
            if acc["held_out_gap_reduction"] == acc["held_out_gap_reduction"]:
                ho_gap.append(acc["held_out_gap_reduction"])
        if c["misalignment_m"] is not None:
            a_err.append(float(np.hypot(*(np.array(c["misalignment_m"]) - np.array(c["truth_misalignment_m"])))))
    explained_with_gap = sum(1 for c in cases if c["status"] == "explained" and c.get("final_gap_significant"))
    tilt_vec = [_tilt_vector_error(c["truth"]["angular_misalignment"], c["parameters"]["angular_misalignment"])
                for c in cases if "angular_misalignment" in c["truth"] and "angular_misalignment" in c["effects"]]
    med = lambda v: float(np.median(v)) if v else float("nan")  # noqa: E731
    frac = lambda v: float(np.mean(v)) if v else float("nan")  # noqa: E731
    return dict(
        n_cases=len(cases), n_single=len(singles), n_pairs=len(pairs), n_none=len(nones),
        top1_accuracy_single=frac(top1), exact_set_accuracy_single=frac(exact_single),
        set_accuracy_pairs=frac(set_acc), false_alarm_rate_none=frac(false_alarm),
        median_parameter_error_rel=med(perr), median_held_out_reduction=med(ho),
        median_held_out_gap_reduction=med(ho_gap),
        median_misalignment_error_m=med(a_err), median_tilt_vector_error_rel=med(tilt_vec),
        median_diagnose_s=med([c["diagnose_s"] for c in cases]), max_diagnose_s=max([c["diagnose_s"] for c in cases], default=float("nan")),
        median_generate_s=med([c["generate_s"] for c in cases]),
        errors=sum(1 for c in cases if c["error"]),
        explained_with_significant_cell=explained_with_gap,
        withheld=score_withheld(cases),
        per_effect={k: {"n": v["n"], "found": v["found"], "median_parameter_error_rel": med(v["errors"])}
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


def table(summary, cases):
    s = summary
    L = ["| metric | value |", "|---|---|",
         f"| cases (none / single / pairs) | {s['n_cases']} ({s['n_none']} / {s['n_single']} / {s['n_pairs']}) |",
         f"| top-1 accuracy, single effects | {s['top1_accuracy_single']:.2f} |",
         f"| exact-set accuracy, single effects | {s['exact_set_accuracy_single']:.2f} |",
         f"| set accuracy, pairs | {s['set_accuracy_pairs']:.2f} |",
         f"| false-alarm rate, none | {s['false_alarm_rate_none']:.2f} |",
         f"| median parameter error (relative to the effect size) | {s['median_parameter_error_rel']:.3f} |",
         f"| median held-out chi2 reduction (accepted effects, in the round they were accepted) | {s['median_held_out_reduction']:.3f} |",
         f"| median held-out gap reduction (of chi2 - n, the excess over noise) | {s['median_held_out_gap_reduction']:.3f} |",
         f"| median tilt vector error (up to sign; the magnitude is in the parameter error) | {s['median_tilt_vector_error_rel']:.3f} |",
         f"| median misalignment error | {s['median_misalignment_error_m'] * 1e6:.2f} um |",
         f"| diagnosis run time per case (median / max) | {s['median_diagnose_s']:.1f} s / {s['max_diagnose_s']:.1f} s |",
         f"| generation run time per case (median) | {s['median_generate_s']:.1f} s |",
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
    L += [
         "| effect | cases | found | median parameter error |", "|---|---|---|---|"]
    for k, v in s["per_effect"].items():
        L.append(f"| {k} | {v['n']} | {v['found']} | {v['median_parameter_error_rel']:.3f} |")
    L += ["", "| case | truth | diagnosed (status) | parameter errors | remaining gap | diagnose s |",
          "|---|---|---|---|---|---|"]
    for c in cases:
        errs = ", ".join(f"{n} {_param_error(n, t, c['parameters'][n]):.2f}" for n, t in c["truth"].items() if n in c["effects"])
        truth = "+".join((f"{n} (withheld)" if n == c.get("withheld") else n) for n in c["truth"]) or "none"
        shown = "+".join(c["effects"]) or "-"
        if c.get("possible_stand_ins"):
            shown += f" (not named: {'+'.join(c['possible_stand_ins'])})"
        L.append(f"| {c['index']} | {truth} | {shown} ({c['status']}) "
                 f"| {errs} | {c.get('remaining_gap') or ''} | {c['diagnose_s']:.1f} |")
    return "\n".join(L)


def _case_task(task, rng):
    """One blind case in a sweep worker (generation and diagnosis both happen inside the worker)."""
    return run_case(task["out_root"], task["seed"], task["index"], task.get("generate_kwargs"), task.get("withhold"),
                    task.get("withheld_only", False))


def run_benchmark(n_cases: int, seed: int, out_dir, log=print, generate_kwargs=None, start: int = 0,
                  workers=None, scheduler=None, withhold=None, withheld_only=False):
    """Run cases ``start .. start + n_cases - 1`` through the sweep layer (:func:`rotorbearing.sweep.run_sweep`).

    Finished cases are stored in ``out_dir/cases.jsonl`` as they complete, so an interrupted benchmark
    resumes; ``workers``/``scheduler`` as in the sweep layer (1: plain loop; default: local Dask cluster).
    """
    from ..sweep import run_sweep

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    case_types(withhold, withheld_only)  # a bad effect name fails here, before any work
    tasks = [dict(id=i, out_root=str(out / "cases"), seed=seed + i, index=i, generate_kwargs=generate_kwargs,
                  withhold=withhold, withheld_only=withheld_only) for i in range(start, start + n_cases)]
    t0 = time.perf_counter()
    sweep = run_sweep(_case_task, tasks, workers=workers, scheduler=scheduler, out=out / "cases.jsonl", seed=seed,
                      desc="blind benchmark")
    cases = sweep.values()
    for c in cases:
        _progress(log, c, t0)
    for f in sweep.failures:
        log(f"case {f.task.get('index')}: FAILED in the worker: {f.error}")
    summary = _write(out, cases, dict(seed=seed, withhold=withhold, withheld_only=withheld_only))
    summary["sweep"] = dict(backend=sweep.backend, n_workers=sweep.n_workers, wall_s=sweep.wall_s,
                            startup_s=sweep.startup_s, failed_tasks=len(sweep.failures))
    return summary, cases


def _progress(log, c, t0):
    log(f"case {c['index']:3d}: truth {'+'.join(c['truth']) or 'none'} -> {'+'.join(c['effects']) or '-'} ({c['status']})"
        f"{' ERROR ' + c['error'] if c['error'] else ''}  gen {c['generate_s']:.0f} s, diag {c['diagnose_s']:.0f} s "
        f"[{time.perf_counter() - t0:.0f} s]")


def _write(out, cases, run=None):
    cases = sorted(cases, key=lambda c: c["index"])
    summary = score(cases)
    run = run or {}
    types = case_types(run.get("withhold"), run.get("withheld_only", False))
    (out / "benchmark.json").write_text(json.dumps({"summary": summary, "cases": cases, "settings": dict(
        case_types=[list(t) for t in types], gen_mesh=GEN_MESH, gen_orbit_mesh=GEN_ORBIT_MESH,
        gen_speeds=GEN_SPEEDS, **run)}, indent=2, default=float) + "\n")
    doc = (__doc__ or "").strip()
    (out / "benchmark.md").write_text("# Blind benchmark of `rotorbearing diagnose`\n\n" + table(summary, cases) +
                                      "\n\n## Settings\n\n```\n" + doc + "\n```\n")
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
    summary = _write(out, cases, {k: old[k] for k in ("seed", "withhold", "withheld_only") if k in old})
    return summary, sorted(cases, key=lambda c: c["index"])


def parser() -> argparse.ArgumentParser:
    """The parser of `rotorbearing blind-benchmark`."""
    p = argparse.ArgumentParser(prog="rotorbearing blind-benchmark", formatter_class=argparse.ArgumentDefaultsHelpFormatter,
                                description="Random hidden effects through the virtual rig, diagnosed blind, scored.")
    p.add_argument("--cases", type=int, default=10, help="number of generated folders (each one diagnosis)")
    p.add_argument("--seed", type=int, default=0,
                   help="benchmark seed (effects, sizes, noise); seeds 0 and 9100 were used for tuning "
                        "(docs/diagnosis.md): report a seed no development step has seen beside them")
    p.add_argument("--out", required=True, help="output folder: the cases, cases.jsonl (resumable), the table")
    p.add_argument("--start", type=int, default=0, help="first case index (to split a benchmark over runs)")
    p.add_argument("--rescore", action="store_true", help="only score the finished cases in --out again")
    p.add_argument("--withhold", choices=CANDIDATES, default=None,
                   help="leave-one-effect-out: the diagnosis's candidate list lacks this effect (the cases may hold "
                        "it; the right verdict on those is `unexplained` with no effect named in its place)")
    p.add_argument("--withheld-only", action="store_true",
                   help="with --withhold: only case types that hold the withheld effect (default: every case type)")
    add_sweep_arguments(p)
    return p


def main(argv=None) -> int:
    p = parser()
    ns = p.parse_args(argv)
    if ns.rescore:
        summary, cases = rescore(ns.out)
        print(table(summary, cases))
        return 0
    if ns.withheld_only and not ns.withhold:
        p.error("--withheld-only needs --withhold EFFECT")
    summary, cases = run_benchmark(ns.cases, ns.seed, ns.out, start=ns.start, withhold=ns.withhold,
                                   withheld_only=ns.withheld_only, **sweep_options(ns))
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
