"""`rotorbearing bench experiments`: the Table 2 analogue, measured side by side in one run (prints only).

Targets (issue): B1 at most 5x A1, A2 and B2 at most 2 % of A1, each nonlinear model's
experiment-2 run under 60 s on 2 cores, and the default Gauss-Seidel step at least 20x
larger than the zero-order-hold step of equal accuracy.
"""
from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

from .reproduce import DEFAULT_STEPS_PER_REVOLUTION, SHIPPED_FOLDER, experiment_1, experiment_2, read_folder


def _equal_accuracy_step_ratio(study, target):
    """Largest step of each method whose error is within ``target``; their ratio (GS / ZOH)."""
    best = {}
    for method in ("gs", "jacobi"):
        ok = [r["step_s"] for r in study if r["method"] == method and r["orbit_error"] <= target]
        best[method] = max(ok) if ok else None
    ratio = best["gs"] / best["jacobi"] if best["gs"] and best["jacobi"] else float("nan")
    return best, ratio


def bench_experiments(data_dir=None, out=sys.stdout):
    folder = read_folder(data_dir or SHIPPED_FOLDER)
    with tempfile.TemporaryDirectory() as tmp:
        e1, _ = experiment_1(folder, Path(tmp))
        a = np.asarray(e1["misalignment_m"])
        e2, _ = experiment_2(folder, a, Path(tmp), zoh_extra_steps_per_revolution=(640, 1280))
    mono = {r["model"]: r for r in e2["table2_monolithic"]}
    print("Table 2 analogue (paper: A1 11.7 s 100 %, A2 1.06 %, B1 11478 %, B2 38.1 %), identified a = "
          f"[{a[0] * 1e3:.4f}, {a[1] * 1e3:.4f}] mm, {folder.path}", file=out)
    print(f"{'model':6} {'FMU run [s]':>12} {'rel. to A1':>11} {'orbit err':>10} {'monolithic [s]':>15} {'rel.':>8}",
          file=out)
    for row in e2["table2"]:
        m = mono[row["model"]]
        print(f"{row['model']:6} {row['run_time_s']:12.3f} {100 * row['relative_time']:10.1f}% "
              f"{100 * row['orbit_error']:9.2f}% {m['run_time_s']:15.3f} {100 * m['relative_time']:7.1f}%", file=out)
    rel = {r["model"]: r["relative_time"] for r in e2["table2"]}
    print(f"targets: B1/A1 = {rel['B1']:.2f} (<= 5); A2/A1 = {100 * rel['A2']:.1f} % and B2/A1 = "
          f"{100 * rel['B2']:.1f} % (<= 2 %)", file=out)
    print("accuracy against communication step (A1, orbit deviation from the monolithic A1 / semi-major axis):",
          file=out)
    for r in e2["step_study"]:
        error = "failed (no orbit; expected for ZOH at large steps)" if r["failed"] else f"{r['orbit_error']:.2e}"
        print(f"  {r['method']:6} P/{r['steps_per_revolution']:<4d} step {r['step_s'] * 1e3:7.3f} ms  "
              f"run {r['run_time_s']:6.2f} s  error {error}", file=out)
    gs_default = next(r for r in e2["step_study"] if r["method"] == "gs"
                      and r["steps_per_revolution"] == DEFAULT_STEPS_PER_REVOLUTION)
    best, ratio = _equal_accuracy_step_ratio(e2["step_study"], gs_default["orbit_error"])
    zoh = f"{best['jacobi'] * 1e3:.3f} ms" if best["jacobi"] else "none of the tried steps"
    print(f"default GS step P/{DEFAULT_STEPS_PER_REVOLUTION} has error {gs_default['orbit_error']:.2e}; ZOH reaches it at "
          f"{zoh}: step ratio {ratio:.1f} (target >= 20; nan = ZOH never reached it)", file=out)
    best1, ratio1 = _equal_accuracy_step_ratio(e2["step_study"], 0.01)
    print(f"at 1 % accuracy: GS step {best1['gs'] * 1e3 if best1['gs'] else float('nan'):.3f} ms, ZOH "
          f"{best1['jacobi'] * 1e3 if best1['jacobi'] else float('nan'):.3f} ms, ratio {ratio1:.1f}", file=out)
    return e2
