"""One bearing solve (F, K, D) on the paper's and the fine meshes, numpy (sparse LU above
DENSE_LIMIT) against the compiled kernel, side by side in one process.

    python examples/bench_kernel_fine_mesh.py [--before OLD_KERNEL.py]

``--before`` times a second compiled kernel from another source file with the same
``evaluate`` signature minus the envelope arrays (the dense-storage kernel of an older commit:
``git show 34f30cf:fmu_src/rotorbearing/reynolds/kernel.py > /tmp/kernel_before.py``).
Prints medians per call over interleaved rounds along a warm-started orbit, and the load
average; asserts nothing (docs/performance.md keeps the figures).
"""
import argparse
import importlib.util
import os
import sys
import time

import numpy as np

from rotorbearing import JournalBearing
from rotorbearing._blas import limit_blas_threads
from rotorbearing.reynolds import compiled

MESHES = ((16, 3), (64, 12), (128, 16))
OMEGA = 2 * np.pi * 21


def orbit(clearance, n=6):
    """States on an ellipse of 20 x 12 um around eps = 0.5 (as `bench bearing`)."""
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    r = np.c_[20e-6 * np.cos(t), -0.5 * clearance + 12e-6 * np.sin(t)]
    v = np.c_[-20e-6 * OMEGA * np.sin(t), 12e-6 * OMEGA * np.cos(t)]
    return list(zip(r, v))


def load_before(path):
    spec = importlib.util.spec_from_file_location("rotorbearing_kernel_before", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # numba's cache reloads the module by name
    spec.loader.exec_module(module)
    return module


def timed_path(jb, states, kernel_module=None):
    """Seconds per evaluation along the path; kernel_module swaps the compiled kernel in for the call."""
    new = compiled._kernel
    if kernel_module is not None:
        compiled._kernel = kernel_module
    try:
        start = time.perf_counter()
        for r, v in states:
            jb.evaluate(r, v, OMEGA)
        return (time.perf_counter() - start) / len(states)
    finally:
        compiled._kernel = new


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", help="source file of an older compiled kernel to time too")
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    limit_blas_threads()
    compiled.load_kernel()
    before = load_before(args.before) if args.before else None
    print(f"load average before: {os.getloadavg()}")
    print("| mesh | free nodes | envelope entries | numpy (sparse LU above 1500) | compiled, dense storage | "
          "compiled, envelope | numpy / envelope |")
    print("|---|---|---|---|---|---|---|")
    for nc, na in MESHES:
        numpy_jb = JournalBearing(kernel="numpy", n_circumferential=nc, n_axial=na)
        env_jb = JournalBearing(kernel="compiled", n_circumferential=nc, n_axial=na)
        runs = {"numpy": (numpy_jb, None), "envelope": (env_jb, None)}
        if before is not None:
            dense_jb = JournalBearing(kernel="numpy", n_circumferential=nc, n_axial=na)
            dense_jb.kernel = "compiled"
            arrays = env_jb._kernel_arrays
            dense_jb._kernel_arrays = arrays[:10] + arrays[12:]  # without env_first, env_ptr
            runs["dense"] = (dense_jb, before)
        states = orbit(numpy_jb.clearance)
        for jb, module in runs.values():  # compile, and warm-start every kernel on the orbit
            timed_path(jb, states[:2], module)
        times = {name: [] for name in runs}
        for _ in range(args.rounds):
            for name, (jb, module) in runs.items():
                times[name].append(timed_path(jb, states, module))
        med = {name: np.median(t) for name, t in times.items()}
        dense = f"{med['dense'] * 1e3:.2f} ms" if "dense" in med else "-"
        print(f"| {nc} x {na} | {env_jb.ops.n_free} | {env_jb._kernel_arrays[11][-1]} | {med['numpy'] * 1e3:.2f} ms | "
              f"{dense} | {med['envelope'] * 1e3:.2f} ms | {med['numpy'] / med['envelope']:.1f} |", flush=True)
    print(f"load average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
