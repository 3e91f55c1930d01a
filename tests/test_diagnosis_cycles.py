"""diagnosis/cycles.py: correction cycles with an acceptance test, on a closed-form coarse/fine pair.

Data y = 0, fine model F(x) = b x, coarse model C(x) = a x, objective chi^2(x) = F(x)^2. The additive
(zeroth-order) correction c_k = F(x_k) - C(x_k) makes the corrected refit x_{k+1} = x_k - F(x_k) / a =
(1 - b / a) x_k exactly: it cycles between x0 and -x0 at b = 2 a and diverges (factor 1 - b/a < -1) for b > 2 a.
"""
from __future__ import annotations

import math

import pytest

from rotorbearing.diagnosis.cycles import managed_cycles


def toy(a, b):
    """(refresh, refit, calls) of the pair C = a x, F = b x against y = 0; ``refresh`` counts its calls."""
    calls = []

    def refresh(x):
        calls.append(x)
        return b * x - a * x, (b * x) ** 2  # the correction at x and the fine chi^2 there

    def refit(x, correction, t=1.0):
        # argmin (a x + correction)^2, the corrected model's optimum, within t times the trust radius |x* - x|
        # (the nearest point of the interval to x*: on the segment towards it)
        return x + t * (-correction / a - x)

    return refresh, refit, calls


def plain_cycles(a, b, x0, n):
    """The iteration without the acceptance test: every refit taken."""
    refresh, refit, _ = toy(a, b)
    x = x0
    for _ in range(n):
        x = refit(x, refresh(x)[0])
    return x


@pytest.mark.parametrize("b, behaviour", [(2.0, "cycles"), (3.0, "diverges")])
def test_plain_correction_cycles_fail_where_the_coarse_slope_is_too_small(b, behaviour):
    """The closed form: x_n = (1 - b / a)^n x0."""
    x0 = 1.0
    for n in (1, 2, 5, 6):
        assert plain_cycles(1.0, b, x0, n) == pytest.approx((1 - b) ** n * x0, rel=1e-12)
    if behaviour == "cycles":
        assert plain_cycles(1.0, b, x0, 6) == pytest.approx(x0)  # back where it started, chi^2 never lower
    else:
        assert abs(plain_cycles(1.0, b, x0, 6)) == pytest.approx(2.0**6)


def test_acceptance_rule_converges_where_the_plain_cycles_cycle():
    """b = 2 a: the full step lands on -x0, whose fine chi^2 equals x0's (not below): rejected; the refit within
    half the trust radius lands on the fine optimum x = 0 exactly and is accepted; the next refit does not move
    (settled)."""
    refresh, refit, calls = toy(1.0, 2.0)
    out = managed_cycles(1.0, refresh, refit, cycles=3, settled=lambda x, y: abs(y - x) < 1e-12)
    assert out.x == 0.0 and out.value == 0.0
    assert out.values == [4.0, 0.0] and out.rejected == 1
    assert calls == [1.0, -1.0, 0.0]  # start, rejected full step, accepted half step; no refresh after settling
    assert out.stopped == "settled"


def test_acceptance_rule_decreases_the_fine_chi2_where_the_plain_cycles_diverge():
    """b = 3 a: a full step doubles |F| (factor -2), a step within half the radius halves it (1 - 3/2 = -1/2): every cycle is one
    rejected and one accepted trial, so after n cycles x = (-1/2)^n x0 and chi^2 falls by 4 per cycle, where
    the plain cycles end at (-2)^n x0."""
    refresh, refit, _ = toy(1.0, 3.0)
    out = managed_cycles(1.0, refresh, refit, cycles=4)
    assert out.x == pytest.approx((-0.5) ** 4)
    assert out.values == pytest.approx([9.0 * 0.25 ** k for k in range(5)])
    assert all(v1 < v0 for v0, v1 in zip(out.values, out.values[1:]))
    assert out.rejected == 4 and out.refreshes == 1 + 8 and out.stopped == "budget"
    assert abs(plain_cycles(1.0, 3.0, 1.0, 4)) == pytest.approx(16.0)


def test_acceptance_rule_keeps_the_start_when_no_trial_gains():
    """b = 8 a: full step factor -7, half -3, quarter -1 (chi^2 equal: not below): with two shrinks no trial
    gains, the cycles stop at the start with the start's correction; with a known start no refresh is made
    there."""
    refresh, refit, calls = toy(1.0, 8.0)
    start = refresh(1.0)
    calls.clear()
    out = managed_cycles(1.0, refresh, refit, cycles=3, start=start, max_shrinks=2)
    assert out.x == 1.0 and out.model == start[0] and out.value == 64.0
    assert calls == [-7.0, -3.0, -1.0] and out.stopped == "no gain" and out.cycles == 1


def test_infinite_trial_is_rejected_and_bad_options_are_refused():
    """A trial without a fine solution (value inf) is rejected like a worse one; cycles and shrink are checked."""
    refresh, refit, _ = toy(1.0, 2.0)

    def broken_far(x):
        return (None, math.inf) if abs(x) > 0.9 and x < 0 else refresh(x)

    out = managed_cycles(1.0, broken_far, refit, cycles=1)
    assert out.x == 0.0 and out.rejected == 1
    with pytest.raises(ValueError, match="cycles"):
        managed_cycles(1.0, refresh, refit, cycles=-1)
    with pytest.raises(ValueError, match="shrink"):
        managed_cycles(1.0, refresh, refit, cycles=1, shrink=1.0)


def first_order_toy(a, b):
    """(refresh, refit) of the same pair with first-order corrections: at x_k the value correction
    c_k = F(x_k) - C(x_k) and the slope correction g = F'(x_k) - C'(x_k), by finite differences of one step
    ``h`` (one more fine and coarse evaluation, as Problem.first_order_corrections); the corrected model is
    C(x) + c_k + g (x - x_k)."""
    h = 1e-3

    def refresh(x):
        c = b * x - a * x
        g = ((b * (x + h) - a * (x + h)) - c) / h
        return (x, c, g), (b * x) ** 2

    def refit(x, model, t=1.0):
        xk, c, g = model
        # argmin (a x + c + g (x - xk))^2: the corrected model's zero, within t times the radius
        target = (g * xk - c) / (a + g)
        return x + t * (target - x)

    return refresh, refit


@pytest.mark.parametrize("b", [0.5, 1.0, 2.0, 3.0, 8.0])
def test_first_order_corrections_reach_the_fine_optimum_in_one_refit(b):
    """First-order consistency (Alexandrov et al. 1998): the corrected model C + c_k + g (x - x_k) equals F in
    value and slope at x_k, and here (both linear) everywhere, so one refit lands on the fine optimum x* = 0
    whatever b / a -- where the zeroth-order cycles give x_1 = (1 - b/a) x0 (and diverge for b > 2 a). The next
    refit does not move (settled); no trial is rejected."""
    refresh, refit = first_order_toy(1.0, b)
    out = managed_cycles(1.0, refresh, refit, cycles=3, settled=lambda x, y: abs(y - x) < 1e-9)
    assert out.x == pytest.approx(0.0, abs=1e-9) and out.value == pytest.approx(0.0, abs=1e-15)
    assert out.rejected == 0 and out.stopped == "settled" and out.refreshes == 2
    assert plain_cycles(1.0, b, 1.0, 1) == pytest.approx(1.0 - b)  # the zeroth-order refit, for contrast
