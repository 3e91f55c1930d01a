"""The bearing benchmark's ROSS job (equilibrium under a load + 8 coefficients per speed) against laws."""
import numpy as np
import pytest

from rotorbearing import JournalBearing
from rotorbearing.studies.bearing_study import equilibrium_job


def test_equilibria_are_equilibria_of_the_numpy_reference():
    """The positions found (compiled kernel where available) carry the load within the Newton tolerance
    when evaluated afresh by the numpy reference, and K, D are that evaluation's."""
    rows = equilibrium_job(speeds_rps=(10.0, 30.0, 60.0), load_N=25.0)
    assert [row["speed_rps"] for row in rows] == [10.0, 30.0, 60.0]
    eps = [row["eccentricity_ratio"] for row in rows]
    assert eps[0] > eps[1] > eps[2] > 0  # faster journal, smaller eccentricity under the same load
    for row in rows:
        ref = JournalBearing(kernel="numpy").evaluate(row["position_m"], (0.0, 0.0), 2 * np.pi * row["speed_rps"])
        assert np.abs(ref.force - [0.0, 25.0]).max() <= 2e-9 * 25.0
        assert np.allclose(row["K"], ref.stiffness, rtol=1e-9, atol=0)
        assert np.allclose(row["D"], ref.damping, rtol=1e-9, atol=0)


def test_twice_the_speed_under_twice_the_load_is_the_same_equilibrium():
    """At v = 0 the film force is omega f(r): the equilibrium under 2 W at 2 omega is the one under W at
    omega, with K doubled and D unchanged (the cavitation set is the same)."""
    (slow,) = equilibrium_job(speeds_rps=(20.0,), load_N=25.0)
    (fast,) = equilibrium_job(speeds_rps=(40.0,), load_N=50.0)
    assert np.allclose(fast["position_m"], slow["position_m"], rtol=0, atol=1e-8 * JournalBearing().clearance)
    assert np.allclose(fast["K"], 2 * np.array(slow["K"]), rtol=1e-7)
    assert np.allclose(fast["D"], slow["D"], rtol=1e-7)


def test_counts_report_the_evaluations_per_speed():
    counts = []
    equilibrium_job(speeds_rps=(10.0, 20.0), counts=counts)
    assert len(counts) == 2 and all(1 <= c <= 50 for c in counts)
