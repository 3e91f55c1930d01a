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
``**sweep_options(args)`` on. This module knows no task of its own: the package's sweeps live with
their callers (experiment 1's equilibria and the sweep benchmark in
:mod:`rotorbearing.experiments.sweeps`, the blind benchmark in :mod:`rotorbearing.diagnosis.blind`).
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
    "same_results",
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


def same_results(a, b) -> bool:
    """Exact equality of decoded plain data (arrays by dtype, shape and bits; NaN equals NaN)."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.dtype == b.dtype
                and a.shape == b.shape and a.tobytes() == b.tobytes())
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(same_results(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(same_results(x, y) for x, y in zip(a, b))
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
        if not same_results(_decode(rec.get("task")), tasks[tid]) or rec.get("seed") != seed:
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

    import dask
    from distributed import Client, LocalCluster

    if kind == "scheduler":
        return Client(address, timeout="30s"), None
    if getattr(multiprocessing.current_process(), "_inheriting", False):
        raise RuntimeError("run_sweep with local workers was called while a spawned worker process imported the "
                           "main module: put the script's sweep under `if __name__ == \"__main__\":`")
    # the workers' statistical profiler samples the task thread every 10 ms, at a cost in every task's
    # CPU (docs/performance.md, Dask); the nannies hand the config to their workers
    with dask.config.set({"distributed.worker.profile.enabled": False}):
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
