"""The sweep layer: same results serially, on a LocalCluster and on a separately started Dask cluster;
failures reported with their inputs; interrupted sweeps resume to the same table."""
import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from rotorbearing import sweep
from rotorbearing.sweep import SCHEDULER_ENV, SweepFileError, run_sweep, task_rng

TESTS = Path(__file__).parent


# ----------------------------------------------------------------------------- task functions (module level:
# LocalCluster workers import this module through the parent's sys.path, the external worker through PYTHONPATH)
def noisy_bearing_task(task, rng):
    """A small noisy computation with the task's Generator plus one bearing evaluation."""
    from rotorbearing import JournalBearing

    bearing = JournalBearing()  # built inside the task, never passed in
    eps = task["eps"] + 0.01 * rng.standard_normal()
    phi = rng.uniform(0.0, 2 * np.pi)
    r = eps * bearing.clearance * np.array([np.cos(phi), np.sin(phi)])
    res = bearing.evaluate(r, np.zeros(2), 2 * np.pi * task["speed_rps"])
    return {"eps": eps, "noise": rng.standard_normal(4), "force": res.force, "stiffness": res.stiffness,
            "n": int(rng.integers(0, 1 << 30)), "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS")}


def failing_task(task, rng):
    if task["id"] == 3:
        raise ValueError(f"bad speed {task['speed_rps']}")
    return noisy_bearing_task(task, rng)


def slow_task(task, rng):
    time.sleep(task.get("sleep", 0.0))
    return {"x": rng.standard_normal(3), "id": task["id"]}


def _tasks(n=8):
    return [{"id": i, "eps": 0.1 + 0.08 * i, "speed_rps": 5.0 + 10 * i} for i in range(n)]


def _physics(result):
    """Everything but the worker-environment probe."""
    return {k: v for k, v in result.items() if k != "blas_threads"}


def assert_same_results(a, b):
    assert list(a.results) == list(b.results)
    for tid in a.results:
        assert sweep.same_results(_physics(a.results[tid]), _physics(b.results[tid])), tid


# ----------------------------------------------------------------------------- an external cluster on loopback
@pytest.fixture(scope="module")
def external_scheduler():
    """A `dask scheduler` and a `dask worker` (2 threads would break nothing, we use 1) as real processes."""
    tmp = tempfile.TemporaryDirectory()
    sched_file = Path(tmp.name) / "scheduler.json"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)}
    procs = []
    try:
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0",
             "--no-dashboard", "--dashboard-address", "127.0.0.1:0", "--scheduler-file", str(sched_file)],
            stdout=subprocess.DEVNULL, stderr=open(Path(tmp.name) / "scheduler.log", "w"), env=env,
            start_new_session=True))
        deadline = time.monotonic() + 60
        address = None
        while time.monotonic() < deadline:
            if procs[0].poll() is not None:
                raise RuntimeError("dask scheduler exited: " + (Path(tmp.name) / "scheduler.log").read_text())
            try:
                address = json.loads(sched_file.read_text())["address"]
                break
            except (FileNotFoundError, json.JSONDecodeError, KeyError):
                time.sleep(0.1)
        assert address and address.startswith("tcp://127.0.0.1:"), address
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1", "--nworkers", "1",
             "--host", "127.0.0.1", "--no-dashboard", "--death-timeout", "60"],
            stdout=subprocess.DEVNULL, stderr=open(Path(tmp.name) / "worker.log", "w"), env=env,
            cwd=tmp.name, start_new_session=True))
        from distributed import Client

        with Client(address, timeout="30s") as client:
            client.wait_for_workers(1, timeout=90)
        yield address
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
        for p in reversed(procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
        tmp.cleanup()


# ----------------------------------------------------------------------------- tests
def test_serial_local_and_external_cluster_give_identical_results(external_scheduler, monkeypatch):
    tasks = _tasks(8)
    monkeypatch.delenv(SCHEDULER_ENV, raising=False)
    serial = run_sweep(noisy_bearing_task, tasks, workers=1, progress=False, seed=7)
    assert serial.ok and serial.backend == "serial" and list(serial.results) == list(range(8))
    # each task's Generator comes from (seed, task id) only
    for tid, res in serial.results.items():
        rng = task_rng(7, tid)
        assert res["eps"] == tasks[tid]["eps"] + 0.01 * rng.standard_normal()
    assert len({r["n"] for r in serial.results.values()}) == 8
    assert isinstance(serial.results[0]["force"], np.ndarray) and serial.results[0]["stiffness"].shape == (2, 2)

    local = run_sweep(noisy_bearing_task, tasks, workers=2, progress=False, seed=7)
    assert local.ok and local.backend == "local" and local.n_workers == 2
    assert {r["blas_threads"] for r in local.results.values()} == {"1"}
    assert_same_results(serial, local)

    remote = run_sweep(noisy_bearing_task, tasks, scheduler=external_scheduler, progress=False, seed=7)
    assert remote.ok and remote.backend == external_scheduler and remote.n_workers == 1
    assert {r["blas_threads"] for r in remote.results.values()} == {"1"}  # the nanny's pre-spawn environment
    assert_same_results(serial, remote)

    monkeypatch.setenv(SCHEDULER_ENV, external_scheduler)  # the environment variable picks the cluster
    via_env = run_sweep(noisy_bearing_task, list(reversed(tasks)), progress=False, seed=7)
    assert via_env.backend == external_scheduler
    assert_same_results(serial, via_env)  # task order in the list does not matter either
    # an explicit workers=1 still means the plain loop
    assert run_sweep(noisy_bearing_task, tasks[:2], workers=1, progress=False, seed=7).backend == "serial"

    other_seed = run_sweep(noisy_bearing_task, tasks[:2], workers=1, progress=False, seed=8)
    assert other_seed.results[0]["eps"] != serial.results[0]["eps"]


@pytest.mark.parametrize("where", ["serial", "external"])
def test_failed_task_is_reported_and_the_rest_complete(where, request, tmp_path):
    opts = {"workers": 1} if where == "serial" else {"scheduler": request.getfixturevalue("external_scheduler")}
    out = tmp_path / "sweep.jsonl"
    res = run_sweep(failing_task, _tasks(6), out=out, progress=False, **opts)
    assert list(res.results) == [0, 1, 2, 4, 5]
    assert len(res.failures) == 1 and not res.ok
    f = res.failures[0]
    assert f.task_id == 3 and f.task == _tasks(6)[3]
    assert f.error == "ValueError: bad speed 35.0"
    assert "failing_task" in f.traceback and "ValueError" in f.traceback
    assert "task 3" in str(f) and '"speed_rps": 35.0' in str(f)
    with pytest.raises(RuntimeError, match="1 of 6 sweep tasks failed"):
        res.raise_on_failure()
    recs = [json.loads(line) for line in out.read_text().splitlines()]
    assert sorted(r["id"] for r in recs) == list(range(6))
    assert [r for r in recs if r["status"] == "error"][0]["task"]["speed_rps"] == 35.0
    col = res.column("eps")
    assert np.isnan(col[3]) and np.all(np.isfinite(np.delete(col, 3)))
    # a rerun keeps the 5 results and runs only the failed task again
    again = run_sweep(failing_task, _tasks(6), workers=1, out=out, progress=False)
    assert again.reused == [0, 1, 2, 4, 5] and [f.task_id for f in again.failures] == [3]
    assert_same_results(res, again)


def test_result_that_is_not_plain_data_is_a_failure():
    res = run_sweep(lambda task, rng: {"obj": object()} if task["id"] else {"x": 1.0}, [{"id": 0}, {"id": 1}], workers=1,
                    progress=False)
    assert list(res.results) == [0] and res.failures[0].task_id == 1
    assert "not plain data" in res.failures[0].error


def test_resume_after_half_the_tasks(tmp_path, external_scheduler):
    tasks = _tasks(8)
    fresh = run_sweep(noisy_bearing_task, tasks, workers=1, progress=False, seed=3)
    out = tmp_path / "half.jsonl"
    first = run_sweep(noisy_bearing_task, tasks[:4], workers=1, out=out, progress=False, seed=3)
    assert first.reused == [] and len(out.read_text().splitlines()) == 4
    resumed = run_sweep(noisy_bearing_task, tasks, scheduler=external_scheduler, out=out, progress=False, seed=3)
    assert resumed.reused == [0, 1, 2, 3] and resumed.ok
    assert_same_results(fresh, resumed)
    assert len(out.read_text().splitlines()) == 8
    # everything stored: nothing runs, no cluster needed
    done = run_sweep(noisy_bearing_task, tasks, scheduler="tcp://127.0.0.1:1", out=out, progress=False, seed=3)
    assert done.reused == list(range(8)) and done.startup_s == 0.0
    assert_same_results(fresh, done)
    # another seed or other inputs do not silently reuse the file
    with pytest.raises(SweepFileError, match="other inputs or seed"):
        run_sweep(noisy_bearing_task, tasks, workers=1, out=out, progress=False, seed=4)
    changed = [dict(t, eps=0.5) if t["id"] == 2 else t for t in tasks]
    with pytest.raises(SweepFileError, match="task 2"):
        run_sweep(noisy_bearing_task, changed, workers=1, out=out, progress=False, seed=3)


def test_resume_after_kill(tmp_path):
    """Kill a running sweep after some results are written (and cut its last line), then rerun."""
    out = tmp_path / "killed.jsonl"
    tasks = [{"id": i, "sleep": 0.25} for i in range(12)]
    script = textwrap.dedent(f"""
        import sys; sys.path.insert(0, {str(TESTS)!r})
        from test_sweep import slow_task
        from rotorbearing.sweep import run_sweep
        run_sweep(slow_task, {tasks!r}, workers=1, out={str(out)!r}, progress=False, seed=11)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if out.exists() and len(out.read_text().splitlines()) >= 3:
                break
            assert proc.poll() is None, "the sweep ended before it could be interrupted"
            time.sleep(0.02)
        proc.kill()
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    n_done = len(out.read_text().splitlines())
    assert 3 <= n_done < 12
    partial = '{"id": 11, "status": "ok", "seed": 11, "task": {"id": 11, "sl'
    with open(out, "a") as fh:  # as if killed in the middle of writing a record
        fh.write(partial)
    quick = [dict(t, sleep=0.0) for t in tasks]
    resumed = run_sweep(slow_task, tasks, workers=1, out=out, progress=False, seed=11)
    assert resumed.reused == list(range(n_done)) and resumed.ok
    fresh = run_sweep(slow_task, quick, workers=1, progress=False, seed=11)
    assert list(resumed.results) == list(fresh.results) == list(range(12))
    for tid in range(12):
        assert sweep.same_results(resumed.results[tid], fresh.results[tid])
    lines = out.read_text().splitlines()
    assert lines[n_done] == partial and len(lines) == 13  # the cut record stays on its own line
    assert sorted(json.loads(line)["id"] for i, line in enumerate(lines) if i != n_done) == list(range(12))


def test_plain_data_encoding_roundtrip():
    data = {"f": 0.1, "nan": float("nan"), "i": np.int64(3), "b": np.bool_(True), "t": (1, 2.5),
            "a": np.arange(6, dtype=np.float32).reshape(2, 3) / 3, "ai": np.arange(3), "c": 1 + 2j,
            "ac": np.array([1 + 1e-17j, 1 / 3 - 2j]), "nested": {"x": [np.float64(1 / 7), None, "s"]}}
    back = sweep._roundtrip(data)
    assert back["a"].dtype == np.float32 and np.array_equal(back["a"], data["a"])
    assert back["ai"].dtype == data["ai"].dtype and back["ac"].tobytes() == data["ac"].tobytes()
    assert back["t"] == [1, 2.5] and back["i"] == 3 and type(back["i"]) is int and back["b"] is True
    assert back["c"] == 1 + 2j and back["nested"]["x"][0] == 1 / 7 and np.isnan(back["nan"])
    assert sweep.same_results(back, sweep._roundtrip(back))
    with pytest.raises(TypeError):
        sweep._encode({1: 2})


def test_task_ids_and_seeds():
    tasks = [{"id": "b", "v": 1}, {"id": "a", "v": 2}, {"id": 5, "v": 3}]
    res = run_sweep(lambda t, rng: {"v": t["v"], "u": rng.random()}, tasks, workers=1, progress=False)
    assert list(res.results) == [5, "a", "b"]
    assert res.results["a"]["u"] == task_rng(0, "a").random() != task_rng(0, "b").random()
    assert task_rng(0, 5).random() != task_rng(0, "5").random()
    with pytest.raises(ValueError, match="duplicate"):
        run_sweep(lambda t, rng: {}, [{"id": 1}, {"id": 1}], workers=1, progress=False)


def test_equilibrium_sweep_matches_the_continuation_curve():
    from rotorbearing import TABLE_1
    from rotorbearing.experiments import equilibrium_curve

    a, speeds = (-0.15e-3, 0.07e-3), [3.0, 21.0, 60.0, 100.0]
    from rotorbearing.experiments.sweeps import equilibrium_sweep

    eq = equilibrium_sweep(TABLE_1, a, speeds, workers=1, progress=False)
    assert eq.sweep.ok and eq.positions.shape == (4, 2) and eq.journal_positions.shape == (4, 2, 2)
    curve = equilibrium_curve(TABLE_1, a, speeds, "A")
    np.testing.assert_allclose(eq.positions, curve.positions, rtol=0, atol=1e-9 * TABLE_1.radial_clearance_m)
    np.testing.assert_allclose(eq.coefficients_table(), curve.coefficients_table(), rtol=1e-8)
    np.testing.assert_allclose(eq.eccentricity_ratios, curve.eccentricity_ratios, rtol=1e-8)


def test_cli_helpers(monkeypatch):
    parser = sweep.add_sweep_arguments(argparse.ArgumentParser())
    assert sweep.sweep_options(parser.parse_args([])) == {"workers": None, "scheduler": None}
    opts = sweep.sweep_options(parser.parse_args(["--workers", "2", "--scheduler", "tcp://127.0.0.1:8786"]))
    assert opts == {"workers": 2, "scheduler": "tcp://127.0.0.1:8786"}
    monkeypatch.setenv(SCHEDULER_ENV, "tcp://127.0.0.1:9")
    assert sweep._resolve_backend(None, None) == ("scheduler", None, "tcp://127.0.0.1:9")
    assert sweep._resolve_backend(1, None)[0] == "serial"
    assert sweep._resolve_backend(3, None) == ("local", 3, None)
    with pytest.raises(ValueError):
        sweep._resolve_backend(0, None)


def test_progress_line_without_tqdm(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "tqdm.auto", None)  # import of tqdm.auto now fails
    res = run_sweep(failing_task, _tasks(4), workers=1, progress=True, desc="plain")
    err = capsys.readouterr().err
    assert len(res.results) == 3 and "plain: 4/4 tasks (1 failed)" in err


def test_equilibria_command_resumes_from_its_out_file(tmp_path, capsys):
    from rotorbearing.experiments import sweeps

    argv = ["equilibria", "--speeds", "10:40:3", "--misalignment-mm", "-0.15", "0.07", "--workers", "1",
            "--out", str(tmp_path / "eq.jsonl"), "--quiet"]
    assert sweeps.main(argv) == 0
    first = capsys.readouterr()
    assert first.out.splitlines()[0].startswith("speed_rps,x_m,y_m,K_N_per_m") and len(first.out.splitlines()) == 4
    assert sweeps.main(argv) == 0
    again = capsys.readouterr()
    assert again.out == first.out and "3 reused" in again.err
