"""The fits' robust finite-difference columns (diagnosis/jacobian.py) against independent checks: the analytic
derivative of a smooth function, the mean slope of a rough one (a line plus dense kinks, as the coarse
model's secant K near the bearing centre), and the subgradient mean at a genuine kink."""
from __future__ import annotations

import numpy as np
import pytest

from rotorbearing.diagnosis.jacobian import MAX_GROWTHS, ROUGH, STEP_GROWTH, robust_column, roughness

#: kink spacing of the rough test function, and the fits' misalignment step it is compared with (the coarse
#: model near the centre: kinks 0.05-1 um apart against a 0.4 um step, docs/diagnosis.md)
KINK_SPACING = 0.1
STEP = 0.4


def _triangle(t):
    """Unit-amplitude triangle wave of period 1 (piecewise linear, a kink every half period)."""
    return 2.0 * np.abs(t - np.floor(t + 0.5))


def _rough(x):
    """Three observations: a line of slope (2, -1, 0.5) plus kinks of slope +-8 every KINK_SPACING / 2 (the
    kink pattern shifted per observation): piecewise linear, mean slope (2, -1, 0.5) at scales >> spacing."""
    slopes = np.array([2.0, -1.0, 0.5])
    shifts = np.array([0.0, 0.31, 0.77])
    return slopes * x[0] + 0.4 * KINK_SPACING * _triangle(x[0] / KINK_SPACING + shifts)


def test_smooth_function_central_difference_at_the_given_step():
    """A smooth function: no growth, and the column is the central difference (error O(h^2) against the
    analytic derivative, far below the one-sided O(h))."""
    def f(x):
        return np.array([np.sin(x[0]), np.exp(0.5 * x[0]), x[0] ** 3])

    x, h = np.array([0.3]), 1e-2
    col = robust_column(f, x, 0, f(x), h)
    exact = np.array([np.cos(0.3), 0.5 * np.exp(0.15), 3 * 0.09])
    assert col.step == h and col.evaluations == 2 and col.roughness < ROUGH
    assert np.max(np.abs(col.values - exact)) < 1.5 * h**2  # the central error h^2 f''' / 6, at most h^2 here
    one_sided = (f(x + h) - f(x)) / h
    assert np.max(np.abs(one_sided - exact)) > 10 * np.max(np.abs(col.values - exact))


def test_rough_function_the_step_grows_to_the_slope():
    """Dense kinks: at the fits' step the forward and backward halves disagree (a one-sided column is off by
    tens of % at many points), the rule grows the step, and its column agrees with a central difference of
    a much larger step and with the mean slope of the function."""
    mean_slope = np.array([2.0, -1.0, 0.5])
    one_sided_err, robust_err = [], []
    h = 0.3 * KINK_SPACING  # below the spacing of the kinks (KINK_SPACING / 2)
    for x0 in np.linspace(-1.0, 1.0, 37):
        x = np.array([x0])
        z0 = _rough(x)
        col = robust_column(_rough, x, 0, z0, h)
        big = 40 * KINK_SPACING
        wide = (_rough(x + big) - _rough(x - big)) / (2 * big)
        forward = (_rough(x + h) - z0) / h
        one_sided_err.append(np.linalg.norm(forward - mean_slope) / np.linalg.norm(mean_slope))
        robust_err.append(np.linalg.norm(col.values - mean_slope) / np.linalg.norm(mean_slope))
        assert np.linalg.norm(col.values - wide) < 0.15 * np.linalg.norm(wide), x0
        assert col.step <= h * STEP_GROWTH**MAX_GROWTHS
    assert np.median(one_sided_err) > 0.3  # the one-sided column is the slope of a kink's side
    assert max(robust_err) < 0.15


def test_genuine_kink_gives_the_mean_of_both_slopes_from_either_side():
    """|x| scaled per observation at its kink: no step makes the sides agree; the column is the mean of the
    one-sided slopes (0 here, a subgradient), whichever side of the kink the point lies on by round-off."""
    def f(x):
        return np.array([3.0, -2.0]) * abs(x[0]) + np.array([1.0, 1.0]) * x[0]

    for x0 in (0.0, 1e-15, -1e-15):
        x = np.array([x0])
        col = robust_column(f, x, 0, f(x), 0.1)
        assert col.roughness > ROUGH
        np.testing.assert_allclose(col.values, [1.0, 1.0], atol=1e-12)


def test_bounds_and_missing_solutions_give_one_sided_columns():
    def f(x):
        return np.array([x[0] ** 2])

    x = np.array([1.0])
    at_bound = robust_column(f, x, 0, f(x), 0.01, lo=np.array([-5.0]), hi=np.array([1.0]))
    assert at_bound.values[0] == pytest.approx((1.0 - 0.99**2) / 0.01) and np.isnan(at_bound.roughness)
    no_forward = robust_column(lambda xp: None if xp[0] > 1 else f(xp), x, 0, f(x), 0.01)
    assert no_forward.values[0] == pytest.approx((1.0 - 0.99**2) / 0.01)
    assert robust_column(lambda xp: None, x, 0, f(x), 0.01) is None


def test_roughness_and_bad_steps():
    assert roughness([1.0, 2.0], [1.0, 2.0]) == 0.0
    assert roughness([1.0], [-1.0]) == 1.0
    with pytest.raises(ValueError, match="step of parameter 0 must be positive"):
        robust_column(lambda x: x, np.array([0.0]), 0, np.array([0.0]), 0.0)


def test_flat_direction_gives_a_zero_column_not_round_off_over_the_step():
    """A parameter the residuals do not depend on (round-off only, as a groove pressure where the film is full
    everywhere): the column is exactly zero, not noise / step (which least_squares would follow with a huge
    step); where the slope starts beyond the step, the grown step finds it."""
    rng = np.random.default_rng(3)

    def flat(x):
        return np.array([1.0, 2.0, 3.0]) + 1e-9 * rng.standard_normal(3)

    col = robust_column(flat, np.array([5.0]), 0, flat(np.array([5.0])), 0.1)
    assert not np.any(col.values) and col.roughness == 0.0

    def ramp(x):  # zero within 0.2 of the point, then slope 1 (a dead zone wider than the step)
        return np.array([max(abs(x[0]) - 0.2, 0.0) * np.sign(x[0])])

    col = robust_column(ramp, np.array([0.0]), 0, ramp(np.array([0.0])), 0.1)
    assert col.step > 0.2 and col.values[0] > 0.3
