"""The size test's likelihood-ratio form and the profile-likelihood intervals (diagnosis/profile.py,
selection.profile_beyond_neutral) on toy least-squares models whose profiles are known in closed form: a
saturating parameter (y = a + min(p, 1) x: any p >= 1 fits alike, a plateau), a linear one (y = a + p x: the
quadratic case, where the profile and the Wald answers coincide) and a cubic one (y = a + p^3 x: a bounded but
skewed profile). The nuisance a is refitted at every p (the profile), as the diagnosis refits the misalignment.
No bearing solve."""
import math

import numpy as np
import pytest

from rotorbearing.diagnosis.profile import CHI2_95, QUADRATIC_RTOL, ROOT_RTOL, parameter_words, profile_interval
from rotorbearing.diagnosis.selection import (NEUTRAL_SE, beyond_neutral, complex_beyond_neutral, neutral_threshold,
                                              profile_beyond_neutral)

X = np.linspace(0.0, 1.0, 21)
SXX = float(np.sum((X - X.mean()) ** 2))


def _profile_chi2(g, y, sigma):
    """min over a of sum ((y - a - g x) / sigma)^2 for the model's slope g (closed form: a = mean(y - g x))."""
    r = y - g * X
    return float(np.sum((r - r.mean()) ** 2)) / sigma**2


def _wald_se(slope, p_hat, sigma, h=1e-6):
    """Wald SE of p from (J^T J)^-1 of the two-parameter model (a, p) at p_hat, J by central differences (as the
    diagnosis's: the inverse of the Fisher information at the fit); inf where the p column vanishes."""
    dp = (slope(p_hat + h) - slope(p_hat - h)) / (2 * h)
    J = np.column_stack([np.ones_like(X), dp * X]) / sigma
    info = J.T @ J
    if abs(np.linalg.det(info)) < 1e-12 * np.trace(info) ** 2:
        return math.inf
    return float(math.sqrt(np.linalg.inv(info)[1, 1]))


def _saturating(p):
    return min(p, 1.0)


def test_plateau_refused_by_wald_accepted_by_the_likelihood_ratio():
    """y = 0.3 + x (truth p = 2, on the plateau p >= 1), sigma 0.05: at the fit p = 2 the Wald SE is unbounded, so
    the Wald rule calls p within 2 SE of neutral (0); the profile at p = 0 rises by Sxx / sigma^2 (closed form),
    far above 4: the likelihood-ratio rule calls it beyond."""
    sigma, p_hat = 0.05, 2.0
    y = 0.3 + X
    se = _wald_se(_saturating, p_hat, sigma)
    assert math.isinf(se)
    assert not beyond_neutral({"p": p_hat}, {"p": se}, {"p": 0.0})
    rise0 = _profile_chi2(_saturating(0.0), y, sigma) - _profile_chi2(_saturating(p_hat), y, sigma)
    assert rise0 == pytest.approx(SXX / sigma**2, rel=1e-12)
    assert profile_beyond_neutral(rise0, 1)


def test_plateau_interval_is_one_sided_and_holds_the_truth():
    """The same toy: below p = 1 the profile rises as (1 - p)^2 Sxx / sigma^2, so the 95 % interval is
    p >= 1 - sqrt(3.84 sigma^2 / Sxx), open above (up to the bound 10); the truth p = 2 lies inside it."""
    sigma, p_hat = 0.05, 2.0
    y = 0.3 + X
    chi2_min = _profile_chi2(1.0, y, sigma)

    def rise(p):
        return _profile_chi2(_saturating(p), y, sigma) - chi2_min

    iv = profile_interval(rise, p_hat, 1.96 * _wald_se(_saturating, p_hat, sigma), 0.0, 10.0)
    exact = 1.0 - math.sqrt(CHI2_95 * sigma**2 / SXX)
    assert iv.sided == "lower bound" and iv.upper is None and iv.method == "profile likelihood"
    # the root search stops at a rise within ROOT_RTOL of 3.84: sqrt(rise) within ~ROOT_RTOL / 2 of 1.96
    assert abs(iv.lower - exact) <= 0.6 * ROOT_RTOL * (1.0 - exact)
    assert iv.lower <= 2.0
    assert iv.to_json() == dict(lower=iv.lower, upper=None, method="profile likelihood", sided="lower bound")
    words = parameter_words(dict(parameters={"p": p_hat}, parameters_ci95={"p": math.inf},
                                 parameters_interval95={"p": iv.to_json()}), "p")
    assert words.startswith(f"p >= {iv.lower:.4g} (95 %, profile likelihood")


@pytest.mark.parametrize("p_true_in_se", [0.5, 1.9, 2.1, 4.0])
def test_quadratic_case_rule_and_interval_are_walds(p_true_in_se):
    """y = a + p x with noise: the profile's rise is ((p - p_hat) / SE)^2 exactly, so the likelihood-ratio rule
    decides as the Wald one and the interval is the Wald interval p_hat +- 1.96 SE (both sides within
    QUADRATIC_RTOL: kept as Wald's, 2 profile points)."""
    sigma = 0.05
    se_true = sigma / math.sqrt(SXX)
    rng = np.random.default_rng(7)
    y = 0.3 + p_true_in_se * se_true * X + sigma * rng.standard_normal(X.size)
    p_hat = float(np.polyfit(X, y, 1)[0])
    se = _wald_se(lambda p: p, p_hat, sigma)
    assert se == pytest.approx(se_true, rel=1e-6)
    chi2_min = _profile_chi2(p_hat, y, sigma)

    def rise(p):
        return _profile_chi2(p, y, sigma) - chi2_min

    assert rise(0.0) == pytest.approx((p_hat / se) ** 2, rel=1e-9)
    assert profile_beyond_neutral(rise(0.0), 1) == beyond_neutral({"p": p_hat}, {"p": se}, {"p": 0.0})
    iv = profile_interval(rise, p_hat, 1.96 * se, p_hat - 100 * se, p_hat + 100 * se)
    assert iv.method == "Wald" and len(iv.points) == 2
    assert (iv.lower, iv.upper) == pytest.approx((p_hat - 1.96 * se, p_hat + 1.96 * se), rel=1e-12)


def test_skewed_profile_gets_its_own_end_points():
    """y = a + p^3 x, truth p = 0.5, sigma 0.2: the profile rises as (p^3 - p_hat^3)^2 Sxx / sigma^2, so the
    95 % end points are cbrt(p_hat^3 -+ 1.96 sigma / sqrt(Sxx)), far from the Wald interval (the SE from
    the slope 3 p_hat^2 at the fit); the interval is the profile's, two-sided, within the root search's
    tolerance."""
    sigma, p_true = 0.2, 0.5
    rng = np.random.default_rng(3)
    y = 0.3 + p_true**3 * X + sigma * rng.standard_normal(X.size)
    g_hat = float(np.polyfit(X, y, 1)[0])
    p_hat = float(np.cbrt(g_hat))
    chi2_min = _profile_chi2(g_hat, y, sigma)

    def rise(p):
        return _profile_chi2(p**3, y, sigma) - chi2_min

    se = _wald_se(lambda p: p**3, p_hat, sigma)
    iv = profile_interval(rise, p_hat, 1.96 * se, -3.0, 3.0)
    half = 1.96 * sigma / math.sqrt(SXX)
    exact = (float(np.cbrt(g_hat - half)), float(np.cbrt(g_hat + half)))
    assert iv.method == "profile likelihood" and iv.sided == "two-sided"
    for end, want in zip((iv.lower, iv.upper), exact):
        assert abs(rise(end) - CHI2_95) <= ROOT_RTOL * CHI2_95 * 1.0001
        assert end == pytest.approx(want, abs=0.05 * (exact[1] - exact[0]))
    assert abs(p_hat - (exact[0] + exact[1]) / 2) > 0.2 * (exact[1] - exact[0])  # skewed: Wald's would be wrong


def test_rule_thresholds_and_bad_input():
    """k^2 = 4 for one parameter (the Wald rule's 2 SE squared), (k + 1)^2 = 9 for two (complex_beyond_neutral's);
    an infinite rise (no equilibrium at neutral) is beyond; an effect with 3 nonlinear parameters, and an estimate
    outside its bounds, are errors naming the values."""
    assert neutral_threshold(1) == NEUTRAL_SE**2 == 4.0 and neutral_threshold(2) == 9.0
    assert not profile_beyond_neutral(3.99, 1) and profile_beyond_neutral(4.01, 1)
    assert not profile_beyond_neutral(8.99, 2) and profile_beyond_neutral(9.01, 2)
    assert profile_beyond_neutral(math.inf, 2) and not profile_beyond_neutral(math.nan, 1)
    assert QUADRATIC_RTOL < 1
    with pytest.raises(ValueError, match="3 nonlinear parameters"):
        profile_beyond_neutral(100.0, 3)
    with pytest.raises(ValueError, match=r"estimate 5.0 must lie inside finite bounds \[0.0, 1.0\]"):
        profile_interval(lambda x: x, 5.0, 1.0, 0.0, 1.0)


@pytest.mark.parametrize("scale", [0.6, 1.0, 1.6])
def test_two_parameter_quadratic_rule_is_complex_beyond_neutrals(scale):
    """y = a + p1 x + p2 x^2 (a linear model: quadratic chi^2), the pair (p1, p2) with neutral (0, 0), strongly
    correlated: the joint profile's rise at neutral (a refitted) is the Wald statistic v^T C^-1 v, so the
    two-parameter rule decides as complex_beyond_neutral (the same threshold 9) at departures around it."""
    sigma = 0.05
    A = np.column_stack([np.ones_like(X), X, X**2]) / sigma
    C = np.linalg.inv(A.T @ A)[1:, 1:]
    rng = np.random.default_rng(11)
    direction = np.array([1.0, -0.4])
    v_true = scale * 3.0 * direction / math.sqrt(direction @ np.linalg.solve(C, direction))
    y = 0.3 + v_true[0] * X + v_true[1] * X**2 + 0.2 * sigma * rng.standard_normal(X.size)
    coef = np.linalg.lstsq(A, y / sigma, rcond=None)[0]
    chi2_min = float(np.sum((y / sigma - A @ coef) ** 2))
    chi2_neutral = float(np.sum((y - np.mean(y)) ** 2)) / sigma**2  # p1 = p2 = 0, a refitted
    rise = chi2_neutral - chi2_min
    wald = float(coef[1:] @ np.linalg.solve(C, coef[1:]))
    assert rise == pytest.approx(wald, rel=1e-9)
    assert profile_beyond_neutral(rise, 2) == complex_beyond_neutral(coef[1:], C)


def test_real_groove_plateau_named_with_a_one_sided_interval(tmp_path):
    """The bearing model's own plateau: a 1.2 bar groove pressure (equilibria and coefficients, 6 speeds, data on
    24 x 4; fits on 16 x 3 with a 24 x 4 correction) fills the film at every speed, so every larger pressure
    fits alike. Fitted from 3 bar, the pressure ends on the plateau with an unbounded Wald SE: the Wald rule
    calls it within 2 SE of neutral, the likelihood-ratio rule (its profile at zero rises by > 10^4) beyond;
    its interval is one-sided, "pressure >= X", X below the truth, the profile's rise at X 3.84 (within the
    root search's tolerance), and the fitted film is full at every speed (the premise: a cavitated node would
    make the pressure act). A few CPU seconds."""
    from test_diagnosis_search import _small_real_baseline

    from rotorbearing.diagnosis.decide import _parameter_intervals, _parameters_with_ci, _profile_chi2, _profile_rise
    from rotorbearing.diagnosis.search import corrected_fit
    from rotorbearing.models import build_model, equilibrium

    truth_Pa, g = 1.2e5, ("groove_pressure",)
    problem, base = _small_real_baseline(tmp_path, {g[0]: {"pressure_Pa": truth_Pa}}, (-0.15e-3, 0.07e-3), seed=21)
    f = problem.fit(g, {**base.theta, "pressure": 3e5}, max_iter=15, covariance=False)
    f = corrected_fit(problem, g, f, max_iter=10, covariance=True, profile_first=True)
    assert f.chi2 < base.chi2 / 100
    se = f.stderr()["pressure"]
    assert not beyond_neutral(f.theta, {"pressure": se}, {"pressure": 0.0})
    rise = _profile_rise(problem, f, g[0], base.theta)
    assert rise > 1e4 and profile_beyond_neutral(rise, 1)

    model = build_model(problem.rig, "laval", (f.theta["a_x"], f.theta["a_y"]), {g[0]: {"pressure_Pa": f.theta["pressure"]}},
                        (16, 3))
    for speed in problem.obs.eq_speeds:
        eq = equilibrium(model.system(2 * math.pi * speed))
        assert all(res.lcp.active_set.all() for res in eq.bearing_results), speed

    _, ci, _ = _parameters_with_ci(g[0], f)
    iv = _parameter_intervals(problem, f, g[0], ci)["pressure_Pa"]
    assert iv["sided"] == "lower bound" and iv["method"] == "profile likelihood", iv
    assert iv["lower"] < truth_Pa
    p = problem.with_corrections(f.corrections)
    rise_at_lower = _profile_chi2(p, f.effects, [{**f.theta, "pressure": iv["lower"]}], ("pressure",)) - f.chi2
    assert abs(rise_at_lower - CHI2_95) <= ROOT_RTOL * CHI2_95 * 1.01
