"""models/RotorBearingSystem.ssp in OMSimulator 3.0's command line, against the generic master.

Optional: runs where an ``OMSimulator`` executable is found (``$ROTORBEARING_OMSIMULATOR``, else
``PATH``); ``tests/hosts/build_omsimulator.sh`` builds one from its public sources.  OMSimulator
is an FMI/SSP importer written independently of ours (C++, fmi4c), started here in a clean
environment (``env -i PATH=/usr/bin:/bin``, no LD_PRELOAD, no PYTHONPATH: the FMUs load Python
themselves).

What is expected, and why: OMSimulator's fixed-step master ``oms-ma`` steps every FMU from the
inputs of the last communication point, then passes the outputs on along its dependency graph,
which it takes from the FMUs' ModelStructure: the rotor's outputs depend on no input, the
bearing's F, K, D depend on its journal state.  So after each step the rotor's new journal state
reaches the bearings, their outputs are read for that state, and those reach the rotor before
its next step: the Gauss-Seidel sequence of ``rotorbearing cosim --method gs`` (rotor first, with
the bearings' interface Jacobians), not a Jacobi lag.  The orbits agree to the 12 significant
digits of OMSimulator's CSV; against our Jacobi method (the bearings one step behind) they differ
by orders of magnitude more.
"""
import csv
import json
import os
import shutil
import subprocess
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest

from conftest import run_py


def _omsimulator():
    exe = os.environ.get("ROTORBEARING_OMSIMULATOR") or shutil.which("OMSimulator")
    return exe if exe and os.access(exe, os.X_OK) else None


OMSIMULATOR = _omsimulator()
pytestmark = pytest.mark.skipif(
    OMSIMULATOR is None,
    reason="no OMSimulator executable (set ROTORBEARING_OMSIMULATOR or put OMSimulator on PATH; "
           "tests/hosts/build_omsimulator.sh builds it from its sources)")

H = 1e-4          # s, the SSP's step (OMSimulator's command line takes the step from the SSD)
T_END = 0.02      # s, 200 steps
#: OMSimulator writes %.12g: the disk positions (~1.2e-4 m) agree to ~1e-16 m; the tolerance is
#: far above that round-off and far below the Jacobi lag (see the module docstring)
GS_TOL_M = 1e-12
ROOT = "RotorBearingSystem.RotorBearingSystem."   # OMSimulator's names: model.system.component.variable
COMPARED = ("rotor.disk_x", "rotor.disk_y", "rotor.r1_x", "rotor.r2_y", "bearing_1.F_x", "bearing_2.F_y")


@pytest.fixture(scope="module")
def ssp(built_fmus, tmp_path_factory):
    """The rig's SSP (model A1, the paper's misalignment, from the equilibrium) at step H."""
    from rotorbearing.cosim.ssp import write_ssp
    from rotorbearing.experiments.rig_system import PAPER_MISALIGNMENT_M, RigSystem

    spec = RigSystem(misalignment_m=PAPER_MISALIGNMENT_M, models_dir=built_fmus).spec(step_size=H, stop_time=T_END)
    return write_ssp(tmp_path_factory.mktemp("oms_ssp") / "RotorBearingSystem.ssp", spec)


def run_omsimulator(ssp_path, workdir, stop_time=T_END):
    """OMSimulator's command line in a clean environment from ``workdir``: (process, result path)."""
    result = Path(workdir) / "oms.csv"
    proc = subprocess.run(["env", "-i", "PATH=/usr/bin:/bin", OMSIMULATOR, f"--stopTime={stop_time}",
                           f"--resultFile={result}", str(ssp_path)],
                          capture_output=True, text=True, cwd=workdir, timeout=600)
    return proc, result


def read_oms_csv(path) -> dict:
    """column -> values of OMSimulator's CSV, one row per time: it writes two rows per communication
    point (before and after passing the outputs on); the second is the state after the step."""
    with open(path) as fh:
        rows = csv.reader(fh, skipinitialspace=True)
        names = [n.strip() for n in next(rows)]
        data = np.array([[float(x) for x in row] for row in rows])
    t = data[:, 0]
    last = np.r_[t[1:] != t[:-1], True]
    return {n.removeprefix(ROOT): data[last, i] for i, n in enumerate(names)}


@pytest.fixture(scope="module")
def omsimulator_run(ssp, tmp_path_factory):
    proc, result = run_omsimulator(ssp, tmp_path_factory.mktemp("oms_run"))
    return proc, result


@pytest.fixture(scope="module")
def master_runs(ssp):
    """``rotorbearing cosim`` (the generic master) on the same SSP, Gauss-Seidel and Jacobi."""
    return run_py("""
        import sys, json
        from rotorbearing.cosim.master import run_system
        names = sys.argv[2].split(",")
        out = {}
        for method in ("gs", "jacobi"):
            res = run_system(sys.argv[1], method=method, progress=False)
            assert res.success, res.message
            out[method] = {"time": res.time.tolist(), **{n: res[n].tolist() for n in names}}
        print(json.dumps(out))
        """, ssp, ",".join(COMPARED), timeout=600)


def test_omsimulator_runs_the_ssp_in_a_clean_environment(omsimulator_run):
    proc, result = omsimulator_run
    log = proc.stdout + proc.stderr
    assert "error" not in log.lower() and "warning" not in log.lower(), log
    # a crash at exit is a failure (the shim finalises Python before the libraries' exit handlers:
    # docs/fmu_outside_python.md, "Python's finalisation at host exit")
    assert proc.returncode == 0, (proc.returncode, log)
    oms = read_oms_csv(result)
    # every communication point of the SSP's step, to the stop time given on the command line
    np.testing.assert_allclose(oms["time"], np.linspace(0, T_END, round(T_END / H) + 1), rtol=0, atol=1e-12)
    # the SSP's values reached the FMUs: the rig's speed, the misalignment, the start equilibrium
    from rotorbearing.experiments.rig_system import PAPER_MISALIGNMENT_M
    from rotorbearing.rig import TABLE_1

    for comp in ("rotor", "bearing_1", "bearing_2"):
        np.testing.assert_allclose(oms[f"{comp}.omega"], 2 * np.pi * TABLE_1.orbit_speed_rps, rtol=1e-11)
    for k in (1, 2):
        np.testing.assert_allclose(oms[f"bearing_{k}.a_x"], PAPER_MISALIGNMENT_M[0], rtol=1e-11)
        np.testing.assert_allclose(oms[f"bearing_{k}.a_y"], PAPER_MISALIGNMENT_M[1], rtol=1e-11)
    assert np.all(np.isfinite(oms["bearing_1.F_x"]))


def test_omsimulator_orbit_is_the_gauss_seidel_orbit(omsimulator_run, master_runs):
    _, result = omsimulator_run
    oms = read_oms_csv(result)
    gs, jacobi = master_runs["gs"], master_runs["jacobi"]
    np.testing.assert_allclose(oms["time"], gs["time"], rtol=0, atol=1e-12)
    disk = np.column_stack([oms["rotor.disk_x"], oms["rotor.disk_y"]])
    travel = np.max(np.linalg.norm(disk - disk[0], axis=1))
    assert travel > 2e-6, f"the disk moved only {travel:.3g} m: the unbalance orbit did not start"
    d_gs = np.linalg.norm(disk - np.column_stack([gs["rotor.disk_x"], gs["rotor.disk_y"]]), axis=1)
    d_jacobi = np.linalg.norm(disk - np.column_stack([jacobi["rotor.disk_x"], jacobi["rotor.disk_y"]]), axis=1)
    assert d_gs.max() < GS_TOL_M, f"OMSimulator vs rotorbearing cosim --method gs: {d_gs.max():.3g} m"
    # the comparison can tell the two coupling schemes apart
    assert d_jacobi.max() > 1e3 * GS_TOL_M, f"OMSimulator vs --method jacobi only {d_jacobi.max():.3g} m apart"
    for name in COMPARED:
        scale = np.max(np.abs(gs[name]))
        np.testing.assert_allclose(oms[name], gs[name], rtol=0, atol=1e-9 * scale, err_msg=name)


def test_omsimulator_needs_the_system_annotation(ssp, tmp_path):
    """Without the ``org.openmodelica`` master annotation on the system, OMSimulator 3.0 cannot
    tell what kind of system it is and stops at import: the reason the writer adds it."""
    from rotorbearing.cosim.ssp import NS

    with zipfile.ZipFile(ssp) as z:
        members = {n: z.read(n) for n in z.namelist()}
    root = ET.fromstring(members["SystemStructure.ssd"])
    system = root.find("ssd:System", NS)
    annotations = system.find("ssd:Annotations", NS)
    assert annotations.find("ssc:Annotation[@type='org.openmodelica']", NS) is not None
    system.remove(annotations)
    members["SystemStructure.ssd"] = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
    stripped = tmp_path / "no_annotation.ssp"
    with zipfile.ZipFile(stripped, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in members.items():
            z.writestr(name, data)
    proc, result = run_omsimulator(stripped, tmp_path, stop_time=1e-3)
    assert "[NewSystem] internal error" in proc.stdout + proc.stderr, (proc.returncode, proc.stdout, proc.stderr)
    assert not result.exists()
