"""How far the two-sided mesh uncertainty (fit.CHECK_MESHES) widens the observations' sigmas against the coarser check
mesh alone (main's rule before 2026-12-18 evening: 48x8 by its own Newton), at the truth's parameters of each
synthetic folder (truth.json), per gap-map cell (docs/diagnosis.md, "The mesh uncertainty from both sides").

    python examples/mesh_uncertainty_growth.py FOLDER...
"""
import json, sys, time
from pathlib import Path
import numpy as np
from rotorbearing.datafolder import read_folder
from rotorbearing.diagnosis.gap import build_observations
from rotorbearing.diagnosis.fit import Problem

MODEL = {"tilt_x_rad": "tilt_x", "tilt_y_rad": "tilt_y", "factor": "factor", "pressure_Pa": "pressure"}

def theta_of(truth):
    th = {"a_x": truth["misalignment_m"][0], "a_y": truth["misalignment_m"][1]}
    eff = truth["effect"]
    params = truth["parameters"] if isinstance(eff, str) else {k: v for p in truth["parameters"].values() for k, v in p.items()}
    for k, v in params.items():
        if k in MODEL:
            th[MODEL[k]] = v
    return th

for path in sys.argv[1:]:
    folder = read_folder(path)
    obs = build_observations(folder)
    truth = json.load(open(Path(path) / "truth.json"))
    theta = theta_of(truth)
    t0 = time.process_time()
    new = Problem(obs, folder.rig).with_mesh_uncertainty(theta)[0].obs
    t1 = time.process_time()
    # main's rule: the 48x8 mesh by its own Newton
    old_p = Problem(obs, folder.rig, check_mesh=(48, 8))
    full = np.ones(obs.n, bool)
    pf, *_ = old_p._predict_state(old_p.fine, old_p.fine.solve(theta, obs.speeds_needed(full)), full)
    ck = old_p.checks[0]
    pk, *_ = old_p._predict_state(ck, ck.solve(theta, obs.speeds_needed(full)), full)
    diff = np.where(np.isfinite(pf) & np.isfinite(pk), np.abs(pf - pk), 0.0)
    old_sm = np.maximum(obs.sigma_model, diff)
    old_sigma = np.sqrt(obs.sigma_noise**2 + old_sm**2)
    ratio = new.sigma / old_sigma
    print(f"{Path(path).name} (truth {truth['effect']}, {t1 - t0:.1f} CPU-s for the new rule): "
          f"{int(np.sum(ratio > 1.001))} of {obs.n} sigmas grew")
    cells = {}
    for i in range(obs.n):
        cells.setdefault(obs.cell[i], []).append(i)
    for key, idx in cells.items():
        r = ratio[idx]
        if np.max(r) > 1.05:
            worst = idx[int(np.argmax(r))]
            # information (sum 1/sigma^2) of the cell, new / old: how much of a shift's chi2 is left
            info = np.sum(1 / new.sigma[idx] ** 2) / np.sum(1 / old_sigma[idx] ** 2)
            grown = ", ".join(f"{obs.speed[i]:g}: {old_sigma[i]:.3g} -> {new.sigma[i]:.3g}" for i in idx if ratio[i] > 1.05)
            print(f"  {key[0]} at {key[1]}: {int(np.sum(r > 1.05))} of {len(idx)} sigmas grew >5 % (rev/s: old -> new "
                  f"sigma, SI) {grown}; sum 1/sigma^2 x{info:.2f}")
