"""Frozen-set parameter sensitivities (issue 14 item 2): the kernel's force derivatives along the bearing
inputs, the diagnosis model's derivatives of its equilibria and secant K, D, and the fits' analytic Jacobian,
each against a second method (central differences of full solves) or a symmetry law."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rotorbearing import JournalBearing
from rotorbearing.reynolds import compiled

pytestmark = pytest.mark.skipif(not compiled.available(), reason="the sensitivities need the compiled kernel")

ROOT = Path(__file__).resolve().parents[1]
STEPS = {"a_x": 0.4e-6, "a_y": 0.4e-6, "tilt_x": 5e-5, "tilt_y": 5e-5, "factor": 1e-3, "pressure": 100.0}


def test_force_derivatives_agree_with_central_differences_and_with_evaluate():
    """Each direction's frozen-set derivative against a central difference of the force (steps small enough
    that no node changes set), and the position and velocity rows equal evaluate's -K_f, -D_f to the bit."""
    options = dict(radius=0.05, clearance=170e-6, length=0.02, viscosity=0.021, density=880, tilt_x=3e-4,
                   tilt_y=-2e-4, z_offset=0.015, p_end_1=3e4, p_end_2=1e4)
    bearing = JournalBearing(**options)
    r, v, omega = np.array([60e-6, -40e-6]), np.array([1e-4, -2e-4]), 2 * np.pi * 21
    forces, dF = bearing.force_derivatives([r], [v], omega)
    reference = JournalBearing(**options).evaluate(r, v, omega)
    assert np.array_equal(forces[0], reference.force)
    assert np.array_equal(-dF[0, :2].T, reference.stiffness) and np.array_equal(-dF[0, 2:4].T, reference.damping)
    steps = {"tilt_x": 1e-8, "tilt_y": 1e-8, "viscosity": 1e-7, "p_end_1": 1.0, "p_end_2": 1.0}
    for name, h in steps.items():
        plus = JournalBearing(**{**options, name: options[name] + h}).force(r, v, omega)
        minus = JournalBearing(**{**options, name: options[name] - h}).force(r, v, omega)
        central = (plus - minus) / (2 * h)
        row = dF[0, JournalBearing.DERIVATIVE_DIRECTIONS.index(name)]
        assert np.linalg.norm(row - central) < 1e-6 * np.linalg.norm(central), name


def test_states_on_one_film_give_consecutive_evaluations_to_the_bit():
    """The secant's nine states (the equilibrium, four position and four velocity states; the velocity states
    share the equilibrium's film and, where their start set is its last one, its factor) in one call give what
    consecutive evaluate calls give: forces and -K_f, -D_f to the bit, and the same forces as forces()."""
    options = dict(tilt_x=2e-4, tilt_y=-1e-4, z_offset=0.015, p_end_1=2e4, p_end_2=5e3)
    bearing = JournalBearing(**options)
    c, omega = bearing.clearance, 2 * np.pi * 30
    r0, d = np.array([0.35 * c, -0.5 * c]), 0.004 * c
    r = np.array([r0, r0 + [d, 0], r0 - [d, 0], r0 + [0, d], r0 - [0, d]] + [r0] * 4)
    v = np.zeros((9, 2))
    v[5:] = [[d * omega, 0], [-d * omega, 0], [0, d * omega], [0, -d * omega]]
    forces, dF = bearing.force_derivatives(r, v, omega)
    consecutive = JournalBearing(**options)
    for k in range(9):
        reference = consecutive.evaluate(r[k], v[k], omega)
        assert np.array_equal(forces[k], reference.force), k
        assert np.array_equal(-dF[k, :2].T, reference.stiffness) and np.array_equal(-dF[k, 2:4].T, reference.damping), k
    assert np.array_equal(JournalBearing(**options).forces(r, v, omega), forces)


def test_force_derivatives_name_a_closed_film():
    from rotorbearing.bearing import BearingInputError

    bearing = JournalBearing()
    with pytest.raises(BearingInputError, match="clearance"):
        bearing.force_derivatives([[bearing.clearance, 0.0]], [[0.0, 0.0]], 100.0)


@pytest.fixture(scope="module")
def model():
    from rotorbearing.diagnosis.effects import DiagnosisModel
    from rotorbearing.rig import load_rig

    return DiagnosisModel(load_rig(ROOT / "models" / "rig_paper_synthetic" / "rig.json"), (16, 3),
                          linearization="secant")


def _relative_error(analytic, central):
    return np.linalg.norm(analytic - central) / np.linalg.norm(central)


@pytest.mark.parametrize("theta", [
    dict(a_x=-150e-6, a_y=70e-6, factor=1.2),  # the mirror shortcut: one bearing solved for both
    dict(a_x=-150e-6, a_y=70e-6, tilt_x=1e-3, tilt_y=-0.9e-3, pressure=4e4),
])
def test_model_sensitivities_agree_with_central_differences_of_full_solves(model, theta):
    """dr, dK, dD of the secant model's state against central differences of full solves (Newton to its
    tolerance at theta +- h): the implicit function theorem and the chain rule through the secant's 8 states,
    against a second method. Measured: 1e-5 to 1e-3 of the norm (the differences carry the Newton tolerance;
    over a step of 0.1 of the fits' a kink of the secant lay within it at 10 rev/s and moved D's by 13 %)."""
    speeds = [3.0, 10.0, 21.0, 40.0]
    names = list(theta)
    state = model.solve(theta, speeds)
    sens = model.parameter_sensitivities(state, theta, names, [STEPS[n] for n in names])
    for j, name in enumerate(names):
        h = 0.02 * STEPS[name]
        plus = model.solve({**theta, name: theta[name] + h}, speeds)
        minus = model.solve({**theta, name: theta[name] - h}, speeds)
        for s in speeds:
            for analytic, (f_plus, f_0, f_minus) in zip(sens[s], ((plus.r[s], state.r[s], minus.r[s]),
                                                                  (plus.K[s], state.K[s], minus.K[s]),
                                                                  (plus.D[s], state.D[s], minus.D[s]))):
                analytic = analytic[..., j]
                # the secant is piecewise smooth (a node of one of its 8 states changes set): the derivative is
                # that of the piece theta lies on, so it agrees with the difference on at least one side
                error = min(_relative_error(analytic, (f_plus - f_minus) / (2 * h)),
                            _relative_error(analytic, (f_plus - f_0) / h), _relative_error(analytic, (f_0 - f_minus) / h))
                assert error < 1e-2, (name, s, error)


def test_tilt_sensitivity_vanishes_at_zero_tilt_by_symmetry(model):
    """A tilt and its negative act alike on the symmetric bearing pair, so at zero tilt every derivative of
    the pair's state along the tilt is zero -- where the mirror shortcut solves one bearing for both and
    maps its derivatives to the other (a wrong map would double them instead)."""
    theta = dict(a_x=-150e-6, a_y=70e-6, tilt_x=0.0, tilt_y=0.0)
    state = model.solve(theta, [5.0, 30.0])
    sens = model.parameter_sensitivities(state, theta, list(theta), [STEPS[n] for n in theta])
    for s in (5.0, 30.0):
        dr, dK, dD = sens[s]
        assert np.linalg.norm(dr[:, 2:]) < 1e-9 * np.linalg.norm(dr[:, :2]) * 1e-4 / STEPS["a_x"]
        assert np.linalg.norm(dK[:, :, 2:]) < 1e-9 * np.linalg.norm(dK[:, :, :2]) * 1e-4 / STEPS["a_x"]
        assert np.linalg.norm(dD[:, :, 2:]) < 1e-9 * np.linalg.norm(dD[:, :, :2]) * 1e-4 / STEPS["a_x"]
        assert np.linalg.norm(dr[:, :2]) > 0


def test_tangent_model_refuses_sensitivities():
    from rotorbearing.diagnosis.effects import DiagnosisModel
    from rotorbearing.rig import TABLE_1

    tangent = DiagnosisModel(TABLE_1)
    theta = dict(a_x=0.0, a_y=0.0)
    state = tangent.solve(theta, [10.0])
    with pytest.raises(ValueError, match="secant"):
        tangent.parameter_sensitivities(state, theta, ["a_x"], [1e-7])


@pytest.fixture(scope="module")
def shipped_problem():
    from rotorbearing.datafolder import read_folder
    from rotorbearing.diagnosis.fit import Problem
    from rotorbearing.diagnosis.gap import build_observations

    folder = read_folder(ROOT / "models" / "rig_paper_synthetic")
    return Problem(build_observations(folder), folder.rig, fine_mesh=None)


def test_analytic_jacobian_agrees_with_central_differences_of_the_fit_objective(shipped_problem):
    """The fits' analytic Jacobian (every observation kind: equilibria, K, k, D, d and orbit harmonics with
    the linear amplitudes solved at each point) against central differences of full evaluations."""
    problem = shipped_problem
    effects = ("angular_misalignment", "groove_pressure")
    theta = dict(a_x=-150e-6, a_y=70e-6, tilt_x=2e-4, tilt_y=2e-3, pressure=3e4)
    J, names = problem.parameter_jacobian(effects, theta, analytic=True)
    z0 = problem.evaluate(theta, effects).z
    for j, name in enumerate(names):
        h = 0.01 * STEPS[name]
        plus = problem.evaluate({**theta, name: theta[name] + h}, effects).z
        minus = problem.evaluate({**theta, name: theta[name] - h}, effects).z
        # piecewise smooth (see above): the derivative of the piece theta lies on, on at least one side
        error = min(_relative_error(J[:, j], (plus - minus) / (2 * h)), _relative_error(J[:, j], (plus - z0) / h),
                    _relative_error(J[:, j], (z0 - minus) / h))
        assert error < 0.03, (name, error)


def test_fit_with_the_analytic_jacobian_reaches_the_difference_fits_minimum(monkeypatch, tmp_path):
    """The same least-squares problem fitted with each Jacobian ends at one minimum (chi^2 within 0.05, the
    parameters within 0.2 standard errors), and the analytic fit solves fewer bearing states."""
    from rotorbearing.datafolder import read_folder
    from rotorbearing.diagnosis import fit as fit_module
    from rotorbearing.diagnosis.decide import _initial_theta
    from rotorbearing.diagnosis.fit import Problem
    from rotorbearing.diagnosis.gap import build_observations
    from rotorbearing.virtual_rig import generate

    generate(tmp_path / "f", seed=5, mesh=(24, 4), speeds=(3, 8, 30, 100), orbit=False,
             effect="viscosity_change", params={"factor": 1.15})
    folder = read_folder(tmp_path / "f")
    obs = build_observations(folder)
    start = _initial_theta(obs, folder.rig)
    results = {}
    for method in fit_module.JACOBIANS:
        monkeypatch.setattr(fit_module, "JACOBIAN", method)
        problem = Problem(obs, folder.rig, mesh=(16, 3), fine_mesh=None)
        solves = problem.bearing_solves
        fitted = problem.fit(("viscosity_change",), {**start, "factor": 1.0}, max_iter=30)
        assert fitted.success, (method, fitted.message)
        results[method] = (fitted, problem.bearing_solves - solves)
    (difference, solves_d), (analytic, solves_a) = results["difference"], results["analytic"]
    assert analytic.chi2 == pytest.approx(difference.chi2, abs=0.05)
    se = difference.stderr()
    for name in ("a_x", "a_y", "factor"):
        assert abs(analytic.theta[name] - difference.theta[name]) < 0.2 * se[name], name
    assert solves_a < solves_d


def test_fewer_directions_give_the_same_rows():
    """The kernel's first 4, 6 or 7 directions are the same numbers as with all 9 (the rest zero), and so is
    every direction but the velocity's without them (those rows zero)."""
    bearing = JournalBearing(tilt_x=3e-4, tilt_y=-2e-4, z_offset=-0.015, p_end_1=2e4)
    r, v = np.array([[50e-6, -60e-6], [52e-6, -60e-6]]), np.array([[0.0, 0.0], [1e-4, 0.0]])
    full = bearing.force_derivatives(r, v, 150.0)[1]
    assert np.all(np.any(full != 0, axis=2))  # every row of the reference is a number that can differ
    for n in (4, 6, 7, 9):
        part = bearing.force_derivatives(r, v, 150.0, directions=n)[1]
        assert np.array_equal(part[:, :n], full[:, :n]) and not np.any(part[:, n:])
        kept = [d for d in range(n) if d not in (2, 3)]
        no_velocity = bearing.force_derivatives(r, v, 150.0, directions=n, velocity=False)[1]
        assert np.array_equal(no_velocity[:, kept], full[:, kept]) and not np.any(no_velocity[:, 2:4])
        assert not np.any(no_velocity[:, n:])
    with pytest.raises(ValueError, match="directions"):
        bearing.force_derivatives(r, v, 150.0, directions=5)


def test_force_derivatives_name_a_bad_value():
    from rotorbearing.bearing import BearingInputError

    bearing = JournalBearing()
    with pytest.raises(BearingInputError, match="v must be finite"):
        bearing.force_derivatives([[1e-5, 0.0]], [[np.nan, 0.0]], 100.0)
    with pytest.raises(BearingInputError, match="omega"):
        bearing.force_derivatives([[1e-5, 0.0]], [[0.0, 0.0]], np.inf)


def _change_clearance(params, z_m, options):
    options["clearance"] = options["clearance"] + params["delta_clearance_m"]


def _side_load(params, t_s, omega, force):
    return force + params["load_N"]


@pytest.mark.parametrize("effect, theta, reason", [
    (dict(name="clearance_change_toy", parameters=("delta_clearance_m", "m", "delta_clearance", 1e-7, (-50e-6, 50e-6)),
          bearing_options=_change_clearance), dict(delta_clearance=5e-6), "clearance"),
    (dict(name="side_load_toy", parameters=("load_N", "N", "load", 0.1, (-50.0, 50.0)), add_external_force=_side_load),
     dict(load=5.0), "external force"),
])
def test_effects_outside_the_sensitivities_fall_back_to_differences(model, effect, theta, reason):
    """A registered effect whose parameter moves a bearing option the kernel does not differentiate (here the
    clearance), or acts through an external force, gets no frozen-set sensitivity (never a zero or wrong
    column): parameter_sensitivities says why, and the fit's Jacobian is the finite-difference one."""
    from rotorbearing import effects as registry
    from rotorbearing.diagnosis.fit import Problem
    from rotorbearing.datafolder import read_folder
    from rotorbearing.diagnosis.gap import build_observations

    name, unit, model_name, step, bounds = effect["parameters"]
    entry = registry.Effect(
        name=effect["name"], parameters=(registry.Parameter(name, unit, 0.0, model_name=model_name, fd_step=step,
                                                            search_bounds=bounds),),
        observables=("equilibrium", "coefficients"), description="a test effect",
        **{k: v for k, v in effect.items() if k in ("bearing_options", "add_external_force")})
    with registry.registered(entry):
        full = dict(a_x=-150e-6, a_y=70e-6, **theta)
        state = model.solve(full, [10.0, 40.0])
        with pytest.raises(ValueError, match=reason):
            model.parameter_sensitivities(state, full, list(full), [0.4e-6, 0.4e-6, step])
        folder = read_folder(ROOT / "models" / "rig_paper_synthetic")
        problem = Problem(build_observations(folder), folder.rig, fine_mesh=None)
        with pytest.raises(ValueError, match="no frozen-set sensitivities"):
            problem.parameter_jacobian((effect["name"],), full, analytic=True)
        J, names = problem.parameter_jacobian((effect["name"],), full, sensitivities=False)
        assert np.linalg.norm(J[:, names.index(model_name)]) > 0
