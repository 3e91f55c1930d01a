"""JournalBearing.forces in one kernel call and .forces_at_velocities (the secant's states: the velocity states on
one film) against per-state force solves, their back-substitution and fallback counts, the law that on a fixed
cavitation set the force is affine in the velocity (eqs. 3 and 8-12: v enters only the load vector), so a central
difference in v equals the frozen-set tangent D of eq. 17, and the pivoting's partial refactorisation."""
import math

import numpy as np
import pytest
from conftest import envelope_free_matrix

from rotorbearing import JournalBearing
from rotorbearing import bearing as bearing_module
from rotorbearing.bearing import BearingInputError
from rotorbearing.diagnosis.effects import DiagnosisModel
from rotorbearing.reynolds import compiled
from rotorbearing.rig import TABLE_1

pytestmark = pytest.mark.skipif(not compiled.available(), reason="numba not installed")

OMEGA = 2 * np.pi * 25
C = JournalBearing().clearance
SECANT_V = 0.01 * C * OMEGA  # the diagnosis's secant velocity step (DiagnosisModel.SECANT_STEP)

CASES = {  # (bearing options, journal position r, velocity step)
    "16x3": (dict(), (30e-6, -90e-6), SECANT_V),
    "16x3 tilt, end pressures": (dict(tilt_x=2e-3, tilt_y=-1e-3, z_offset=0.015, p_end_1=1e4, p_end_2=5e4),
                                 (-20e-6, -80e-6), SECANT_V),
    "16x3 full film (supply pressure at the ends)": (dict(p_end_1=2.5e5, p_end_2=2.5e5), (5e-6, -15e-6), SECANT_V),
    "64x12 full film, tilt": (dict(n_circumferential=64, n_axial=12, p_end_1=2.5e5, p_end_2=2.5e5, tilt_x=1e-3),
                              (10e-6, -40e-6), SECANT_V),
    "64x12 tilt": (dict(n_circumferential=64, n_axial=12, tilt_x=1e-3, tilt_y=-5e-4), (30e-6, -90e-6), SECANT_V),
    "64x12": (dict(n_circumferential=64, n_axial=12), (-40e-6, -100e-6), SECANT_V),
}


def velocities(h):
    """The secant's velocity states: +v_x, -v_x, +v_y, -v_y."""
    return np.array([[h, 0.0], [-h, 0.0], [0.0, h], [0.0, -h]])


def warm_pair(options, r):
    """Two bearings with the same warm start: the set of the state at rest at r."""
    one, two = JournalBearing(**options), JournalBearing(**options)
    for jb in (one, two):
        jb.force(r, (0.0, 0.0), OMEGA)
    assert np.array_equal(one.warm_start, two.warm_start)
    return one, two


@pytest.mark.parametrize("case", list(CASES))
def test_forces_at_velocities_are_consecutive_force_calls_bit_for_bit(case):
    options, r, h = CASES[case]
    new, reference = warm_pair(options, r)
    V = velocities(h)
    F = new.forces_at_velocities(r, V, OMEGA)
    F_ref = np.array([reference.force(r, v, OMEGA) for v in V])
    assert np.array_equal(F, F_ref)
    assert np.array_equal(new.warm_start, reference.warm_start)  # the same set is left for the next solve
    assert new.n_velocity_backsubstitutions + new.n_velocity_fallbacks == len(V) - 1


@pytest.mark.parametrize("case", list(CASES))
def test_forces_at_velocities_equal_independent_cold_solves_to_round_off(case):
    """Each state solved alone from no warm start (another pivoting path to the LCP's unique solution)."""
    options, r, h = CASES[case]
    new, _ = warm_pair(options, r)
    V = velocities(h)
    F = new.forces_at_velocities(r, V, OMEGA)
    F_cold = np.array([JournalBearing(**options).force(r, v, OMEGA) for v in V])
    assert np.abs(F - F_cold).max() <= 1e-12 * np.abs(F_cold).max()


@pytest.mark.parametrize("case", ["16x3 full film (supply pressure at the ends)", "64x12 full film, tilt"])
def test_on_a_full_film_every_later_velocity_state_is_back_substituted(case):
    """No node cavitated at any of the states: the set never changes, so no factor after the first."""
    options, r, h = CASES[case]
    new, _ = warm_pair(options, r)
    new.forces_at_velocities(r, velocities(h), OMEGA)
    assert new.warm_start.all()
    assert new.n_velocity_backsubstitutions == 3 and new.n_velocity_fallbacks == 0


def test_forces_shares_the_film_of_a_position_that_comes_back():
    """The secant's 8 states in one forces() call (+r_x, -r_x, +v_x, -v_x, +r_y, -r_y, +v_y, -v_y): bit for bit
    consecutive force() calls, and the later velocity states start from the film's factor where the set
    is the film's last one."""
    options, r, h = CASES["16x3 full film (supply pressure at the ends)"]
    new, reference = warm_pair(options, r)
    h_r = 0.01 * C
    q, qd = [], []
    for e in np.eye(2):
        q += [np.add(r, e * h_r), np.subtract(r, e * h_r), r, r]
        qd += [np.zeros(2), np.zeros(2), e * h, -e * h]
    F = new.forces(np.array(q), np.array(qd), OMEGA)
    assert np.array_equal(F, np.array([reference.force(x, v, OMEGA) for x, v in zip(q, qd)]))
    assert new.n_velocity_backsubstitutions == 3  # -v_x, +v_y (its start set, -r_y's, is r's too), -v_y


def test_a_small_velocity_step_keeps_the_set_and_is_back_substituted():
    options, r, _ = CASES["64x12 tilt"]
    new, reference = warm_pair(options, r)
    V = velocities(SECANT_V * 1e-3)
    F = new.forces_at_velocities(r, V, OMEGA)
    assert new.n_velocity_backsubstitutions == len(V) - 1 and new.n_velocity_fallbacks == 0
    assert np.array_equal(F, np.array([reference.force(r, v, OMEGA) for v in V]))


def test_a_large_velocity_step_changes_the_set_and_falls_back_to_pivoting():
    """The squeeze term of +-v moves the cavitation boundary: the second state's start set fails
    complementarity, pivoting goes on from there, and the forces are still the per-state solves'."""
    options, r, _ = CASES["16x3"]
    new, reference = warm_pair(options, r)
    V = velocities(0.3 * C * OMEGA)
    F = new.forces_at_velocities(r, V, OMEGA)
    assert new.n_velocity_fallbacks == len(V) - 1 and new.n_velocity_backsubstitutions == 0
    sets = []
    for v in V:
        reference.force(r, v, OMEGA)
        sets.append(reference.warm_start.copy())
    assert all(not np.array_equal(a, b) for a, b in zip(sets, sets[1:]))  # the set did change every time
    F_cold = np.array([JournalBearing(**options).force(r, v, OMEGA) for v in V])
    assert np.abs(F - F_cold).max() <= 1e-12 * np.abs(F_cold).max()


@pytest.mark.parametrize("case", ["16x3", "64x12 tilt"])
def test_central_difference_in_velocity_on_a_fixed_set_is_the_frozen_set_tangent_damping(case):
    """F is affine in v on a fixed cavitation set, so (F(+h) - F(-h)) / 2h is dF/dv exactly (round-off only)."""
    options, r, _ = CASES[case]
    jb = JournalBearing(**options)
    tangent = jb.evaluate(r, (0.0, 0.0), OMEGA)
    centre_set = jb.warm_start.copy()
    h = SECANT_V * 1e-3
    F = jb.forces_at_velocities(r, velocities(h), OMEGA)
    assert jb.n_velocity_fallbacks == 0 and np.array_equal(jb.warm_start, centre_set)  # the set held
    D = -np.column_stack([(F[0] - F[1]) / (2 * h), (F[2] - F[3]) / (2 * h)])
    assert np.abs(D - tangent.damping).max() <= 1e-8 * np.abs(tangent.damping).max()


def test_numpy_reference_path_agrees():
    options, r, h = CASES["16x3 tilt, end pressures"]
    fast, _ = warm_pair(options, r)
    slow = JournalBearing(kernel="numpy", **options)
    slow.force(r, (0.0, 0.0), OMEGA)
    V = velocities(h)
    F_fast, F_slow = fast.forces_at_velocities(r, V, OMEGA), slow.forces_at_velocities(r, V, OMEGA)
    assert np.abs(F_fast - F_slow).max() <= 1e-11 * np.abs(F_slow).max()


def test_inputs_are_validated_with_the_value_and_the_limit():
    jb = JournalBearing()
    with pytest.raises(BearingInputError, match=r"v_points\[1\] must be finite"):
        jb.forces_at_velocities((0.0, -50e-6), [[0.0, 0.0], [np.nan, 0.0]], OMEGA)
    with pytest.raises(BearingInputError, match="shape"):
        jb.forces_at_velocities((0.0, -50e-6), [0.0, 0.0, 1.0], OMEGA)
    with pytest.raises(BearingInputError, match="r must be finite"):
        jb.forces_at_velocities((np.nan, -50e-6), [[0.0, 0.0]], OMEGA)
    with pytest.raises(BearingInputError, match="reaches the clearance"):
        jb.forces_at_velocities((0.0, -C), [[0.0, 0.0]], OMEGA)
    with pytest.raises(BearingInputError, match="omega must be finite"):
        jb.forces_at_velocities((0.0, -50e-6), [[0.0, 0.0]], math.inf)


def test_secant_coefficients_in_one_kernel_call_equal_one_call_per_state_and_count_the_same_solves(monkeypatch):
    theta = {"a_x": -1.5e-4, "a_y": 7e-5, "tilt_x": 2e-4, "tilt_y": -1e-4}
    model = DiagnosisModel(TABLE_1, (16, 3))
    speed = 25.0
    r = model.solve(theta, [speed]).r[speed]
    out = {}
    for reuse in (False, True):
        monkeypatch.setattr(bearing_module, "FORCES_ONE_CALL", reuse)
        model._set_warm_start(theta, speed)
        before = model.n_force_evaluations
        K, D = model.secant_coefficients(theta, r, 2 * math.pi * speed)
        out[reuse] = (K, D, model.n_force_evaluations - before)
    assert np.array_equal(out[True][0], out[False][0]) and np.array_equal(out[True][1], out[False][1])
    assert out[True][2] == out[False][2] == 16  # 8 states, two bearings (tilted: no mirror shortcut)


def test_a_pivoting_step_refactors_from_the_lowest_moved_index_only():
    """_refactor_subset keeps the rows of the previous set's factor below the first index that changed set:
    the result equals the full factor of the new set bit for bit, and LAPACK's Cholesky of the submatrix."""
    A, first, ptr, lower = envelope_free_matrix(OMEGA)
    n = A.shape[0]
    kernel = compiled.load_kernel()
    old = np.arange(n) % 3 != 1
    new = old.copy()
    lowest = n // 2
    new[lowest:lowest + 7] = ~new[lowest:lowest + 7]  # a block pivot from index n/2 on
    idx_old, idx_new = np.flatnonzero(old).astype(np.int64), np.flatnonzero(new).astype(np.int64)
    L_old, _, _ = kernel._factor_subset(lower, first, ptr, old, idx_old, idx_old.size)
    keep = int(old[:lowest].sum())
    assert 0 < keep < idx_new.size
    L, f, p = kernel._refactor_subset(lower, first, ptr, new, idx_new, idx_new.size, L_old, keep)
    L_full, f_full, p_full = kernel._factor_subset(lower, first, ptr, new, idx_new, idx_new.size)
    assert np.array_equal(L, L_full) and np.array_equal(f, f_full) and np.array_equal(p, p_full)
    dense = np.zeros((idx_new.size, idx_new.size))
    for i in range(idx_new.size):
        dense[i, f[i]:i + 1] = L[p[i]:p[i + 1]]
    reference = np.linalg.cholesky(A[np.ix_(idx_new, idx_new)])
    assert np.abs(dense - reference).max() <= 1e-12 * np.abs(reference).max()


def test_a_closed_film_in_a_batch_raises_after_the_states_before_it_as_consecutive_calls_do():
    options, r, h = CASES["16x3"]
    new, reference = warm_pair(options, r)
    q = np.array([r, np.add(r, (1e-6, 0.0)), (0.0, -C), r])
    qd = np.zeros((4, 2))
    with pytest.raises(BearingInputError, match="reaches the clearance"):
        new.forces(q, qd, OMEGA)
    for x in q[:2]:
        reference.force(x, (0.0, 0.0), OMEGA)
    assert np.array_equal(new.warm_start, reference.warm_start)
    with pytest.raises(BearingInputError, match=r"r must be finite"):
        new.forces(np.array([r, (np.nan, 0.0)]), np.zeros((2, 2)), OMEGA)
