"""The generic master (rotorbearing.cosim.master) on the rig's systems built by
experiments.rig_system: LavalRotor/ElasticRotor + two JournalBearing FMUs.

Each FMU scenario is a module-level function ``scenario_*`` next to the tests that assert on its
result (CosimRuns come back pickled).  The scenarios run in one spawned interpreter per module
(conftest's ``fmu_process``), not in pytest's own: the FMUs load their embedded Python package
into the host process and stay loaded for the life of the process (the same FMU binary of
another test module would share that state), and a crash inside an FMU must fail these tests,
not end the test session.  The worker is reused by every scenario of the module, so the
isolation costs one interpreter start.
"""
import math

import numpy as np
import pytest
from conftest import in_fmu_process

from rotorbearing.experiments.rig_system import RigSystem
from rotorbearing.rig import TABLE_1

A = (-0.15e-3, 0.07e-3)  # the paper's misalignment
W = 2 * math.pi * TABLE_1.orbit_speed_rps
PERIOD = 2 * math.pi / W
N_REV = 6  # revolutions of the orbit scenarios (from the static equilibrium)


def system(models, **kw) -> RigSystem:
    return RigSystem(models_dir=models, misalignment_m=A, **kw)


def orbit_run(models, n_per_rev, method="gs", n_rev=N_REV, **kw):
    """The rig from its static equilibrium over ``n_rev`` revolutions at step P/n_per_rev."""
    from rotorbearing.cosim import run_system

    run_kw = {k: kw.pop(k) for k in ("output_interval", "output_start") if k in kw}
    return run_system(system(models, **kw).spec(step_size=PERIOD / n_per_rev, stop_time=n_rev * PERIOD),
                      method=method, progress=False, **run_kw)


def last_rev(run, n=1):
    """(t, disk xy) of the last ``n`` revolutions, the end point excluded."""
    t, xy = run.time, run.xy("rotor", "disk_x", "disk_y")
    keep = t >= t[-1] - n * PERIOD * (1 + 1e-9)
    return t[keep][:-1], xy[keep][:-1]


def semi_major(t, xy):
    from rotorbearing.harmonics import orbit_metrics

    return orbit_metrics(t, xy, W).semi_major


# ----------------------------------------------------------------------------- no FMU needed
def test_system_description_swaps_rotor_by_one_word():
    from rotorbearing.cosim.master import bearing_links

    a, b = RigSystem(rotor="laval"), RigSystem(rotor="elastic")
    assert a.connections() == b.connections()
    assert a.components()["rotor"].name == "LavalRotor.fmu" and b.components()["rotor"].name == "ElasticRotor.fmu"
    assert a.model_name == "A1" and RigSystem(rotor="elastic", fluid_model="linearized").model_name == "B2"
    assert len(a.connections()) == 2 * (4 + 10)
    assert a.bearing_parameters(1)["z_offset"] == TABLE_1.bearing_axial_positions_m[1]
    # the master finds the roles from the connections alone
    links = bearing_links(a.connections())
    assert [(lk.bearing, lk.rotor, lk.k) for lk in links] == [("bearing_1", "rotor", 1), ("bearing_2", "rotor", 2)]
    with pytest.raises(ValueError, match="rotor"):
        RigSystem(rotor="rigid")


def test_cosim_imports_nothing_from_the_physics_or_the_fmu_modules():
    """cosim/ knows FMUs only through their model descriptions (checked on the sources' imports)."""
    import ast
    from pathlib import Path

    import rotorbearing.cosim as cosim

    banned = {"bearing", "reynolds", "rotors", "models", "rig", "fmus", "kinematics", "experiments", "diagnosis",
              "virtual_rig", "datafolder"}
    for path in Path(cosim.__file__).parent.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                parts = (node.module or "").split(".")
                # relative: level 1 = cosim itself (fine); level 2 = rotorbearing.<module>
                top = parts[0] if node.level == 2 else parts[1] if parts[0] == "rotorbearing" and len(parts) > 1 else None
                names = {a.name for a in node.names} if node.level == 2 and not node.module else set()
                assert node.level <= 2 and top not in banned and not names & banned, \
                    f"{path.name} imports {'.' * node.level}{node.module or names}"
            elif isinstance(node, ast.Import):
                for alias in node.names:
                    parts = alias.name.split(".")
                    assert not (parts[0] == "rotorbearing" and len(parts) > 1 and parts[1] in banned), \
                        f"{path.name} imports {alias.name}"


@pytest.mark.parametrize("rotor", ["laval", "elastic"])
def test_linearized_rotor_step_is_exact_over_any_length(rotor):
    """What the master's decoupled stepping relies on: the frozen linear model with the harmonic
    unbalance is integrated exactly, so one step of 3 revolutions equals 120 steps of P/40
    (the semigroup law of the exact propagator; a forcing held constant within a step breaks it
    by the whole unbalance response)."""
    from rotorbearing.fmus._rotor import RotorDynamics

    rs = RigSystem(rotor=rotor, fluid_model="linearized", misalignment_m=A)
    structure = rs.core_rotor()
    eq = rs.core_equilibrium()
    inputs = {"omega": W, "F_ext_x": 0.0, "F_ext_y": 0.0}
    for k, (F, K, D) in enumerate(zip(eq.forces, eq.stiffness, eq.damping), start=1):
        inputs.update({f"F{k}_x": F[0], f"F{k}_y": F[1]})
        inputs.update({f"K{k}_{ij}": K.flat[i] for i, ij in enumerate(("xx", "xy", "yx", "yy"))})
        inputs.update({f"D{k}_{ij}": D.flat[i] for i, ij in enumerate(("xx", "xy", "yx", "yy"))})

    def after(n_steps, h):
        dyn = RotorDynamics(structure, "linearized", eq.q, np.zeros(structure.n_q), TABLE_1.unbalance_kg_m, 0.0)
        for _ in range(n_steps):
            dyn.step(inputs, h)
        return dyn.q, dyn.qd

    q_fine, qd_fine = after(120, PERIOD / 40)
    q_big, qd_big = after(1, 3 * PERIOD)
    motion = np.max(np.abs(q_fine - eq.q))
    assert motion > 1e-7  # the unbalance moves the rotor (the comparison is not trivial)
    np.testing.assert_allclose(q_big, q_fine, rtol=0, atol=1e-9 * motion)
    np.testing.assert_allclose(qd_big, qd_fine, rtol=0, atol=1e-9 * np.max(np.abs(qd_fine)))


# ----------------------------------------------------------------------------- equilibrium
def scenario_equilibrium(models):
    """The static equilibrium through FMI calls alone, from the centred start (no core model)."""
    from rotorbearing.cosim import Master

    out = {}
    for key, omega in (("21", None), ("50", 2 * math.pi * 50)):
        with Master(system(models).spec(start="centred")) as m:
            if omega is not None:
                m.set_inputs({b: {"omega": omega} for b in ("bearing_1", "bearing_2")})
            out[key] = m.find_equilibrium()
    return out


def test_equilibrium_through_fmus_satisfies_eq15(fmu_process, built_fmus):
    """Found through FMI calls alone (settle steps of the rotor FMU): c r = 2 F_f (eq. 15) to 1e-9
    relative, and the same point as the core models' Newton."""
    from rotorbearing.models import build_model, equilibrium

    eqs = in_fmu_process(fmu_process, scenario_equilibrium, built_fmus)
    eq = eqs["21"]
    r = np.array([eq["rotor.r1_x"], eq["rotor.r1_y"]])
    F = np.array([[eq[f"bearing_{k}.F_x"], eq[f"bearing_{k}.F_y"]] for k in (1, 2)])
    c = TABLE_1.shaft_stiffness_N_per_m
    assert np.linalg.norm(c * r - F.sum(axis=0)) <= 1e-9 * np.linalg.norm(c * r)
    np.testing.assert_array_equal(F[0], F[1])  # identical bearings at the same journal position
    assert np.hypot(*(r - A)) > 0.1 * TABLE_1.radial_clearance_m  # not a trivial (centred) solution
    ref = equilibrium(build_model(TABLE_1, "laval", A).system())
    np.testing.assert_allclose(r, ref.q, rtol=0, atol=1e-9 * TABLE_1.radial_clearance_m)
    # at 50 rev/s the journal sits closer to the bearing centre (Guembel curve)
    r50 = np.array([eqs["50"]["rotor.r1_x"], eqs["50"]["rotor.r1_y"]])
    assert np.hypot(*(r50 - A)) < np.hypot(*(r - A))


# ----------------------------------------------------------------------------- model A1: methods
def scenario_a1_methods(models):
    """Model A1 by each method; steps are whole fractions of the period (P/40 = 1.19 ms, the
    reference P/200 = 0.24 ms). ``grid``: P/40 again, recorded every second step from P/2 on."""
    runs = {"gs_ref": orbit_run(models, 200), "gs": orbit_run(models, 40), "zoh": orbit_run(models, 40, "jacobi"),
            "iter": orbit_run(models, 40, "iterated")}
    runs["grid"] = orbit_run(models, 40, n_rev=1, output_interval=PERIOD / 20, output_start=PERIOD / 2)
    return runs


@pytest.fixture(scope="module")
def a1_runs(fmu_process, built_fmus):
    return in_fmu_process(fmu_process, scenario_a1_methods, built_fmus)


def test_gauss_seidel_orbit_is_steady_and_matches_monolithic(a1_runs):
    from rotorbearing.models import simulate_orbit

    run = a1_runs["gs"]
    assert run.success and run.n_rejected == 0 and not run.decoupled
    t1, last = last_rev(run)
    prev = run.xy("rotor", "disk_x", "disk_y")[-2 * len(last) - 1:-len(last) - 1]
    semi = semi_major(t1, last)
    assert np.max(np.hypot(*(last - prev).T)) < 1e-3 * semi  # steady orbit
    mono = simulate_orbit("A1", TABLE_1, A, TABLE_1.orbit_speed_rps, n_revolutions_record=1)
    ref = semi_major(*mono.last_revolution())
    assert semi == pytest.approx(ref, rel=1e-2)
    assert semi_major(*last_rev(a1_runs["gs_ref"])) == pytest.approx(ref, rel=1e-3)


def test_zoh_is_less_accurate_than_gauss_seidel_at_a_large_step(a1_runs):
    """Same 1.19 ms step (P/40), against the fine-step (P/200) Gauss-Seidel reference at the same times."""
    ref = a1_runs["gs_ref"]
    ref_t, ref_xy = ref.time, ref.xy("rotor", "disk_x", "disk_y")
    errs = {}
    for name in ("gs", "zoh", "iter"):
        run = a1_runs[name]
        assert run.success, run.failure
        t, xy = run.time, run.xy("rotor", "disk_x", "disk_y")
        idx = np.searchsorted(ref_t, t - 1e-12)
        assert np.allclose(ref_t[idx], t, atol=1e-12)
        tail = t >= t[-1] - PERIOD
        errs[name] = np.max(np.hypot(*(xy[tail] - ref_xy[idx][tail]).T))
    semi = semi_major(*last_rev(ref))
    assert errs["gs"] < 2e-3 * semi
    assert errs["zoh"] > 10 * errs["gs"] and errs["zoh"] > 0.1 * semi
    assert errs["iter"] < 2e-3 * semi


def test_output_grid_records_without_changing_the_steps(a1_runs):
    """Recording every second step from P/2 on gives the every-step run's values at those times
    (to round-off: the step lengths differ in the last bits where they land on an output time)."""
    grid, full = a1_runs["grid"], a1_runs["gs"]
    assert grid.success and grid.n_steps == 40
    np.testing.assert_allclose(grid.time, PERIOD / 2 + PERIOD / 20 * np.arange(11), rtol=0, atol=1e-12)
    idx = np.searchsorted(full.time, grid.time - 1e-12)
    for name in ("rotor.disk_x", "rotor.disk_y", "bearing_1.F_y"):
        np.testing.assert_allclose(grid[name], full[name][idx], rtol=1e-12, atol=0)


# ----------------------------------------------------------------------------- rotor swap, model A2
def scenario_b1_a2(models):
    return {"B1": orbit_run(models, 50, rotor="elastic"), "A2": orbit_run(models, 50, fluid_model="linearized")}


def test_elastic_rotor_swap_runs_and_linearized_model(fmu_process, built_fmus, a1_runs):
    runs = in_fmu_process(fmu_process, scenario_b1_a2, built_fmus)
    b1, a2, a1 = runs["B1"], runs["A2"], a1_runs["gs"]
    assert b1.success and a2.success
    s_a1 = semi_major(*last_rev(a1))
    # the paper: all four models give nearly the same orbit
    assert semi_major(*last_rev(b1)) == pytest.approx(s_a1, rel=0.15)
    assert semi_major(*last_rev(a2)) == pytest.approx(s_a1, rel=0.05)
    # through FMUs == monolithic reference (B1, A2) within 1 % of the semi-major axis
    from rotorbearing.models import simulate_orbit

    for name, run in (("B1", b1), ("A2", a2)):
        mono = simulate_orbit(name, TABLE_1, A, TABLE_1.orbit_speed_rps, n_revolutions_record=1)
        assert semi_major(*last_rev(run)) == pytest.approx(semi_major(*mono.last_revolution()), rel=1e-2), name
    assert a2.n_bearing_evaluations == 2  # linearized: bearings evaluated once (before the first step)
    assert a2.decoupled and not b1.decoupled
    # elastic: both journals move (here nearly alike: symmetric rig) and differ from the disk
    assert np.max(np.abs(b1.xy("rotor", "r1_x", "r1_y") - b1.xy("rotor", "disk_x", "disk_y"))) > 0


# ----------------------------------------------------------------------------- A2, B2 at their true cost
def scenario_linearized_output_steps(models):
    """A2 and B2 over N_REV revolutions: one doStep to the last revolution, then one per output
    (P/16); and the same systems at the communication step P/40 with every step recorded."""
    runs = {}
    for name, rotor in (("A2", "laval"), ("B2", "elastic")):
        runs[name] = orbit_run(models, 40, rotor=rotor, fluid_model="linearized", output_interval=PERIOD / 16,
                               output_start=(N_REV - 1) * PERIOD)
        runs[name + "_every_step"] = orbit_run(models, 40, rotor=rotor, fluid_model="linearized")
    return runs


def test_linearized_models_step_at_the_output_interval_and_match_their_twins(fmu_process, built_fmus):
    """A decoupled system (only fluid_model = 2 rotors) takes 1 + 16 doSteps instead of 240; the
    orbit equals the monolithic twin (rotorbearing.models, Radau) within 1e-4 of the semi-major
    axis at the output times, and the P/40 run at the common times to round-off (exact steps)."""
    from rotorbearing.models import simulate_orbit

    runs = in_fmu_process(fmu_process, scenario_linearized_output_steps, built_fmus)
    for name in ("A2", "B2"):
        run, fine = runs[name], runs[name + "_every_step"]
        assert run.success and fine.success and run.decoupled
        assert run.n_steps == 1 + 16 and run.n_stepped == run.n_steps and run.n_bearing_evaluations == 2
        np.testing.assert_allclose(run.time, (N_REV - 1) * PERIOD + PERIOD / 16 * np.arange(17), rtol=0, atol=1e-12)
        # against the monolithic twin: its 128 samples per revolution contain the 16 output phases
        mono = simulate_orbit(name, TABLE_1, A, TABLE_1.orbit_speed_rps, n_revolutions_record=1)
        semi = semi_major(mono.times, mono.disk)
        t, xy = run.time[:-1], run.xy("rotor", "disk_x", "disk_y")[:-1]
        np.testing.assert_allclose(mono.times, PERIOD / 128 * np.arange(128), rtol=0, atol=1e-12)
        ref = mono.disk[np.rint(np.mod(t, PERIOD) / (PERIOD / 128)).astype(int) % 128]
        err = np.max(np.hypot(*(xy - ref).T)) / semi
        assert err < 1e-4, (name, err)
        # exact stepping: the big steps land where the P/40 steps land (common times: every P/8)
        common = np.searchsorted(fine.time, run.time[::2] - 1e-12)
        np.testing.assert_allclose(fine.time[common], run.time[::2], rtol=0, atol=1e-12)
        np.testing.assert_allclose(run.xy("rotor", "disk_x", "disk_y")[::2], fine.xy("rotor", "disk_x", "disk_y")[common],
                                   rtol=0, atol=1e-9 * semi)


# ----------------------------------------------------------------------------- failures and bad input
def scenario_failure(models):
    """A huge unbalance drives the journal into the shell: halvings, then a report."""
    from rotorbearing.cosim import Master

    big = TABLE_1.replace(unbalance_kg_m=0.5)
    with Master(RigSystem(rig=big, models_dir=models, misalignment_m=A).spec()) as sim:
        return sim.run(0.1, 1e-3, max_halvings=3, progress=False)


def test_failure_is_reported_after_halvings(fmu_process, built_fmus):
    run = in_fmu_process(fmu_process, scenario_failure, built_fmus)
    assert not run.success
    f = run.failure
    assert f.component.startswith("bearing") and f.status == "Discard" and "film thickness" in f.message
    assert 0 < f.time < 0.1 and run.n_rejected >= 3


def scenario_bad_output_grid(models):
    """The errors of bad output grids (nothing is stepped)."""
    from rotorbearing.cosim import Master

    errors = {}
    with Master(system(models).spec(step_size=1e-3, stop_time=0.01)) as sim:
        for key, kw in (("interval", dict(output_interval=0.0)), ("start", dict(output_start=0.02))):
            try:
                sim.run(progress=False, **kw)
            except ValueError as e:
                errors[key] = str(e)
        errors["t"] = sim.t
    return errors


def test_bad_output_grid_is_an_error_naming_the_value(fmu_process, built_fmus):
    errors = in_fmu_process(fmu_process, scenario_bad_output_grid, built_fmus)
    assert "output_interval" in errors["interval"] and "0.0" in errors["interval"]
    assert "output_start" in errors["start"] and "0.02" in errors["start"] and "0.01" in errors["start"]
    assert errors["t"] == 0.0
