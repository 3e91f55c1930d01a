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

All FMU work in one subprocess (pythonfmu FMUs share one interpreter per process).
"""
import csv
import json
import math
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import scipy.integrate

from rotorbearing.experiments.rig_system import PAPER_MISALIGNMENT_M
from rotorbearing.rig import TABLE_1

ROOT = Path(__file__).resolve().parents[1]
T_END = 0.05  # s, about one revolution at 21 rev/s
H = 1e-4  # s, communication step

SCRIPT = r'''
import json, subprocess, sys, zipfile
from pathlib import Path
from xml.etree import ElementTree as ET
import numpy as np
models, root, t_end, h = Path(sys.argv[1]), Path(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4])
sys.path.insert(0, str(root / "examples"))
sys.path.insert(0, str(root / "examples" / "ocvirk_bearing"))
from swap_component import NS, swap
from build import build as build_ocvirk
from rotorbearing.fmus import build_all
from rotorbearing.experiments.rig_system import PAPER_MISALIGNMENT_M, RigSystem, write_system_ssp
from rotorbearing.cosim import EquilibriumError, Master, SspError, run_system

build_all(models, verbose=False)
ssp = write_system_ssp(models, verbose=False)          # A1 with the paper's misalignment
ocvirk = build_ocvirk(models)
out = {}
out["removed_bearing"] = swap(ssp, models / "ocvirk.ssp", {"bearing_1", "bearing_2"}, ocvirk)
out["removed_rotor"] = swap(ssp, models / "elastic.ssp", {"rotor"}, models / "ElasticRotor.fmu")

def pack(r):
    return dict(ok=r.success, msg=r.message, t=r.time.tolist(), disk=r.xy("rotor", "disk_x", "disk_y").tolist(),
                eq=r.equilibrium)

# the Ocvirk FMU's outputs at a few journal states (checked against the test-side closed form)
from rotorbearing.fmus._harness import FmuHarness
hb = FmuHarness(ocvirk, "check")
assert hb.initialize() == 0, hb.messages
out["ocvirk_points"] = []
for st in ([3e-5, -9e-5, 1e-4, -2e-4, 1e-5, 0.0], [-1.2e-4, 2e-5, 0.0, 0.0, 0.0, 2e-5], [5e-5, 1.1e-4, -3e-4, 0.0, -2e-5, 1e-5]):
    hb.set(r_x=st[0], r_y=st[1], v_x=st[2], v_y=st[3], a_x=st[4], a_y=st[5])
    out["ocvirk_points"].append([st, hb.outputs()])
hb.set(r_x=1e-3)
out["ocvirk_outside"] = [hb.get("F_x"), hb.messages[-1][2], hb.step(0.0, 1e-3)]
hb.close()
# the Ocvirk bearings through the Python function
out["ocvirk"] = pack(run_system(models / "ocvirk.ssp", stop_time=t_end, step=h, start="equilibrium", progress=False))
# the elastic rotor through the command line
cli = Path(sys.executable).parent / "rotorbearing"
p = subprocess.run([str(cli), "cosim", str(models / "elastic.ssp"), "--stop-time", str(t_end), "--step", str(h),
                    "--start", "equilibrium", "--out", str(models / "elastic.csv")], capture_output=True, text=True)
out["elastic_cli"] = [p.returncode, p.stdout, p.stderr]

# ---- bad systems: each an edit of the SSP
def edit(name, ssd=None, ssv=None, drop=()):
    with zipfile.ZipFile(ssp) as z:
        files = {n: z.read(n) for n in z.namelist() if n not in drop}
    if ssd:
        r = ET.fromstring(files["SystemStructure.ssd"]); ssd(r); files["SystemStructure.ssd"] = ET.tostring(r)
    if ssv:
        key = "resources/RotorBearingSystem.ssv"
        r = ET.fromstring(files[key]); ssv(r); files[key] = ET.tostring(r)
    path = models / f"{name}.ssp"
    with zipfile.ZipFile(path, "w") as z:
        for n, d in files.items():
            z.writestr(n, d)
    return path

def connection(r, end_connector):
    c = r.find("ssd:System/ssd:Connections/ssd:Connection[@endConnector='F1_x']", NS)
    c.set("endConnector", end_connector)

def add_parameter(r, name, value):
    p = ET.SubElement(r.find("ssv:Parameters", NS), f"{{{NS['ssv']}}}Parameter", name=name)
    ET.SubElement(p, f"{{{NS['ssv']}}}Real", value=value)

def set_parameter(r, name, value):
    r.find(f"ssv:Parameters/ssv:Parameter[@name='{name}']/ssv:Real", NS).set("value", value)

bad = {
    "missing_variable": edit("bad1", ssd=lambda r: connection(r, "F1_z")),
    "causality": edit("bad2", ssd=lambda r: connection(r, "r1_x")),
    "type": edit("bad3", ssd=lambda r: connection(r, "settle")),
    "binding": edit("bad4", ssv=lambda r: add_parameter(r, "rotor.shaft_stifness", "3e5")),
    "missing_fmu": edit("bad5", drop=("resources/LavalRotor.fmu",)),
}
out["bad"] = {}
for key, path in bad.items():
    try:
        with Master(path):
            out["bad"][key] = None
    except SspError as e:
        out["bad"][key] = str(e)
p = subprocess.run([str(cli), "cosim", str(bad["missing_variable"]), "--out", str(models / "bad.csv")],
                   capture_output=True, text=True)
out["bad_cli"] = [p.returncode, p.stderr, (models / "bad.csv").exists()]
# fails mid-run: a huge unbalance drives the journal into the shell
huge = edit("huge", ssv=lambda r: set_parameter(r, "rotor.unbalance_kg_m", "5.0"))
r = run_system(huge, stop_time=0.1, step=1e-3, progress=False)
out["huge"] = dict(ok=r.success, msg=r.message, t_last=float(r.time[-1]), n=len(r.time),
                   failure=[r.failure.time, r.failure.component, r.failure.status, r.failure.message])
p = subprocess.run([str(cli), "cosim", str(huge), "--stop-time", "0.1", "--step", "1e-3", "--out",
                    str(models / "huge.csv")], capture_output=True, text=True)
out["huge_cli"] = [p.returncode, p.stdout, p.stderr]
# equilibrium that does not converge is an error, never a result
try:
    with Master(RigSystem(misalignment_m=PAPER_MISALIGNMENT_M, models_dir=models).spec(start="centred")) as m:
        m.find_equilibrium(max_iter=2)
    out["no_convergence"] = None
except EquilibriumError as e:
    out["no_convergence"] = str(e)
print(json.dumps(out))
'''


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    models = tmp_path_factory.mktemp("models")
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(SCRIPT), str(models), str(ROOT), str(T_END), str(H)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"subprocess failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    out["models"] = str(models)
    return out


def _compare(t, disk, t_ref, disk_ref):
    size = np.hypot(*(disk_ref - disk_ref[0]).T).max()
    err = np.hypot(*(disk - disk_ref).T).max()
    assert np.allclose(t, t_ref, atol=1e-12)
    return err, size


def test_ocvirk_fmu_equals_the_closed_form_and_its_derivatives(runs):
    """OcvirkBearing.fmu (its defaults are the rig's bearing) against tests/short_bearing_reference:
    F to 1e-10, K and D against central differences of the reference force."""
    from short_bearing_reference import short_bearing_force

    rig = TABLE_1
    W = 2 * math.pi * rig.orbit_speed_rps
    geo = (rig.bearing_radius_m, rig.radial_clearance_m, rig.bearing_length_m, rig.viscosity_Pa_s)
    for (rx, ry, vx, vy, ax, ay), out in runs["ocvirk_points"]:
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
    F_x, message, status = runs["ocvirk_outside"]
    assert math.isnan(F_x) and "outside the clearance" in message and status == 0


def test_ocvirk_bearing_swapped_in_matches_its_monolithic_twin(runs):
    from short_bearing_reference import short_bearing_force

    # the edit removed exactly the JournalBearing parameters the Ocvirk FMU does not have
    assert sorted(runs["removed_bearing"]) == [f"bearing_{k}.{n}" for k in (1, 2)
                                               for n in ("density", "tilt_x", "tilt_y", "z_offset")]
    run = runs["ocvirk"]
    assert run["ok"], run["msg"]
    rig, a = TABLE_1, np.array(PAPER_MISALIGNMENT_M)
    W = 2 * math.pi * rig.orbit_speed_rps
    geo = (rig.bearing_radius_m, rig.radial_clearance_m, rig.bearing_length_m, rig.viscosity_Pa_s)
    eq = run["eq"]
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

    t = np.array(run["t"])
    sol = scipy.integrate.solve_ivp(rhs, (0, t[-1]), np.r_[r0, 0, 0], method="DOP853", t_eval=t, rtol=1e-10,
                                    atol=1e-15)
    assert sol.success
    err, size = _compare(t, np.array(run["disk"]), sol.t, sol.y[:2].T)
    assert size > 2e-6  # the unbalance orbit builds up
    assert err < 1e-3 * size, f"Ocvirk swap vs monolithic: {err:.3e} m = {err / size:.2%} of {size:.3e} m"


def test_elastic_rotor_swapped_in_matches_model_b1(runs):
    from rotorbearing.models import OrbitODE, equilibrium, make_system, unbalance_force

    # only the Laval rotor's shaft stiffness is not a variable of ElasticRotor.fmu (its defaults are Table 1)
    assert runs["removed_rotor"] == ["rotor.shaft_stiffness_N_per_m"]
    rc, stdout, stderr = runs["elastic_cli"]
    assert rc == 0, stderr
    assert "complete" in stdout
    with open(Path(runs["models"]) / "elastic.csv") as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    assert header[0] == "time" and "rotor.disk_x" in header and "bearing_2.D_yy" in header
    data = np.array(rows[1:], dtype=float)
    t, disk = data[:, 0], data[:, [header.index("rotor.disk_x"), header.index("rotor.disk_y")]]
    system = make_system(TABLE_1, "B", PAPER_MISALIGNMENT_M)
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


@pytest.mark.parametrize("key, words", [
    ("missing_variable", ["rotor", "F1_z", "no variable"]),
    ("causality", ["rotor.r1_x", "causality", "output"]),
    ("type", ["rotor.settle", "type mismatch", "Boolean"]),
    ("binding", ["rotor", "shaft_stifness", "no variable"]),
    ("missing_fmu", ["component rotor", "LavalRotor.fmu", "missing"]),
])
def test_bad_system_is_reported_before_the_first_step(runs, key, words):
    msg = runs["bad"][key]
    assert msg is not None, f"{key}: no error"
    for w in words:
        assert w in msg, (key, msg)


def test_bad_system_on_the_command_line(runs):
    rc, stderr, wrote = runs["bad_cli"]
    assert rc == 2 and "F1_z" in stderr and not wrote


def test_failure_mid_run_is_reported_and_marked_incomplete(runs):
    h = runs["huge"]
    assert not h["ok"]
    t, comp, status, msg = h["failure"]
    assert comp.startswith("bearing_") and status == "Discard" and "film thickness" in msg
    assert 0 < t < 0.1 and h["t_last"] <= t < 0.1
    assert "failed" in h["msg"] and comp in h["msg"]
    rc, stdout, stderr = runs["huge_cli"]
    assert rc == 1
    text = (Path(runs["models"]) / "huge.csv").read_text().splitlines()
    assert text[0].startswith("# INCOMPLETE:") and "film thickness" in text[0]
    assert text[1].startswith("time,")


def test_equilibrium_not_converged_is_an_error(runs):
    msg = runs["no_convergence"]
    assert msg is not None and "did not converge" in msg
