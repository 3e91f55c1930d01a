"""One ``DiagnosisModel.secant_coefficients`` call (the diagnosis's secant K, D at an equilibrium), one
compiled-kernel call per force state (main's path, ``bearing.FORCES_ONE_CALL`` off) against the 8 states in one
call (:func:`rotorbearing.reynolds.kernel.forces_at_states`: the velocity states on one film, a back-substitution
where a start set holds), side by side in one process, interleaved rounds.

    python examples/bench_secant_velocity_reuse.py [--rounds 5] [--rig FOLDER] [--main-kernel FILE]

``--main-kernel`` runs the one-call-per-state side on another kernel source (main's:
``git show main:fmu_src/rotorbearing/reynolds/kernel.py > /tmp/kernel_main.py``), so that it is main's path
whole, the pivoting's factorisations included.

With the rig of FOLDER (default /work/vset/none), on the paper's 16 x 3 and the fine 64 x 12 mesh, at the equilibria of a few speeds (baseline model and a
tilted one), every call from the same warm start (the equilibrium's cavitation sets). Prints per mesh: CPU
seconds per call (time.process_time, median over rounds), bearing solves per call (the diagnosis's count),
the velocity states that started from their film's factor (solved by the back-substitution alone, or
needing more pivoting steps), whether the two
paths' K, D are equal bit for bit, and the load average. Asserts nothing (docs/performance.md keeps the
figures).
"""
import argparse
import importlib.util
import math
import os
import statistics
import sys
import time

import numpy as np

from rotorbearing import bearing
from rotorbearing.diagnosis.effects import DiagnosisModel
from rotorbearing.reynolds import compiled
from rotorbearing.rig import load_rig

SPEEDS = (5.0, 12.0, 25.0, 50.0, 100.0)
# the misalignment of the verdict set's folders (the shaft spring pulls the journals off the bearing centres)
THETAS = ({"a_x": -1.5e-4, "a_y": 7e-5}, {"a_x": -1.5e-4, "a_y": 7e-5, "tilt_x": 2e-4, "tilt_y": -1e-4})


def prepared(rig, mesh):
    """(model, [(theta, speed, r)]) with every equilibrium solved once (its warm-start sets kept)."""
    model = DiagnosisModel(rig, mesh, linearization="tangent")
    points = []
    for theta in THETAS:
        state = model.solve(theta, SPEEDS)
        points += [(theta, s, state.r[s]) for s in SPEEDS]
    return model, points


def load_kernel_source(path):
    spec = importlib.util.spec_from_file_location("rotorbearing_kernel_before", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # numba's cache reloads the module by name
    spec.loader.exec_module(module)
    return module


def one_pass(model, points, reuse, kernels):
    """CPU seconds, solves, back-substituted and fallback states, and the K, D of every point."""
    bearing.FORCES_ONE_CALL = reuse
    compiled._kernel = kernels[reuse]
    pairs = {id(b): b for theta, _, _ in points for b in model.bearings(theta)[0]}.values()
    back0 = sum(b.n_velocity_backsubstitutions for b in pairs)
    fall0 = sum(b.n_velocity_fallbacks for b in pairs)
    solves0 = model.n_force_evaluations
    out = []
    cpu = 0.0
    for theta, s, r in points:
        model._set_warm_start(theta, s)
        start = time.process_time()
        out.append(model.secant_coefficients(theta, r, 2 * math.pi * s))
        cpu += time.process_time() - start
    back = sum(b.n_velocity_backsubstitutions for b in pairs) - back0
    fall = sum(b.n_velocity_fallbacks for b in pairs) - fall0
    return cpu, model.n_force_evaluations - solves0, back, fall, out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--rig", default="/work/vset/none", help="a data folder (or rig.json) for the rig")
    parser.add_argument("--main-kernel", help="kernel source file for the one-call-per-state side")
    args = parser.parse_args()
    rig = load_rig(args.rig)
    kernels = {True: compiled.load_kernel()}
    kernels[False] = load_kernel_source(args.main_kernel) if args.main_kernel else kernels[True]
    for mesh in ((16, 3), (64, 12)):
        model, points = prepared(rig, mesh)
        one_pass(model, points, True, kernels)  # compile / warm up both paths
        one_pass(model, points, False, kernels)
        times = {False: [], True: []}
        for _ in range(args.rounds):
            for reuse in (False, True):
                cpu, solves, back, fall, out = one_pass(model, points, reuse, kernels)
                times[reuse].append(cpu / len(points))
                if reuse:
                    new = (solves, back, fall, out)
                else:
                    old = (solves, out)
        same = all(np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]) for a, b in zip(old[1], new[3]))
        n = len(points)
        t_old, t_new = statistics.median(times[False]), statistics.median(times[True])
        print(f"mesh {mesh[0]}x{mesh[1]}: {n} calls; per call: main {t_old * 1e3:.2f} ms CPU, {old[0] / n:.1f} solves; "
              f"one call {t_new * 1e3:.2f} ms CPU, {new[0] / n:.1f} solves ({t_new / t_old:.3f} of main); velocity "
              f"states that started from their film's factor: {new[1]} back-substituted, {new[2]} needed more "
              f"pivoting (per pass of {n} calls); "
              f"K, D bit for bit equal: {same}")
    compiled._kernel = kernels[True]
    print("main side's kernel:", args.main_kernel or "this branch's")
    print("load average:", " ".join(f"{x:.2f}" for x in os.getloadavg()))


if __name__ == "__main__":
    main()
