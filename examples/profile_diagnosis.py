"""Profile one diagnosis by caller and phase: every bearing evaluation (``JournalBearing.evaluate``) is filed
under its caller -- the first of: mesh uncertainty, nonlinear orbit correction, secant K, D, finite-difference
Jacobian, fine-mesh correction, else the LM evaluation's own Newton -- and its phase (search starts, search
refinement, the selection's own fits), with the wall and CPU seconds spent inside it.

    python examples/profile_diagnosis.py FOLDER [--json OUT]

With ``--phases`` it also times every phase as a whole (CPU seconds, exclusive of the phases nested in it):
the search's starts (brief coarse fits), its screening (one fine correction cycle per basin), its refinement
(the remaining cycles), the candidate's own fit after its search (covariance), the held-out fits, the accepted
model's cycles, the backward tests, the gap map and everything else (the baseline, the report's numbers).

Prints a table (``JournalBearing.evaluate`` and, where it exists, ``JournalBearing.forces``, one solve per
state); the counts include the orbit correction's copies of the bearings (which the diagnosis's
``bearing_solves`` counted only from 2026-12-18 on).
"""
from __future__ import annotations

import argparse
import json
import os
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


def install_phase_timers(whole):
    """Wrap the diagnosis's phase functions with CPU timers; a phase's time excludes the phases called in it."""
    from rotorbearing.diagnosis import decide, search

    stack = []

    def timed(label_of, original):
        def wrapper(*a, **k):
            label = label_of(*a, **k)
            c0 = time.process_time()
            stack.append(0.0)  # CPU of nested phases
            try:
                return original(*a, **k)
            finally:
                total = time.process_time() - c0
                nested = stack.pop()
                whole[label][0] += 1
                whole[label][1] += total - nested
                if stack:
                    stack[-1] += total
        return wrapper

    def refine_label(task, rng=None):
        return "search refinement" if task.get("resume") is not None else (
            "search screening" if task.get("cycles") == 1 else "search refinement (no screening)")

    search.coarse_fit_task = timed(lambda *a, **k: "search starts", search.coarse_fit_task)
    search.refine_fit_task = timed(refine_label, search.refine_fit_task)
    original_fit_candidate = decide.fit_candidate

    def fit_candidate(problem, folder_path, effects, candidate, theta, **k):
        if candidate not in search.SPACES:
            return timed(lambda *a, **k: "linear candidate's fit", original_fit_candidate)(
                problem, folder_path, effects, candidate, theta, **k)
        # the search itself is timed by its tasks; what remains in fit_candidate is the covariance fit
        return timed(lambda *a, **k: "candidate's fit after its search", original_fit_candidate)(
            problem, folder_path, effects, candidate, theta, **k)

    decide.fit_candidate = fit_candidate
    decide._held_out = timed(lambda *a, **k: "held-out fits", decide._held_out)
    decide._accept = timed(lambda *a, **k: "accepted model (cycles, covariance)", decide._accept)
    decide._backward_test = timed(lambda *a, **k: "backward tests", decide._backward_test)
    decide.gap_map = timed(lambda *a, **k: "gap maps", decide.gap_map)
    decide._signature = timed(lambda *a, **k: "stand-in signatures", decide._signature)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("folder")
    ap.add_argument("--json", help="write the tables' numbers here")
    ap.add_argument("--phases", action="store_true", help="also time each phase as a whole (module docstring)")
    ap.add_argument("--result", help="write the diagnosis's diagnosis.json content here")
    ap.add_argument("--fit-parts", action="store_true",
                    help="also file the search's fits by stage and part (examples/fit_parts.py)")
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
    if hasattr(JB, "force_derivatives"):  # the analytic Jacobian's states (2026-12-25 on): one solve per state
        JB.force_derivatives = wrap(JB.force_derivatives, lambda r_points, *a, **k: len(r_points))
    from rotorbearing.diagnosis import diagnose

    whole = defaultdict(lambda: [0, 0.0])  # phase -> [calls, exclusive CPU s]
    if args.phases:
        install_phase_timers(whole)
    if args.fit_parts:
        sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
        import fit_parts

        parts, moves = defaultdict(lambda: [0, 0, 0.0, 0, 0]), defaultdict(list)
        fit_parts.install(parts, moves)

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
    if args.phases:
        other = cpu - sum(c for _, c in whole.values())
        print("| phase (whole, exclusive) | calls | CPU s | share of CPU |")
        print("|---|---|---|---|")
        for key, (n, c) in sorted(list(whole.items()) + [("rest (baseline, selection, report)", (1, other))],
                                  key=lambda kv: -kv[1][1]):
            print(f"| {key} | {n} | {c:.1f} s | {100 * c / cpu:.1f} % |")
    if args.fit_parts:
        fit_parts.print_parts(parts, moves, cpu)
    if args.result:
        with open(args.result, "w") as f:
            json.dump({**r.to_json(), "_cpu_s": cpu, "_wall_s": wall, "_load": [load0, list(os.getloadavg())]}, f)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(dict(wall=wall, cpu=cpu, reported=r.bearing_solves, status=r.verdict.status,
                           effects=list(r.verdict.effects), callers=dict(counts), phases=dict(phases), whole=dict(whole),
                           load=os.getloadavg()), f, indent=1)


if __name__ == "__main__":
    main()
