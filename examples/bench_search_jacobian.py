"""The search's brief fits with a finite-difference Jacobian at every accepted step ("full", the earlier path)
against one finite-difference Jacobian and Broyden rank-one updates ("broyden"), side by side in one process:
CPU seconds (time.process_time), bearing solves, the end point's chi^2 and its distance to the other path's
end point in the search's basin metric (search.SPACES: 30 % of size, 20 degrees of direction; <= 1 is the
same basin).

Every start of each candidate's search grid, on the coarse model (16 x 3) with the corrections frozen at the
baseline (as the search's starts run: profile of the misalignment first, then all, 3 accepted steps each).

    python examples/bench_search_jacobian.py [FOLDER] [CANDIDATE ...]
"""
import os
import sys
import time
from pathlib import Path

import numpy as np

from rotorbearing.datafolder import read_folder
from rotorbearing.diagnosis import limit_blas_threads
from rotorbearing.diagnosis.decide import _initial_theta
from rotorbearing.diagnosis.fit import Problem
from rotorbearing.diagnosis.gap import build_observations
from rotorbearing.diagnosis.search import DEAD_START_ERRORS, SPACES, start_points


def brief_fit(problem, effects, theta, updates):
    theta = problem.fit(effects[:-1], theta, max_iter=3, covariance=False, jacobian_updates=updates).theta
    return problem.fit(effects, theta, max_iter=3, covariance=False, jacobian_updates=updates)


def main(folder_path, candidates):
    limit_blas_threads()
    folder = read_folder(folder_path)
    obs = build_observations(folder)
    problem = Problem(obs, folder.rig, check_mesh=None)
    base = problem.fit((), _initial_theta(obs, folder.rig), max_iter=15, covariance=False)
    problem = problem.with_corrections(problem.corrections_at(base.theta, base.lin, ()))
    base = problem.fit((), base.theta, max_iter=6, covariance=False)
    print(f"folder {Path(folder_path).name}, baseline chi2 {base.chi2:.1f} / {base.n_obs}, "
          f"load average {os.getloadavg()}", flush=True)
    totals = {"full": [0.0, 0], "broyden": [0.0, 0]}
    for c in candidates:
        space = SPACES[c]
        for k, start in enumerate(start_points(space)):
            row = {}
            for updates in ("full", "broyden"):
                s0, t0 = problem.bearing_solves, time.process_time()
                try:
                    f = brief_fit(problem, (c,), {**base.theta, **start}, updates)
                    end = (f.theta, f.chi2)
                except DEAD_START_ERRORS as exc:
                    end = (None, np.inf)
                cpu, solves = time.process_time() - t0, problem.bearing_solves - s0
                totals[updates][0] += cpu
                totals[updates][1] += solves
                row[updates] = (end, cpu, solves)
            (tf, cf), cpu_f, n_f = row["full"]
            (tb, cb), cpu_b, n_b = row["broyden"]
            dist = space.distance(tf, tb) if tf is not None and tb is not None else float("nan")
            print(f"{c:22} start {k:2}: full chi2 {cf:9.1f} {cpu_f:5.1f} s {n_f:6} solves | broyden chi2 {cb:9.1f} "
                  f"{cpu_b:5.1f} s {n_b:6} solves | end points {dist:.2f} apart", flush=True)
    (cf, nf), (cb, nb) = totals["full"], totals["broyden"]
    print(f"total: full {cf:.1f} s CPU, {nf} solves; broyden {cb:.1f} s CPU, {nb} solves; "
          f"ratio {cf / cb:.2f}x CPU, {nf / nb:.2f}x solves; load average {os.getloadavg()}")


if __name__ == "__main__":
    args = sys.argv[1:]
    folder = args[0] if args else Path(__file__).resolve().parents[1] / "models" / "rig_paper_synthetic"
    main(folder, args[1:] or ["angular_misalignment", "viscosity_change", "groove_pressure"])
