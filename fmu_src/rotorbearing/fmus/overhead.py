"""The JournalBearing FMU's overhead over a direct evaluate, and its instantiation time (issue 14, item 4).

Part of `rotorbearing bench bearing` (printed after the kernel figures of
:func:`rotorbearing.studies.bearing_study.bench_bearing`); never asserted in tests.
"""
from __future__ import annotations

import ctypes
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ..bearing import JournalBearing
from ..rig import TABLE_1
from ..studies.bearing_study import _orbit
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


def _per_call_medians(cases, n, rounds) -> dict:
    """Median seconds of single calls of each case, in interleaved rounds.

    On a loaded machine a block of calls is often preempted, which inflates a block's mean by
    several times; the median of single calls is the uninterrupted cost."""
    clock = time.perf_counter
    samples = {name: [] for name in cases}
    for _ in range(rounds):
        for name, fn in cases.items():
            fn(0)
            times = samples[name]
            for i in range(n):
                t0 = clock()
                fn(i)
                times.append(clock() - t0)
    return {name: float(np.median(t)) for name, t in samples.items()}


def _bundled_bearing_class():
    """The JournalBearing class of the package copy bundled in the loaded FMU (not this package)."""
    for name, module in sys.modules.items():
        if name.endswith(".fmus.journal_bearing") and module is not sys.modules.get(__package__ + ".journal_bearing"):
            return module.JournalBearing
    raise RuntimeError("no bundled rotorbearing package loaded")


def _raw_fmi_calls(fmu, inputs, outputs, rows):
    """The cycle's three FMI calls through ctypes with preallocated arrays (fmpy builds them per call)."""
    dll, component = fmu.dll, fmu.component
    set_real, get_real, do_step = dll.fmi2SetReal, dll.fmi2GetReal, dll.fmi2DoStep
    set_real.argtypes = get_real.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p]
    do_step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
    set_real.restype = get_real.restype = do_step.restype = ctypes.c_int
    vr_in = (ctypes.c_uint * len(inputs))(*inputs)
    vr_out = (ctypes.c_uint * len(outputs))(*outputs)
    out = (ctypes.c_double * len(outputs))()
    rows_c = [(ctypes.c_double * len(x))(*x) for x in rows]
    n_in, n_out = len(inputs), len(outputs)

    def cycle(i):
        set_real(component, vr_in, n_in, rows_c[i % len(rows_c)])
        do_step(component, 0.0, 1e-3, 1)
        get_real(component, vr_out, n_out, out)
        return out

    return cycle


def bench_fmu_overhead(rig=TABLE_1, n=200, rounds=7) -> dict:
    """A JournalBearing.fmu set/doStep/get cycle (fmpy) against a direct evaluate of the same states,
    its parts (the same FMI calls without fmpy's wrappers; the FMU's layers with the bundled bearing
    replaced by a cached result), and the instantiation time of the FMU with a cold and a warm
    kernel cache."""
    with tempfile.TemporaryDirectory(prefix="rotorbearing-bench-") as tmp:
        fmu_path, _ = build_fmu("JournalBearing", tmp)
        cache = Path(tmp) / "kernel-cache"
        cold = _instantiation_seconds(fmu_path, cache)
        warm = _instantiation_seconds(fmu_path, cache)
        h = FmuHarness(fmu_path, "bench", logging_on=False)
        h.initialize(**rig.bearing_kwargs())
        fmu = h.fmu
        inputs = [h.vars[k].valueReference for k in ("r_x", "r_y", "v_x", "v_y", "omega", "a_x", "a_y")]
        outputs = [h.vars[k].valueReference for k in JournalBearing.OUTPUT_NAMES]
        jb = JournalBearing.from_rig(rig)
        r, v, omega = _orbit(jb.clearance, n)
        rows = [[float(r[i, 0]), float(r[i, 1]), float(v[i, 0]), float(v[i, 1]), float(omega), 0.0, 0.0]
                for i in range(n)]

        def cycle(i):
            fmu.setReal(inputs, rows[i % n])
            fmu.doStep(0.0, 1e-3)
            return fmu.getReal(outputs)

        def direct(i):
            x = rows[i % n]
            return jb.evaluate((x[0], x[1]), (x[2], x[3]), x[4], (x[5], x[6]))

        def direct_outputs(i):
            return jb.evaluate_outputs(*rows[i % n])

        raw = _raw_fmi_calls(fmu, inputs, outputs, rows)
        t = _per_call_medians({"direct evaluate": direct, "direct evaluate_outputs": direct_outputs,
                               "FMU cycle": cycle, "FMU cycle, raw ctypes": raw}, n, rounds)
        agree = float(np.abs(np.array(cycle(5)) - np.array(direct_outputs(5))).max())
        bundled = _bundled_bearing_class()
        cached = jb.evaluate_outputs(*rows[0])
        solve = bundled.evaluate_outputs
        bundled.evaluate_outputs = lambda self, *args: cached  # the layers alone: no bearing solve
        try:
            layers = _per_call_medians({"FMU layers": cycle, "FMU layers, raw ctypes": raw}, 10 * n, rounds)
        finally:
            bundled.evaluate_outputs = solve
        t.update(layers)
        h.close()
    return dict(times_s=t, kernel=jb.kernel, cold_instantiation_s=cold["seconds"],
                warm_instantiation_s=warm["seconds"], cold_process_cpu_s=cold["cpu_s"],
                warm_process_cpu_s=warm["cpu_s"], fmu_minus_direct_max_abs=agree, load=_load())


def print_fmu_overhead(f: dict, out=sys.stdout) -> None:
    t = f["times_s"]
    d = t["direct evaluate"]
    print(f"  JournalBearing.fmu ({f['kernel']} kernel), medians of single calls, load average {f['load']}:", file=out)
    for name in ("direct evaluate", "direct evaluate_outputs", "FMU cycle", "FMU cycle, raw ctypes"):
        print(f"    {name:26s} {t[name] * 1e6:8.1f} us  {t[name] / d:.3f}x direct evaluate "
              f"({(t[name] - d) * 1e6:+.1f} us)", file=out)
    print(f"    FMU layers alone (the bundled bearing returns a cached result): fmpy {t['FMU layers'] * 1e6:.1f} us, "
          f"raw ctypes {t['FMU layers, raw ctypes'] * 1e6:.1f} us; FMU and direct outputs differ by at most "
          f"{f['fmu_minus_direct_max_abs']:.1e}", file=out)
    print(f"  FMU import + instantiate + initialise + 1 doStep in a fresh process: cold kernel cache "
          f"{f['cold_instantiation_s']:.2f} s, warm {f['warm_instantiation_s']:.2f} s (CPU time of the whole "
          f"process: {f['cold_process_cpu_s']:.2f} s, {f['warm_process_cpu_s']:.2f} s)", file=out)


def _load():
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "unknown"
