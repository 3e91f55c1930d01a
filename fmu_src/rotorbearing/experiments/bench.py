"""`rotorbearing bench experiments`: the Table 2 analogue through the FMUs, measured side by side
in one run (prints only, asserts nothing), and the accuracy of Gauss-Seidel against zero-order
hold over the communication step.

* Table 2: A1, A2, B1, B2 through the FMUs (the generic master, Gauss-Seidel at step P/40, outputs
  over the recorded revolutions only: the linearized systems are decoupled and step straight to
  them) and as monolithic ODEs (``rotorbearing.models``, Radau).  Run time is the best of
  ``repeat`` runs (the machine is shared; its load average is printed before and after);
  the orbit error is the largest distance between the FMU orbit and its monolithic twin over
  the last revolution, at the FMU's output times (the twin is sampled at a multiple of the
  output rate, so nothing is interpolated), over the twin's semi-major axis.
* Step study: model A1 at steps P/10 .. P/320, Gauss-Seidel (interface Jacobians) against
  zero-order hold (to P/1280), the same orbit error against the monolithic A1 (outputs every
  step, at most every P/40).

Targets (issues): B1 at most 5x A1, A2 and B2 at most 2 % of A1 each, the default Gauss-Seidel
step at least 20x larger than the zero-order-hold step of equal accuracy.
"""
from __future__ import annotations

import math
import os
import sys

import numpy as np

from ..harmonics import orbit_metrics
from .orbit import run_orbit_models
from .reproduce import DEFAULT_STEPS_PER_REVOLUTION, MODELS_DIR, SHIPPED_FOLDER, fmu_orbit, read_folder
from .rig_system import MODELS as FMU_MODELS
from .rig_system import PAPER_MISALIGNMENT_M

__all__ = ["bench_experiments", "table2_through_fmus", "orbit_error_at_samples"]

N_TRANSIENT, N_RECORD = 6, 2  # revolutions of the FMU runs (as experiment 2)


def orbit_error_at_samples(times, xy, twin, omega: float) -> float:
    """max over the last revolution of |z(t_i) - z_twin(t_i)| / the twin's semi-major axis.

    ``times`` are key-phasor times (t = 0: unbalance along +x, as the twin's); the twin
    (an OrbitResult) must be sampled at every phase of ``times`` (a multiple of their rate).
    """
    period = 2 * math.pi / omega
    t, xy = np.asarray(times, float), np.asarray(xy, float)
    keep = t >= t[-1] - period * (1 - 1e-9)
    n_twin = twin.samples_per_revolution
    phase = np.mod(t[keep], period)
    k = np.rint(phase / (period / n_twin)).astype(int)
    if np.max(np.abs(phase - k * period / n_twin)) > 1e-9 * period:
        raise ValueError(f"the twin's {n_twin} samples per revolution do not contain the output phases")
    ref = twin.disk[-n_twin:][k % n_twin]  # the twin's last revolution, phases k P / n_twin
    semi = orbit_metrics(twin.times, twin.disk, omega).semi_major
    return float(np.max(np.hypot(*(xy[keep] - ref).T)) / semi)


def table2_through_fmus(rig, a, twins, steps_per_revolution=DEFAULT_STEPS_PER_REVOLUTION, repeat=3,
                        models_dir=MODELS_DIR) -> list[dict]:
    """Rows {model, run_time_s, relative_time, n_steps, n_bearing_evaluations, orbit_error, decoupled}."""
    omega = 2 * math.pi * rig.orbit_speed_rps
    step = 1.0 / rig.orbit_speed_rps / steps_per_revolution
    rows = []
    for model in FMU_MODELS:
        best = None
        for _ in range(repeat):
            res, orbit = fmu_orbit(rig, a, model, step, n_transient=N_TRANSIENT, n_record=N_RECORD,
                                   models_dir=models_dir)
            if orbit is None:
                raise RuntimeError(f"{model} through the FMUs failed: {res.message}")
            if best is None or res.run_time_s < best[0].run_time_s:
                best = (res, orbit)
        res, (times, xy) = best
        rows.append(dict(model=model, run_time_s=res.run_time_s, n_steps=res.n_steps, n_stepped=res.n_stepped,
                         n_bearing_evaluations=res.n_bearing_evaluations, decoupled=res.decoupled,
                         orbit_error=orbit_error_at_samples(times, xy, twins[model], omega)))
    ref = rows[0]["run_time_s"]
    for row in rows:
        row["relative_time"] = row["run_time_s"] / ref
    return rows


def _load() -> str:
    return ", ".join(f"{x:.2f}" for x in os.getloadavg())


def _step_study(rig, a, twin_a1, models_dir, out):
    omega = 2 * math.pi * rig.orbit_speed_rps
    period = 1.0 / rig.orbit_speed_rps
    study = []
    print("accuracy against communication step (A1, orbit error to the monolithic A1 at the output times, "
          "every step up to P/40):", file=out)
    for n_per_rev in (10, 20, 40, 80, 160, 320, 640, 1280):
        for method in ("gs", "jacobi"):
            if method == "gs" and n_per_rev > 320:
                continue
            # outputs at the step, at most P/40 (phases the twin has)
            res, orbit = fmu_orbit(rig, a, "A1", period / n_per_rev, method, n_transient=N_TRANSIENT,
                                   n_record=N_RECORD, models_dir=models_dir,
                                   output_interval=period / min(n_per_rev, DEFAULT_STEPS_PER_REVOLUTION))
            err = orbit_error_at_samples(*orbit, twin_a1, omega) if orbit is not None else math.inf
            study.append(dict(method=method, n=n_per_rev, err=err, run=res.run_time_s))
            error = f"{err:.2e}" if orbit is not None else "failed (no orbit; expected for ZOH at large steps)"
            print(f"  {method:6} P/{n_per_rev:<4d} step {period / n_per_rev * 1e3:7.3f} ms  error {error}  "
                  f"run {res.run_time_s:.2f} s", file=out, flush=True)
    gs_default = next(r for r in study if r["method"] == "gs" and r["n"] == DEFAULT_STEPS_PER_REVOLUTION)
    zoh = [r["n"] for r in study if r["method"] == "jacobi" and r["err"] <= gs_default["err"]]
    if zoh:
        reach = f"reaches it at P/{min(zoh)}: step ratio {min(zoh) / DEFAULT_STEPS_PER_REVOLUTION:.0f}"
    else:
        n_max = max(r["n"] for r in study)
        reach = f"does not reach it down to P/{n_max}: step ratio > {n_max // DEFAULT_STEPS_PER_REVOLUTION}"
    print(f"default GS step P/{DEFAULT_STEPS_PER_REVOLUTION} has error {gs_default['err']:.2e}; zero-order hold "
          f"{reach} (target >= 20)", file=out)
    return study


def bench_experiments(data_dir=None, out=sys.stdout, *, misalignment_m=PAPER_MISALIGNMENT_M, repeat=3,
                      step_study=True, models_dir=MODELS_DIR):
    """Print the Table 2 analogue (and the step study); return the rows."""
    from ..fmus._build import build_all

    folder = read_folder(data_dir or SHIPPED_FOLDER)
    rig, a = folder.rig, tuple(misalignment_m)
    build_all(models_dir, verbose=False)
    load_before = _load()
    n_out = DEFAULT_STEPS_PER_REVOLUTION
    twins = run_orbit_models(rig, a, samples_per_revolution=4 * n_out)
    rows = table2_through_fmus(rig, a, twins, n_out, repeat, models_dir)
    mono_ref = twins["A1"].run_time_s
    print(f"Table 2 analogue through the FMUs, rig of {folder.path}, a = [{a[0] * 1e3:.3f}, {a[1] * 1e3:.3f}] mm, "
          f"{rig.orbit_speed_rps:g} rev/s, {N_TRANSIENT} + {N_RECORD} revolutions, Gauss-Seidel step "
          f"P/{n_out}, run time best of {repeat}; load average (1, 5, 15 min) before: {load_before}", file=out)
    print("paper (variable-step solver): A1 11.7 s 100 %, A2 1.06 %, B1 11478 %, B2 38.1 %", file=out)
    print(f"{'model':6} {'FMU run [s]':>12} {'rel. to A1':>11} {'doSteps':>8} {'bearing ev.':>12} "
          f"{'orbit err':>10} {'monolithic [s]':>15} {'rel.':>8}", file=out)
    for row in rows:
        m = twins[row["model"]].run_time_s
        print(f"{row['model']:6} {row['run_time_s']:12.4f} {100 * row['relative_time']:10.2f}% {row['n_steps']:8d} "
              f"{row['n_bearing_evaluations']:12d} {100 * row['orbit_error']:9.4f}% {m:15.3f} "
              f"{100 * m / mono_ref:7.1f}%", file=out)
    rel = {r["model"]: r["relative_time"] for r in rows}
    print(f"targets: B1/A1 = {rel['B1']:.2f} (<= 5); A2/A1 = {100 * rel['A2']:.2f} % and B2/A1 = "
          f"{100 * rel['B2']:.2f} % (<= 2 %); orbit error of each model to its twin <= 1 %", file=out)
    print(f"load average after: {_load()}", file=out, flush=True)
    if step_study:
        _step_study(rig, a, twins["A1"], models_dir, out)
        print(f"load average after the step study: {_load()}", file=out)
    return rows
