"""Experiment 1's equilibria as a parallel sweep, and the sweep layer's benchmark.

The sweep layer (:mod:`rotorbearing.sweep`) is generic; this module holds the tasks of this package
that run on it:

* :func:`equilibrium_sweep`: experiment 1's equilibria (eq. 15), one speed per task, with the data
  contract's mean coefficients per speed;
* :func:`bench_sweep`: wall times of representative sweeps with 1 and 2 workers, side by side;
* ``python -m rotorbearing.experiments.sweeps equilibria|bench``: both from the command line.
"""
from __future__ import annotations

import argparse
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..models import build_model, equilibrium, model_spec, simulate_orbit
from ..rig import TABLE_1, load_rig, rig_from_dict
from ..sweep import SweepResult, add_sweep_arguments, run_sweep, same_results, sweep_options
from .equilibrium import mean_coefficients


def _equilibrium_task(task: dict, rng) -> dict:
    """One Laval equilibrium (eq. 15): the task builds its own system (bearings included)."""
    rig = rig_from_dict(task["rig"], source="sweep task")
    system = build_model(rig, model_spec(task.get("model", "A"))[0], task["misalignment_m"],
                         speed_rps=task["speed_rps"], **task.get("bearing_options", {})).system()
    eq = equilibrium(system)
    coeffs = [mean_coefficients(K, D) for K, D in zip(eq.stiffness, eq.damping)]
    K, k, D, d = np.mean(np.array(coeffs), axis=0)  # mean over the bearings, one bearing's value
    return {"speed_rps": float(task["speed_rps"]), "position_m": eq.disk_position,
            "journal_positions_m": np.array(eq.journal_positions), "K": K, "k": k, "D": D, "d": d,
            "eccentricity_ratios": np.array(eq.eccentricity_ratios), "iterations": eq.iterations,
            "residual_norm": eq.residual_norm}


@dataclass
class EquilibriumSweep:
    speeds_rps: np.ndarray  # (n,) as given
    positions: np.ndarray  # (n, 2) disk (= journal for model A) centre, m; NaN where the task failed
    journal_positions: np.ndarray  # (n, n_bearings, 2) m
    K: np.ndarray  # (n,) N/m, mean direct stiffness of one bearing
    k: np.ndarray
    D: np.ndarray  # (n,) N s/m
    d: np.ndarray
    eccentricity_ratios: np.ndarray  # (n, n_bearings)
    sweep: SweepResult = field(repr=False)

    def coefficients_table(self) -> np.ndarray:
        """Rows (speed_rps, K, k, D, d) as in coefficients.csv."""
        return np.column_stack([self.speeds_rps, self.K, self.k, self.D, self.d])


def equilibrium_sweep(rig=None, misalignment_m=(0.0, 0.0), speeds_rps=(3.0, 100.0), *, model: str = "A",
                      bearing_options: dict | None = None, **sweep_opts) -> EquilibriumSweep:
    """Experiment 1's equilibria, one speed per task (each task builds its own system and starts
    Newton from the centred guess, so no continuation between speeds): positions and the data
    contract's mean coefficients per speed. ``sweep_opts`` go to :func:`run_sweep` (``workers``,
    ``scheduler``, ``out``, ``progress``). Failed speeds give NaN rows and stay in ``.sweep.failures``.
    """
    rig = TABLE_1 if rig is None else rig
    speeds = np.asarray(speeds_rps, dtype=float).reshape(-1)
    a = [float(v) for v in np.asarray(misalignment_m, dtype=float).reshape(2)]
    tasks = [{"id": i, "speed_rps": float(s), "misalignment_m": a, "model": model, "rig": rig.to_dict(),
              "bearing_options": dict(bearing_options or {})} for i, s in enumerate(speeds)]
    sweep_opts.setdefault("desc", "equilibria")
    res = run_sweep(_equilibrium_task, tasks, **sweep_opts)
    n_b = len(rig.bearing_axial_positions_m)
    return EquilibriumSweep(
        speeds_rps=speeds,
        positions=res.column("position_m", shape=(2,)).reshape(len(speeds), 2),
        journal_positions=res.column("journal_positions_m", shape=(n_b, 2)).reshape(len(speeds), n_b, 2),
        K=res.column("K", shape=()), k=res.column("k", shape=()), D=res.column("D", shape=()),
        d=res.column("d", shape=()),
        eccentricity_ratios=res.column("eccentricity_ratios", shape=(n_b,)).reshape(len(speeds), n_b), sweep=res)


# ----------------------------------------------------------------------------- benchmark
def _tiny_task(task: dict, rng) -> dict:
    return {"x": float(rng.random()) + task["id"]}


def _orbit_task(task: dict, rng) -> dict:
    """One experiment-2 orbit (model A1 by default): a representative heavy task."""
    rig = rig_from_dict(task["rig"], source="sweep task")
    orbit = simulate_orbit(task.get("model", "A1"), rig, task["misalignment_m"], task["speed_rps"])
    pos = orbit.positions
    return {"speed_rps": task["speed_rps"], "x_amplitude_m": float(np.ptp(pos[:, 0]) / 2),
            "y_amplitude_m": float(np.ptp(pos[:, 1]) / 2)}


def _autogroup() -> str | None:
    """This process's CFS autogroup (Linux with sched_autogroup_enabled), e.g. "/autogroup-55 nice 0"."""
    try:
        if Path("/proc/sys/kernel/sched_autogroup_enabled").read_text().strip() != "1":
            return None
        return Path("/proc/self/autogroup").read_text().strip()
    except OSError:
        return None


def bench_sweep(speeds: int = 16, orbits: int = 8, orbit_model: str = "A1", tiny: int = 400) -> None:
    """Wall time of representative sweeps with 1 and 2 workers, side by side in one run (prints)."""
    a = (-0.15e-3, 0.07e-3)
    print(f"# sweep benchmark on {os.cpu_count()} cores (load average now {os.getloadavg()[0]:.2f}); "
          "wall times include the LocalCluster start-up", flush=True)
    group = _autogroup()
    if group is not None:
        print(f"# CFS autogroups are on: this session ({group}) and its Dask workers share one session's CPU "
              "share, so while other sessions keep the cores busy 2 workers get no more CPU than 1 "
              "(compare the task CPU sums with the walls; docs/performance.md)", flush=True)
    speed_grid = np.linspace(3.0, 100.0, speeds)
    for w in (1, 2):
        r = equilibrium_sweep(TABLE_1, a, speed_grid, workers=w, progress=False).sweep
        print(f"equilibria  {len(speed_grid):3d} speeds, workers={w}: wall {r.wall_s:7.3f} s (start-up {r.startup_s:.3f} s, "
              f"sum of task times {sum(r.timings.values()):.3f} s, of which CPU {sum(r.cpu_s.values()):.3f} s)", flush=True)
    orbit_speeds = np.linspace(10.0, 30.0, orbits)
    tasks = [{"id": i, "speed_rps": float(s), "misalignment_m": list(a), "model": orbit_model,
              "rig": TABLE_1.to_dict()} for i, s in enumerate(orbit_speeds)]
    walls = {}
    for w in (1, 2):
        r = run_sweep(_orbit_task, tasks, workers=w, progress=False).raise_on_failure()
        walls[w] = r.wall_s
        print(f"orbits {orbit_model} {len(tasks):3d} speeds, workers={w}: wall {r.wall_s:7.3f} s "
              f"(start-up {r.startup_s:.3f} s, sum of task times {sum(r.timings.values()):.3f} s, "
              f"of which CPU {sum(r.cpu_s.values()):.3f} s; mean task {np.mean(list(r.timings.values())):.3f} s)",
              flush=True)
    print(f"orbit sweep speed-up with 2 workers: {walls[1] / walls[2]:.2f} x", flush=True)
    tiny = [{"id": i} for i in range(tiny)]
    r1 = run_sweep(_tiny_task, tiny, workers=1, progress=False)
    r2 = run_sweep(_tiny_task, tiny, workers=2, progress=False)
    per1 = r1.wall_s / len(tiny)
    per2 = (r2.wall_s - r2.startup_s) / len(tiny)
    print(f"tiny tasks  {len(tiny)}: plain loop {per1 * 1e6:8.1f} us/task; Dask 2 workers {per2 * 1e3:6.2f} ms/task "
          f"after a {r2.startup_s:.2f} s cluster start-up (overhead ~{(per2 - per1) * 1e3:.2f} ms/task)", flush=True)
    same = all(same_results(r1.results[i], r2.results[i]) for i in r1.results)
    print(f"tiny-task results identical with 1 and 2 workers: {same}; load average now {os.getloadavg()[0]:.2f}")


def _equilibria_command(args) -> None:
    rig = load_rig(args.rig) if args.rig else TABLE_1
    start, stop, n = (float(v) for v in args.speeds.split(":"))
    speeds = np.linspace(start, stop, int(n))
    eq = equilibrium_sweep(rig, np.asarray(args.misalignment_mm) * 1e-3, speeds, model=args.model, out=args.out,
                               progress=not args.quiet, **sweep_options(args))
    print(eq.sweep.summary(), file=sys.stderr)
    for f in eq.sweep.failures:
        print(f, file=sys.stderr)
    print("speed_rps,x_m,y_m,K_N_per_m,k_N_per_m,D_N_s_per_m,d_N_s_per_m")
    for s_, (x, y), K, k, D, d in zip(eq.speeds_rps, eq.positions, eq.K, eq.k, eq.D, eq.d):
        print(f"{s_:.6g},{x:.9e},{y:.9e},{K:.9e},{k:.9e},{D:.9e},{d:.9e}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rotorbearing.experiments.sweeps", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    bench = sub.add_parser("bench", help="wall time of representative sweeps with 1 and 2 workers")
    bench.add_argument("--speeds", type=int, default=16, help="equilibrium speeds (default 16)")
    bench.add_argument("--orbits", type=int, default=8, help="orbit tasks (default 8)")
    bench.add_argument("--orbit-model", default="A1", help="orbit model of the heavy tasks, 10..30 rev/s (default A1)")
    bench.add_argument("--tiny", type=int, default=400, help="tiny tasks for the per-task overhead (default 400)")
    eqp = sub.add_parser("equilibria", help="experiment 1's equilibria, one speed per task, as CSV on stdout")
    eqp.add_argument("--speeds", default="3:100:16", metavar="START:STOP:N", help="linspace of speeds, rev/s")
    eqp.add_argument("--misalignment-mm", type=float, nargs=2, default=(0.0, 0.0), metavar=("AX", "AY"),
                     help="parallel misalignment a in mm (default 0 0)")
    eqp.add_argument("--model", default="A", help='"A" (LAVAL, default) or "B" (elastic)')
    eqp.add_argument("--rig", default=None, help="rig.json or data folder (default: Table 1)")
    eqp.add_argument("--out", default=None, help="JSON-lines record file; rerun with the same file to resume")
    eqp.add_argument("--quiet", action="store_true", help="no progress bar")
    add_sweep_arguments(eqp)
    args = parser.parse_args(argv)
    if args.command == "bench":
        bench_sweep(args.speeds, args.orbits, args.orbit_model, args.tiny)
    elif args.command == "equilibria":
        _equilibria_command(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
