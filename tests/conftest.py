import csv
import sys
from pathlib import Path

import pytest

TESTS = Path(__file__).parent
REFERENCE = TESTS / "reference"
sys.path.insert(0, str(TESTS))  # short_bearing_reference and other test-side references


def read_reference_csv(name):
    """Rows of a published table in tests/reference (its first line names its source)."""
    with open(REFERENCE / name) as fh:
        lines = [line for line in fh if not line.startswith('"#')]
    return [{k: (float(v) if k != "L_over_D" else v) for k, v in row.items()} for row in csv.DictReader(lines)]


def envelope_free_matrix(omega, n_circumferential=24, n_axial=6):
    """A bearing's free-node matrix A_ff on the kernel's RCM order (dense) and its lower envelope: (A, first, ptr,
    lower), the kernel's storage (``compiled.envelope``) of the numpy reference's assembly at one eccentric state."""
    import numpy as np

    from rotorbearing import JournalBearing
    from rotorbearing.reynolds import compiled

    jb = JournalBearing(kernel="numpy", n_circumferential=n_circumferential, n_axial=n_axial)
    A, _, _, _ = jb.assemble([10e-6, -70e-6], [0.0, 0.0], omega)
    order = compiled.banded_order(jb.ops)
    A = A.toarray()[np.ix_(jb.ops.free, jb.ops.free)][np.ix_(order, order)]
    n = A.shape[0]
    first, ptr = compiled.envelope(*np.nonzero(A), n)
    lower = np.concatenate([A[i, first[i]:i + 1] for i in range(n)])
    return A, first, ptr, lower


@pytest.fixture
def paper_bearing():
    from rotorbearing import JournalBearing

    return JournalBearing()


def run_py(code, *args, timeout=120, env=None):
    """Run ``code`` in a fresh interpreter (FMU builds and hosts must not share ours); return its last
    stdout line parsed as JSON. A non-zero exit (a crashed importer included) fails the test."""
    import json
    import subprocess
    import textwrap

    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(code), *map(str, args)],
                          capture_output=True, text=True, timeout=timeout, env=env)
    assert proc.returncode == 0, f"subprocess failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}"
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="session")
def built_fmus(tmp_path_factory):
    """Folder with JournalBearing.fmu, LavalRotor.fmu and ElasticRotor.fmu, built once per session
    (in a fresh interpreter, as the other FMU tests do)."""
    out = tmp_path_factory.mktemp("built_fmus")
    run_py("""
        import sys, json
        from rotorbearing.fmus import build_all
        print(json.dumps([str(p) for p in build_all(sys.argv[1], verbose=False)]))
        """, out)
    return out


@pytest.fixture(scope="module")
def fmu_process():
    """One spawned interpreter per test module for its FMU scenarios (module-level ``scenario_*``
    functions, called through :func:`in_fmu_process`). Not pytest's own process: the FMUs load their
    embedded Python package into the host process and stay loaded for its life (the same FMU binary
    of another test module would share that state), and a crash inside an FMU must fail the module's
    tests, not end the session. The worker is reused by every scenario of the module."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn")) as pool:
        yield pool


def in_fmu_process(pool, scenario, *args, timeout=600):
    """``scenario(*args)`` in the module's FMU process; its (picklable) return value comes back."""
    return pool.submit(scenario, *args).result(timeout=timeout)


def in_fresh_process(scenario, *args, timeout=600):
    """``scenario(*args)`` in a spawned interpreter of its own, for scenarios that must not share a
    process with any other FMU host (e.g. libcosim or a container FMU next to fmpy's imports)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn")) as pool:
        return pool.submit(scenario, *args).result(timeout=timeout)
