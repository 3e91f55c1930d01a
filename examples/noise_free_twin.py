"""Model-form error of the diagnosis model against a `none` folder's noise-free twin (issue 13).

The twin is the same case (blind.draw_case of ``--combinations none``, seed S + i, the benchmark's data mesh
and speeds) generated with the noise off and no orbit. The diagnosis model's fine mesh (with the check meshes'
uncertainty) is evaluated at the case's true misalignment, so what remains is model-form error only; it is
printed per coefficient and equilibrium observation in units of the sigma that the gap map uses at noise x 1
and x 2 (noise of the predicted direct coefficient, the floor, the mesh uncertainty).

    python examples/noise_free_twin.py SEED I OUT_DIR
"""
import math
import sys
from pathlib import Path

import numpy as np

from rotorbearing.datafolder import read_folder, read_truth
from rotorbearing.diagnosis import blind, limit_blas_threads
from rotorbearing.diagnosis.fit import Problem
from rotorbearing.diagnosis.gap import build_observations, direct_coefficient_index
from rotorbearing.virtual_rig import NOISE_COEFFICIENT_REL, NOISE_POSITION_M, generate


def main(seed, i, out):
    limit_blas_threads()
    effects, a = blind.draw_case(seed + i, i, blind.case_types(combinations="none"))
    path = Path(out) / f"twin_{seed + i}"
    generate(path, effect=effects or "none", misalignment_m=a, seed=seed + i, mesh=blind.GEN_MESH,
             speeds=blind.GEN_SPEEDS, noise_position_m=0.0, noise_coefficient_rel=0.0, orbit=False)
    folder = read_folder(path)
    obs = build_observations(folder)
    problem = Problem(obs, folder.rig)
    theta = {"a_x": float(a[0]), "a_y": float(a[1])}
    problem, _ = problem.with_mesh_uncertainty(theta)
    full = np.ones(obs.n, bool)
    state = problem.fine.solve(theta, obs.speeds_needed(full))
    pred, *_ = problem._predict_state(problem.fine, state, full)
    direct = direct_coefficient_index(obs)
    print(f"case {i} (seed {seed + i}), true a = ({a[0] * 1e6:.2f}, {a[1] * 1e6:.2f}) um; truth {read_truth(path).get('effects')}")
    print("obs  speed   data      model     (data-model)/ref %   z at noise x1   z at noise x2   sigma_model/ref %")
    for k in range(obs.n):
        if obs.kind[k] == "coef":
            ref = abs(pred[direct[k]])
            noise = lambda f: NOISE_COEFFICIENT_REL * f * ref  # noqa: E731
        else:
            ref = 1e-6
            noise = lambda f: NOISE_POSITION_M * f  # noqa: E731
        sm = problem.obs.sigma_model[k]
        err = obs.values[k] - pred[k]
        z1, z2 = (err / math.hypot(noise(f), sm) for f in (1, 2))
        print(f"{obs.observable[k]:3s} {obs.speed[k]:5g} {obs.values[k]:10.5g} {pred[k]:10.5g} {100 * err / ref:+8.2f}"
              f"        {z1:+6.2f}          {z2:+6.2f}          {100 * sm / ref:6.2f}")


if __name__ == "__main__":
    main(int(sys.argv[1]), int(sys.argv[2]), sys.argv[3])
