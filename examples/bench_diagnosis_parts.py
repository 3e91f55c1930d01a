"""The parts of a diagnosis that changed on 2026-12-18, each measured against its earlier path side by side in
one process (CPU seconds by time.process_time, bearing solves by the models' counters), on the shipped folder:

1. the secant K, D: 8 force solves as one batch per bearing against 8 system calls (bit for bit the same);
2. the nonlinear orbit correction: the periodic orbit by collocation against the time-domain run;
3. the fits' Jacobian: columns from the base equilibria against full solves per column;
4. the fine-mesh correction's Newton: started from the coarse mesh's shift against the last fine equilibrium.

    python examples/bench_diagnosis_parts.py [FOLDER]
"""
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from rotorbearing.datafolder import read_folder
from rotorbearing.diagnosis import fit as fit_module
from rotorbearing.diagnosis.fit import Problem
from rotorbearing.diagnosis.gap import build_observations

FOLDER = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parents[1] / "models" / "rig_paper_synthetic"
THETA = dict(a_x=-150e-6, a_y=70e-6, tilt_x=0.0, tilt_y=2e-3)
EFFECTS = ("angular_misalignment", "third_harmonic_excitation")


def cpu(f, *a, repeat=1):
    t = time.process_time()
    for _ in range(repeat):
        out = f(*a)
    return (time.process_time() - t) / repeat, out


def secant_by_system_calls(model, theta, r, omega):
    system = model.system(theta, omega)
    h_r = model.secant_step * model.rig.radial_clearance_m
    h_v = h_r * omega
    K, D = np.zeros((2, 2)), np.zeros((2, 2))
    for j in range(2):
        e = np.zeros(2)
        e[j] = 1.0
        for M, dr, dv, h in ((K, e * h_r, np.zeros(2), h_r), (D, np.zeros(2), e * h_v, h_v)):
            M[:, j] = -(sum(system.fluid_forces(r + dr, dv)) - sum(system.fluid_forces(r - dr, -dv))) / (2 * h)
    return K, D


def main():
    folder = read_folder(FOLDER)
    obs = build_observations(folder)
    print(f"folder {FOLDER.name}, load average {os.getloadavg()}")
    problem = Problem(obs, folder.rig, check_mesh=None)
    model = problem.model
    state = model.solve(THETA, [21.0])
    r, omega = state.r[21.0], 2 * math.pi * 21.0
    t_old, (K0, D0) = cpu(secant_by_system_calls, model, THETA, r, omega, repeat=200)
    t_new, (K1, D1) = cpu(model.secant_coefficients, THETA, r, omega, repeat=200)
    print(f"1. secant K, D (tilt, two films): system calls {t_old * 1e6:.0f} us, batch {t_new * 1e6:.0f} us "
          f"({t_old / t_new:.2f}x); identical: {np.array_equal(K0, K1) and np.array_equal(D0, D1)}")

    u = complex(1e-5, 1e-5)
    rows = []
    for method in ("time-domain", "collocation"):
        fit_module.ORBIT_METHOD = method
        before = problem.bearing_solves
        t, h = cpu(problem._nonlinear_harmonics, THETA, u, 0.27, -3.7)
        rows.append((method, t, problem.bearing_solves - before, h))
    fit_module.ORBIT_METHOD = "collocation"
    diff = max(float(np.max(np.abs(rows[0][3][n] - rows[1][3][n]))) for n in (1, 2, 3)) * 1e6
    print(f"2. orbit correction at 21 rev/s: time-domain {rows[0][1]:.2f} s / {rows[0][2]} solves, collocation "
          f"{rows[1][1]:.2f} s / {rows[1][2]} solves ({rows[0][1] / rows[1][1]:.1f}x time, "
          f"{rows[0][2] / rows[1][2]:.1f}x solves); harmonics differ by <= {diff:.1e} um")

    for label, sensitivities in (("full solves", False), ("from the equilibria", True)):
        problem.evaluate(THETA, EFFECTS)  # the base state, solved before the clock starts
        before = model.n_force_evaluations
        t, _ = cpu(problem.parameter_jacobian, EFFECTS, THETA, None, sensitivities)
        print(f"3. Jacobian, 4 columns ({label}): {t:.2f} s CPU, {model.n_force_evaluations - before} solves")

    lin = {}
    for label, predict in (("from the last fine equilibrium", False), ("moved by the coarse shift", True)):
        p = Problem(obs, folder.rig, check_mesh=None, nonlinear_orbit=False)
        p.corrections_at(THETA, lin, EFFECTS)
        if not predict:
            p._shared["fine_anchor"] = None
        theta = dict(THETA, a_x=THETA["a_x"] + 2e-6, tilt_y=THETA["tilt_y"] + 2e-5)
        before = p.fine.n_force_evaluations
        t, _ = cpu(p.corrections_at, theta, lin, EFFECTS)
        print(f"4. fine-mesh correction, Newton {label}: {t:.2f} s CPU, {p.fine.n_force_evaluations - before} "
              f"fine solves")
    print(f"load average after {os.getloadavg()}")


if __name__ == "__main__":
    main()
