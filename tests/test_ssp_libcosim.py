"""SSP export (models/RotorBearingSystem.ssp) and the coupled system in libcosim (OSP) vs the fmpy master.

FMUs run in subprocesses (pythonfmu FMUs share one interpreter per process).  The two long runs
(libcosim and R's fmpy Gauss-Seidel master, 0.3 s each) run concurrently.

Tolerance of libcosim vs fmpy-GS: libcosim's fixed-step master is Jacobi-type, so the rotor
gets the bearing's F, K, D evaluated at the journal state one step older than with the fmpy
Gauss-Seidel master; the rotor treats them as belonging to its current state, a force error
~ K v h: first order in h.  Measured on the A1 unbalance orbit (21 rev/s, a = [-0.15, 0.07] mm):
max journal-position difference 2.1 % of the orbit's semi-major axis at h = 2e-4 s and 1.05 %
at h = 1e-4 s.  The test runs at h = 2e-4 s and allows 3.5 %.
"""
import json
import subprocess
import sys
import textwrap
import zipfile
from xml.etree import ElementTree as ET

import numpy as np
import pytest

pytest.importorskip("libcosimpy.CosimExecution", reason="libcosimpy (OSP libcosim) is not installed")

from rotorbearing.cosim.ssp import NS, PAPER_MISALIGNMENT_M, read_ssd_summary  # noqa: E402
from rotorbearing.rig import TABLE_1  # noqa: E402

H = 2e-4          # communication step of the comparison, s
T_END = 0.3       # s (6.3 revolutions at 21 rev/s)
REL_TOL = 0.035   # of the orbit's semi-major axis (see module docstring)


def _code(src):
    return [sys.executable, "-c", textwrap.dedent(src)]


def run_py(code, *args, timeout=300):
    proc = subprocess.run(_code(code) + [str(a) for a in args], capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f"subprocess failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}"
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    out = tmp_path_factory.mktemp("models")
    run_py("""
        import sys, json
        from rotorbearing.fmus import build_all
        from rotorbearing.cosim.ssp import write_system_ssp
        build_all(sys.argv[1], verbose=False)
        print(json.dumps(str(write_system_ssp(sys.argv[1], verbose=False))))
        """, out)
    return out


# ----------------------------------------------------------------------------- the SSP file
def test_ssp_written_by_build(models):
    ssp = models / "RotorBearingSystem.ssp"
    assert ssp.exists()
    with zipfile.ZipFile(ssp) as z:
        names = set(z.namelist())
        root = ET.fromstring(z.read("SystemStructure.ssd"))  # well-formed XML
    assert {"SystemStructure.ssd", "resources/LavalRotor.fmu", "resources/JournalBearing.fmu"} <= names
    assert root.tag == f"{{{NS['ssd']}}}SystemStructureDescription" and root.get("version") == "1.0"


def test_ssp_validates_against_ssp_schema(models):
    from fmpy.ssp.ssd import read_ssd

    ssd = read_ssd(str(models / "RotorBearingSystem.ssp"), validate=True)
    assert sorted(c.name for c in ssd.system.elements) == ["bearing_1", "bearing_2", "rotor"]


def test_ssp_components_connections_parameters(models):
    s = read_ssd_summary(models / "RotorBearingSystem.ssp")
    assert s["components"] == {"rotor": "resources/LavalRotor.fmu", "bearing_1": "resources/JournalBearing.fmu",
                               "bearing_2": "resources/JournalBearing.fmu"}
    conns = set(s["connections"])
    assert len(conns) == len(s["connections"]) == 2 * (4 + 10)
    for k in (1, 2):
        b = f"bearing_{k}"
        for r, bi in (("r{k}_x", "r_x"), ("r{k}_y", "r_y"), ("v{k}_x", "v_x"), ("v{k}_y", "v_y")):
            assert ("rotor", r.format(k=k), b, bi) in conns
        for q in ("F_x", "F_y", "K_xx", "K_xy", "K_yx", "K_yy", "D_xx", "D_xy", "D_yx", "D_yy"):
            name, sub = q.split("_")
            assert (b, q, "rotor", f"{name}{k}_{sub}") in conns
    p = s["parameters"]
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
    assert r["fluid_model"] == "nonlinear"
    assert float(r["omega"]) == pytest.approx(omega, rel=1e-15)
    # the rotor starts at the static equilibrium, and the bearings' start inputs are that state
    from rotorbearing.cosim.ssp import core_equilibrium, make_system

    eq = core_equilibrium(make_system("LavalRotor"))
    assert (float(r["r_init_x"]), float(r["r_init_y"])) == pytest.approx(tuple(eq.q), rel=1e-9)
    assert (float(p["bearing_1"]["r_x"]), float(p["bearing_1"]["r_y"])) == pytest.approx(tuple(eq.q), rel=1e-9)
    assert s["base_step_size"] == 1e-4 and s["stop_time"] == 0.3


# ----------------------------------------------------------------------------- running it
LIBCOSIM = """
    import sys, json
    import numpy as np
    from rotorbearing.cosim.ssp import system_spec
    from rotorbearing.cosim.libcosim_run import run_libcosim, run_libcosim_ssp
    models, h, t_end, t_short = sys.argv[1], float(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4])
    spec = system_spec(step_size=h, stop_time=t_end, models_dir=models)
    long = run_libcosim(spec, models)
    # programmatic vs SSP, at the SSP's own step (its OSP annotation: 1e-4 s)
    prog = run_libcosim(system_spec(step_size=1e-4, stop_time=t_short, models_dir=models), models)
    ssp = run_libcosim_ssp(models + "/RotorBearingSystem.ssp", stop_time=t_short)
    print(json.dumps(dict(q0=spec.info["q0"], t=long.time.tolist(), j1=long.journal(1).tolist(),
                          j2=long.journal(2).tolist(), disk=long.disk().tolist(),
                          prog=prog.journal(1).tolist(), ssp=ssp.journal(1).tolist(),
                          ssp_disk=ssp.disk().tolist(), prog_disk=prog.disk().tolist())))
"""

FMPY_GS = """
    import sys, json
    import numpy as np
    from rotorbearing.cosim.ssp import system_spec, make_system
    from rotorbearing.cosim.masters import CoSimulation
    models, h, t_end = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
    spec = system_spec(step_size=h, stop_time=t_end, models_dir=models)   # same equilibrium start
    sim = CoSimulation(make_system("LavalRotor", models_dir=models), logging_on=False)
    sim.initialize(start="q0", q0=np.array(spec.info["q0"]))
    res = sim.run(t_end, h, "gs", progress=False)
    sim.close()
    assert res.ok, res.failure
    print(json.dumps(dict(t=res.times.tolist(), j1=res.journals[0].tolist(), j2=res.journals[1].tolist(),
                          disk=res.disk.tolist())))
"""


@pytest.fixture(scope="module")
def runs(models):
    procs = {
        "libcosim": subprocess.Popen(_code(LIBCOSIM) + [str(models), str(H), str(T_END), "0.02"],
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True),
        "gs": subprocess.Popen(_code(FMPY_GS) + [str(models), str(H), str(T_END)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True),
    }
    out = {}
    for name, p in procs.items():
        stdout, stderr = p.communicate(timeout=300)
        assert p.returncode == 0, f"{name} failed ({p.returncode}):\n{stdout}\n{stderr}"
        out[name] = json.loads(stdout.strip().splitlines()[-1])
    return out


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


def test_ssp_runs_in_fmpy_ssp(models):
    """fmpy.ssp (a second SSP importer) runs the same archive.  Not compared closely: it starts
    every connector at 0 (the rotor's first step sees F = K = D = 0, a kick of a few um) and
    applies only the parameter set it is given (the SSD's, via fmpy_ssp_parameter_set)."""
    out = run_py("""
        import sys, json
        from fmpy.ssp.simulation import simulate_ssp
        from rotorbearing.cosim.ssp import fmpy_ssp_parameter_set
        ssp = sys.argv[1]
        res = simulate_ssp(ssp, stop_time=0.01, step_size=1e-4, parameter_set=fmpy_ssp_parameter_set(ssp))
        print(json.dumps(dict(n=len(res), x=res["rotor.r1_x"].tolist(), y=res["rotor.r1_y"].tolist(),
                              fx=res["bearing_1.F_x"].tolist())))
        """, models / "RotorBearingSystem.ssp")
    xy = np.column_stack([out["x"], out["y"]])
    a = np.array(PAPER_MISALIGNMENT_M)
    assert out["n"] in (100, 101) and np.all(np.isfinite(xy)) and np.all(np.isfinite(out["fx"]))
    assert np.hypot(*(xy - a).T).max() < TABLE_1.radial_clearance_m
