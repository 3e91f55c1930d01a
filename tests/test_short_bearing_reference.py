"""Self-consistency tests of the short-bearing (Ocvirk) reference in short_bearing_reference.py.

The central test is ``test_closed_form_coefficients_equal_numerical_derivatives``: the published
closed-form K and D (Friswell et al. 2010, via ROSS), rotated into the project's x/y frame, must
equal central differences of the independently integrated pi-film force. This validates the
transcription, the frame transformation and all signs at once.
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad
from scipy.optimize import brentq

from short_bearing_reference import (
    film_thickness,
    numerical_coefficients,
    published_frame_basis,
    published_frame_to_xy,
    short_bearing_coefficients_closed_form,
    short_bearing_force,
    short_bearing_force_grid,
    short_bearing_load_closed_form,
    short_bearing_pressure,
    short_bearing_reference,
)

# A short bearing, L/D = 0.05.
R, C, L, MU, OMEGA = 0.05, 100e-6, 0.005, 0.02, 300.0
GEOM = dict(R=R, c=C, L=L, mu=MU)
EPS_GRID = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8]
LOAD_ANGLES = [-np.pi / 2, 0.7, np.pi]


def _rot(beta):
    return np.array([[np.cos(beta), -np.sin(beta)], [np.sin(beta), np.cos(beta)]])


def _state(eps, angle, v=(0.0, 0.0)):
    return eps * C * np.array([np.cos(angle), np.sin(angle)]), np.asarray(v, dtype=float)


# --------------------------------------------------------------------------- pressure field


def test_source_term_is_wedge_plus_squeeze_of_film_thickness():
    """S(phi) used in p_short equals (omega/2) dh/dphi + dh/dt, both by finite differences of h."""
    e, v = _state(0.6, -1.0, v=(0.01, -0.02))
    phi = np.linspace(0.0, 2 * np.pi, 37)
    d = 1e-6
    dh_dphi = (film_thickness(phi + d, e, C) - film_thickness(phi - d, e, C)) / (2 * d)
    dh_dt = (film_thickness(phi, e + d * v, C) - film_thickness(phi, e - d * v, C)) / (2 * d)
    S = 0.5 * OMEGA * dh_dphi + dh_dt
    # p_short(z=0) = -(6 mu/h^3) S L^2/4
    p_mid = short_bearing_pressure(phi, 0.0, e, v, OMEGA, cavitation=False, **GEOM)
    h = film_thickness(phi, e, C)
    np.testing.assert_allclose(p_mid, -6 * MU / h**3 * S * L**2 / 4, rtol=1e-7, atol=1e-9 * np.abs(p_mid).max())


def test_pressure_solves_short_reynolds_equation_with_boundary_conditions():
    """d/dz(h^3/(12 mu) dp/dz) = S (constant in z) and p(+-L/2) = 0; positive where converging."""
    e, v = _state(0.5, -np.pi / 2)
    phi = np.linspace(0.0, 2 * np.pi, 25)
    h = film_thickness(phi, e, C)
    for z in (-L / 2, L / 2):
        np.testing.assert_allclose(short_bearing_pressure(phi, z, e, v, OMEGA, cavitation=False, **GEOM), 0.0, atol=1e-9)
    z0, dz = 0.3 * L / 2, 1e-4 * L
    p = [short_bearing_pressure(phi, z0 + k * dz, e, v, OMEGA, cavitation=False, **GEOM) for k in (-1, 0, 1)]
    lhs = h**3 / (12 * MU) * (p[2] - 2 * p[1] + p[0]) / dz**2
    S = 0.5 * OMEGA * (e[0] * np.sin(phi) - e[1] * np.cos(phi))
    np.testing.assert_allclose(lhs, S, rtol=1e-5, atol=1e-8 * np.abs(S).max())
    # journal sunk (e_y < 0), rotating +x -> +y: film converges on the -x side -> p > 0 there
    dh_dphi = e[0] * np.sin(phi) - e[1] * np.cos(phi)
    p_cav = short_bearing_pressure(phi, 0.0, e, v, OMEGA, **GEOM)
    assert np.all(p_cav[dh_dphi < -1e-12 * C] > 0)
    assert np.all(p_cav[dh_dphi > 1e-12 * C] == 0)


# --------------------------------------------------------------------------- force integration


@pytest.mark.parametrize("eps", [0.1, 0.5, 0.8, 0.9])
@pytest.mark.parametrize("v", [(0.0, 0.0), (0.01, -0.02), (-0.03, 0.0)])
def test_force_quadrature_agrees_with_brute_force_and_adaptive_routes(eps, v):
    e, v = _state(eps, 0.4, v=v)
    F = short_bearing_force(e, v, OMEGA, **GEOM)
    # uniform 20000-point grid with pointwise max(0, p): O(n^-2) error from the two kinks
    np.testing.assert_allclose(short_bearing_force_grid(e, v, OMEGA, **GEOM), F, rtol=0, atol=1e-6 * np.abs(F).max())

    # adaptive quad over [0, 2 pi] with breakpoints at the film-rupture angles (found by brentq)
    def S(p):
        return 0.5 * OMEGA * (e[0] * np.sin(p) - e[1] * np.cos(p)) - v[0] * np.cos(p) - v[1] * np.sin(p)

    t = np.linspace(0.0, 2 * np.pi, 721)
    s = S(t)
    brk = [brentq(S, t[j], t[j + 1], xtol=1e-15) for j in np.nonzero(np.sign(s[:-1]) != np.sign(s[1:]))[0]]
    assert len(brk) == 2 and np.isclose(brk[1] - brk[0], np.pi)  # pi film, also with squeeze

    def integrand(p, trig):
        return max(0.0, -S(p)) / film_thickness(p, e, C) ** 3 * trig(p)

    scale = np.abs(F).max() / (MU * R * L**3)  # absolute tolerance: one component may be ~0
    Fq = -MU * R * L**3 * np.array(
        [quad(integrand, 0, 2 * np.pi, args=(f,), points=brk, limit=200, epsabs=1e-13 * scale, epsrel=1e-13)[0] for f in (np.cos, np.sin)]
    )
    np.testing.assert_allclose(F, Fq, rtol=0, atol=1e-11 * np.abs(Fq).max())


def test_zero_state_gives_zero_force_and_invalid_inputs_raise():
    assert np.all(short_bearing_force((0.0, 0.0), (0.0, 0.0), OMEGA, **GEOM) == 0.0)
    with pytest.raises(ValueError):
        short_bearing_force((C, 0.0), (0.0, 0.0), OMEGA, **GEOM)
    with pytest.raises(ValueError):
        short_bearing_load_closed_form(1.0, R, C, L, MU, OMEGA)
    with pytest.raises(ValueError):
        short_bearing_load_closed_form(0.5, R, C, L, MU, -OMEGA)


@settings(max_examples=40, deadline=None)
@given(
    eps=st.floats(0.05, 0.9),
    ang=st.floats(-np.pi, np.pi),
    beta=st.floats(-np.pi, np.pi),
    vx=st.floats(-0.05, 0.05),
    vy=st.floats(-0.05, 0.05),
    s=st.floats(0.1, 10.0),
)
def test_force_is_rotation_equivariant_and_linear_in_speeds(eps, ang, beta, vx, vy, s):
    e, v = _state(eps, ang, v=(vx, vy))
    F = short_bearing_force(e, v, OMEGA, **GEOM)
    Q = _rot(beta)
    F_rot = short_bearing_force(Q @ e, Q @ v, OMEGA, **GEOM)
    tol = 1e-10 * max(np.abs(F).max(), 1e-12)
    np.testing.assert_allclose(F_rot, Q @ F, rtol=0, atol=tol)
    np.testing.assert_allclose(short_bearing_force(e, s * v, s * OMEGA, **GEOM), s * F, rtol=0, atol=s * tol)


# --------------------------------------------------------------------------- closed forms


@pytest.mark.parametrize("load_angle", LOAD_ANGLES)
@pytest.mark.parametrize("eps", EPS_GRID)
def test_closed_form_load_and_attitude_balance_integrated_force(eps, load_angle):
    ref = short_bearing_reference(eps, load_angle, R, C, L, MU, OMEGA)
    np.testing.assert_allclose(np.linalg.norm(ref["e"]), eps * C, rtol=1e-14)
    F = short_bearing_force(ref["e"], (0.0, 0.0), OMEGA, **GEOM)
    np.testing.assert_allclose(F, ref["F"], rtol=0, atol=1e-10 * ref["W"])
    np.testing.assert_allclose(ref["F"], -ref["W"] * np.array([np.cos(load_angle), np.sin(load_angle)]), atol=1e-12 * ref["W"])


@pytest.mark.parametrize("load_angle", LOAD_ANGLES)
@pytest.mark.parametrize("eps", EPS_GRID)
def test_closed_form_coefficients_equal_numerical_derivatives(eps, load_angle):
    """Published K, D (rotated to x/y) == central differences of the integrated force, 1e-4 rel."""
    ref = short_bearing_reference(eps, load_angle, R, C, L, MU, OMEGA)
    K_num, D_num = numerical_coefficients(ref["e"], OMEGA, R, C, L, MU, rel_step=1e-5)
    for M, M_num in ((ref["K"], K_num), (ref["D"], D_num)):
        floor = 1e-8 * np.abs(M_num).max()  # only matters for an entry passing through zero
        np.testing.assert_array_less(np.abs(M - M_num), 1e-4 * np.abs(M_num) + floor)


def test_published_frame_is_xy_for_downward_load():
    """For gravity load (ROSS's setup) the published matrices are the x/y matrices unchanged."""
    np.testing.assert_allclose(published_frame_basis(-np.pi / 2), np.eye(2), atol=1e-15)
    cf = short_bearing_coefficients_closed_form(0.5, R, C, L, MU, OMEGA)
    ref = short_bearing_reference(0.5, -np.pi / 2, R, C, L, MU, OMEGA)
    np.testing.assert_allclose(ref["K"], cf["K"], rtol=1e-14)
    np.testing.assert_allclose(ref["D"], cf["D"], rtol=1e-14)


@settings(max_examples=30, deadline=None)
@given(eps=st.floats(0.05, 0.9), load_angle=st.floats(-np.pi, np.pi), beta=st.floats(-np.pi, np.pi))
def test_reference_rotates_with_the_load(eps, load_angle, beta):
    r0 = short_bearing_reference(eps, load_angle, R, C, L, MU, OMEGA)
    r1 = short_bearing_reference(eps, load_angle + beta, R, C, L, MU, OMEGA)
    Q = _rot(beta)
    np.testing.assert_allclose(r1["e"], Q @ r0["e"], atol=1e-12 * C)
    np.testing.assert_allclose(r1["F"], Q @ r0["F"], atol=1e-12 * r0["W"])
    np.testing.assert_allclose(r1["K"], Q @ r0["K"] @ Q.T, atol=1e-12 * np.abs(r0["K"]).max())
    np.testing.assert_allclose(r1["D"], Q @ r0["D"] @ Q.T, atol=1e-12 * np.abs(r0["D"]).max())
    np.testing.assert_allclose(published_frame_to_xy(r0["K_published"], load_angle), r0["K"], rtol=1e-14)


@pytest.mark.parametrize("eps", EPS_GRID)
def test_physical_signs_for_gravity_load(eps):
    """Journal sinks and is displaced in the rotation sense; K, D have the textbook signs."""
    ref = short_bearing_reference(eps, -np.pi / 2, R, C, L, MU, OMEGA)
    e, K, D = ref["e"], ref["K"], ref["D"]
    assert e[1] < 0 < e[0]  # below centre, shifted towards +x (rotation +x -> +y carries it there)
    assert ref["F"][1] > 0 and abs(ref["F"][0]) < 1e-12 * ref["W"]
    assert K[0, 0] > 0 and K[1, 1] > 0
    assert K[1, 0] < 0  # pushing +x gives a +y force: drives forward (+x -> +y) whirl
    assert K[0, 1] - K[1, 0] > 0
    np.testing.assert_allclose(D, D.T, rtol=1e-14)  # short-bearing pi-film damping is symmetric
    assert np.all(np.linalg.eigvalsh(D) > 0)


def test_small_eccentricity_limits():
    """eps -> 0: a_11 -> 8/pi (radial stiffness along e), a_22 -> 4/pi, eps a_12 -> 1, eps a_21 -> -1."""
    eps = 1e-4
    a = short_bearing_coefficients_closed_form(eps, R, C, L, MU, OMEGA)["a"]
    np.testing.assert_allclose([a[0, 0], a[1, 1], eps * a[0, 1], eps * a[1, 0]], [8 / np.pi, 4 / np.pi, 1.0, -1.0], rtol=1e-6)
