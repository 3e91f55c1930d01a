"""This kernel's ``evaluate`` against another kernel source's (main's), bit for bit, along warm-started paths of
random states with large jumps (several pivoting steps each), with and without K, D; and the CPU of both.

    git show main:fmu_src/rotorbearing/reynolds/kernel.py > /tmp/kernel_main.py
    python examples/check_kernel_against.py /tmp/kernel_main.py

(numba caches a kernel file under the module name it was first loaded with: give each source its own file.)
Prints per mesh whether force, K, D, pressure, residual, step counts and the cavitation set are equal to the
bit, the mean and largest number of pivoting steps, and both kernels' CPU seconds; exits 1 if anything differs.
"""
import argparse
import importlib.util
import sys
import time

import numpy as np

from rotorbearing import JournalBearing
from rotorbearing.reynolds import compiled

CONFIGURATIONS = (dict(), dict(tilt_x=2e-3, tilt_y=-1e-3, z_offset=0.015, p_end_1=1e4, p_end_2=5e4),
                  dict(n_circumferential=64, n_axial=12, tilt_x=1e-3), dict(n_circumferential=64, n_axial=12))


def load_source(path):
    spec = importlib.util.spec_from_file_location("rotorbearing_kernel_other", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # numba's cache reloads the module by name
    spec.loader.exec_module(module)
    return module


def compare(other, this, options, n, rng, omega=2 * np.pi * 25):
    jb = JournalBearing(**options)
    C = jb.clearance
    set_other, set_this = np.zeros(jb.ops.n_free, bool), np.zeros(jb.ops.n_free, bool)
    same, steps, cpu = True, [], [0.0, 0.0]
    for k in range(n):
        eps, angle = rng.uniform(0.05, 0.9), rng.uniform(0, 2 * np.pi)
        v = rng.uniform(-0.03, 0.03, 2)
        args = (eps * C * np.cos(angle), eps * C * np.sin(angle), float(jb.tilt[0]), float(jb.tilt[1]), v[0], v[1],
                omega, jb.journal_radius, jb.radius, jb.density, jb.viscosity, *jb._kernel_arrays)
        out = []
        for i, (kernel, active) in enumerate(((other, set_other), (this, set_this))):
            start = time.process_time()
            out.append(kernel.evaluate(*args, active, bool(k % 2)))
            cpu[i] += time.process_time() - start
        steps.append(out[0][1])
        same &= all(np.array_equal(np.asarray(a), np.asarray(b)) for a, b in zip(*out))
        same &= np.array_equal(set_other, set_this)
    return same, steps, cpu


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("other", help="another kernel source file (e.g. main's)")
    args = parser.parse_args()
    other, this = load_source(args.other), compiled.load_kernel()
    rng = np.random.default_rng(5)
    ok = True
    for options in CONFIGURATIONS:
        n = 60 if options.get("n_axial", 3) == 3 else 16
        compare(other, this, options, 2, np.random.default_rng(0))  # compile both
        same, steps, cpu = compare(other, this, options, n, rng)
        ok &= same
        print(f"{options or 'paper 16x3'}: {n} states, bit for bit equal: {same}; pivoting steps mean "
              f"{np.mean(steps):.2f}, max {max(steps)}; CPU other {cpu[0]:.3f} s, this {cpu[1]:.3f} s "
              f"({cpu[1] / cpu[0]:.3f})")
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
