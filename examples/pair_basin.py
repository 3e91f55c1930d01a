"""chi^2 of a set of effects fitted from given start points, on one folder, under the calibrated baseline's sigmas:
to compare the basin a selection path reached with the truth's basin (docs/diagnosis.md, "2026-12-25 (branch
pairpath)"). Every fit gets the selection's correction cycles (``search.corrected_fit``: 3 cycles, 10 steps each,
the last effect profiled first), so the numbers compare like the selection's.

    python examples/pair_basin.py FOLDER EFFECTS START_JSON [EFFECTS START_JSON ...]

EFFECTS: comma-separated effect names (e.g. groove_pressure,angular_misalignment); START_JSON: the model's
nonlinear parameters to start from, e.g. '{"a_x": -1.5e-4, "a_y": 7e-5, "pressure": 1.5e5, "tilt_x": 1e-3,
"tilt_y": -9e-4}' (the misalignment defaults to the calibrated baseline's).
"""
from __future__ import annotations

import json
import sys
import time


def calibrated(folder_path):
    """The problem with the baseline's sigmas and the calibrated baseline, as ``decide.run_diagnosis`` makes them."""
    import dataclasses
    import math

    import numpy as np

    from rotorbearing.datafolder import read_folder
    from rotorbearing.diagnosis import decide
    from rotorbearing.diagnosis.fit import Problem
    from rotorbearing.diagnosis.gap import MODEL_FLOOR, build_observations, direct_coefficient_index
    from rotorbearing.diagnosis.search import corrected_fit

    folder = read_folder(folder_path)
    obs = build_observations(folder)
    problem = Problem(obs, folder.rig)
    base = problem.fit((), decide._initial_theta(obs, folder.rig), max_iter=15, covariance=False)
    base = corrected_fit(problem, (), base, max_iter=6, covariance=True)
    direct_of = direct_coefficient_index(obs)
    co = np.flatnonzero(direct_of >= 0)
    if co.size and "noise_coefficient_rel" in obs.estimated:
        direct = np.abs(base.pred[direct_of[co]])
        ok = direct > 0
        rel = (obs.values[co[ok]] - base.pred[co[ok]]) / direct[ok]
        est = math.sqrt(max(np.mean(rel**2) - MODEL_FLOOR["coefficient_rel"] ** 2, 1e-6))
        obs = dataclasses.replace(obs, estimated={**obs.estimated, "noise_coefficient_rel": est})
    if co.size:
        problem = decide._coefficient_noise_at(problem.with_observations(obs), base.pred)
        base = decide._reweighted(problem, base)
    problem, grown = problem.with_mesh_uncertainty(base.theta)
    if grown:
        base = decide._reweighted(problem, base)
    return problem, base


def fit_from(problem, base, effects, start):
    from rotorbearing.diagnosis.search import FINE_FIT_MAX_ITER, corrected_fit

    theta = {**base.theta, **start}
    f = problem.fit(effects, theta, max_iter=FINE_FIT_MAX_ITER, covariance=False, corrections=base.corrections)
    f = corrected_fit(problem, effects, f, max_iter=FINE_FIT_MAX_ITER, profile_first=True)
    return f


def main(argv):
    problem, base = calibrated(argv[0])
    print(json.dumps(dict(effects=[], chi2=base.chi2, bic=base.bic(), theta=base.theta)), flush=True)
    for eff_text, start_text in zip(argv[1::2], argv[2::2]):
        effects = tuple(e for e in eff_text.split(",") if e)
        c0 = time.process_time()
        f = fit_from(problem, base, effects, json.loads(start_text))
        print(json.dumps(dict(effects=list(effects), start=json.loads(start_text), chi2=f.chi2, bic=f.bic(),
                              dbic_vs_baseline=f.bic() - base.bic(), theta=f.theta, cpu_s=time.process_time() - c0,
                              solves=problem.bearing_solves)), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
