"""Where the global search's fits spend their bearing solves and CPU, part by part (docs/performance.md,
"Diagnosis", 2026-12-18 late evening): every :meth:`Problem.fit` and :meth:`Problem.corrections_at` of the
search is filed under its stage (brief fits of the starts, screening, refinement) and its part (the profile of
the other parameters, the joint fit, the fine tasks' first one-step fit, the fine-mesh corrections).

    python examples/fit_parts.py search ROOT CASE ... [search_failure_rate flags]   # search only
    python examples/profile_diagnosis.py FOLDER --phases --fit-parts                  # whole diagnosis

Also counts each part's accepted steps and model evaluations, its bearing solves in Jacobian columns against those
of its other evaluations (start and trial points), how far each profile moved the misalignment and the accepted
effects (in units of their finite-difference steps: was the profile paid for nothing?), and after each search which
screened basins ended within one radius of a better one. ``FIT_PARTS_TRACE=1`` prints chi^2 at every accepted point
of the screening's and refinement's fits.
"""
from __future__ import annotations

import os
import sys
import time
from collections import defaultdict
from pathlib import Path


#: FIT_PARTS_TRACE=1: print chi2 at every accepted point of the screening's and refinement's fits
TRACE = os.environ.get("FIT_PARTS_TRACE", "0") == "1"
trace = []
in_jacobian, current = [False], [None]
split = defaultdict(lambda: [0, 0])  # (stage, part) -> [solves in Jacobian columns, in other evaluations]


def _stage(frame, effects_arg):
    """(stage, part) of a fit called from ``frame``."""
    in_corrected = False
    while frame is not None:
        name = frame.f_code.co_name
        if name == "corrected_fit":
            in_corrected = True
        if name in ("coarse_fit_task", "refine_fit_task"):
            task = frame.f_locals.get("task", {})
            task_effects = tuple(frame.f_locals.get("effects") or task.get("effects") or ())
            if name == "coarse_fit_task":
                stage = "brief fits"
            else:
                stage = "refinement" if task.get("resume") is not None or task.get("cycles", 2) != 1 else "screening"
            if effects_arg is None:
                return stage, "fine-mesh corrections"
            if stage != "brief fits" and not in_corrected:
                return stage, "first one-step fit"
            return stage, "profile" if len(tuple(effects_arg)) < len(task_effects) else "joint fit"
        frame = frame.f_back
    return "outside the search", "corrections" if effects_arg is None else "fits"


def install(parts, moves):
    """Wrap Problem.fit and Problem.corrections_at; ``parts[(stage, part)] = [calls, solves, CPU s, steps]``,
    ``moves[stage]``: per profile the largest move of a profiled parameter in units of its step."""
    from rotorbearing.diagnosis import fit as fit_module

    P = fit_module.Problem
    original_fit, original_corrections = P.fit, P.corrections_at
    depth = [0]

    def counted(original, is_fit):
        def wrapper(self, *a, **k):
            if depth[0]:
                return original(self, *a, **k)
            effects = (a[0] if a else k.get("effects")) if is_fit else None
            key = _stage(sys._getframe(1), effects)
            s0, c0, e0 = self.bearing_solves, time.process_time(), self.nfev
            del trace[:]
            current[0] = key
            depth[0] += 1
            try:
                out = original(self, *a, **k)
            finally:
                depth[0] -= 1
                row = parts[key]
                row[0] += 1
                row[1] += self.bearing_solves - s0
                row[2] += time.process_time() - c0
                row[4] += self.nfev - e0
            if is_fit:
                parts[key][3] += out.iterations
                if TRACE and key[0] in ("screening", "refinement") and key[1] != "first one-step fit":
                    print(f"  [{key[0]} {key[1]}] chi2 at accepted points: "
                          f"{' '.join(f'{v:.2f}' for v in trace)} -> {out.chi2:.2f} ({out.message})", flush=True)
                if key[1] == "profile":
                    theta0 = a[1] if len(a) > 1 else k.get("theta0")
                    spec = fit_module.nl_spec(tuple(effects))
                    moves[key[0]].append(max(abs(float(out.theta[n]) - float(theta0.get(n, d))) / step
                                             for n, d, step, *_ in spec))
            return out
        return wrapper

    import scipy.optimize

    original_lsq = scipy.optimize.least_squares

    def traced_lsq(fun, x0, *a, jac=None, **k):
        def traced_jac(x, *ja):  # least_squares asks for a Jacobian at the start and at every accepted point
            r = fun(x)  # the fit's residuals there are cached: no evaluation
            trace.append(float(r @ r))
            in_jacobian[0] = True
            try:
                return jac(x, *ja)
            finally:
                in_jacobian[0] = False
        return original_lsq(fun, x0, *a, jac=traced_jac if callable(jac) else jac, **k)

    scipy.optimize.least_squares = traced_lsq
    original_evaluate = P.evaluate

    def evaluate(self, *a, **k):  # solves of the Jacobians' columns against those of trial steps
        s0 = self.bearing_solves
        try:
            return original_evaluate(self, *a, **k)
        finally:
            split[current[0]][0 if in_jacobian[0] else 1] += self.bearing_solves - s0

    P.evaluate = evaluate
    P.fit = counted(original_fit, True)
    P.corrections_at = counted(original_corrections, False)
    _report_duplicates()
    if TRACE:
        _trace_cycles()


def _trace_cycles():
    """``FIT_PARTS_TRACE=1``: print the fine model's chi^2 along every correction cycle's accepted points, the
    rejected trials and why the cycles stopped (where corrected_fit keeps a trace: diagnosis/cycles.py)."""
    import inspect

    from rotorbearing.diagnosis import search

    original = search.corrected_fit
    if "trace" not in inspect.signature(original).parameters:
        return

    def traced(problem, effects, fit, **k):
        paths = []
        out = original(problem, effects, fit, trace=paths, **k)
        for r in paths:
            print(f"  [cycles {'+'.join(effects) or 'baseline'}] fine chi2 at accepted points: "
                  f"{' '.join(f'{v:.2f}' for v in r.values)}; {r.cycles} refit(s), {r.rejected} rejected trial(s), "
                  f"{r.refreshes} refresh(es), stopped: {r.stopped}", flush=True)
        return out

    search.corrected_fit = traced


def _report_duplicates():
    """After every global search: which screened basins ended within one radius of a better screened one (the
    same basin after one cycle), and whether the refined ones did."""
    from rotorbearing.diagnosis import search

    original = search.global_search

    def reporting(fit_task, refine_task, base_task, space, **k):
        res = original(fit_task, refine_task, base_task, space, **k)
        radius = k.get("radius", 1.0)
        done = sorted((b for b in res.basins if b.screened_fun is not None), key=lambda b: b.screened_fun)
        dup = [any(space.distance(b.screened["x"], a.screened["x"]) <= radius for a in done[:i])
               for i, b in enumerate(done)]
        refined = [b for b in done if b.refined_fun is not None]
        same = (len(refined) == 2 and space.distance(refined[0].refined_x, refined[1].refined_x) <= radius)
        print(f"[search {base_task['effects'][-1]}] basins {len(res.basins)}, screened {len(done)} "
              f"(duplicates of a better screened one: {sum(dup)}; screened chi2 "
              f"{', '.join(f'{b.screened_fun:.1f}' + ('*' if d else '') for b, d in zip(done, dup))}); "
              f"refined {len(refined)}, top two screened the same basin: {len(done) > 1 and dup[1]}, "
              f"refined the same basin: {same}; best {res.fun:.2f}", flush=True)
        return res

    search.global_search = reporting


def print_parts(parts, moves, cpu=None):
    total_s = sum(v[1] for v in parts.values())
    total_c = sum(v[2] for v in parts.values())
    print("| stage | part | calls | accepted steps | model evaluations | bearing solves | share | CPU s | share |")
    print("|---|---|---|---|---|---|---|---|---|")
    for (stage, part), (n, s, c, it, ev) in sorted(parts.items()):
        print(f"| {stage} | {part} | {n} | {it} | {ev} | {s:,} | {100 * s / max(total_s, 1):.1f} % | {c:.1f} | "
              f"{100 * c / max(total_c, 1e-9):.1f} % |")
    print(f"| all | | | | | {total_s:,} | | {total_c:.1f} | |" + (f" (process CPU {cpu:.1f} s)" if cpu else ""))
    print("solves in Jacobian columns / in the other evaluations (start, trial steps): " + "; ".join(
        f"{k[0]} {k[1]} {v[0]:,} / {v[1]:,}" for k, v in sorted(split.items(), key=str) if k))
    for stage, m in sorted(moves.items()):
        if m:
            m = sorted(m)
            print(f"profiles of {stage}: {len(m)}, largest move in steps: median {m[len(m) // 2]:.2f}, "
                  f"< 1 step: {sum(v < 1 for v in m)}, < 0.1 step: {sum(v < 0.1 for v in m)}")


def main(argv):
    if not argv or argv[0] != "search":
        raise SystemExit(__doc__)
    sys.path.insert(0, str(Path(__file__).parent))
    import search_failure_rate as sfr

    parts = defaultdict(lambda: [0, 0, 0.0, 0, 0])
    moves = defaultdict(list)
    install(parts, moves)
    args = argv[1:]
    c0 = time.process_time()
    sfr.main(args[0], [a for a in args[1:] if not a.startswith("--")], profile_first="--profile-first" in args,
             search_only=True, cycles=int(next((a.split("=")[1] for a in args if a.startswith("--cycles=")), 2)))
    print_parts(parts, moves, time.process_time() - c0)


if __name__ == "__main__":
    main(sys.argv[1:])
