"""SSP export (models/RotorBearingSystem.ssp) and the coupled system in libcosim (OSP) and in FMPy's
own ``simulate_ssp`` vs the generic master (Gauss-Seidel).

Each FMU scenario is a module-level function ``scenario_*`` next to the tests that assert on its
result, run in a spawned interpreter of its own (conftest's ``in_fresh_process``): the FMUs stay
loaded in their host process, and libcosim, FMPy's ``simulate_ssp``, the container FMU and our
master are separate FMU hosts that must not share one.  The two long runs (libcosim and the
generic master, 0.3 s each) run concurrently, in two such interpreters.

Tolerance of libcosim vs fmpy-GS: libcosim's fixed-step master is Jacobi-type, so the rotor
gets the bearing's F, K, D evaluated at the journal state one step older than with the fmpy
Gauss-Seidel master; the rotor treats them as belonging to its current state, a force error
~ K v h: first order in h.  Measured on the A1 unbalance orbit (21 rev/s, a = [-0.15, 0.07] mm):
max journal-position difference 2.1 % of the orbit's semi-major axis at h = 2e-4 s and 1.05 %
at h = 1e-4 s.  The test runs at h = 2e-4 s and allows 3.5 %.
"""
import multiprocessing
import sys
import zipfile
from concurrent.futures import ProcessPoolExecutor
from xml.etree import ElementTree as ET

import numpy as np
import pytest
from conftest import in_fresh_process

pytest.importorskip("libcosimpy.CosimExecution", reason="libcosimpy (OSP libcosim) is not installed")

from rotorbearing.cosim.ssp import NS, read_ssp  # noqa: E402
from rotorbearing.experiments.rig_system import PAPER_MISALIGNMENT_M, RigSystem  # noqa: E402
from rotorbearing.rig import TABLE_1  # noqa: E402

H = 2e-4          # communication step of the comparison, s
T_END = 0.3       # s (6.3 revolutions at 21 rev/s)
REL_TOL = 0.035   # of the orbit's semi-major axis (see module docstring)


def scenario_build(models):
    """The FMUs and the rig's SSP (A1, the paper's misalignment) in ``models``."""
    from rotorbearing.experiments.rig_system import write_system_ssp
    from rotorbearing.fmus import build_all

    build_all(models, verbose=False)
    return write_system_ssp(models, verbose=False)


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    out = tmp_path_factory.mktemp("models")
    in_fresh_process(scenario_build, out)
    return out


# ----------------------------------------------------------------------------- the SSP file
def test_ssp_written_by_build(models):
    ssp = models / "RotorBearingSystem.ssp"
    assert ssp.exists()
    with zipfile.ZipFile(ssp) as z:
        names = set(z.namelist())
        root = ET.fromstring(z.read("SystemStructure.ssd"))  # well-formed XML
    assert {"SystemStructure.ssd", "resources/LavalRotor.fmu", "resources/JournalBearing.fmu",
            "resources/RotorBearingSystem.ssv"} <= names
    assert root.tag == f"{{{NS['ssd']}}}SystemStructureDescription" and root.get("version") == "1.0"
    system = root.find("ssd:System", NS)
    # the values bound at system level from the .ssv, names component.variable
    binding = system.find("ssd:ParameterBindings/ssd:ParameterBinding", NS)
    assert binding.get("source") == "resources/RotorBearingSystem.ssv"
    # OMSimulator 3.0's master annotation on the system, at the SSP's step
    master = system.find("ssd:Annotations/ssc:Annotation[@type='org.openmodelica']/oms:Annotations/"
                         "oms:SimulationInformation/oms:FixedStepMaster", NS)
    assert master is not None and master.get("description") == "oms-ma" and float(master.get("stepSize")) == 1e-4


def test_ssp_validates_against_ssp_schema(models):
    from fmpy.ssp.ssd import read_ssd

    ssd = read_ssd(str(models / "RotorBearingSystem.ssp"), validate=True)
    assert sorted(c.name for c in ssd.system.elements) == ["bearing_1", "bearing_2", "rotor"]


def test_ssp_components_connections_parameters(models):
    from fmpy.ssp.ssd import read_ssv

    s = read_ssp(models / "RotorBearingSystem.ssp")
    assert {c: p.split("/")[-1] for c, p in s.components.items()} == {
        "rotor": "LavalRotor.fmu", "bearing_1": "JournalBearing.fmu", "bearing_2": "JournalBearing.fmu"}
    conns = set(s.connections)
    assert len(conns) == len(s.connections) == 2 * (4 + 10)
    for k in (1, 2):
        b = f"bearing_{k}"
        for r, bi in (("r{k}_x", "r_x"), ("r{k}_y", "r_y"), ("v{k}_x", "v_x"), ("v{k}_y", "v_y")):
            assert ("rotor", r.format(k=k), b, bi) in conns
        for q in ("F_x", "F_y", "K_xx", "K_xy", "K_yx", "K_yy", "D_xx", "D_xy", "D_yx", "D_yy"):
            name, sub = q.split("_")
            assert (b, q, "rotor", f"{name}{k}_{sub}") in conns
    p = s.parameters
    # FMPy's own reader gives the same values from the .ssv, with component.variable names
    ssv = read_ssv(str(models / "RotorBearingSystem.ssp"), resource="resources/RotorBearingSystem.ssv")
    flat = {f"{c}.{n}": v for c, vals in p.items() for n, v in vals.items()}
    assert {q.name: float(q.value) for q in ssv.parameters} == pytest.approx(flat, rel=1e-15)
    assert not [q for q in ssv.parameters if q.type == "String"]
    omega = 2 * np.pi * TABLE_1.orbit_speed_rps
    for k, z in enumerate(TABLE_1.bearing_axial_positions_m, start=1):
        b = p[f"bearing_{k}"]
        assert float(b["z_offset"]) == z
        assert float(b["radius"]) == TABLE_1.bearing_radius_m
        assert float(b["clearance"]) == TABLE_1.radial_clearance_m
        assert float(b["length"]) == TABLE_1.bearing_length_m
        assert float(b["viscosity"]) == TABLE_1.viscosity_Pa_s
        assert float(b["density"]) == TABLE_1.density_kg_per_m3
        assert (float(b["a_x"]), float(b["a_y"])) == PAPER_MISALIGNMENT_M
        assert float(b["omega"]) == pytest.approx(omega, rel=1e-15)
    r = p["rotor"]
    assert float(r["unbalance_kg_m"]) == TABLE_1.unbalance_kg_m
    assert float(r["rotor_mass_kg"]) == TABLE_1.rotor_mass_kg
    assert float(r["shaft_stiffness_N_per_m"]) == TABLE_1.shaft_stiffness_N_per_m
    assert r["fluid_model"] == 1  # Integer: 1 = nonlinear
    assert float(r["omega"]) == pytest.approx(omega, rel=1e-15)
    # the rotor starts at the static equilibrium, and the bearings' start inputs are that state
    eq = RigSystem(misalignment_m=PAPER_MISALIGNMENT_M).core_equilibrium()
    assert (float(r["r_init_x"]), float(r["r_init_y"])) == pytest.approx(tuple(eq.q), rel=1e-9)
    assert (float(p["bearing_1"]["r_x"]), float(p["bearing_1"]["r_y"])) == pytest.approx(tuple(eq.q), rel=1e-9)
    assert s.step_size == 1e-4 and s.stop_time == 0.3


# ----------------------------------------------------------------------------- running it
def scenario_libcosim(models, h, t_end, t_short):
    """libcosim on the rig (programmatic set-up at step h over t_end), and the SSP against the same
    programmatic set-up at the SSP's own step (its OSP annotation: 1e-4 s) over t_short."""
    from rotorbearing.cosim.libcosim_run import run_libcosim, run_libcosim_ssp

    rs = RigSystem(misalignment_m=PAPER_MISALIGNMENT_M, models_dir=models)
    spec = rs.spec(step_size=h, stop_time=t_end)
    long = run_libcosim(spec)
    prog = run_libcosim(rs.spec(step_size=1e-4, stop_time=t_short))
    ssp = run_libcosim_ssp(str(models / "RotorBearingSystem.ssp"), stop_time=t_short)
    q0 = [spec.parameters["rotor"]["r_init_x"], spec.parameters["rotor"]["r_init_y"]]
    return dict(q0=q0, t=long.time, j1=long.journal(1), j2=long.journal(2), disk=long.disk(),
                prog=prog.journal(1), ssp=ssp.journal(1), ssp_disk=ssp.disk(), prog_disk=prog.disk())


def scenario_master_gs(models, h, t_end):
    """The generic master, Gauss-Seidel, from the same equilibrium start as libcosim's."""
    from rotorbearing.cosim import run_system

    spec = RigSystem(misalignment_m=PAPER_MISALIGNMENT_M, models_dir=models).spec(step_size=h, stop_time=t_end)
    res = run_system(spec, method="gs", progress=False)
    assert res.success, res.message
    return dict(t=res.time, j1=res.xy("rotor", "r1_x", "r1_y"), j2=res.xy("rotor", "r2_x", "r2_y"),
                disk=res.xy("rotor", "disk_x", "disk_y"))


@pytest.fixture(scope="module")
def runs(models):
    """libcosim and the master concurrently, each in a spawned interpreter of its own."""
    spawn = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=1, mp_context=spawn) as a, ProcessPoolExecutor(max_workers=1, mp_context=spawn) as b:
        lc = a.submit(scenario_libcosim, models, H, T_END, 0.02)
        gs = b.submit(scenario_master_gs, models, H, T_END)
        return {"libcosim": lc.result(timeout=300), "gs": gs.result(timeout=300)}


def _semi_major(xy, n):
    last = np.asarray(xy)[-n:]
    last = last - last.mean(axis=0)
    return float(np.linalg.svd(last, compute_uv=False)[0] * np.sqrt(2.0 / len(last)))


def test_libcosim_agrees_with_fmpy_gauss_seidel(runs):
    lc, gs = runs["libcosim"], runs["gs"]
    n = int(round(T_END / H))
    t_lc, t_gs = np.array(lc["t"]), np.array(gs["t"])
    assert len(t_lc) == n and len(t_gs) == n + 1  # fmpy master records t = 0 as well
    np.testing.assert_allclose(t_lc, t_gs[1:], rtol=0, atol=1e-12)
    per_rev = int(round(1.0 / (TABLE_1.orbit_speed_rps * H)))
    for key in ("j1", "j2", "disk"):
        a, b = np.array(lc[key]), np.array(gs[key])[1:]
        semi = _semi_major(b, per_rev)
        # a real orbit (unbalance response of ~10 um), not the equilibrium standing still
        assert 2e-6 < semi < 0.5 * TABLE_1.radial_clearance_m
        err = float(np.abs(a - b).max())
        assert err < REL_TOL * semi, f"{key}: max |libcosim - fmpy GS| = {err:.3e} m = {err / semi:.2%} of {semi:.3e} m"
    # started at the same equilibrium: the first step barely moves
    q0 = np.array(lc["q0"])
    assert np.abs(np.array(lc["j1"][0]) - q0).max() < 1e-3 * TABLE_1.radial_clearance_m
    np.testing.assert_allclose(np.array(gs["j1"][0]), q0, rtol=0, atol=1e-15)


def test_ssp_in_libcosim_equals_programmatic_setup(runs):
    lc = runs["libcosim"]
    ssp, prog = np.array(lc["ssp"]), np.array(lc["prog"])
    assert ssp.shape == prog.shape == (200, 2)
    np.testing.assert_allclose(ssp, prog, rtol=0, atol=1e-15)
    np.testing.assert_allclose(np.array(lc["ssp_disk"]), np.array(lc["prog_disk"]), rtol=0, atol=1e-15)
    assert np.abs(ssp[-1] - ssp[0]).max() > 1e-7  # it moved (unbalance switched on)


def scenario_fmpy_simulate_ssp(ssp, t_end):
    """FMPy's own two calls, no helper of ours; then our master on the same archive."""
    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import read_ssv

    from rotorbearing.cosim import run_system

    res = simulate_ssp(str(ssp), stop_time=t_end, step_size=1e-5,
                       parameter_set=read_ssv(str(ssp), resource="resources/RotorBearingSystem.ssv"))
    ours = run_system(ssp, stop_time=t_end, step=1e-5, progress=False)
    assert ours.success, ours.message
    return dict(t=res["time"], x=res["rotor.disk_x"], y=res["rotor.disk_y"], t_ours=ours.time,
                ours=ours.xy("rotor", "disk_x", "disk_y"))


FMPY_T_END = 0.05  # s: FMPy starts every connector at 0 (a kick, decayed below 0.5 % after 0.035 s)


def test_fmpy_simulate_ssp_with_its_own_read_ssv_matches_the_master(models):
    """``simulate_ssp(ssp, parameter_set=read_ssv(ssp, resource=...))`` at step 1e-5 s gives the orbit
    of the generic master within 2 % of the orbit's size once FMPy's start kick (every connector 0 at
    the first step: the bearings see r = 0, i.e. a journal at 0.97 of the clearance for the paper's
    misalignment) has decayed: compared over the last quarter of a 0.05 s run."""
    out = in_fresh_process(scenario_fmpy_simulate_ssp, models / "RotorBearingSystem.ssp", FMPY_T_END, timeout=300)
    ours, t_ours = np.array(out["ours"]), np.array(out["t_ours"])
    n = len(t_ours) - 1
    # FMPy's row i holds the outputs after its step from time[i], i.e. at time[i] + h
    fmpy_xy = np.column_stack([out["x"], out["y"]])[:n]
    np.testing.assert_allclose(np.array(out["t"])[:n] + 1e-5, t_ours[1:], rtol=0, atol=1e-9)
    ours = ours[1:]
    start = np.array(out["ours"][0])
    size = np.hypot(*(ours - start).T).max()  # the unbalance orbit growing from the equilibrium
    assert 5e-6 < size < 0.5 * TABLE_1.radial_clearance_m
    tail = slice(3 * n // 4, None)
    err = np.hypot(*(fmpy_xy[tail] - ours[tail]).T).max()
    assert err < 0.02 * size, f"FMPy vs master {err:.3e} m = {err / size:.2%} of {size:.3e} m"
    # and the parameters really were applied (a defaults-only run would start at r = 0)
    assert np.hypot(*(fmpy_xy[0] - start)) < 0.05 * np.hypot(*start)


def scenario_container(models, t_end):
    """fmucontainer builds one FMU from our JSON description; fmpy runs it; then our master."""
    import subprocess
    from pathlib import Path

    from fmpy import simulate_fmu

    from rotorbearing.cosim import run_system

    exe = Path(sys.executable).parent / "fmucontainer"
    p = subprocess.run([str(exe), "-container", str(models / "RotorBearingSystem.json"), "-fmu-directory", str(models)],
                       capture_output=True, text=True)
    assert p.returncode == 0 and (models / "RotorBearingSystem.fmu").exists(), p.stdout + p.stderr
    r = simulate_fmu(str(models / "RotorBearingSystem.fmu"), stop_time=t_end, step_size=1e-4, output_interval=1e-4,
                     output=["rotor.disk_x", "rotor.disk_y"])
    o = run_system(models / "RotorBearingSystem.ssp", stop_time=t_end, step=1e-4, progress=False)
    return dict(t=r["time"], x=r["rotor.disk_x"], y=r["rotor.disk_y"], t_ours=o.time,
                ours=o.xy("rotor", "disk_x", "disk_y"))


def test_fmucontainer_from_our_json_runs_in_fmpy_like_the_master(models):
    """fmu-manipulation-toolbox's SSD import drops the parameter bindings; the JSON container
    description written beside the SSP keeps them: the container FMU it builds runs in fmpy within
    2 % of the generic master (its sequential mode is Gauss-Seidel in SSD order)."""
    import shutil
    from pathlib import Path

    if shutil.which("fmucontainer", path=str(Path(sys.executable).parent)) is None:
        pytest.skip("fmu-manipulation-toolbox (fmucontainer) is not installed")
    out = in_fresh_process(scenario_container, models, 0.02, timeout=300)
    ours, t = np.array(out["ours"]), np.array(out["t_ours"])
    n = min(len(t), len(out["t"]))
    np.testing.assert_allclose(np.array(out["t"])[:n], t[:n], rtol=0, atol=1e-9)
    xy = np.column_stack([out["x"], out["y"]])[:n]
    size = np.hypot(*(ours - ours[0]).T).max()
    assert size > 1e-6
    err = np.hypot(*(xy - ours[:n]).T).max()
    assert err < 0.02 * size, f"container vs master: {err:.3e} m = {err / size:.2%} of {size:.3e} m"
