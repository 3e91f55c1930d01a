"""Diagnose one folder and write its verdict as JSON (status, effects, parameters with their standard errors,
misalignment, bearing solves, CPU seconds), for the fixed verdict set's side-by-side comparison of two code
versions (docs/performance.md, "Diagnosis"); ``--compare A.json B.json`` prints how far B moved from A in
units of A's standard errors (a direction pair whose sign does not matter, the tilt's: its registry search axis has
period pi, is compared with B's pair or its negative, whichever is nearer).

    python examples/verdict_set.py run FOLDER OUT.json
    python examples/verdict_set.py compare A.json B.json
"""
from __future__ import annotations

import json
import os
import sys
import time


def run(folder, out):
    from rotorbearing.diagnosis import diagnose
    from rotorbearing.diagnosis.result import jsonable

    load0 = os.getloadavg()
    c0, t0 = time.process_time(), time.perf_counter()
    r = diagnose(folder, None, plots=False, log=False)
    cpu, wall = time.process_time() - c0, time.perf_counter() - t0
    v = r.verdict
    params = {}
    for d in v.details:
        for name, value in d["parameters"].items():
            ci = d["parameters_ci95"].get(name)
            params[f"{d['name']}.{name}"] = jsonable((value, None if ci is None else ci / 1.96))  # inf SE: null
    for k, name in enumerate(("a_x", "a_y")):
        ci = r.final_misalignment_ci95_m[k]
        params[name] = jsonable((r.final_misalignment_m[k], None if ci is None else ci / 1.96))
    intervals = {f"{d['name']}.{name}": iv for d in v.details for name, iv in d.get("parameters_interval95", {}).items()}
    sizes = [dict(effect=t["name"], on_top_of=t.get("on_top_of"), qualifies=t.get("qualifies"), **t["size_test"])
             for rnd in r.rounds for t in rnd.tried if t.get("size_test", {}).get("profile_chi2_rise")]
    rec = dict(folder=str(folder), status=v.status, effects=list(v.effects), parameters=params,
               intervals95=jsonable(intervals), size_tests=jsonable(sizes), summary=v.summary,
               bearing_solves=r.bearing_solves, model_evaluations=r.model_evaluations, cpu_s=cpu, wall_s=wall,
               load_before=load0, load_after=os.getloadavg())
    with open(out, "w") as f:
        json.dump(rec, f, indent=1)
    print(json.dumps(rec))


def _sign_symmetric_pairs(names):
    """Pairs of ``names`` ("effect.tilt_x_rad", "effect.tilt_y_rad": the verdict's names, the registry's search-axis
    names plus a unit) that act alike with both signs (a direction search axis of period pi)."""
    import math

    from rotorbearing import effects as registry

    def verdict_name(effect, axis_name):
        hits = [n for n in names if n == f"{effect}.{axis_name}" or n.startswith(f"{effect}.{axis_name}_")]
        return hits[0] if len(hits) == 1 else None

    pairs = []
    for effect in registry.names():
        for axis in registry.get(effect).search or ():
            if axis.kind == "direction" and abs(axis.period - math.pi) < 1e-12:
                pair = tuple(verdict_name(effect, n) for n in axis.names)
                if None not in pair:
                    pairs.append(pair)
    return pairs


def _aligned(a_params, b_params):
    """B's parameters with each sign-symmetric pair negated where its negative is nearer A's (in A's SEs)."""
    out = dict(b_params)
    for px, py in _sign_symmetric_pairs(list(a_params)):
        if not all(n in a_params and n in b_params for n in (px, py)):
            continue
        (ax, sx), (ay, sy) = a_params[px], a_params[py]
        bx, by = b_params[px][0], b_params[py][0]
        d_same = ((bx - ax) / sx) ** 2 + ((by - ay) / sy) ** 2
        d_flip = ((-bx - ax) / sx) ** 2 + ((-by - ay) / sy) ** 2
        if d_flip < d_same:
            out[px], out[py] = [-bx, b_params[px][1]], [-by, b_params[py][1]]
            print(f"  ({px}, {py}): B's pair negated (the effect is sign-symmetric)")
    return out


def compare(a_path, b_path):
    a, b = (json.load(open(p)) for p in (a_path, b_path))
    b["parameters"] = _aligned(a["parameters"], b["parameters"])
    same = (a["status"], sorted(a["effects"])) == (b["status"], sorted(b["effects"]))
    print(f"{os.path.basename(a['folder'])}: {a['status']} {a['effects']} -> {b['status']} {b['effects']}; "
          f"same status and effects: {same}")
    worst = 0.0
    for name, (va, sa) in a["parameters"].items():
        if name not in b["parameters"]:
            print(f"  {name}: missing in B")
            continue
        vb, _ = b["parameters"][name]
        n_se = abs(vb - va) / sa if sa else float("nan")  # sa None: A's SE unbounded (not identified)
        worst = max(worst, n_se) if n_se == n_se else worst
        print(f"  {name}: {va:.6g} -> {vb:.6g} (SE {'not identified' if sa is None else format(sa, '.3g')}): {n_se:.2f} SE")
    print(f"  largest move {worst:.2f} SE; solves {a['bearing_solves']} -> {b['bearing_solves']} "
          f"({b['bearing_solves'] / a['bearing_solves']:.3f}); CPU {a['cpu_s']:.0f} s -> {b['cpu_s']:.0f} s "
          f"({a['cpu_s'] / b['cpu_s']:.2f}x faster)")


if __name__ == "__main__":
    if sys.argv[1] == "run":
        run(sys.argv[2], sys.argv[3])
    else:
        compare(sys.argv[2], sys.argv[3])
