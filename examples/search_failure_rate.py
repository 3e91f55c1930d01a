"""Failure rate and cost of the global search against today's safeguards (docs/diagnosis_search.md).

For each folder (examples/search_folders.py) and its true effect: the baseline calibrated as
run_diagnosis does, then the candidate fitted (a) as run_diagnosis's first round does today (prescan grid,
LM, tilt polish near + far, own correction, rescue start for the groove pressure when chi2/n > 20) and
(b) by diagnosis.search.search_candidate. A result is in the truth's basin when its distance to the truth
(search.SPACES' metric: 30 % of size, 20 degrees of direction up to sign) is <= 1.

    python examples/search_failure_rate.py FOLDERS_ROOT [CASE ...] [--data-start]

--data-start: the search also starts every grid point from the misalignment read from the data
(decide._initial_theta) on the coarse model without the frozen corrections; --profile-first: each brief
fit first fits the misalignment at the start's value of the candidate's parameters.

The safeguards (a) were removed from decide.py when run_diagnosis switched to the search; (a) runs only
at a commit that still has them (c1c8ac0, where docs/diagnosis_search.md was measured), else (b) alone.
"""
import json
import math
import sys
import time
from pathlib import Path

from rotorbearing.datafolder import read_folder, read_truth, truth_effects
from rotorbearing.diagnosis import decide, limit_blas_threads
from rotorbearing.diagnosis.fit import Problem
from rotorbearing.diagnosis.gap import build_observations
from rotorbearing.diagnosis.search import SPACES, corrected_fit, search_candidate

TO_MODEL = {"tilt_x_rad": "tilt_x", "tilt_y_rad": "tilt_y", "factor": "factor", "pressure_Pa": "pressure"}


def baseline(folder):
    obs = build_observations(folder)
    problem = Problem(obs, folder.rig)
    base = problem.fit((), decide._initial_theta(obs, folder.rig), max_iter=15, covariance=False)
    base = corrected_fit(problem, (), base, max_iter=6, covariance=True)
    problem, grown = problem.with_mesh_uncertainty(base.theta)
    problem = problem.with_corrections(base.corrections)
    if grown:
        base = decide._reweighted(problem, base)  # as run_diagnosis: one correction cycle under the new sigmas
    return problem, base


def solves(problem):
    return problem.model.n_force_evaluations + (problem.fine.n_force_evaluations if problem.fine else 0)


def today(problem, base, c):
    eff = (c,)
    saved = problem.get_corrections()
    start = decide._prescan(problem, eff, c, base)
    f = problem.fit(eff, start, max_iter=6, covariance=False)
    tilted = c == "angular_misalignment"
    if tilted:
        f = decide._polish_tilt(problem, eff, f)
    polished = f
    f = decide._refit_corrected(problem, eff, f)
    if tilted:
        f = decide._far_tilt_check(problem, eff, f, polished, saved)
    if f.chi2 / f.n_obs > decide.RESCUE_CHI2_PER_OBS and c in decide.RESCUE_EFFECTS:
        problem.set_corrections(saved)
        r = decide._rescue_fit(problem, eff, c, base, lambda *_: None)
        if r.chi2 < f.chi2:
            f = r
    problem.set_corrections(saved)
    return f.theta, f.chi2


def main(root, names, data_start=False, profile_first=False, search_only=False, cycles=2, today_only=False):
    limit_blas_threads()
    rows = []
    for d in sorted(Path(root).glob("case_*")):
        if names and d.name not in names:
            continue
        folder = read_folder(d)
        (c, params), = truth_effects(read_truth(d)).items()
        truth = {TO_MODEL[k]: v for k, v in params.items()}
        space = SPACES[c]
        t0 = time.process_time()
        problem, base = baseline(folder)
        t_base = time.process_time() - t0
        row = dict(case=d.name, effect=c, truth=truth, baseline_chi2=base.chi2, n_obs=base.n_obs, baseline_cpu_s=t_base)
        methods = ("today", "search") if hasattr(decide, "_prescan") and not search_only else ("search",)
        for method in [m for m in methods if not (today_only and m == "search")]:
            s0, t0 = solves(problem), time.process_time()
            if method == "today":
                theta, chi2 = today(problem, base, c)
                extra = {}
            else:
                nz = [decide._initial_theta(problem.obs, folder.rig)] if data_start else []
                res = search_candidate(problem, d, (), c, base.theta, nuisance_starts=nz,
                                       profile_first=profile_first, cycles=cycles)
                theta, chi2 = res.x, res.fun
                extra = dict(bearing_solves=res.bearing_solves, n_starts=res.n_starts, n_fits=res.n_fits, n_basins=len(res.basins),
                             truth_basin_found=any(space.distance(b.x, truth) <= 1 or (
                                 b.refined_x is not None and space.distance(b.refined_x, truth) <= 1)
                                                   for b in res.basins),
                             basins=[dict(coarse=b.fun, refined=b.refined_fun, n=b.n_members,
                                          x={k: b.x[k] for k in space.names}) for b in res.basins])
            row[method] = dict(theta={k: theta[k] for k in space.names}, chi2=chi2,
                               distance_to_truth=space.distance(theta, truth),
                               in_truth_basin=space.distance(theta, truth) <= 1,
                               cpu_s=time.process_time() - t0, **({"bearing_solves": solves(problem) - s0} | extra))
        print(json.dumps(row), flush=True)
        rows.append(row)
    return rows


if __name__ == "__main__":
    args = sys.argv[1:]
    main(args[0], [a for a in args[1:] if not a.startswith("--")], data_start="--data-start" in args,
         profile_first="--profile-first" in args, search_only="--search-only" in args, today_only="--today-only" in args,
         cycles=int(next((a.split("=")[1] for a in args if a.startswith("--cycles=")), 2)))
