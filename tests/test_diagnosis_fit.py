"""diagnosis/fit.py: the fit is scipy.optimize.least_squares, and corrections and sigmas are values.

One small noise-level folder without orbit (four speeds), small meshes: a few seconds.
"""
from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture(scope="module")
def problem_and_start(tmp_path_factory):
    from rotorbearing.datafolder import read_folder
    from rotorbearing.diagnosis.decide import _initial_theta
    from rotorbearing.diagnosis.fit import Problem
    from rotorbearing.diagnosis.gap import build_observations
    from rotorbearing.virtual_rig import generate

    out = tmp_path_factory.mktemp("fit") / "f"
    generate(out, seed=5, mesh=(24, 4), speeds=(3, 8, 30, 100), orbit=False)
    folder = read_folder(out)
    obs = build_observations(folder)
    problem = Problem(obs, folder.rig, mesh=(16, 3), fine_mesh=(24, 4), check_mesh=(20, 4))
    return problem, _initial_theta(obs, folder.rig)


def test_fit_reports_least_squares_termination(problem_and_start):
    """A one-step budget from the data-derived start ends before convergence (success False, status 0, as
    least_squares says); with a budget the same fit converges (status > 0) to a lower chi^2, and agrees with
    Nelder-Mead on the same chi^2."""
    import scipy.optimize

    problem, start = problem_and_start
    brief = problem.fit((), start, max_iter=1, covariance=False)
    assert not brief.success and brief.status == 0 and "budget" in brief.message
    full = problem.fit((), start, max_iter=30)
    assert full.success and full.status > 0, full.message
    assert full.chi2 < brief.chi2
    assert full.cov is not None and np.all(np.diag(full.cov) > 0)

    def chi2(x_um):  # a second method, free of derivatives (the objective is smooth only to the Newton tolerance)
        return float(problem.evaluate({"a_x": x_um[0] * 1e-6, "a_y": x_um[1] * 1e-6}, ()).chi2)

    ref = scipy.optimize.minimize(chi2, [start["a_x"] * 1e6, start["a_y"] * 1e6], method="Nelder-Mead",
                                  options=dict(xatol=1e-3, fatol=1e-3, maxiter=400))
    ref.x = ref.x * 1e-6
    assert full.chi2 == pytest.approx(ref.fun, abs=0.05)
    se = full.stderr()
    assert abs(full.theta["a_x"] - ref.x[0]) < 0.2 * se["a_x"] and abs(full.theta["a_y"] - ref.x[1]) < 0.2 * se["a_y"]


def test_corrections_are_values_passed_to_the_fit(problem_and_start):
    from rotorbearing.diagnosis.fit import Corrections

    problem, start = problem_and_start
    base = problem.fit((), start, max_iter=10, covariance=False)
    before = problem.corrections
    assert not np.any(before.corr)
    c = problem.corrections_at(base.theta, base.lin, ())
    assert isinstance(c, Corrections) and np.any(c.corr) and problem.corrections is before  # nothing changed
    with pytest.raises(ValueError):
        c.corr[0] = 1.0  # read-only
    f = problem.fit((), base.theta, max_iter=4, covariance=False, corrections=c)
    assert f.corrections is c and problem.corrections is before
    # the same as fitting the problem that holds them; different from fitting without them
    g = problem.with_corrections(c).fit((), base.theta, max_iter=4, covariance=False)
    # (to the Newton tolerance: the model's equilibria start from its previous solution)
    assert g.chi2 == pytest.approx(f.chi2, abs=1e-4)
    assert all(abs(g.theta[k] - f.theta[k]) < 1e-9 for k in f.theta)
    assert problem.fit((), base.theta, max_iter=4, covariance=False).chi2 != pytest.approx(f.chi2, abs=1e-6)
    with pytest.raises(ValueError, match="corrections for 3 observations"):
        problem.with_corrections(Corrections.zero(3))


def test_mesh_uncertainty_returns_a_new_problem(problem_and_start):
    problem, start = problem_and_start
    base = problem.fit((), start, max_iter=10, covariance=False)
    sigma_before = problem.obs.sigma_model.copy()
    n_before = problem.nfev
    widened, grown = problem.with_mesh_uncertainty(base.theta)
    np.testing.assert_array_equal(problem.obs.sigma_model, sigma_before)  # the caller's objective is unchanged
    assert np.all(widened.obs.sigma_model >= sigma_before)
    assert grown == bool(np.any(widened.obs.sigma_model > sigma_before))
    widened.fit((), base.theta, max_iter=1, covariance=False)
    assert problem.nfev > n_before  # derived problems count into the same evaluation counter


@pytest.fixture(scope="module")
def shipped_problem():
    from pathlib import Path

    from rotorbearing.datafolder import read_folder
    from rotorbearing.diagnosis.fit import Problem
    from rotorbearing.diagnosis.gap import build_observations

    folder = read_folder(Path(__file__).resolve().parents[1] / "models" / "rig_paper_synthetic")
    return Problem(build_observations(folder), folder.rig, fine_mesh=None)


@pytest.mark.parametrize("effects, theta", [
    ((), {}),
    (("angular_misalignment", "third_harmonic_excitation"), dict(tilt_x=2e-4, tilt_y=2e-3)),
    (("viscosity_change", "groove_pressure"), dict(factor=1.1, pressure=3e4)),
])
def test_jacobian_from_the_equilibria_agrees_with_full_finite_differences(shipped_problem, effects, theta):
    """The fits' Jacobian from one Newton step per column and speed (implicit function theorem, then the
    secant K, D at the stepped equilibrium) against the finite difference of full solves (Newton to its
    tolerance at every column): a second method. Both are one-sided differences of the same step, so they
    differ by O(step) (measured up to 8 % of a column's norm where a cavitation boundary moves, most
    columns < 2 %); every observation kind (equilibria, K, k, D, d, orbit harmonics with the linear
    amplitudes solved at each point) is in the rows."""
    problem = shipped_problem
    theta = dict(a_x=-150e-6, a_y=70e-6, **theta)
    J_sens, names = problem.parameter_jacobian(effects, theta)
    J_full, names_full = problem.parameter_jacobian(effects, theta, sensitivities=False)
    assert names == names_full and J_sens.shape == J_full.shape == (problem.obs.n, len(names))
    for j, name in enumerate(names):
        norm = np.linalg.norm(J_full[:, j])
        assert norm > 0
        assert np.linalg.norm(J_sens[:, j] - J_full[:, j]) < 0.12 * norm, name
        kinds = {k for k, row in zip(problem.obs.kind, J_full[:, j]) if row != 0}
        assert {"eq", "coef", "orbit"} <= kinds


def test_systematic_shift_is_the_refit_under_the_mesh_difference(problem_and_start):
    """The misalignment interval's systematic part (Problem.systematic_shift: the linearised least-squares
    response to the signed fine-minus-check mesh difference) against a second method: refitting with every
    prediction moved by that difference (the corrections shifted by it) moves the parameters by as much."""
    from rotorbearing.diagnosis.fit import Corrections

    problem, start = problem_and_start
    base = problem.fit((), start, max_iter=15, covariance=False)
    corrections = problem.corrections_at(base.theta, base.lin, ())
    widened, _ = problem.with_mesh_uncertainty(base.theta)
    d = widened.mesh_difference
    assert np.any(d) and np.all(np.abs(d) <= widened.obs.sigma_model + 1e-300)
    fit = widened.fit((), base.theta, max_iter=15, corrections=corrections)
    shift = widened.systematic_shift(fit)
    moved = widened.fit((), fit.theta, max_iter=15, corrections=Corrections(corrections.corr + d, corrections.dB1,
                                                                               corrections.dB3))
    se = fit.stderr()
    for n in ("a_x", "a_y"):
        refit = abs(moved.theta[n] - fit.theta[n])
        assert refit > 0.01 * se[n]  # the test means something: the difference does move the fit
        assert shift[n] == pytest.approx(refit, rel=0.2, abs=0.05 * se[n]), (n, shift[n], refit, se[n])
    # nothing to carry without a mesh difference or without a Jacobian
    assert problem.systematic_shift(fit) == {"a_x": 0.0, "a_y": 0.0}
    assert widened.systematic_shift(widened.fit((), fit.theta, max_iter=1, covariance=False)) == {"a_x": 0.0,
                                                                                                   "a_y": 0.0}
