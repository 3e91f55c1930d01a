"""Swapping FMUs by editing the SSP only, and bad systems reported before the first step.

* The Ocvirk short bearing of ``examples/ocvirk_bearing`` (written without rotorbearing) replaces
  both JournalBearing instances; ElasticRotor.fmu replaces LavalRotor.fmu.  Each edited archive
  runs in the generic master (``--start equilibrium``: found through FMI calls alone) and is
  compared with a monolithic ODE of the same models (scipy ``solve_ivp``): the Laval rotor with the
  closed-form short-bearing force of ``tests/short_bearing_reference.py``, and model B1 of
  ``rotorbearing.models``.
* Bad systems (missing variable, wrong causality or type, binding to a missing variable, FMU
  missing from the archive) raise :class:`~rotorbearing.cosim.ssp.SspError` naming component and
  variable; a run that fails mid-way is reported with time, component and message and its CSV
  is marked incomplete.

Each FMU scenario is a module-level function ``scenario_*`` next to the tests that assert on its
result, run in the module's spawned FMU process (conftest's ``fmu_process``: the FMUs stay loaded
in their host process, and an FMU crash must fail these tests, not the session); the command
line runs in its own process, called from the tests.
"""
import csv
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.integrate
from conftest import in_fmu_process

from rotorbearing.experiments.rig_system import PAPER_MISALIGNMENT_M
from rotorbearing.rig import TABLE_1

ROOT = Path(__file__).resolve().parents[1]
T_END = 0.05  # s, about one revolution at 21 rev/s
H = 1e-4  # s, communication step
CLI = Path(sys.executable).parent / "rotorbearing"


def _examples():
    for sub in ("examples", "examples/ocvirk_bearing"):
        if str(ROOT / sub) not in sys.path:
            sys.path.insert(0, str(ROOT / sub))


def cli(*args):
    """``rotorbearing ARGS`` in its own process: (exit code, stdout, stderr)."""
    p = subprocess.run([str(CLI), *map(str, args)], capture_output=True, text=True, timeout=600)
    return p.returncode, p.stdout, p.stderr


# ----------------------------------------------------------------------------- the swapped systems
def scenario_swapped_systems(models):
    """The rig's SSP (A1, the paper's misalignment), the Ocvirk FMU, and the two swaps of the SSP."""
    _examples()
    from build import build as build_ocvirk
    from swap_component import swap

    from rotorbearing.experiments.rig_system import write_system_ssp

    ssp = write_system_ssp(models, verbose=False)
    ocvirk = build_ocvirk(models)
    return dict(ssp=ssp, ocvirk=ocvirk, ocvirk_ssp=models / "ocvirk.ssp", elastic_ssp=models / "elastic.ssp",
                removed_bearing=swap(ssp, models / "ocvirk.ssp", {"bearing_1", "bearing_2"}, ocvirk),
                removed_rotor=swap(ssp, models / "elastic.ssp", {"rotor"}, models / "ElasticRotor.fmu"))


@pytest.fixture(scope="module")
def systems(fmu_process, built_fmus, tmp_path_factory):
    models = tmp_path_factory.mktemp("swap_models")
    for fmu in built_fmus.glob("*.fmu"):
        shutil.copy(fmu, models)
    return in_fmu_process(fmu_process, scenario_swapped_systems, models)


def _compare(t, disk, t_ref, disk_ref):
    size = np.hypot(*(disk_ref - disk_ref[0]).T).max()
    err = np.hypot(*(disk - disk_ref).T).max()
    assert np.allclose(t, t_ref, atol=1e-12)
    return err, size


def scenario_ocvirk_points(ocvirk_fmu):
    """The Ocvirk FMU's outputs at a few journal states, and at one outside the clearance."""
    from rotorbearing.fmus._harness import FmuHarness

    hb = FmuHarness(ocvirk_fmu, "check")
    assert hb.initialize() == 0, hb.messages
    points = []
    for st in ([3e-5, -9e-5, 1e-4, -2e-4, 1e-5, 0.0], [-1.2e-4, 2e-5, 0.0, 0.0, 0.0, 2e-5],
               [5e-5, 1.1e-4, -3e-4, 0.0, -2e-5, 1e-5]):
        hb.set(r_x=st[0], r_y=st[1], v_x=st[2], v_y=st[3], a_x=st[4], a_y=st[5])
        points.append([st, hb.outputs()])
    hb.set(r_x=1e-3)
    outside = [hb.get("F_x"), hb.messages[-1][2], hb.step(0.0, 1e-3)]
    hb.close()
    return points, outside


def test_ocvirk_fmu_equals_the_closed_form_and_its_derivatives(fmu_process, systems):
    """OcvirkBearing.fmu (its defaults are the rig's bearing) against tests/short_bearing_reference:
    F to 1e-10, K and D against central differences of the reference force."""
    from short_bearing_reference import short_bearing_force

    rig = TABLE_1
    W = 2 * math.pi * rig.orbit_speed_rps
    geo = (rig.bearing_radius_m, rig.radial_clearance_m, rig.bearing_length_m, rig.viscosity_Pa_s)
    points, outside = in_fmu_process(fmu_process, scenario_ocvirk_points, systems["ocvirk"])
    for (rx, ry, vx, vy, ax, ay), out in points:
        e, v = np.array([rx - ax, ry - ay]), np.array([vx, vy])
        F = short_bearing_force(e, v, W, *geo)
        np.testing.assert_allclose([out["F_x"], out["F_y"]], F, rtol=1e-10, atol=1e-12)
        de, dv = 1e-9, 1e-7
        K = np.column_stack([-(short_bearing_force(e + de * u, v, W, *geo) - short_bearing_force(e - de * u, v, W, *geo))
                             / (2 * de) for u in np.eye(2)])
        D = np.column_stack([-(short_bearing_force(e, v + dv * u, W, *geo) - short_bearing_force(e, v - dv * u, W, *geo))
                             / (2 * dv) for u in np.eye(2)])
        np.testing.assert_allclose([out[f"K_{ij}"] for ij in ("xx", "xy", "yx", "yy")], K.ravel(), rtol=1e-6,
                                   atol=1e-6 * np.abs(K).max())
        np.testing.assert_allclose([out[f"D_{ij}"] for ij in ("xx", "xy", "yx", "yy")], D.ravel(), rtol=1e-6,
                                   atol=1e-6 * np.abs(D).max())
    F_x, message, status = outside
    assert math.isnan(F_x) and "outside the clearance" in message and status == 0


def scenario_run_from_equilibrium(ssp):
    """The archive from its static equilibrium (found through FMI calls alone) over T_END."""
    from rotorbearing.cosim import run_system

    return run_system(ssp, stop_time=T_END, step=H, start="equilibrium", progress=False)


def test_ocvirk_bearing_swapped_in_matches_its_monolithic_twin(fmu_process, systems):
    from short_bearing_reference import short_bearing_force

    # the edit removed exactly the JournalBearing parameters the Ocvirk FMU does not have
    assert sorted(systems["removed_bearing"]) == [f"bearing_{k}.{n}" for k in (1, 2)
                                               for n in ("density", "tilt_x", "tilt_y", "z_offset")]
    run = in_fmu_process(fmu_process, scenario_run_from_equilibrium, systems["ocvirk_ssp"])
    assert run.success, run.message
    rig, a = TABLE_1, np.array(PAPER_MISALIGNMENT_M)
    W = 2 * math.pi * rig.orbit_speed_rps
    geo = (rig.bearing_radius_m, rig.radial_clearance_m, rig.bearing_length_m, rig.viscosity_Pa_s)
    eq = run.equilibrium
    r0 = np.array([eq["rotor.r1_x"], eq["rotor.r1_y"]])
    c, m = rig.shaft_stiffness_N_per_m, rig.rotor_mass_kg
    # the FMI-only equilibrium is the closed form's: c r = 2 F(r - a, 0) (eq. 15)
    F0 = short_bearing_force(r0 - a, np.zeros(2), W, *geo)
    assert np.linalg.norm(c * r0 - 2 * F0) < 1e-8 * np.linalg.norm(c * r0)
    assert np.hypot(*(r0 - a)) > 0.1 * rig.radial_clearance_m

    def rhs(t, y):
        r, v = y[:2], y[2:]
        f = 2 * short_bearing_force(r - a, v, W, *geo) - c * r
        f = f + rig.unbalance_kg_m * W**2 * np.array([math.cos(W * t), math.sin(W * t)])
        return np.r_[v, f / m]

    t = run.time
    sol = scipy.integrate.solve_ivp(rhs, (0, t[-1]), np.r_[r0, 0, 0], method="DOP853", t_eval=t, rtol=1e-10,
                                    atol=1e-15)
    assert sol.success
    err, size = _compare(t, run.xy("rotor", "disk_x", "disk_y"), sol.t, sol.y[:2].T)
    assert size > 2e-6  # the unbalance orbit builds up
    assert err < 1e-3 * size, f"Ocvirk swap vs monolithic: {err:.3e} m = {err / size:.2%} of {size:.3e} m"


def test_elastic_rotor_swapped_in_matches_model_b1(systems, tmp_path):
    from rotorbearing.models import OrbitODE, build_model, equilibrium, unbalance_force

    # only the Laval rotor's shaft stiffness is not a variable of ElasticRotor.fmu (its defaults are Table 1)
    assert systems["removed_rotor"] == ["rotor.shaft_stiffness_N_per_m"]
    rc, stdout, stderr = cli("cosim", systems["elastic_ssp"], "--stop-time", T_END, "--step", H,
                             "--start", "equilibrium", "--out", tmp_path / "elastic.csv")
    assert rc == 0, stderr
    assert "complete" in stdout
    with open(tmp_path / "elastic.csv") as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    assert header[0] == "time" and "rotor.disk_x" in header and "bearing_2.D_yy" in header
    data = np.array(rows[1:], dtype=float)
    t, disk = data[:, 0], data[:, [header.index("rotor.disk_x"), header.index("rotor.disk_y")]]
    system = build_model(TABLE_1, "elastic", PAPER_MISALIGNMENT_M).system()
    eq = equilibrium(system)
    # the FMI-only equilibrium is the core model's
    np.testing.assert_allclose(disk[0], system.rotor.disk_port @ eq.q, rtol=0, atol=1e-9 * TABLE_1.radial_clearance_m)
    ode = OrbitODE(system, eq, unbalance_force(TABLE_1, system.omega), linear=False)
    sol = scipy.integrate.solve_ivp(ode.rhs, (0, t[-1]), np.zeros(2 * system.n_q), method="Radau", t_eval=t,
                                    rtol=1e-8, atol=ode.atol(1e-8), jac=ode.jac)
    assert sol.success
    ref = (system.rotor.disk_port @ (eq.q[:, None] + sol.y[:system.n_q])).T
    err, size = _compare(t, disk, sol.t, ref)
    assert size > 2e-6
    assert err < 1e-3 * size, f"elastic swap vs B1: {err:.3e} m = {err / size:.2%} of {size:.3e} m"


# ----------------------------------------------------------------------------- bad systems
def edited(ssp, path, ssd=None, ssv=None, drop=()):
    """A copy of the archive with its SSD / system-level SSV edited in place, files dropped."""
    import zipfile
    from xml.etree import ElementTree as ET

    with zipfile.ZipFile(ssp) as z:
        files = {n: z.read(n) for n in z.namelist() if n not in drop}
    if ssd:
        r = ET.fromstring(files["SystemStructure.ssd"])
        ssd(r)
        files["SystemStructure.ssd"] = ET.tostring(r)
    if ssv:
        key = "resources/RotorBearingSystem.ssv"
        r = ET.fromstring(files[key])
        ssv(r)
        files[key] = ET.tostring(r)
    with zipfile.ZipFile(path, "w") as z:
        for n, d in files.items():
            z.writestr(n, d)
    return path


def _ns():
    _examples()
    from swap_component import NS

    return NS


def reconnect(r, end_connector):
    c = r.find("ssd:System/ssd:Connections/ssd:Connection[@endConnector='F1_x']", _ns())
    c.set("endConnector", end_connector)


def add_parameter(r, name, value):
    from xml.etree import ElementTree as ET

    ns = _ns()
    p = ET.SubElement(r.find("ssv:Parameters", ns), f"{{{ns['ssv']}}}Parameter", name=name)
    ET.SubElement(p, f"{{{ns['ssv']}}}Real", value=value)


def set_parameter(r, name, value):
    r.find(f"ssv:Parameters/ssv:Parameter[@name='{name}']/ssv:Real", _ns()).set("value", value)


BAD_EDITS = {
    "missing_variable": dict(ssd=lambda r: reconnect(r, "F1_z")),
    "causality": dict(ssd=lambda r: reconnect(r, "r1_x")),
    "type": dict(ssd=lambda r: reconnect(r, "settle")),
    "binding": dict(ssv=lambda r: add_parameter(r, "rotor.shaft_stifness", "3e5")),
    "missing_fmu": dict(drop=("resources/LavalRotor.fmu",)),
}


@pytest.fixture(scope="module")
def bad_systems(systems, tmp_path_factory):
    out = tmp_path_factory.mktemp("bad_systems")
    return {key: edited(systems["ssp"], out / f"{key}.ssp", **kw) for key, kw in BAD_EDITS.items()}


def scenario_open(ssp):
    """Open the archive in the master: the SspError's message, or None if it opened."""
    from rotorbearing.cosim import Master, SspError

    try:
        with Master(ssp):
            return None
    except SspError as e:
        return str(e)


@pytest.mark.parametrize("key, words", [
    ("missing_variable", ["rotor", "F1_z", "no variable"]),
    ("causality", ["rotor.r1_x", "causality", "output"]),
    ("type", ["rotor.settle", "type mismatch", "Boolean"]),
    ("binding", ["rotor", "shaft_stifness", "no variable"]),
    ("missing_fmu", ["component rotor", "LavalRotor.fmu", "missing"]),
])
def test_bad_system_is_reported_before_the_first_step(fmu_process, bad_systems, key, words):
    msg = in_fmu_process(fmu_process, scenario_open, bad_systems[key])
    assert msg is not None, f"{key}: no error"
    for w in words:
        assert w in msg, (key, msg)


def test_bad_system_on_the_command_line(bad_systems, tmp_path):
    rc, _, stderr = cli("cosim", bad_systems["missing_variable"], "--out", tmp_path / "bad.csv")
    assert rc == 2 and "F1_z" in stderr and not (tmp_path / "bad.csv").exists()


def scenario_run(ssp, stop_time, step):
    from rotorbearing.cosim import run_system

    return run_system(ssp, stop_time=stop_time, step=step, progress=False)


def test_failure_mid_run_is_reported_and_marked_incomplete(fmu_process, systems, tmp_path):
    """A huge unbalance drives the journal into the shell mid-run."""
    huge = edited(systems["ssp"], tmp_path / "huge.ssp", ssv=lambda r: set_parameter(r, "rotor.unbalance_kg_m", "5.0"))
    run = in_fmu_process(fmu_process, scenario_run, huge, 0.1, 1e-3)
    assert not run.success
    f = run.failure
    assert f.component.startswith("bearing_") and f.status == "Discard" and "film thickness" in f.message
    assert 0 < f.time < 0.1 and run.time[-1] <= f.time < 0.1
    assert "failed" in run.message and f.component in run.message
    rc, stdout, stderr = cli("cosim", huge, "--stop-time", 0.1, "--step", 1e-3, "--out", tmp_path / "huge.csv")
    assert rc == 1
    text = (tmp_path / "huge.csv").read_text().splitlines()
    assert text[0].startswith("# INCOMPLETE:") and "film thickness" in text[0]
    assert text[1].startswith("time,")


def scenario_equilibrium_in_two_iterations(models):
    """Newton from the centred start stopped after 2 iterations: the EquilibriumError's message."""
    from rotorbearing.cosim import EquilibriumError, Master
    from rotorbearing.experiments.rig_system import RigSystem

    try:
        with Master(RigSystem(misalignment_m=PAPER_MISALIGNMENT_M, models_dir=models).spec(start="centred")) as m:
            m.find_equilibrium(max_iter=2)
    except EquilibriumError as e:
        return str(e)
    return None


def test_equilibrium_not_converged_is_an_error(fmu_process, systems):
    msg = in_fmu_process(fmu_process, scenario_equilibrium_in_two_iterations, systems["ssp"].parent)
    assert msg is not None and "did not converge" in msg
