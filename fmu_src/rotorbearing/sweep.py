"""One sweep layer for every parallel job: independent tasks on a Dask cluster, or a plain loop.

:func:`run_sweep` runs ``func(task, rng)`` for each task of a list of plain-parameter dicts

* serially in this process (``workers=1``, no Dask at all),
* on a ``dask.distributed.LocalCluster`` of worker processes, one thread each, sized to the machine
  (``workers=None``: ``os.cpu_count()``; ``workers=N``: N processes), or
* on an existing Dask cluster (``scheduler="tcp://host:8786"``, or the environment variable
  ``ROTORBEARING_DASK_SCHEDULER`` when neither ``scheduler`` nor ``workers`` is given),

and gives the same results (bit for bit) in all three cases:

* every task gets its own ``numpy.random.Generator`` derived from ``(seed, task id)`` with
  ``numpy.random.SeedSequence``, so the random numbers a task draws do not depend on the number of
  workers, on which worker runs it or on the order tasks finish;
* every result goes through the same JSON encoding (the one of the ``out`` file) before it is
  returned, so a result read back from ``out`` on a resumed run equals a freshly computed one.

Contract for ``func`` (it runs in a worker process)
    * ``func(task, rng)`` takes the task dict (plain JSON data: numbers, strings, lists, dicts) and the
      task's Generator, and returns plain data: a dict (or list) of floats, ints, strings, bools,
      None, lists, nested dicts and numpy arrays / scalars. Tuples come back as lists, numpy scalars as
      Python numbers, arrays as arrays of the same dtype and shape.
    * It builds (or loads) everything heavy itself -- bearings, systems, rotors, FMU instances -- inside
      the task. Never pass such objects in a task or through a closure: pythonfmu FMUs share one
      Python interpreter per process (an FMU instance belongs to the process that instantiated it,
      and two FMUs of one process share its modules), and a bearing's warm-start state would make a
      task's result depend on which tasks ran before it in the same worker.
    * It must be importable on the workers: a module-level function of an installed package (this
      package, installed on every node of an external cluster) or of ``__main__`` (pickled by value).
      A script that starts local workers must keep its sweep under ``if __name__ == "__main__":``
      (the worker processes are spawned and import the main module, as with ``multiprocessing``).
    * Each worker process runs one task at a time (``threads_per_worker=1``) with
      ``OPENBLAS_NUM_THREADS = OMP_NUM_THREADS = MKL_NUM_THREADS = 1`` (the rig's matrices are small:
      multithreaded BLAS only adds overhead); Dask's nanny sets the same for ``dask worker``, and each
      task also applies the package's run-time limit (threadpoolctl, ``ROTORBEARING_BLAS_THREADS``).

Failures, progress, resume
    A task that raises is reported as a :class:`TaskFailure` with its inputs, the error and the
    traceback text; the other tasks go on. Results are appended to ``out`` (JSON lines, one record per
    finished task, flushed at once) as they complete; a rerun with the same ``out`` skips the tasks
    already stored there with status "ok" (same id, same inputs, same seed) and reuses their results,
    so an interrupted sweep resumes where it stopped. Failed tasks are run again. A record that was
    cut short by the interruption (the file's last line) is ignored. A stored record whose inputs or
    seed differ from the current task's raises :class:`SweepFileError` (use a new file).
    Progress is a tqdm bar on stderr (or a plain stderr line without tqdm); ``progress=False`` for none.

Command-line tools add ``--workers`` and ``--scheduler`` with :func:`add_sweep_arguments` and pass
``**sweep_options(args)`` on. Demonstration: :func:`equilibrium_sweep` (experiment 1's speeds, one
Laval equilibrium per task; ``python -m rotorbearing.sweep equilibria --speeds 3:100:16 [--workers N |
--scheduler ADDRESS] [--out FILE]`` prints them as CSV). ``python -m rotorbearing.sweep bench`` times
sweeps with 1 and 2 workers.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from ._blas import limit_blas_threads, threads as _blas_threads

__all__ = [
    "SCHEDULER_ENV",
    "BLAS_ENV",
    "TaskFailure",
    "SweepResult",
    "SweepFileError",
    "run_sweep",
    "task_rng",
    "add_sweep_arguments",
    "sweep_options",
    "EquilibriumSweep",
    "equilibrium_sweep",
]

SCHEDULER_ENV = "ROTORBEARING_DASK_SCHEDULER"
BLAS_ENV = {var: str(_blas_threads()) for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}


class SweepFileError(ValueError):
    """The ``out`` file of a sweep holds a record that does not belong to this sweep."""


# ----------------------------------------------------------------------------- plain-data encoding
def _encode(obj):
    """Plain data -> JSON-compatible data (arrays tagged so they decode to the same dtype and values)."""
    if isinstance(obj, dict):
        out = {}
        for k, v in obj.items():
            if not isinstance(k, str):
                raise TypeError(f"dict keys must be strings for a sweep result, got {k!r}")
            out[k] = _encode(v)
        return out
    if isinstance(obj, (list, tuple)):
        return [_encode(v) for v in obj]
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind in "biuf":
            return {"__ndarray__": obj.tolist(), "dtype": obj.dtype.str, "shape": list(obj.shape)}
        if obj.dtype.kind == "c":
            return {"__ndarray__": [obj.real.tolist(), obj.imag.tolist()], "dtype": obj.dtype.str,
                    "shape": list(obj.shape), "complex": True}
        raise TypeError(f"arrays of dtype {obj.dtype} are not plain data")
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj)
    if isinstance(obj, (complex, np.complexfloating)):
        return {"__complex__": [float(obj.real), float(obj.imag)]}
    if obj is None or isinstance(obj, str):
        return obj
    raise TypeError(f"{type(obj).__name__} is not plain data (dict/list/number/str/None/ndarray)")


def _decode(obj):
    if isinstance(obj, dict):
        if "__ndarray__" in obj:
            dtype = np.dtype(obj["dtype"])
            if obj.get("complex"):
                re, im = obj["__ndarray__"]
                arr = np.asarray(re, dtype=np.float64) + 1j * np.asarray(im, dtype=np.float64)
                return arr.astype(dtype).reshape(obj["shape"])
            return np.asarray(obj["__ndarray__"], dtype=dtype).reshape(obj["shape"])
        if "__complex__" in obj and len(obj) == 1:
            return complex(*obj["__complex__"])
        return {k: _decode(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_decode(v) for v in obj]
    return obj


def _roundtrip(obj):
    return _decode(json.loads(json.dumps(_encode(obj))))


def _same(a, b) -> bool:
    """Exact equality of decoded plain data (arrays by dtype, shape and bits; NaN equals NaN)."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.dtype == b.dtype
                and a.shape == b.shape and a.tobytes() == b.tobytes())
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return type(a) is type(b) and a == b


# ----------------------------------------------------------------------------- seeds and tasks
def _spawn_key(task_id) -> tuple:
    if isinstance(task_id, bool) or not isinstance(task_id, (int, str)):
        raise TypeError(f"task ids must be ints or strings, got {task_id!r}")
    if isinstance(task_id, int):
        return (0, task_id) if task_id >= 0 else (2, -task_id)
    digest = hashlib.sha256(task_id.encode("utf-8")).digest()
    return (1, int.from_bytes(digest[:16], "little"))


def task_rng(seed: int, task_id) -> np.random.Generator:
    """The Generator of task ``task_id`` in a sweep with ``seed`` (independent of workers and order)."""
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=_spawn_key(task_id)))


def _id_order(task_id):
    return (0, task_id, "") if isinstance(task_id, int) else (1, 0, task_id)


def _normalise_tasks(tasks) -> list[tuple[Any, dict]]:
    """[(id, task)]: the task's "id" entry if it has one, else its index in the list."""
    out, seen = [], set()
    for i, task in enumerate(tasks):
        if not isinstance(task, dict):
            raise TypeError(f"task {i} must be a dict of plain parameters, got {type(task).__name__}")
        tid = task.get("id", i)
        _spawn_key(tid)
        if tid in seen:
            raise ValueError(f"duplicate task id {tid!r}")
        seen.add(tid)
        try:
            plain = _roundtrip(task)
        except TypeError as exc:
            raise TypeError(f"task {tid!r} is not plain data: {exc}") from exc
        out.append((tid, plain))
    return out


def _run_one(func: Callable, task: dict, task_id, seed: int) -> dict:
    """Runs in the worker: the task's Generator, the call, timing, and the error as text."""
    for k, v in BLAS_ENV.items():  # for any subprocess the task starts (BLAS of this process is set at spawn)
        os.environ.setdefault(k, v)
    limit_blas_threads()  # and at run time, for workers started without these variables (threadpoolctl)
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        result = _encode(func(task, task_rng(seed, task_id)))
        json.dumps(result)
        status, error, tb = "ok", None, None
    except Exception as exc:  # noqa: BLE001 -- reported with the task's inputs, the others go on
        result, status = None, "error"
        error, tb = f"{type(exc).__name__}: {exc}", traceback.format_exc()
    return {"id": task_id, "status": status, "seed": int(seed), "task": task, "result": result,
            "error": error, "traceback": tb, "elapsed_s": time.perf_counter() - t0,
            "cpu_s": time.process_time() - c0, "worker": _worker_name(), "pid": os.getpid()}


def _worker_name() -> str:
    if "distributed" not in sys.modules:
        return "serial"
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except Exception:  # noqa: BLE001 -- not in a Dask worker (serial loop)
        return "serial"


# ----------------------------------------------------------------------------- results
@dataclass
class TaskFailure:
    task_id: Any
    task: dict  # the task's inputs
    error: str  # "ExceptionType: message"
    traceback: str  # traceback text from the worker (or the client, if the worker died)

    def __str__(self) -> str:
        return f"task {self.task_id!r} {json.dumps(_encode(self.task))} failed: {self.error}"


@dataclass
class SweepResult:
    """Results of :func:`run_sweep`, every mapping ordered by task id (ints first, then strings)."""

    tasks: dict  # id -> task inputs, all tasks
    results: dict  # id -> result, tasks that succeeded (freshly or reused from ``out``)
    failures: list  # TaskFailure, ordered by task id
    timings: dict  # id -> seconds the task's func took in its worker (as stored, for reused ones)
    wall_s: float  # wall time of the whole call, cluster start included
    startup_s: float  # of which starting a LocalCluster / connecting to the scheduler
    backend: str  # "serial", "local" or the scheduler address
    n_workers: int
    reused: list = field(default_factory=list)  # ids taken from ``out`` without running
    workers_of: dict = field(default_factory=dict, repr=False)  # id -> worker address ("serial")
    cpu_s: dict = field(default_factory=dict, repr=False)  # id -> CPU seconds of the task's process

    @property
    def ids(self) -> list:
        return list(self.tasks)

    @property
    def ok(self) -> bool:
        return not self.failures

    def values(self) -> list:
        """Results in task-id order (failed tasks left out)."""
        return list(self.results.values())

    def column(self, key: str, missing=np.nan, shape=None) -> np.ndarray:
        """``np.array([result[key] for each task])`` in id order; a failed task gives ``missing``
        filled to ``shape`` (default: the shape of the first successful task's value)."""
        if shape is None:
            shape = next((np.shape(r[key]) for r in self.results.values()), ())
        return np.array([self.results[i][key] if i in self.results else np.full(shape, missing)
                         for i in self.tasks])

    def raise_on_failure(self) -> "SweepResult":
        if self.failures:
            lines = "\n".join(str(f) for f in self.failures)
            raise RuntimeError(f"{len(self.failures)} of {len(self.tasks)} sweep tasks failed:\n{lines}\n\n"
                               f"first traceback:\n{self.failures[0].traceback}")
        return self

    def summary(self) -> str:
        busy = sum(self.timings.values())
        return (f"{len(self.results)}/{len(self.tasks)} tasks ok, {len(self.failures)} failed, "
                f"{len(self.reused)} reused; {self.backend} with {self.n_workers} worker(s); wall {self.wall_s:.3f} s "
                f"(start-up {self.startup_s:.3f} s), task time {busy:.3f} s")


# ----------------------------------------------------------------------------- the out file
def _read_out(path: Path, tasks: dict, seed: int) -> dict:
    """id -> stored "ok" record of this sweep (later records win); checks inputs and seed."""
    done = {}
    if not path.exists():
        return done
    with open(path, encoding="utf-8") as fh:
        lines = fh.read().split("\n")
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            if n == len(lines):  # the record being written when the sweep was interrupted
                continue
            raise SweepFileError(f"{path}:{n}: not a JSON record") from None
        tid = rec.get("id")
        if tid not in tasks or rec.get("status") != "ok":
            continue
        if not _same(_decode(rec.get("task")), tasks[tid]) or rec.get("seed") != seed:
            raise SweepFileError(f"{path}:{n}: task {tid!r} was stored with other inputs or seed "
                                 f"(stored {rec.get('task')!r}, seed {rec.get('seed')!r}; now {tasks[tid]!r}, "
                                 f"seed {seed}); use a new out file")
        done[tid] = rec
    return done


class _Writer:
    def __init__(self, path: Path | None):
        self.fh = None
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            cut = path.exists() and path.stat().st_size > 0 and not path.read_bytes().endswith(b"\n")
            self.fh = open(path, "a", encoding="utf-8")
            if cut:  # end the line an interrupted write left open, so the next record starts afresh
                self.fh.write("\n")

    def write(self, rec: dict) -> None:
        if self.fh is not None:
            self.fh.write(json.dumps(rec, allow_nan=True) + "\n")
            self.fh.flush()

    def close(self) -> None:
        if self.fh is not None:
            self.fh.close()


class _Progress:
    def __init__(self, total: int, initial: int, enabled: bool, desc: str):
        self.bar, self.enabled, self.total, self.n, self.failed = None, enabled, total, initial, 0
        self.desc, self.t_last = desc, 0.0
        if not enabled:
            return
        try:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=total, initial=initial, desc=desc, unit="task", file=sys.stderr,
                            dynamic_ncols=True)
        except ImportError:
            self._line(force=True)

    def _line(self, force=False):
        now = time.monotonic()
        if force or now - self.t_last > 0.5 or self.n == self.total:
            self.t_last = now
            sys.stderr.write(f"\r{self.desc}: {self.n}/{self.total} tasks ({self.failed} failed)")
            sys.stderr.flush()

    def update(self, failed: bool) -> None:
        self.n += 1
        self.failed += bool(failed)
        if self.bar is not None:
            if failed:
                self.bar.set_postfix(failed=self.failed)
            self.bar.update(1)
        elif self.enabled:
            self._line()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        elif self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()


# ----------------------------------------------------------------------------- run_sweep
def _resolve_backend(workers, scheduler) -> tuple[str, int | None, str | None]:
    if scheduler:
        return "scheduler", None, str(scheduler)
    if workers is None:
        env = os.environ.get(SCHEDULER_ENV, "").strip()
        if env:
            return "scheduler", None, env
        workers = os.cpu_count() or 1
    workers = int(workers)
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    return ("serial", 1, None) if workers == 1 else ("local", workers, None)


def run_sweep(func: Callable[[dict, np.random.Generator], Any], tasks: Sequence[dict], *, workers: int | None = None,
              scheduler: str | None = None, out=None, progress: bool = True, seed: int = 0,
              desc: str = "sweep") -> SweepResult:
    """Run ``func(task, rng)`` for every task; see the module docstring for the contract.

    tasks: dicts of plain parameters; a task's id is its ``"id"`` entry (int or str) if it has one,
        else its index in the list. Ids must be unique.
    workers: ``1`` -- plain serial loop in this process, no Dask; ``N > 1`` -- a LocalCluster of N
        worker processes with one thread each; ``None`` -- ``$ROTORBEARING_DASK_SCHEDULER`` if set,
        else ``os.cpu_count()`` workers.
    scheduler: address of an existing Dask scheduler (``tcp://host:8786``); overrides ``workers``.
    out: JSON-lines file the records are appended to as tasks finish; tasks stored there as "ok"
        are not run again (resume).
    seed: the sweep's seed; task ``i`` draws from ``SeedSequence(seed, spawn_key=(0, i))``.
    Returns a :class:`SweepResult` (results ordered by task id, failures, timings). Never raises for
    a failing task: check ``result.failures`` or call ``result.raise_on_failure()``.
    """
    t_start = time.perf_counter()
    items = _normalise_tasks(tasks)
    items.sort(key=lambda it: _id_order(it[0]))
    task_of = dict(items)
    path = Path(out) if out is not None else None
    stored = _read_out(path, task_of, int(seed)) if path is not None else {}
    pending = [(tid, t) for tid, t in items if tid not in stored]
    records = dict(stored)
    kind, n_workers, address = _resolve_backend(workers, scheduler)
    if kind == "local":
        n_workers = max(1, min(n_workers, len(pending)))
        if n_workers == 1:
            kind = "serial"
    startup = 0.0
    writer = _Writer(path)
    bar = _Progress(len(items), len(stored), progress, desc)

    def finish(rec):
        records[rec["id"]] = rec
        writer.write(rec)
        bar.update(rec["status"] != "ok")

    try:
        if not pending:
            kind = kind if kind != "local" else "serial"
        elif kind == "serial":
            for tid, task in pending:
                finish(_run_one(func, task, tid, seed))
        else:
            t0 = time.perf_counter()
            client, cluster = _connect(kind, n_workers, address)
            startup = time.perf_counter() - t0
            try:
                if kind == "scheduler":
                    n_workers = len(client.nthreads())
                _run_dask(client, func, pending, seed, finish)
            finally:
                client.close()
                if cluster is not None:
                    cluster.close()
    finally:
        bar.close()
        writer.close()

    results, failures, timings, workers_of, cpu = {}, [], {}, {}, {}
    for tid, _ in items:
        rec = records.get(tid)
        if rec is None:  # only if interrupted by KeyboardInterrupt etc. -- not reached normally
            continue
        timings[tid] = float(rec.get("elapsed_s", 0.0))
        workers_of[tid] = rec.get("worker", "")
        cpu[tid] = float(rec.get("cpu_s", 0.0))
        if rec["status"] == "ok":
            results[tid] = _decode(json.loads(json.dumps(rec["result"])))
        else:
            failures.append(TaskFailure(tid, task_of[tid], rec["error"], rec["traceback"]))
    backend = {"serial": "serial", "local": "local"}.get(kind, address)
    return SweepResult(tasks=task_of, results=results, failures=failures, timings=timings,
                       wall_s=time.perf_counter() - t_start, startup_s=startup, backend=backend,
                       n_workers=n_workers or 1, reused=[tid for tid, _ in items if tid in stored],
                       workers_of=workers_of, cpu_s=cpu)


def _connect(kind: str, n_workers: int | None, address: str | None):
    import logging
    import multiprocessing

    from distributed import Client, LocalCluster

    if kind == "scheduler":
        return Client(address, timeout="30s"), None
    if getattr(multiprocessing.current_process(), "_inheriting", False):
        raise RuntimeError("run_sweep with local workers was called while a spawned worker process imported the "
                           "main module: put the script's sweep under `if __name__ == \"__main__\":`")
    cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                           scheduler_port=0, dashboard_address=":0", env=dict(BLAS_ENV),
                           silence_logs=logging.ERROR)
    return Client(cluster), cluster


def _run_dask(client, func, pending, seed, finish) -> None:
    from distributed import as_completed

    futures = {}
    for tid, task in pending:
        fut = client.submit(_run_one, func, task, tid, seed, pure=False)
        futures[fut] = (tid, task)
    for fut in as_completed(futures):
        tid, task = futures[fut]
        try:
            rec = fut.result()
        except Exception as exc:  # noqa: BLE001 -- the worker died (KilledWorker) or could not unpickle func
            rec = {"id": tid, "status": "error", "seed": int(seed), "task": task, "result": None,
                   "error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc(),
                   "elapsed_s": 0.0, "worker": "", "pid": None}
        fut.release()
        finish(rec)


# ----------------------------------------------------------------------------- CLI helpers
def add_sweep_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add ``--workers N`` and ``--scheduler ADDRESS`` to a command-line parser."""
    group = parser.add_argument_group("parallel sweep")
    group.add_argument("--workers", type=int, default=None, metavar="N",
                       help="worker processes on this machine (1: plain loop, no Dask; default: "
                            f"${SCHEDULER_ENV} if set, else one per core)")
    group.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help=f"existing Dask scheduler, e.g. tcp://host:8786 (default: ${SCHEDULER_ENV})")
    return parser


def sweep_options(args: argparse.Namespace) -> dict:
    """``{"workers": ..., "scheduler": ...}`` from parsed arguments, for ``run_sweep(..., **opts)``."""
    return {"workers": getattr(args, "workers", None), "scheduler": getattr(args, "scheduler", None)}


# ----------------------------------------------------------------------------- experiment 1 demonstration
def _equilibrium_task(task: dict, rng) -> dict:
    """One Laval equilibrium (eq. 15): the task builds its own system (bearings included)."""
    from .experiments.equilibrium import mean_coefficients
    from .models import equilibrium, make_system
    from .rig import rig_from_dict

    rig = rig_from_dict(task["rig"], source="sweep task")
    system = make_system(rig, task.get("model", "A"), task["misalignment_m"], task["speed_rps"],
                         **task.get("bearing_options", {}))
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
    from .rig import TABLE_1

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
    """One experiment-2 orbit (model A1 by default, ~1..3 s): a representative heavy task."""
    from .models import simulate_orbit
    from .rig import rig_from_dict

    rig = rig_from_dict(task["rig"], source="sweep task")
    orbit = simulate_orbit(task.get("model", "A1"), rig, task["misalignment_m"], task["speed_rps"])
    pos = orbit.positions
    return {"speed_rps": task["speed_rps"], "x_amplitude_m": float(np.ptp(pos[:, 0]) / 2),
            "y_amplitude_m": float(np.ptp(pos[:, 1]) / 2)}


def _bench(args) -> None:
    from . import sweep as mod  # the importable module (not __main__), so workers unpickle by reference
    from .rig import TABLE_1

    a = (-0.15e-3, 0.07e-3)
    print(f"# sweep benchmark on {os.cpu_count()} cores (load average now {os.getloadavg()[0]:.2f}); "
          "wall times include the LocalCluster start-up", flush=True)
    speeds = np.linspace(3.0, 100.0, args.speeds)
    for w in (1, 2):
        r = mod.equilibrium_sweep(TABLE_1, a, speeds, workers=w, progress=False).sweep
        print(f"equilibria  {len(speeds):3d} speeds, workers={w}: wall {r.wall_s:7.3f} s (start-up {r.startup_s:.3f} s, "
              f"sum of task times {sum(r.timings.values()):.3f} s)", flush=True)
    orbit_speeds = np.linspace(10.0, 30.0, args.orbits)
    tasks = [{"id": i, "speed_rps": float(s), "misalignment_m": list(a), "model": args.orbit_model,
              "rig": TABLE_1.to_dict()} for i, s in enumerate(orbit_speeds)]
    walls = {}
    for w in (1, 2):
        r = mod.run_sweep(mod._orbit_task, tasks, workers=w, progress=False).raise_on_failure()
        walls[w] = r.wall_s
        print(f"orbits {args.orbit_model} {len(tasks):3d} speeds, workers={w}: wall {r.wall_s:7.3f} s "
              f"(start-up {r.startup_s:.3f} s, sum of task times {sum(r.timings.values()):.3f} s, "
              f"of which CPU {sum(r.cpu_s.values()):.3f} s; mean task {np.mean(list(r.timings.values())):.3f} s)",
              flush=True)
    print(f"orbit sweep speed-up with 2 workers: {walls[1] / walls[2]:.2f} x", flush=True)
    tiny = [{"id": i} for i in range(args.tiny)]
    r1 = mod.run_sweep(mod._tiny_task, tiny, workers=1, progress=False)
    r2 = mod.run_sweep(mod._tiny_task, tiny, workers=2, progress=False)
    per1 = r1.wall_s / len(tiny)
    per2 = (r2.wall_s - r2.startup_s) / len(tiny)
    print(f"tiny tasks  {len(tiny)}: plain loop {per1 * 1e6:8.1f} us/task; Dask 2 workers {per2 * 1e3:6.2f} ms/task "
          f"after a {r2.startup_s:.2f} s cluster start-up (overhead ~{(per2 - per1) * 1e3:.2f} ms/task)", flush=True)
    same = all(_same(r1.results[i], r2.results[i]) for i in r1.results)
    print(f"tiny-task results identical with 1 and 2 workers: {same}; load average now {os.getloadavg()[0]:.2f}")
    if args.blind_cases:
        _bench_blind(args.blind_cases)


#: cheap generation settings of the blind-benchmark timing (the sweep layer is timed, not the diagnosis)
_BLIND_BENCH_GENERATION = dict(mesh=(32, 6), orbit_mesh=(16, 3), speeds=(3, 5, 8, 12, 20, 40, 100))


def _bench_blind(n_cases: int, seed: int = 7) -> None:
    """The blind benchmark's wall time with 2 and with 1 worker(s), side by side in one run."""
    import tempfile

    from .diagnosis.blind import run_benchmark

    walls, verdicts = {}, {}
    with tempfile.TemporaryDirectory(prefix="blind_bench_") as tmp:
        for w in (2, 1):
            t0 = time.perf_counter()
            _, cases = run_benchmark(n_cases, seed, Path(tmp) / f"workers{w}", log=lambda *_: None,
                                     generate_kwargs=_BLIND_BENCH_GENERATION, workers=w)
            walls[w] = time.perf_counter() - t0
            verdicts[w] = [c["effects"] for c in cases]
            print(f"blind benchmark {n_cases} cases (cheap generation {_BLIND_BENCH_GENERATION['mesh']}, "
                  f"{len(_BLIND_BENCH_GENERATION['speeds'])} speeds), workers={w}: wall {walls[w]:.1f} s; "
                  f"per-case diagnosis {[round(c['diagnose_s'], 1) for c in cases]} s", flush=True)
    print(f"blind benchmark speed-up with 2 workers: {walls[1] / walls[2]:.2f} x; verdicts identical: "
          f"{verdicts[1] == verdicts[2]}; load average now {os.getloadavg()[0]:.2f}")


def _equilibria_command(args) -> None:
    from . import sweep as mod
    from .rig import TABLE_1, load_rig

    rig = load_rig(args.rig) if args.rig else TABLE_1
    start, stop, n = (float(v) for v in args.speeds.split(":"))
    speeds = np.linspace(start, stop, int(n))
    eq = mod.equilibrium_sweep(rig, np.asarray(args.misalignment_mm) * 1e-3, speeds, model=args.model, out=args.out,
                               progress=not args.quiet, **sweep_options(args))
    print(eq.sweep.summary(), file=sys.stderr)
    for f in eq.sweep.failures:
        print(f, file=sys.stderr)
    print("speed_rps,x_m,y_m,K_N_per_m,k_N_per_m,D_N_s_per_m,d_N_s_per_m")
    for s_, (x, y), K, k, D, d in zip(eq.speeds_rps, eq.positions, eq.K, eq.k, eq.D, eq.d):
        print(f"{s_:.6g},{x:.9e},{y:.9e},{K:.9e},{k:.9e},{D:.9e},{d:.9e}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rotorbearing.sweep", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    bench = sub.add_parser("bench", help="wall time of representative sweeps with 1 and 2 workers")
    bench.add_argument("--speeds", type=int, default=16, help="equilibrium speeds (default 16)")
    bench.add_argument("--orbits", type=int, default=8, help="orbit tasks (default 8)")
    bench.add_argument("--orbit-model", default="A1", help="orbit model of the heavy tasks, 10..30 rev/s (default A1)")
    bench.add_argument("--tiny", type=int, default=400, help="tiny tasks for the per-task overhead (default 400)")
    bench.add_argument("--blind-cases", type=int, default=0, metavar="N",
                       help="also time the blind benchmark on N cases with 2 and 1 workers (4: ~5 min; default 0: skip)")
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
        _bench(args)
    elif args.command == "equilibria":
        _equilibria_command(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
