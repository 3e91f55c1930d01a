"""Exact laws of the bearing model, as property tests (hypothesis), through both kernels."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rotorbearing import JournalBearing
from rotorbearing.bearing import KERNELS
from rotorbearing.reynolds import compiled

C = JournalBearing(kernel="numpy").clearance
OMEGA = 2 * np.pi * 21

fractions = st.floats(0.05, 0.9)
angles = st.floats(0, 2 * np.pi)
settings.register_profile("bearing", max_examples=30, deadline=None, derandomize=True)
settings.load_profile("bearing")


@pytest.fixture(scope="module", params=[
    k if k == "numpy" else pytest.param(k, marks=pytest.mark.skipif(not compiled.available(), reason="no numba"))
    for k in KERNELS])
def kernel(request):
    return request.param


@pytest.fixture(scope="module")
def bearing(kernel):
    return JournalBearing(kernel=kernel)  # Table 1, 16 x 3


def polar(eps, angle):
    return eps * C * np.array([np.cos(angle), np.sin(angle)])


def rotation(angle):
    return np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])


@given(eps=fractions, angle=angles, factor=st.floats(0.1, 10))
def test_force_linear_in_viscosity(eps, angle, factor, bearing, kernel):
    other = JournalBearing(viscosity=bearing.viscosity * factor, kernel=kernel)
    r = polar(eps, angle)
    assert np.allclose(other.force(r, [0, 0], OMEGA), factor * bearing.force(r, [0, 0], OMEGA), rtol=1e-10)


@given(eps=fractions, angle=angles, factor=st.floats(0.05, 20))
def test_force_linear_in_speed_at_rest(eps, angle, factor, bearing):
    r = polar(eps, angle)
    F1 = bearing.force(r, [0, 0], OMEGA)
    assert np.allclose(bearing.force(r, [0, 0], factor * OMEGA), factor * F1, rtol=1e-10, atol=1e-12 * abs(F1).max())


@given(eps=fractions, angle=angles, k=st.integers(1, 15))
def test_rotating_e_by_mesh_angle_rotates_force(eps, angle, k, bearing):
    turn = 2 * np.pi * k / bearing.mesh.n_circumferential
    r = polar(eps, angle)
    F = bearing.force(r, [0, 0], OMEGA)
    F_turned = bearing.force(rotation(turn) @ r, [0, 0], OMEGA)
    assert np.allclose(F_turned, rotation(turn) @ F, rtol=0, atol=1e-9 * np.abs(F).max())


def test_centred_journal_at_rest_carries_no_force(bearing):
    assert np.abs(bearing.force([0, 0], [0, 0], OMEGA)).max() < 1e-9


@given(speed=st.floats(1e-4, 1e-1), angle=angles, eps=st.floats(0, 0.8), e_angle=angles)
def test_pure_squeeze_force_opposes_velocity(speed, angle, eps, e_angle, bearing):
    v = speed * np.array([np.cos(angle), np.sin(angle)])
    F = bearing.force(polar(eps, e_angle), v, 0.0)
    assert F @ v < 0


@given(eps=fractions, angle=angles, vx=st.floats(-0.05, 0.05), vy=st.floats(-0.05, 0.05))
def test_lcp_solution_is_complementary(eps, angle, vx, vy, bearing):
    res = bearing.evaluate(polar(eps, angle), [vx, vy], OMEGA, linearize=False)
    P, w = res.lcp.pressure, res.lcp.residual
    assert P.min() >= 0 and w.min() >= -1e-9 * np.abs(w).max()
    assert np.abs(P * w).max() <= 1e-12 * max(np.abs(P).max() * np.abs(w).max(), 1e-300)


def frozen_set_central_differences(bearing, r, v, omega, step):
    """-dF/dr and -dF/dv by central differences with the cavitation set held fixed."""
    base = bearing.evaluate(r, v, omega, linearize=False)
    active = base.lcp.active_set
    from rotorbearing.reynolds.lcp import SubsetFactor

    def frozen_force(r_, v_):
        ops = bearing.ops
        e_x, e_y, _ = bearing._eccentricity_at_points(np.asarray(r_, float), np.zeros(2))
        kin = bearing._kinematics(e_x, e_y, np.asarray(v_, float), omega)
        k_q = ops.poiseuille_coefficient(kin.h, bearing.density, bearing.viscosity)
        A, b = ops.free_system(ops.element_poiseuille(k_q), ops.element_rhs(kin, bearing.density), None)
        idx = np.flatnonzero(active)
        P = np.zeros(bearing.mesh.n_nodes)
        P[ops.free[idx]] = SubsetFactor(A, idx).solve(b[idx])
        return ops.force(ops.pressure_at_points(P), kin.normal_x, kin.normal_y)

    K = np.empty((2, 2))
    D = np.empty((2, 2))
    for j in range(2):
        d = np.eye(2)[j]
        K[:, j] = -(frozen_force(r + step * d, v) - frozen_force(r - step * d, v)) / (2 * step)
        D[:, j] = -(frozen_force(r, v + 1e-3 * d) - frozen_force(r, v - 1e-3 * d)) / 2e-3
    return K, D


@given(eps=fractions, angle=angles, vx=st.floats(-0.02, 0.02), vy=st.floats(-0.02, 0.02))
@settings(max_examples=15)
def test_linearisation_matches_frozen_set_central_differences(eps, angle, vx, vy, bearing):
    r, v = polar(eps, angle), np.array([vx, vy])
    res = bearing.evaluate(r, v, OMEGA)
    K, D = frozen_set_central_differences(bearing, r, v, OMEGA, step=1e-5 * C)
    assert np.allclose(res.stiffness, K, rtol=0, atol=1e-6 * np.abs(K).max())
    assert np.allclose(res.damping, D, rtol=0, atol=1e-8 * np.abs(D).max())


def test_linearisation_with_tilt_and_end_pressure(kernel):
    jb = JournalBearing(tilt_x=2e-3, tilt_y=-1e-3, z_offset=0.015, p_end_2=5e4, kernel=kernel)
    r, v = np.array([-40e-6, -60e-6]), np.array([1e-3, 2e-3])
    res = jb.evaluate(r, v, OMEGA)
    # plain central differences of the full model: a step of 1e-7 c changes no node's cavitation state here
    F = lambda rr, vv: jb.evaluate(rr, vv, OMEGA, linearize=False).force  # noqa: E731
    h = 1e-7 * C
    for j in range(2):
        d = np.eye(2)[j]
        jb.set_state(res.lcp.active_set)
        col = -(F(r + h * d, v) - F(r - h * d, v)) / (2 * h)
        assert np.allclose(res.stiffness[:, j], col, rtol=1e-4, atol=1e-5 * np.abs(res.stiffness).max())


def test_tilt_enters_as_eccentricity_along_the_bearing(kernel):
    """A tilt with the bearing placed at z_offset equals a parallel shift tilt*z_offset in the thin limit."""
    short = dict(length=1e-4)
    tilted = JournalBearing(tilt_x=1e-3, z_offset=0.02, **short, kernel=kernel)
    shifted = JournalBearing(**short, kernel=kernel)
    r = np.array([0.0, -50e-6])
    F_t = tilted.force(r, [0, 0], OMEGA)
    F_s = shifted.force(r + np.array([1e-3 * 0.02, 0.0]), [0, 0], OMEGA)
    assert np.allclose(F_t, F_s, rtol=1e-3)


@given(eps=st.floats(0, 0.9), angle=angles)
def test_uniform_pressure_exerts_no_net_force(eps, angle, kernel):
    """Equal end pressures, journal at rest, no rotation: p = p0 everywhere and F = 0 for any e."""
    jb = JournalBearing(p_end_1=2e5, p_end_2=2e5, kernel=kernel)
    res = jb.evaluate(polar(eps, angle), [0, 0], 0.0)
    assert np.allclose(res.pressure, 2e5, rtol=1e-12)
    scale = 2e5 * jb.length * 2 * np.pi * jb.radius
    assert np.abs(res.force).max() < 1e-12 * scale
    assert np.abs(res.stiffness).max() < 1e-12 * scale / jb.clearance


def test_linearisation_with_the_iterative_lcp_solver_matches_pivoting(kernel):
    """PGS (an independent LCP method that returns no factor) gives the same force, K and D as pivoting."""
    kw = dict(n_circumferential=8, n_axial=2)
    r, omega = np.array([40e-6, -90e-6]), 2 * np.pi * 10
    ref = JournalBearing(**kw, kernel=kernel).evaluate(r, [1e-4, 0], omega)
    pgs = JournalBearing(**kw, lcp_method="pgs").evaluate(r, [1e-4, 0], omega)
    np.testing.assert_allclose(pgs.force, ref.force, rtol=1e-8)
    np.testing.assert_allclose(pgs.stiffness, ref.stiffness, rtol=1e-6, atol=1e-6 * np.abs(ref.stiffness).max())
    np.testing.assert_allclose(pgs.damping, ref.damping, rtol=1e-6, atol=1e-6 * np.abs(ref.damping).max())
