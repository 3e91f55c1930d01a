"""The JournalBearing FMU's overhead over a direct evaluate, and its instantiation time (issue 14, item 4).

Part of `rotorbearing bench bearing` (printed after the kernel figures of
:func:`rotorbearing.studies.bearing_study.bench_bearing`); never asserted in tests.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from ..bearing import JournalBearing
from ..rig import TABLE_1
from ..studies.bearing_study import _interleaved, _orbit
from ._build import build_fmu
from ._harness import FmuHarness

_FMU_CYCLE = """
import json, sys, time
t0 = time.perf_counter()
from rotorbearing.fmus._harness import FmuHarness
h = FmuHarness(sys.argv[1], "bench")
status = h.initialize()
h.set(r_y=-85e-6)
status = max(status, h.step(0.0, 1e-3))
F = h.get("F_y")
print(json.dumps(dict(seconds=time.perf_counter() - t0, cpu_s=time.process_time(), status=status, F_y=F)))
h.close()
"""


def _instantiation_seconds(fmu_path, cache_dir):
    """Import, instantiate, initialise and one doStep of the bearing FMU in a fresh interpreter."""
    env = dict(os.environ, ROTORBEARING_CACHE_DIR=str(cache_dir))
    proc = subprocess.run([sys.executable, "-c", _FMU_CYCLE, str(fmu_path)], capture_output=True, text=True,
                          env=env, timeout=600)
    if proc.returncode != 0:
        raise RuntimeError(f"FMU instantiation run failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def bench_fmu_overhead(rig=TABLE_1, n=200, rounds=5) -> dict:
    """A JournalBearing.fmu set/doStep/get cycle (fmpy) against a direct evaluate of the same states,
    and the instantiation time of the FMU with a cold and a warm kernel cache."""
    with tempfile.TemporaryDirectory(prefix="rotorbearing-bench-") as tmp:
        fmu_path, _ = build_fmu("JournalBearing", tmp)
        cache = Path(tmp) / "kernel-cache"
        cold = _instantiation_seconds(fmu_path, cache)
        warm = _instantiation_seconds(fmu_path, cache)
        h = FmuHarness(fmu_path, "bench")
        h.initialize(**rig.bearing_kwargs())
        fmu = h.fmu
        inputs = [h.vars[k].valueReference for k in ("r_x", "r_y", "v_x", "v_y", "omega", "a_x", "a_y")]
        outputs = [h.vars[k].valueReference for k in ("F_x", "F_y", "K_xx", "K_xy", "K_yx", "K_yy", "D_xx",
                                                      "D_xy", "D_yx", "D_yy", "eccentricity_ratio", "h_min",
                                                      "p_max")]
        jb = JournalBearing.from_rig(rig)
        r, v, omega = _orbit(jb.clearance, n)
        rows = [[float(r[i, 0]), float(r[i, 1]), float(v[i, 0]), float(v[i, 1]), float(omega), 0.0, 0.0]
                for i in range(n)]

        def cycle(i):
            fmu.setReal(inputs, rows[i])
            fmu.doStep(0.0, 1e-3)
            return fmu.getReal(outputs)

        def direct(i):
            x = rows[i]
            return jb.evaluate((x[0], x[1]), (x[2], x[3]), x[4], (x[5], x[6]))

        t = _interleaved({"direct evaluate": direct, "FMU cycle": cycle}, n, rounds)
        agree = float(np.abs(np.array(cycle(5)[:2]) - direct(5).force).max())
        h.close()
    return dict(times_s=t, kernel=jb.kernel, cold_instantiation_s=cold["seconds"],
                warm_instantiation_s=warm["seconds"], cold_process_cpu_s=cold["cpu_s"],
                warm_process_cpu_s=warm["cpu_s"], fmu_minus_direct_force_N=agree)




def print_fmu_overhead(f: dict, out=sys.stdout) -> None:
    d, c = f["times_s"]["direct evaluate"], f["times_s"]["FMU cycle"]
    print(f"  JournalBearing.fmu ({f['kernel']} kernel): set/doStep/get cycle {c * 1e6:.1f} us, direct evaluate "
          f"{d * 1e6:.1f} us: {c / d:.3f}x (+{(c - d) * 1e6:.1f} us)", file=out)
    print(f"  FMU import + instantiate + initialise + 1 doStep in a fresh process: cold kernel cache "
          f"{f['cold_instantiation_s']:.2f} s, warm {f['warm_instantiation_s']:.2f} s (CPU time of the whole "
          f"process: {f['cold_process_cpu_s']:.2f} s, {f['warm_process_cpu_s']:.2f} s)", file=out)
