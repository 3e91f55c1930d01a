"""The JournalBearing FMU's overhead over a direct evaluate, and its instantiation time (issue 14, item 4).

Part of `rotorbearing bench bearing` (printed after the kernel figures of
:func:`rotorbearing.studies.bearing_study.bench_bearing`); never asserted in tests.
"""
from __future__ import annotations

import ctypes
import json
import math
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


def _per_call_medians(cases, n, rounds) -> tuple[dict, dict]:
    """Median seconds of single calls of each case, in interleaved rounds: wall time and this
    thread's CPU time (which excludes the time the thread was preempted).

    On a loaded machine a block of calls is often preempted, which inflates a block's mean by
    several times; the median of single calls is the uninterrupted cost."""
    wall, cpu = time.perf_counter, time.thread_time
    samples = {name: [] for name in cases}
    cpu_samples = {name: [] for name in cases}
    for _ in range(rounds):
        for name, fn in cases.items():
            fn(0)
            times, cpu_times = samples[name], cpu_samples[name]
            for i in range(n):
                c0 = cpu()
                t0 = wall()
                fn(i)
                t1 = wall()
                c1 = cpu()
                times.append(t1 - t0)
                cpu_times.append(c1 - c0)
    return ({name: float(np.median(t)) for name, t in samples.items()},
            {name: float(np.median(t)) for name, t in cpu_samples.items()})


def _bundled_bearing_classes():
    """The JournalBearing classes of the package copies bundled in the loaded FMUs (not this package)."""
    own = sys.modules.get(__package__ + ".journal_bearing")
    found = [module.JournalBearing for name, module in list(sys.modules.items())
             if name.endswith(".fmus.journal_bearing") and module is not own]
    if not found:
        raise RuntimeError("no bundled rotorbearing package loaded")
    return found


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


def _fmpy_calls(fmu, inputs, outputs, rows):
    n = len(rows)

    def cycle(i):
        fmu.setReal(inputs, rows[i % n])
        fmu.doStep(0.0, 1e-3)
        return fmu.getReal(outputs)

    return cycle


def _instance(fmu_path, name, rig, environment):
    """An initialised instance of ``fmu_path`` created with ``environment`` set (read at instantiation)."""
    saved = {k: os.environ.get(k) for k in environment}
    os.environ.update(environment)
    try:
        h = FmuHarness(fmu_path, name, logging_on=False)
        status = h.initialize(**rig.bearing_kwargs())
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    if status != 0:
        raise RuntimeError(f"{fmu_path}: initialisation returned status {status}: {h.messages}")
    return h


#: the FMUs timed side by side: label -> (which FMU, environment at instantiation)
def _variants(baseline_fmu):
    variants = {"FMU": ("built", {"ROTORBEARING_SHIM_BUFFER": "on"}),
                "FMU, buffer off": ("built", {"ROTORBEARING_SHIM_BUFFER": "off"})}
    if baseline_fmu is not None:
        variants["baseline FMU"] = ("baseline", {})
    return variants


def bench_fmu_overhead(rig=TABLE_1, n=200, rounds=7, baseline_fmu=None, kernels=("compiled", "numpy"),
                       instantiation=True) -> dict:
    """A JournalBearing.fmu set/doStep/get cycle against a direct evaluate of the same states, per
    kernel, all interleaved in one run: through fmpy's ``FMU2Slave`` and through ctypes with
    preallocated arrays; for this build's FMU with the shim's Real buffer on and off (every call
    through pythonfmu, as before the buffer) and, if given, ``baseline_fmu`` (e.g. main's build);
    the FMU layers alone (every bundled bearing returns a cached result); the instantiation time of
    the FMU with a cold and a warm kernel cache."""
    by_kernel = {}
    with tempfile.TemporaryDirectory(prefix="rotorbearing-bench-") as tmp:
        fmu_path, _ = build_fmu("JournalBearing", tmp)
        cache = Path(tmp) / "kernel-cache"
        nothing = dict(seconds=math.nan, cpu_s=math.nan)
        cold = _instantiation_seconds(fmu_path, cache) if instantiation else nothing
        warm = _instantiation_seconds(fmu_path, cache) if instantiation else nothing
        paths = {"built": fmu_path, "baseline": baseline_fmu}
        for kernel in kernels:
            jb = JournalBearing.from_rig(rig, kernel=kernel)
            n_k = n if kernel == "compiled" else max(20, n // 5)
            r, v, omega = _orbit(jb.clearance, n_k)
            rows = [[float(r[i, 0]), float(r[i, 1]), float(v[i, 0]), float(v[i, 1]), float(omega), 0.0, 0.0]
                    for i in range(n_k)]
            harnesses = {label: _instance(paths[which], f"bench-{kernel}-{label}", rig,
                                          dict(env, ROTORBEARING_KERNEL=kernel))
                         for label, (which, env) in _variants(baseline_fmu).items()}

            def direct(i, jb=jb, rows=rows):
                x = rows[i % len(rows)]
                return jb.evaluate((x[0], x[1]), (x[2], x[3]), x[4], (x[5], x[6]))

            def direct_outputs(i, jb=jb, rows=rows):
                return jb.evaluate_outputs(*rows[i % len(rows)])

            # the clocks' own cost, subtracted from every median below
            cases = {"empty call": lambda i: None, "direct evaluate": direct, "direct evaluate_outputs": direct_outputs}
            for label, h in harnesses.items():
                inputs = [h.vars[k].valueReference for k in ("r_x", "r_y", "v_x", "v_y", "omega", "a_x", "a_y")]
                outputs = [h.vars[k].valueReference for k in JournalBearing.OUTPUT_NAMES]
                cases[f"{label} cycle, fmpy"] = _fmpy_calls(h.fmu, inputs, outputs, rows)
                cases[f"{label} cycle, raw ctypes"] = _raw_fmi_calls(h.fmu, inputs, outputs, rows)
            t, cpu = _per_call_medians(cases, n_k, rounds)
            for medians in (t, cpu):
                empty = medians.pop("empty call")
                medians.update({name: value - empty for name, value in medians.items()})
            del cases["empty call"]
            agree = max(float(np.abs(np.array(cases[f"{label} cycle, fmpy"](5)) -
                                     np.array(direct_outputs(5))).max()) for label in harnesses)
            cached = jb.evaluate_outputs(*rows[0])
            bundled = _bundled_bearing_classes()
            solves = [c.evaluate_outputs for c in bundled]
            for c in bundled:
                c.evaluate_outputs = lambda self, *args: cached  # the layers alone: no bearing solve
            try:
                layers, layers_cpu = _per_call_medians(
                    {"empty call": lambda i: None, **{f"{name} (layers)": fn for name, fn in cases.items()
                                                      if name.endswith(("fmpy", "raw ctypes"))}}, 10 * n, rounds)
                for medians in (layers, layers_cpu):
                    empty = medians.pop("empty call")
                    medians.update({name: value - empty for name, value in medians.items()})
            finally:
                for c, solve in zip(bundled, solves):
                    c.evaluate_outputs = solve
            t.update(layers)
            cpu.update(layers_cpu)
            for h in harnesses.values():
                h.close()
            by_kernel[kernel] = dict(times_s=t, cpu_times_s=cpu, kernel=jb.kernel, fmu_minus_direct_max_abs=agree,
                                     labels=list(harnesses))
    return dict(kernels=by_kernel, cold_instantiation_s=cold["seconds"], baseline_fmu=baseline_fmu and str(baseline_fmu),
                warm_instantiation_s=warm["seconds"], cold_process_cpu_s=cold["cpu_s"],
                warm_process_cpu_s=warm["cpu_s"], load=_load())


def print_fmu_overhead(f: dict, out=sys.stdout) -> None:
    print(f"  JournalBearing.fmu set/doStep/get cycle, medians of single calls (wall time; the thread's CPU "
          f"time; the medians of an empty call subtracted), interleaved; load average {f['load']}"
          + (f"; baseline FMU {f['baseline_fmu']}" if f["baseline_fmu"] else "")
          + "; 'buffer off': this FMU with ROTORBEARING_SHIM_BUFFER=off (every call through pythonfmu):", file=out)
    for kernel, k in f["kernels"].items():
        t, c = k["times_s"], k["cpu_times_s"]
        d, dc = t["direct evaluate"], c["direct evaluate"]
        print(f"   {k['kernel']} kernel:", file=out)
        names = ["direct evaluate", "direct evaluate_outputs"] + [
            f"{label} cycle, {via}" for label in k["labels"] for via in ("fmpy", "raw ctypes")]
        for name in names:
            print(f"    {name:34s} {t[name] * 1e6:8.1f} us  {t[name] / d:.3f}x direct ({(t[name] - d) * 1e6:+.1f} us);"
                  f"  CPU {c[name] * 1e6:8.1f} us  {c[name] / dc:.3f}x ({(c[name] - dc) * 1e6:+.1f} us)", file=out)
        layers = ", ".join(f"{name[:-len(' (layers)')]} {t[name] * 1e6:.1f} us (CPU {c[name] * 1e6:.1f})"
                           for name in t if name.endswith("(layers)"))
        print(f"    FMU layers alone (the bundled bearing returns a cached result): {layers}; FMU and direct "
              f"outputs differ by at most {k['fmu_minus_direct_max_abs']:.1e}", file=out)
    print(f"  FMU import + instantiate + initialise + 1 doStep in a fresh process: cold kernel cache "
          f"{f['cold_instantiation_s']:.2f} s, warm {f['warm_instantiation_s']:.2f} s (CPU time of the whole "
          f"process: {f['cold_process_cpu_s']:.2f} s, {f['warm_process_cpu_s']:.2f} s)", file=out)


def _load():
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "unknown"
