"""The baseline gap map of `none` folders at the rig's noise and at doubled noise (issue 13, false alarms).

A `none` folder's verdict is `unexplained` when its calibrated baseline's gap map holds a significant cell
and no candidate qualifies, so the baseline gap map alone measures that kind of false alarm, at ~10 s per
folder instead of minutes for a whole diagnosis. For each folder (made as ``blind.run_case`` makes case i
of ``--combinations none``: same mesh, orbit mesh, speeds, seed S + i) this prints the largest cell of the
baseline gap map twice: with the coefficients' noise sigma taken from the measured direct coefficient (as
before the fix) and from the calibrated model's prediction (``gap.with_coefficient_noise_at``, the fix), and,
for the worst cell, the residual against the noise-free values of the same folder (its noise-free twin:
the generator's report) in units of the noise and model sigmas.

    python examples/noise_false_alarms.py SEED N NOISE_SCALE OUT_DIR
"""
import json
import sys
import time
from pathlib import Path

import numpy as np

from rotorbearing.datafolder import read_folder
from rotorbearing.diagnosis import blind, limit_blas_threads
from rotorbearing.diagnosis.decide import _initial_theta
from rotorbearing.diagnosis.fit import Problem
from rotorbearing.diagnosis.gap import build_observations, gap_map, with_coefficient_noise_at
from rotorbearing.diagnosis.search import corrected_fit
from rotorbearing.virtual_rig import generate

_COEF = {"K": 0, "k": 1, "D": 2, "d": 3}


def baseline(folder, predicted_noise):
    """The calibrated baseline as run_diagnosis makes it (its observations, fit, gap map)."""
    obs = build_observations(folder)
    problem = Problem(obs, folder.rig)
    base = problem.fit((), _initial_theta(obs, folder.rig), max_iter=15, covariance=False)
    base = corrected_fit(problem, (), base, max_iter=6, covariance=True)
    if predicted_noise:
        problem = problem.with_observations(with_coefficient_noise_at(problem.obs, base.pred,
                                                                      folder.rig.noise_coefficient_rel))
        base = problem.fit((), base.theta, max_iter=4, corrections=base.corrections)
    problem, grown = problem.with_mesh_uncertainty(base.theta)
    if grown:
        base = problem.fit((), base.theta, max_iter=4, corrections=base.corrections)
    return problem.obs, base, gap_map(problem.obs, base.z, 0.01)


def noise_free_value(report, obs, i):
    """The noise-free value of coefficient or equilibrium observation i (None for the orbit)."""
    s, name = obs.component[i] if obs.kind[i] in ("eq", "coef") else (None, None)
    if s is None:
        return None
    j = int(np.argmin(np.abs(np.asarray(report.speeds, float) - s)))
    if obs.kind[i] == "coef":
        return float(report.coefficients[j, _COEF[name]])
    rel = report.equilibrium_abs[j] - report.reference_position
    return float(rel[0 if name == "x" else 1])


def main(seed, n, scale, out):
    limit_blas_threads()
    types = blind.case_types(combinations="none")
    kw = dict(mesh=blind.GEN_MESH, orbit_mesh=blind.GEN_ORBIT_MESH, speeds=blind.GEN_SPEEDS)
    kw.update(blind.generation_options(scale))
    rows = []
    for i in range(n):
        effects, a = blind.draw_case(seed + i, i, types)
        t0 = time.process_time()
        report = generate(Path(out) / f"case_{i:03d}" / "data", effect=effects or "none", misalignment_m=a,
                          seed=seed + i, **kw)
        t_gen = time.process_time() - t0
        folder = read_folder(Path(out) / f"case_{i:03d}" / "data")
        row = dict(seed=seed + i, scale=scale, generate_cpu_s=t_gen)
        for label, predicted in (("measured", False), ("predicted", True)):
            t0 = time.process_time()
            obs, base, gm = baseline(folder, predicted)
            worst = max(gm.cells, key=lambda c: c["sigma"])
            idx = [k for k in range(obs.n) if obs.cell[k] == (worst["observable"], worst["range"])]
            detail = []
            for k in idx:
                free = noise_free_value(report, obs, k)
                detail.append(dict(speed=float(obs.speed[k]), measured=float(obs.values[k]), model=float(base.pred[k]),
                                   noise_free=free, sigma_noise=float(obs.sigma_noise[k]),
                                   sigma_model=float(obs.sigma_model[k]), z=float(base.z[k]),
                                   model_error_over_sigma=None if free is None else float((free - base.pred[k]) / obs.sigma[k])))
            row[label] = dict(significant=gm.significant, chi2=float(base.chi2), n=int(obs.n),
                              worst=dict(observable=worst["observable"], range=worst["range"], sigma=worst["sigma"],
                                         chi2=worst["chi2"], n=worst["n"], significant=worst["significant"]),
                              worst_detail=detail, cpu_s=time.process_time() - t0,
                              significant_cells=[(c["observable"], c["range"], round(c["sigma"], 2))
                                                 for c in gm.cells if c["significant"]])
            print(f"seed {seed + i} x{scale:g} {label:9s}: chi2 {base.chi2:6.1f}/{obs.n}, worst {worst['observable']} at "
                  f"{worst['range']} {worst['sigma']:.2f} sigma{' SIGNIFICANT' if gm.significant else ''}; "
                  + "; ".join(f"{d['speed']:g}: z {d['z']:+.2f} (model err {d['model_error_over_sigma']:+.2f})"
                              if d["model_error_over_sigma"] is not None else f"{d['speed']:g}: z {d['z']:+.2f}"
                              for d in detail), flush=True)
        rows.append(row)
        with open(Path(out) / "baseline_gaps.jsonl", "a") as fh:
            fh.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main(int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3]), sys.argv[4])
