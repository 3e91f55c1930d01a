"""The diagnosis's decision rule as pure functions, on fabricated fit summaries (no bearing solve).

Each test builds the numbers a fit would give (BIC differences, held-out chi^2, estimates and standard
errors, p-values of gap cells) and checks the decision against the rule written out independently:
the chi^2 quantiles from scipy.stats, Holm's procedure as the closed testing of Bonferroni tests
(Marcus, Peritz & Gabriel 1976; Holm 1979), the delta method's closed form for amplitude and phase.
"""
from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import scipy.stats

from rotorbearing import effects as registry
from rotorbearing.diagnosis.selection import (BIC_THRESHOLD, CONFOUND_BIC, NEUTRAL_SE, Comparison, are_confounded,
                                              backward_step, best_addition, beyond_neutral, complex_beyond_neutral,
                                              held_out_threshold, pays, verdict_status)

V, G, T = "viscosity_change", "groove_pressure", "angular_misalignment"


def _comparison(effect, *, n_obs, chi2_without, chi2_with, p_added, held_out_without, held_out_with, estimate, se,
                neutral):
    """A Comparison from fabricated fits of S and S + E (BIC = chi^2 + p ln n, as fit.FitResult.bic)."""
    d_bic = (chi2_with + p_added * math.log(n_obs)) - chi2_without
    return Comparison(effect=effect, delta_bic=d_bic, held_out_gain=held_out_without - held_out_with, p_added=p_added,
                      parameters_beyond_neutral=beyond_neutral(estimate, se, neutral))


def test_lower_bic_but_no_held_out_gain_is_rejected():
    """A candidate that lowers chi^2 by 30 with one parameter over 100 observations (dBIC = -30 + ln 100 =
    -25.4) but predicts the other fold only 5 better: the held-out gain is below the chi^2(1) 99 % quantile
    (6.63, scipy), so it does not pay, however good its BIC."""
    c = _comparison(V, n_obs=100, chi2_without=130.0, chi2_with=100.0, p_added=1, held_out_without=140.0,
                    held_out_with=135.0, estimate={"factor": 1.2}, se={"factor": 0.01}, neutral={"factor": 1.0})
    assert c.delta_bic == pytest.approx(-30 + math.log(100))
    assert c.delta_bic < -BIC_THRESHOLD
    assert held_out_threshold(1) == pytest.approx(scipy.stats.chi2.ppf(0.99, 1))
    ok, why = pays(c)
    assert not ok and "held-out gain 5.0" in why and "dBIC" not in why
    assert best_addition([c], (), {frozenset()}) == []
    # with a held-out gain above the quantile the same candidate pays and is the one added
    c2 = _comparison(V, n_obs=100, chi2_without=130.0, chi2_with=100.0, p_added=1, held_out_without=140.0,
                     held_out_with=132.0, estimate={"factor": 1.2}, se={"factor": 0.01}, neutral={"factor": 1.0})
    assert pays(c2) == (True, "")
    assert [x.effect for x in best_addition([c, c2], (), {frozenset()})] == [V]


def test_forward_step_takes_the_lowest_bic_and_skips_visited_sets():
    good = dict(held_out_gain=40.0, p_added=1, parameters_beyond_neutral=True)
    a, b, c = (Comparison(effect=e, delta_bic=d, **good) for e, d in ((V, -50.0), (G, -80.0), (T, -65.0)))
    assert [x.effect for x in best_addition([a, b, c], (), {frozenset()})] == [G, T, V]
    # G on top of T was the set the selection left: it is never visited twice
    assert [x.effect for x in best_addition([a, b], (T,), {frozenset(), frozenset((T,)), frozenset((T, G))})] == [V]


def test_within_two_se_of_neutral_is_dropped_by_backward_elimination():
    """Issue 13's case as fabricated fits: after groove pressure and tilt were added, viscosity's factor is
    1.01 +- 0.02 (half a standard error from neutral) and removing it costs chi^2 0.5, so the backward step
    drops it; the groove pressure (0.4 bar +- 0.01 bar, removing it costs 400) and the tilt stay."""
    n = 120
    full = dict(factor=1.01, pressure=4e4, tilt_x=1.2e-3, tilt_y=-0.3e-3)
    se = dict(factor=0.02, pressure=1e3, tilt_x=1e-4, tilt_y=1e-4)
    neutral = {V: {"factor": 1.0}, G: {"pressure": 0.0}, T: {"tilt_x": 0.0, "tilt_y": 0.0}}
    chi2_full, chi2_without = 118.0, {V: 118.5, G: 518.0, T: 300.0}
    ho_full, ho_without = 125.0, {V: 125.2, G: 530.0, T: 320.0}
    p = {V: 1, G: 1, T: 2}
    tests = [_comparison(e, n_obs=n, chi2_without=chi2_without[e], chi2_with=chi2_full, p_added=p[e],
                         held_out_without=ho_without[e], held_out_with=ho_full, estimate=full, se=se,
                         neutral=neutral[e]) for e in (V, G, T)]
    assert [t.parameters_beyond_neutral for t in tests] == [False, True, True]
    assert [pays(t)[0] for t in tests] == [False, True, True]
    current = (V, G, T)
    visited = {frozenset(), frozenset((V,)), frozenset((V, G)), frozenset(current)}
    dropped, why = backward_step(tests, current, visited)
    assert dropped == V and f"within {NEUTRAL_SE:g} SE of neutral" in why
    # the same drop is refused when the set left would be one visited before
    assert backward_step(tests, current, visited | {frozenset((G, T))})[0] is None
    # nothing to drop when every effect pays
    assert backward_step(tests[1:], current, visited) == (None, "every accepted effect still pays")


def test_beyond_neutral_is_the_two_standard_error_rule():
    assert beyond_neutral({"f": 1.041}, {"f": 0.02}, {"f": 1.0})
    assert not beyond_neutral({"f": 1.039}, {"f": 0.02}, {"f": 1.0})
    # one of two parameters beyond is enough; a zero standard error makes any departure beyond
    assert beyond_neutral({"x": 0.0, "y": 3e-4}, {"x": 1e-4, "y": 1e-4}, {"x": 0.0, "y": 0.0})
    assert beyond_neutral({"x": 1e-12}, {"x": 0.0}, {"x": 0.0})
    assert not beyond_neutral({"x": 0.0}, {"x": 0.0}, {"x": 0.0})


def test_complex_amplitude_rule_is_the_wald_statistic():
    """v^T C^-1 v against (k + 1)^2 = 9: an isotropic unit covariance gives the circle |v| = 3; a correlated
    covariance is checked against the statistic computed by hand for a 2 x 2 matrix."""
    assert complex_beyond_neutral([2.9, 0.5], np.eye(2)) == (2.9**2 + 0.25 > 9)
    assert complex_beyond_neutral([3.0, 0.2], np.eye(2))
    C = np.array([[4.0, 1.5], [1.5, 1.0]])
    v = np.array([4.0, -1.0])
    det = C[0, 0] * C[1, 1] - C[0, 1] ** 2
    wald = (C[1, 1] * v[0] ** 2 - 2 * C[0, 1] * v[0] * v[1] + C[0, 0] * v[1] ** 2) / det
    assert complex_beyond_neutral(v, C) == bool(wald > 9) and wald > 9
    assert not complex_beyond_neutral(v / 2, C)
    assert complex_beyond_neutral([1e-9, 0.0], np.zeros((2, 2)))  # singular: not constrained, counts as beyond


def test_confounding_by_bic_difference_or_parallel_predictions():
    assert are_confounded(CONFOUND_BIC - 0.1, 0.0)
    assert not are_confounded(CONFOUND_BIC + 0.1, 0.5)
    assert are_confounded(50.0, -0.95)


def _holm_by_closed_testing(p, alpha):
    """Holm as the closed test of Bonferroni tests: H_i is rejected iff every intersection hypothesis H_S
    with i in S is rejected by Bonferroni, min_{j in S} p_j <= alpha / |S|. Exponential; for small m."""
    m = len(p)
    out = []
    for i in range(m):
        others = [j for j in range(m) if j != i]
        out.append(all(min(p[j] for j in (i, *rest)) <= alpha / (1 + len(rest))
                       for r in range(m) for rest in itertools.combinations(others, r)))
    return out


def test_holm_step_down_equals_the_closed_bonferroni_test():
    """The step-down shortcut (gap.holm_step_down) against the closed testing principle, on p-values from
    chi^2 cell statistics (scipy.stats.chi2.sf), at several alphas and with ties."""
    from rotorbearing.diagnosis.gap import holm_step_down

    rng = np.random.default_rng(7)
    for trial in range(40):
        m = int(rng.integers(1, 7))
        n_obs = rng.integers(1, 12, size=m)
        chi2 = rng.chisquare(n_obs) * rng.choice([1.0, 3.0, 6.0], size=m)
        p = list(scipy.stats.chi2.sf(chi2, n_obs))
        if trial % 5 == 0 and m > 1:
            p[1] = p[0]
        for alpha in (0.01, 0.05):
            assert holm_step_down(p, alpha)[0] == _holm_by_closed_testing(p, alpha), (p, alpha)
    # the textbook example (Holm 1979 style): 0.01, 0.04, 0.03, 0.005 at alpha 0.05 -> thresholds 0.0125,
    # 0.0167, 0.025, 0.05 for the sorted 0.005, 0.01, 0.03, 0.04: the first two rejected, then it stops
    assert holm_step_down([0.01, 0.04, 0.03, 0.005], 0.05)[0] == [True, False, False, True]


def test_never_explained_with_a_significant_cell():
    for accepted in ([], [V], [V, G]):
        assert verdict_status(accepted, True, True) == "unexplained"
        assert verdict_status(accepted, False, True) == "unexplained"


def test_amplitude_and_phase_intervals_are_the_delta_method():
    """The 3X force's 95 % half-widths from the registry's generic conversion (decide._linear_ci95, central
    differences of from_linear) against the closed form of the delta method for |z| and arg z."""
    from rotorbearing.diagnosis.decide import _linear_ci95

    entry = registry.get("third_harmonic_excitation")
    names = ["u_re", "u_im", *entry.linear_names]
    lin = dict(u_re=1e-5, u_im=0.0, ff_re=0.4, ff_im=-0.3, fb_re=-3.5, fb_im=0.02)
    rng = np.random.default_rng(3)
    L = rng.normal(size=(6, 6)) * 0.05
    cov = L @ L.T + np.eye(6) * 1e-3
    ci, identified = _linear_ci95(entry, lin, names, cov)
    assert all(identified.values()) and set(identified) == set(ci)  # a positive definite covariance
    for stem, amp, ph in (("ff", "forward_amplitude_N", "forward_phase_rad"),
                          ("fb", "backward_amplitude_N", "backward_phase_rad")):
        i, j = names.index(f"{stem}_re"), names.index(f"{stem}_im")
        re, im = lin[f"{stem}_re"], lin[f"{stem}_im"]
        vr, vi, cv = cov[i, i], cov[j, j], cov[i, j]
        a2 = re * re + im * im
        var_a = (re * re * vr + im * im * vi + 2 * re * im * cv) / a2
        var_p = (im * im * vr + re * re * vi - 2 * re * im * cv) / a2**2
        assert ci[amp] == pytest.approx(1.96 * math.sqrt(var_a), rel=1e-5)
        assert ci[ph] == pytest.approx(min(math.pi, 1.96 * math.sqrt(var_p)), rel=1e-5)


def test_candidates_are_read_from_the_registry_at_call_time():
    """An effect registered after import is a candidate; one that acts on the orbit only is left out of a
    folder without an orbit."""
    from rotorbearing.diagnosis.decide import candidate_names

    toy = registry.Effect(name="toy_orbit_force", parameters=(registry.Parameter("amplitude_N", "N", 0.0),),
                          observables=("orbit_1x",), description="a test effect")
    assert "toy_orbit_force" not in candidate_names()
    with registry.registered(toy):
        assert candidate_names()[-1] == "toy_orbit_force"
        assert "toy_orbit_force" not in candidate_names(has_orbit=False)
    assert "third_harmonic_excitation" not in candidate_names(has_orbit=False)
    assert candidate_names((V, G)) == [V, G]
