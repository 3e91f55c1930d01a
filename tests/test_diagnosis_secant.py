"""The diagnosis model's secant K, D (diagnosis/effects.py, ``secant_scheme``): forward differences of the force
(and the mixed scheme: K central, D forward) against the central ones and the frozen-set tangent (eq. 17, a
second method).

* where no node changes its cavitation set over the step, the film force is affine in the journal velocity
  (the velocity enters only the squeeze term of b, eq. 3), so the forward D is the tangent D to round-off;
  the forward K differs from the tangent by O(h), the central one by O(h^2);
* across a change of the set the tangent jumps, the forward secant does not: its change over an interval
  around the change shrinks with the interval (the force is continuous), the tangent's does not.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from rotorbearing.diagnosis.effects import DiagnosisModel
from rotorbearing.rig import TABLE_1

THETA = {"a_x": -1.5e-4, "a_y": 7e-5}
C = TABLE_1.radial_clearance_m


def _model(scheme, step=0.01):
    return DiagnosisModel(TABLE_1, linearization="secant", secant_scheme=scheme, secant_step=step)


def _equilibrium(speed):
    return DiagnosisModel(TABLE_1).solve(THETA, (speed,)).r[speed]


def _tangent(model, theta, r, omega):
    """Pair K, D (frozen set, eq. 17) at r and the first bearing's cavitation set there."""
    res = model.system(theta, omega).bearing_results(r, None, linearize=True)
    return sum(x.stiffness for x in res), sum(x.damping for x in res), res[0].lcp.active_set.copy()


def _sets_over_the_step(model, theta, r, omega, h):
    """The first bearing's cavitation sets at r and at the forward secant's states with the step h (of c)."""
    system = model.system(theta, omega)
    h_r, h_v = h * C, h * C * omega
    states = [(r, (0.0, 0.0))] + [(r + h_r * e, (0.0, 0.0)) for e in np.eye(2)] + [(r, h_v * e) for e in np.eye(2)]
    return [system.bearing_results(q, np.asarray(v), linearize=False)[0].lcp.active_set.copy() for q, v in states]


def test_forward_damping_is_the_tangent_where_no_set_changes_and_stiffness_converges_at_first_order():
    speed = 5.0
    omega = 2 * math.pi * speed
    r = _equilibrium(speed)
    probe = _model("forward")
    K_t, D_t, _ = _tangent(probe, THETA, r, omega)
    steps = (0.004, 0.002, 0.001)
    for h in steps:  # the premise: one cavitation set over every step used below
        sets = _sets_over_the_step(probe, THETA, r, omega, h)
        assert all(np.array_equal(s, sets[0]) for s in sets), f"the set changes within the step {h}"
    err_forward, err_central = [], []
    for h in steps:
        K_f, D_f = _model("forward", h).secant_coefficients(THETA, r, omega)
        K_c, D_c = _model("central", h).secant_coefficients(THETA, r, omega)
        K_m, D_m = _model("mixed", h).secant_coefficients(THETA, r, omega)  # K central, D forward
        np.testing.assert_allclose(K_m, K_c, rtol=1e-9, atol=1e-9 * np.abs(K_c).max())
        np.testing.assert_allclose(D_m, D_t, rtol=1e-9, atol=1e-9 * np.abs(D_t).max())
        np.testing.assert_allclose(D_f, D_t, rtol=1e-9, atol=1e-9 * np.abs(D_t).max())
        np.testing.assert_allclose(D_c, D_t, rtol=1e-9, atol=1e-9 * np.abs(D_t).max())
        err_forward.append(np.abs(K_f - K_t).max() / np.abs(K_t).max())
        err_central.append(np.abs(K_c - K_t).max() / np.abs(K_t).max())
    for a, b in zip(err_forward, err_forward[1:]):
        assert 1.8 < a / b < 2.2, err_forward  # O(h)
    for a, b in zip(err_central, err_central[1:]):
        assert 3.6 < a / b < 4.4, err_central  # O(h^2)
    assert err_central[-1] < err_forward[-1]


def _bracket_set_change(evaluate, lo, hi, tol):
    """Bisection of a parameter interval whose ends have different cavitation sets, to width ``tol``."""
    set_lo = evaluate(lo)[2]
    assert not np.array_equal(set_lo, evaluate(hi)[2]), "no change of the set in the interval"
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if np.array_equal(evaluate(mid)[2], set_lo):
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


@pytest.mark.parametrize("scheme", ["forward", "mixed"])
@pytest.mark.parametrize("parameter", ["position", "tilt"])
def test_secant_is_continuous_across_a_change_of_the_cavitation_set(parameter, scheme):
    speed = 21.0
    omega = 2 * math.pi * speed
    r0 = _equilibrium(speed)
    model = _model(scheme)
    if parameter == "position":  # the journal moves along x: the set at r changes near -0.024 c
        def point(t):
            return THETA, r0 + np.array([t * C, 0.0])
        lo, hi, deltas = -0.03, -0.015, (1e-5, 1e-6)  # of the clearance
    else:  # the journal's tilt_x at fixed r: the set changes between 0.2 and 0.35 mrad
        def point(t):
            return {**THETA, "tilt_x": t}, r0
        lo, hi, deltas = 0.2e-3, 0.35e-3, (1e-7, 1e-8)  # rad (moves the film's ends by ~0.05-0.5 nm)

    def evaluate(t):
        theta, r = point(t)
        return _tangent(model, theta, r, omega)

    t_star = _bracket_set_change(evaluate, lo, hi, 1e-3 * deltas[-1])
    changes = []
    for delta in deltas:
        (K_a, D_a), (K_b, D_b) = (model.secant_coefficients(*point(t_star + side * delta), omega)
                                  for side in (-1, 1))
        Kt_a, Dt_a, _ = evaluate(t_star - delta)
        Kt_b, Dt_b, _ = evaluate(t_star + delta)
        jump = max(np.abs(Kt_b - Kt_a).max() / np.abs(Kt_a).max(), np.abs(Dt_b - Dt_a).max() / np.abs(Dt_a).max())
        assert jump > 5e-3  # the tangent jumps by ~2-3 % across the change
        change = max(np.abs(K_b - K_a).max() / np.abs(K_a).max(), np.abs(D_b - D_a).max() / np.abs(D_a).max())
        assert change < 1e-2 * jump
        changes.append(change)
    assert 5 < changes[0] / changes[1] < 20  # the secant's change is O(interval): continuous


def test_secant_costs_four_six_or_eight_force_solves_per_bearing_and_speed():
    speeds = (5.0, 21.0, 60.0)
    counts = {}
    for name, model in (("tangent", DiagnosisModel(TABLE_1)), ("forward", _model("forward")),
                        ("mixed", _model("mixed")), ("central", _model("central"))):
        model.solve(THETA, speeds)
        counts[name] = model.n_force_evaluations
    n_solved = 2 if not _model("forward")._model(THETA)[1] else 1  # mirror-image bearings: one solve for both
    assert counts["forward"] - counts["tangent"] == 4 * n_solved * len(speeds)
    assert counts["mixed"] - counts["tangent"] == 6 * n_solved * len(speeds)
    assert counts["central"] - counts["tangent"] == 8 * n_solved * len(speeds)
