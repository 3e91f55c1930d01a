"""Covariances where the data do not see every parameter (diagnosis/covariance.py): an unidentified parameter
gets an unbounded variance, never zero, and everything downstream reads that as "not identified".

The identified parameters' covariance is checked against a second method (the covariance of the Jacobian
with the unseen column removed, or with a collinear pair merged into one column); the regular path against
``np.linalg.inv`` / ``np.linalg.pinv`` exactly.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from rotorbearing.diagnosis.covariance import (correlation, identified, linear_covariance, parameter_covariance,
                                               variances_of)
from rotorbearing.diagnosis.fit import FitResult
from rotorbearing.diagnosis.result import jsonable
from rotorbearing.diagnosis.selection import beyond_neutral, complex_beyond_neutral, complex_wald_statistic


def _jacobian(m=40, n=4, seed=0):
    return np.random.default_rng(seed).normal(size=(m, n))


@pytest.mark.parametrize("column", [0, 2, 3])
def test_a_zero_column_gets_inf_variance_and_the_others_the_reduced_jacobians_covariance(column):
    J = _jacobian()
    J[:, column] = 0.0
    C = parameter_covariance(J)
    keep = [j for j in range(J.shape[1]) if j != column]
    assert C[column, column] == math.inf
    assert np.all(C[column, keep] == 0) and np.all(C[keep, column] == 0)
    Jr = J[:, keep]
    np.testing.assert_allclose(C[np.ix_(keep, keep)], np.linalg.inv(Jr.T @ Jr), rtol=1e-10, atol=0)
    assert list(identified(C)) == [j != column for j in range(J.shape[1])]


def test_a_collinear_pair_is_unidentified_and_a_third_parameter_keeps_the_merged_jacobians_variance():
    J = _jacobian(n=3, seed=1)
    J[:, 1] = -2.0 * J[:, 0]  # only theta_0 - 2 theta_1 is seen
    C = parameter_covariance(J)
    assert list(identified(C)) == [False, False, True]
    Jm = J[:, [0, 2]]  # the merged parameter and the third
    np.testing.assert_allclose(C[2, 2], np.linalg.inv(Jm.T @ Jm)[1, 1], rtol=1e-8)


def test_a_regular_jacobian_gives_exactly_the_inverse_and_the_linear_one_exactly_the_pseudo_inverse():
    J = _jacobian(seed=2)
    assert np.array_equal(parameter_covariance(J), np.linalg.inv(J.T @ J))
    assert np.array_equal(linear_covariance(J), np.linalg.pinv(J.T @ J))
    # ill-conditioned but regular: huge, finite, the inverse's (honest) numbers
    J[:, 1] = J[:, 0] + 1e-6 * J[:, 1]
    C = parameter_covariance(J)
    assert np.array_equal(C, np.linalg.inv(J.T @ J)) and np.all(np.isfinite(C)) and C[0, 0] > 1e10


def test_the_linear_covariance_of_an_unseen_amplitude_is_inf_not_the_pseudo_inverses_zero():
    Aw = _jacobian(n=6, seed=3)
    Aw[:, 4:] = 0.0  # e.g. the 3X backward force where no orbit row sees it
    assert np.all(np.diag(np.linalg.pinv(Aw.T @ Aw))[4:] == 0)  # the defect
    C = linear_covariance(Aw)
    assert np.all(np.diag(C)[4:] == math.inf)
    np.testing.assert_allclose(C[:4, :4], np.linalg.inv(Aw[:, :4].T @ Aw[:, :4]), rtol=1e-10)


def test_the_decision_is_scale_free_parameters_in_different_units_are_not_unseen_for_their_units():
    """Columns scaled by 1 and 1e-9 (m next to Pa): J^T J's singular values span 1e-18, below the pseudo-inverse's
    cut, which gave the small column zero variance; the decision on unit-norm columns identifies it, with the
    inverse's covariance (a second method: LU, accurate on a diagonally scaled regular matrix)."""
    Aw = _jacobian(n=3, seed=7) * np.array([1.0, 1e-9, 1.0])
    H = Aw.T @ Aw
    assert np.diag(np.linalg.pinv(H))[1] < 1e-30 * np.linalg.inv(H)[1, 1]  # the defect: ~0 for ~1e16
    C = linear_covariance(Aw)
    assert np.all(identified(C))
    np.testing.assert_allclose(C, np.linalg.inv(H), rtol=1e-8)
    J = Aw.copy()
    J[:, 2] = 0.0
    C = parameter_covariance(J)
    assert list(identified(C)) == [True, True, False]
    np.testing.assert_allclose(C[:2, :2], np.linalg.inv(J[:, :2].T @ J[:, :2]), rtol=1e-8)


def test_an_all_zero_jacobian_identifies_nothing():
    assert not np.any(identified(parameter_covariance(np.zeros((5, 2)))))


def test_correlation_is_nan_in_an_unidentified_row_and_the_regular_formula_elsewhere():
    J = _jacobian(seed=4)
    J[:, 1] = 0.0
    C = parameter_covariance(J)
    R = correlation(C)
    assert np.all(np.isnan(R[1, :])) and np.all(np.isnan(R[:, 1]))
    keep = [0, 2, 3]
    Cr = C[np.ix_(keep, keep)]
    sd = np.sqrt(np.diag(Cr))
    np.testing.assert_allclose(R[np.ix_(keep, keep)], Cr / np.outer(sd, sd), rtol=1e-14)
    np.testing.assert_allclose(np.diag(R)[keep], 1.0, rtol=1e-14)
    assert not np.any(np.abs(R[1]) > 0.9) and not np.any(np.abs(R[:, 1]) > 0.9)  # NaN is never "collinear"


def test_variances_of_a_linear_function_are_inf_only_where_it_touches_an_unidentified_parameter():
    J = _jacobian(n=3, seed=5)
    J[:, 0] = 0.0
    C = parameter_covariance(J)
    G = np.array([[1.0, 0.5, 0.0], [0.0, 1.0, -1.0]])
    var = variances_of(G, C)
    assert var[0] == math.inf
    g = G[1, 1:]
    assert var[1] == pytest.approx(g @ C[1:, 1:] @ g, rel=1e-14) and math.isfinite(var[1])
    Cr = np.linalg.inv(J[:, 1:].T @ J[:, 1:])
    assert np.array_equal(variances_of(G[:, 1:], Cr), np.einsum("ij,jk,ik->i", G[:, 1:], Cr, G[:, 1:]))


def test_an_unbounded_standard_error_is_never_beyond_neutral():
    assert not beyond_neutral({"p": 1e6}, {"p": math.inf}, {"p": 0.0})
    assert beyond_neutral({"p": 1e6, "q": 1.0}, {"p": math.inf, "q": 0.1}, {"p": 0.0, "q": 0.0})
    # a complex amplitude: an unbounded component carries no precision; the other alone decides
    cov = np.array([[math.inf, 0.0], [0.0, 1.0]])
    assert complex_wald_statistic([1e6, 2.0], cov) == pytest.approx(4.0)
    assert not complex_beyond_neutral([1e6, 2.0], cov)
    assert complex_beyond_neutral([1e6, 20.0], cov)
    assert complex_wald_statistic([1e6, 1e6], np.diag([math.inf, math.inf])) == 0.0


def _fit_result(cov):
    names = ["a_x", "a_y", "tilt_x"]
    return FitResult(effects=("tilt",), names=names, theta=dict(zip(names, (1e-6, -2e-6, 3e-4))), lin={},
                     chi2=12.5, z=np.zeros(4), pred=np.zeros(4), cov=cov, lin_cov=None, lin_names=[],
                     n_params=3, n_obs=4, nfev=7, iterations=2)


def test_a_fit_result_with_an_unidentified_parameter_reports_it_and_serialises_to_strict_json():
    J = _jacobian(n=3, seed=6)
    J[:, 2] = 0.0
    fit = _fit_result(parameter_covariance(J))
    se = fit.stderr()
    assert se["tilt_x"] == math.inf and math.isfinite(se["a_x"]) and se["a_x"] > 0
    assert fit.identified() == {"a_x": True, "a_y": True, "tilt_x": False}
    assert np.all(np.isnan(fit.correlation()[2]))
    record = dict(parameters=fit.theta, parameters_ci95={n: 1.96 * s for n, s in se.items()},
                  parameters_identified=fit.identified(), cov=fit.cov)
    text = json.dumps(jsonable(record), allow_nan=False)  # no Infinity token
    back = json.loads(text)
    assert back["parameters_ci95"]["tilt_x"] is None and back["parameters_identified"]["tilt_x"] is False
    assert back["parameters_ci95"]["a_x"] == pytest.approx(1.96 * se["a_x"], rel=1e-15)
    assert back["cov"][2][2] is None and back["cov"][0][0] == pytest.approx(fit.cov[0, 0], rel=1e-15)


@pytest.fixture(scope="module")
def shipped_problem():
    from pathlib import Path

    from rotorbearing.datafolder import read_folder
    from rotorbearing.diagnosis.fit import Problem
    from rotorbearing.diagnosis.gap import build_observations

    folder = read_folder(Path(__file__).resolve().parents[1] / "models" / "rig_paper_synthetic")
    return Problem(build_observations(folder), folder.rig, fine_mesh=None)


def test_a_3x_force_the_data_do_not_see_is_not_identified_and_not_beyond_neutral_end_to_end(shipped_problem):
    """The shipped folder without its 3X orbit rows: the 3X force's four linear parameters have zero columns.
    The fit reports them unidentified (the pseudo-inverse said zero variance, and the complex Wald test then
    said "beyond neutral" for any amplitude); the 1X amplitude keeps the baseline's own covariance (a second
    method: the fit without the 3X force, whose design matrix is the 1X columns alone)."""
    from rotorbearing.diagnosis.decide import _parameters_with_ci, _significant_parameters

    problem = shipped_problem
    obs = problem.obs
    no_3x = np.array([not (k == "orbit" and c[1] == 3) for k, c in zip(obs.kind, obs.component)])
    assert 0 < np.count_nonzero(~no_3x) < obs.n
    theta = dict(a_x=-150e-6, a_y=70e-6)
    effect = "third_harmonic_excitation"
    fit = problem.fit((effect,), theta, mask=no_3x, max_iter=1)
    assert fit.lin_names[:2] == ["u_re", "u_im"] and len(fit.lin_names) == 6
    assert list(identified(fit.lin_cov)) == [True, True, False, False, False, False]
    base = problem.evaluate(fit.theta, (), mask=no_3x)
    np.testing.assert_allclose(fit.lin_cov[:2, :2], base.lin["_cov"], rtol=1e-9, atol=1e-12 * base.lin["_cov"][0, 0])
    assert np.all(identified(fit.cov))  # the misalignment is seen
    assert complex_beyond_neutral([1.0, 0.0], np.zeros((2, 2)))  # what the pseudo-inverse's zero block said
    assert not _significant_parameters(fit, effect)
    params, ci, ident = _parameters_with_ci(effect, fit)
    assert not any(ident.values())
    assert ci["forward_amplitude_N"] == math.inf and ci["forward_phase_rad"] == pytest.approx(math.pi)
    back = json.loads(json.dumps(jsonable(dict(parameters=params, parameters_ci95=ci, parameters_identified=ident)),
                                 allow_nan=False))
    assert back["parameters_ci95"]["forward_amplitude_N"] is None and back["parameters_identified"]["forward_amplitude_N"] is False
    # with its 3X rows the same force is identified
    assert np.all(identified(problem.evaluate(fit.theta, (effect,)).lin["_cov"]))


def test_the_words_say_not_identified_where_the_json_holds_null():
    from rotorbearing.diagnosis.profile import parameter_words
    from rotorbearing.diagnosis.report import _pm

    assert _pm(None, ".2g") == _pm(math.inf, ".2g") == "(not identified)"
    assert _pm(2.5e-7, ".2f", 1e6) == "+- 0.25"
    wald = {"p": dict(lower=None, upper=None, method="Wald", sided="unbounded")}
    words = parameter_words(dict(parameters={"p": 3.0}, parameters_ci95={"p": None}, parameters_identified={"p": False},
                                 parameters_interval95=wald), "p")
    assert "not identified" in words and "nan" not in words
    assert parameter_words(dict(parameters={"p": 3.0}, parameters_ci95={"p": 0.5}), "p") == "p = 3 +- 0.5"
