"""Warm starts of the diagnosis model (diagnosis/effects.py): per-speed equilibria and cavitation sets.

The LCP of every bearing solve has exactly one solution (A is a P-matrix), so a warm start may change
how many pivoting steps and Newton iterations a solve takes, never where it ends: a model started
cold and one carrying another model's warm starts (through the sweep layer's plain-data encoding, as
a search task gets them) must give the same equilibria and coefficients, with fewer solves.
"""
from __future__ import annotations

import numpy as np

from rotorbearing.diagnosis.effects import DiagnosisModel, NEWTON_TOL_M
from rotorbearing.rig import TABLE_1
from rotorbearing.sweep import _roundtrip

SPEEDS = (5.0, 21.0, 60.0)


def _theta(**extra):
    return {"a_x": -1.5e-4, "a_y": 7e-5, **extra}


def test_warm_started_model_reaches_the_cold_models_equilibria_with_fewer_solves():
    tilted = _theta(tilt_x=3e-4, tilt_y=1.2e-3)
    donor = DiagnosisModel(TABLE_1, linearization="secant")
    donor.solve(_theta(), SPEEDS)  # the warm starts come from a neighbouring parameter set
    cold = DiagnosisModel(TABLE_1, linearization="secant")
    ref = cold.solve(tilted, SPEEDS)
    warm = DiagnosisModel(TABLE_1, linearization="secant")
    warm.set_guesses(_roundtrip(donor.guesses()))
    got = warm.solve(tilted, SPEEDS)
    for s in SPEEDS:
        assert np.abs(got.r[s] - ref.r[s]).max() < 10 * NEWTON_TOL_M
        # secant K, D: central differences of the force, a continuous function of r
        np.testing.assert_allclose(got.K[s], ref.K[s], rtol=1e-5, atol=1e-6 * np.abs(ref.K[s]).max())
        np.testing.assert_allclose(got.D[s], ref.D[s], rtol=1e-5, atol=1e-6 * np.abs(ref.D[s]).max())
    assert warm.n_force_evaluations < cold.n_force_evaluations


def test_guesses_are_plain_data_per_speed():
    model = DiagnosisModel(TABLE_1)
    model.solve(_theta(tilt_y=1e-3), SPEEDS)
    data = _roundtrip(model.guesses())  # raises if not the sweep layer's plain data
    assert sorted(float(s) for s in data["r"]) == sorted(SPEEDS)
    other = DiagnosisModel(TABLE_1)
    other.set_guesses(data)
    for s in SPEEDS:
        np.testing.assert_array_equal(other._guess[s], model._guess[s])
        for a, b in zip(other._active[s], model._active[s]):
            np.testing.assert_array_equal(a, b)


def test_repeated_parameters_reuse_the_state_and_a_changed_one_solves_again():
    model = DiagnosisModel(TABLE_1, linearization="secant")
    first = model.solve(_theta(), SPEEDS)
    n = model.n_force_evaluations
    again = model.solve(dict(reversed(list(_theta().items()))), list(reversed(SPEEDS)))  # same set, other order
    assert again is first and model.n_force_evaluations == n
    moved = model.solve(_theta(a_x=-1.5e-4 + 1e-6), SPEEDS)
    assert model.n_force_evaluations > n and not np.array_equal(moved.r[21.0], first.r[21.0])
    fresh = DiagnosisModel(TABLE_1, linearization="secant").solve(_theta(), SPEEDS)
    for s in SPEEDS:
        assert np.abs(first.r[s] - fresh.r[s]).max() < 10 * NEWTON_TOL_M
