"""Profile one diagnosis by caller and phase: every bearing evaluation (``JournalBearing.evaluate``) is filed
under its caller -- the first of: mesh uncertainty, nonlinear orbit correction, secant K, D, finite-difference
Jacobian, fine-mesh correction, else the LM evaluation's own Newton -- and its phase (search starts, search
refinement, the selection's own fits), with the wall and CPU seconds spent inside it.

    python examples/profile_diagnosis.py FOLDER [--json OUT]

Prints a table (``JournalBearing.evaluate`` and, where it exists, ``JournalBearing.forces``, one solve per
state); the counts include the orbit correction's copies of the bearings (which the diagnosis's
``bearing_solves`` counted only from 2026-12-18 on).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from collections import defaultdict

from rotorbearing import bearing as bearing_module

CALLERS = (("with_mesh_uncertainty", "mesh uncertainty"), ("_nonlinear_harmonics", "nonlinear orbit correction"),
           ("secant_coefficients", "secant K, D"), ("_jacobian", "finite-difference Jacobians"),
           ("parameter_sensitivities", "analytic sensitivities"), ("corrections_at", "fine-mesh correction"))
PHASES = (("coarse_fit_task", "search starts"), ("refine_fit_task", "search refinement"))


def classify(frame):
    names = set()
    while frame is not None:
        names.add(frame.f_code.co_name)
        frame = frame.f_back
    caller = next((label for fn, label in CALLERS if fn in names), "LM evaluations' Newton")
    phase = next((label for fn, label in PHASES if fn in names), "selection fits")
    return caller, phase


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("folder")
    ap.add_argument("--json", help="write the tables' numbers here")
    ap.add_argument("--result", help="write the diagnosis's diagnosis.json content here")
    args = ap.parse_args(argv)
    counts = defaultdict(lambda: [0, 0.0, 0.0])
    phases = defaultdict(lambda: [0, 0.0, 0.0])
    def wrap(original, n_solves):
        def counted(self, *a, **k):
            w0, c0 = time.perf_counter(), time.process_time()
            try:
                return original(self, *a, **k)
            finally:
                dw, dc = time.perf_counter() - w0, time.process_time() - c0
                caller, phase = classify(sys._getframe(1))
                for d, key in ((counts, caller), (phases, phase)):
                    d[key][0] += n_solves(*a, **k)
                    d[key][1] += dw
                    d[key][2] += dc
        return counted

    JB = bearing_module.JournalBearing
    JB.evaluate = wrap(JB.evaluate, lambda *a, **k: 1)
    if hasattr(JB, "forces"):  # the batch of force solves (2026-12-18 on): one solve per state
        JB.forces = wrap(JB.forces, lambda r_points, *a, **k: len(r_points))
    from rotorbearing.diagnosis import diagnose

    import os
    load0 = list(os.getloadavg())
    w0, c0 = time.perf_counter(), time.process_time()
    r = diagnose(args.folder, None, plots=False, log=False)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    total = sum(v[0] for v in counts.values())
    print(f"verdict: {r.verdict.status} ({', '.join(r.verdict.effects) or '-'}); wall {wall:.1f} s, CPU {cpu:.1f} s; "
          f"bearing_solves reported {r.bearing_solves}, evaluations counted {total}; load {os.getloadavg()}")
    for title, d in (("caller", counts), ("phase", phases)):
        print(f"| {title} | bearing evaluations | share | CPU s inside | share of CPU |")
        print("|---|---|---|---|---|")
        for key, (n, w, c) in sorted(d.items(), key=lambda kv: -kv[1][2]):
            print(f"| {key} | {n:,} | {100 * n / max(total, 1):.1f} % | {c:.1f} s | {100 * c / cpu:.1f} % |")
    if args.result:
        with open(args.result, "w") as f:
            json.dump({**r.to_json(), "_cpu_s": cpu, "_wall_s": wall, "_load": [load0, list(os.getloadavg())]}, f)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(dict(wall=wall, cpu=cpu, reported=r.bearing_solves, status=r.verdict.status,
                           effects=list(r.verdict.effects), callers=dict(counts), phases=dict(phases),
                           load=os.getloadavg()), f, indent=1)


if __name__ == "__main__":
    main()
