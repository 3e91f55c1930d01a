"""The identifiability rule's likelihood-ratio form (selection.identified_apart; docs/diagnosis.md, "2026-12-25
(branch pairpath)") on toy least-squares models whose profiles are linear least squares (closed form, numpy's
lstsq): a pair whose second member acts only through the first (y = a + t x + s t x^2: s does nothing at t = 0, as a
groove pressure does nothing in a full film without a tilt), and a look-alike pair (one column nearly parallel to
the other's). The correlation of the estimates is (J^T J)^-1's at the fit. No bearing solve."""
import math

import numpy as np
import pytest

from rotorbearing.diagnosis.selection import COLLINEAR, identified_apart, neutral_threshold, profile_beyond_neutral

X = np.linspace(0.0, 1.0, 31)
SIGMA = 0.02
RNG = np.random.default_rng(7)


def _lstsq_chi2(columns, y):
    """min over the coefficients of the columns of sum ((y - A c) / SIGMA)^2 (a linear profile: exact)."""
    A = np.column_stack(columns)
    coef = np.linalg.lstsq(A, y, rcond=None)[0]
    return float(np.sum((y - A @ coef) ** 2)) / SIGMA**2, coef


def _correlation(J, i, j):
    C = np.linalg.inv(J.T @ J)
    return float(C[i, j] / math.sqrt(C[i, i] * C[j, j]))


def _product_model_fit(y):
    """Least squares of y = a + t x + s t x^2 by Gauss-Newton from (0, 1, 1); returns (a, t, s, chi2)."""
    p = np.array([0.0, 1.0, 1.0])
    for _ in range(50):
        a, t, s = p
        r = y - (a + t * X + s * t * X**2)
        J = np.column_stack([np.ones_like(X), X + s * X**2, t * X**2])
        step = np.linalg.lstsq(J, r, rcond=None)[0]
        p = p + step
        if np.max(np.abs(step)) < 1e-13:
            break
    a, t, s = p
    return a, t, s, float(np.sum((y - (a + t * X + s * t * X**2)) ** 2)) / SIGMA**2


def test_a_member_that_acts_only_through_the_other_is_correlated_yet_identified():
    """y = a + t x + s t x^2 with t = 1, s = 1.5 (the candidate t, the accepted s): near the fit s and t trade off
    (their estimates correlate beyond COLLINEAR, so the correlation rule refuses t), but with t at neutral nothing
    of the signal is left (s acts only through t), and with s at neutral t x cannot make the x^2 part: both rises
    are thousands, far beyond their thresholds, and the likelihood-ratio form accepts the pair."""
    y = 0.2 + 1.0 * X + 1.5 * 1.0 * X**2 + SIGMA * RNG.standard_normal(X.size)
    a, t, s, chi2 = _product_model_fit(y)
    J = np.column_stack([np.ones_like(X), X + s * X**2, t * X**2]) / SIGMA
    assert abs(_correlation(J, 1, 2)) > COLLINEAR
    own_rise = float(np.sum((y - y.mean()) ** 2)) / SIGMA**2 - chi2  # t = 0: y = a, s has no effect
    other_rise = _lstsq_chi2([np.ones_like(X), X], y)[0] - chi2  # s = 0: y = a + t x
    assert own_rise > 1e3 and other_rise > 1e2
    assert identified_apart(own_rise, 1, other_rise, 1)


def test_a_look_alike_is_refused_both_ways():
    """y = a + s x + t (x + 0.02 x^2), the data made by s alone (s = 1, t = 0): the columns are nearly parallel, so
    with either at neutral the other takes its place and the rise stays within noise (< 4): not identified apart,
    whatever the correlation. And made by both (s = 1, t = 1): each rise is (estimate / marginal SE)^2, the
    marginal SE widened by the correlation (the quadratic limit), still below 4 here: refused as the correlation
    rule refuses it."""
    one, lin, near = np.ones_like(X), X, X + 0.02 * X**2
    for t_true in (0.0, 1.0):
        y = 0.2 + 1.0 * X + t_true * near + SIGMA * RNG.standard_normal(X.size)
        chi2, coef = _lstsq_chi2([one, lin, near], y)
        J = np.column_stack([one, lin, near]) / SIGMA
        C = np.linalg.inv(J.T @ J)
        assert abs(_correlation(J, 1, 2)) > COLLINEAR
        own_rise = _lstsq_chi2([one, lin], y)[0] - chi2
        other_rise = _lstsq_chi2([one, near], y)[0] - chi2
        # the quadratic limit: the profile's rise is the Wald statistic with the marginal (correlated) SE
        assert own_rise == pytest.approx(coef[2] ** 2 / C[2, 2], rel=1e-6)
        assert other_rise == pytest.approx(coef[1] ** 2 / C[1, 1], rel=1e-6)
        assert not identified_apart(own_rise, 1, other_rise, 1)


def test_identified_apart_needs_both_rises_beyond_their_thresholds():
    """Both rises against neutral_threshold (4 for one parameter, 9 for two): one short is enough to refuse; nan is
    not beyond (profile_beyond_neutral), inf is."""
    for n_own, n_other in ((1, 1), (2, 1), (1, 2), (2, 2)):
        t_own, t_other = neutral_threshold(n_own), neutral_threshold(n_other)
        assert identified_apart(t_own * 1.01, n_own, t_other * 1.01, n_other)
        assert not identified_apart(t_own * 0.99, n_own, t_other * 100, n_other)
        assert not identified_apart(t_own * 100, n_own, t_other * 0.99, n_other)
    assert identified_apart(math.inf, 2, 10.0, 1)
    assert not identified_apart(math.nan, 1, 100.0, 1) and not profile_beyond_neutral(math.nan, 1)
