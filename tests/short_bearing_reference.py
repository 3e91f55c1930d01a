"""Closed-form short-bearing (Ocvirk) reference for testing the journal-bearing model.

Independent of ``rotorbearing.bearing``: nothing here imports the FE model.

Project conventions (data contract)
-----------------------------------
* Bearing frame: x horizontal, y vertical up. The journal turns from +x towards +y
  (counter-clockwise seen in the x/y plane) with angular speed ``omega > 0`` [rad/s].
* Eccentricity ``e = (e_x, e_y)`` = journal centre minus bearing centre [m];
  ``v = de/dt`` [m/s].
* Film thickness ``h(phi) = c - e_x cos(phi) - e_y sin(phi)``, ``phi`` measured from +x
  towards +y.
* ``F`` = fluid-film force ON THE JOURNAL [N].
  ``K_ij = -dF_i/de_j`` [N/m], ``D_ij = -dF_i/dv_j`` [N s/m], both in the x/y frame.
* Bearing radius ``R``, radial clearance ``c``, axial length ``L``, viscosity ``mu``.

Short-bearing pressure (Ocvirk, with squeeze)
---------------------------------------------
With x = R phi, surface speed U = omega R (bearing at rest), Reynolds' equation without the
circumferential Poiseuille term reads

    d/dz( h^3/(12 mu) dp/dz ) = (U/2) dh/dx + dh/dt =: S(phi),
    S(phi) = (omega/2) dh/dphi + dh/dt
           = (omega/2)(e_x sin phi - e_y cos phi) - v_x cos phi - v_y sin phi.

The right-hand side does not depend on z, so with p(+-L/2) = 0

    p_short(phi, z) = (6 mu / h^3) S(phi) (z^2 - L^2/4).

Sign check: (z^2 - L^2/4) <= 0, so p_short > 0 where S < 0, i.e. where the film converges in the
direction of surface motion (dh/dphi < 0) or is being squeezed (dh/dt < 0). Correct.

Cavitation: half-Sommerfeld (pi-film), ``p = max(0, p_short)``, the short-bearing limit of the
Reynolds (Swift-Stieber) condition. Because ``S(phi) = A sin phi + B cos phi`` is a pure first
harmonic (A = omega e_x/2 - v_y, B = -omega e_y/2 - v_x), the active film is exactly the
half-circle where S < 0, also with squeeze motion.

Integrating over z analytically, int_{-L/2}^{L/2} (z^2 - L^2/4) dz = -L^3/6, so

    int p dz = mu L^3 max(0, -S(phi)) / h(phi)^3,
    F = -int int p (cos phi, sin phi) R dphi dz
      = -mu R L^3 int_0^{2 pi} max(0, -S)/h^3 (cos phi, sin phi) dphi.

Published closed forms
----------------------
Static load and attitude angle (Ocvirk short bearing, pi-film), eps = |e|/c:

    W     = (mu omega R L^3 / (4 c^2)) eps/(1-eps^2)^2 sqrt(pi^2 (1-eps^2) + 16 eps^2),
    tan psi = pi sqrt(1-eps^2) / (4 eps),

(radial component mu omega R L^3 eps^2 / (c^2 (1-eps^2)^2), tangential component
pi mu omega R L^3 eps / (4 c^2 (1-eps^2)^{3/2})). psi is the angle from the load line to the
eccentricity vector, measured in the sense of rotation (the journal is displaced "ahead" of the
load line).

Dimensionless stiffness/damping, h0 = 1/(pi^2 (1-eps^2) + 16 eps^2)^{3/2}, K = (W/c) a,
D = (W/(c omega)) b:

    a_11 = 4 h0 (pi^2 (2-eps^2) + 16 eps^2)
    a_12 = h0 pi (pi^2 (1-eps^2)^2 - 16 eps^4) / (eps sqrt(1-eps^2))
    a_21 = -h0 pi (pi^2 (1-eps^2)(1+2 eps^2) + 32 eps^2 (1+eps^2)) / (eps sqrt(1-eps^2))
    a_22 = 4 h0 (pi^2 (1+2 eps^2) + 32 eps^2 (1+eps^2)/(1-eps^2))
    b_11 = 2 pi h0 sqrt(1-eps^2) (pi^2 (1+2 eps^2) - 16 eps^2) / eps
    b_12 = b_21 = -8 h0 (pi^2 (1+2 eps^2) - 16 eps^2)
    b_22 = 2 pi h0 (pi^2 (1-eps^2)^2 + 48 eps^2) / (eps sqrt(1-eps^2))

Source: M. I. Friswell, J. E. T. Penny, S. D. Garvey, A. W. Lees, "Dynamics of Rotating
Machines", Cambridge University Press, 2010, section 5.5 (short plain journal bearing), as
transcribed in the ROSS project (github.com/petrobras/ross), file
``ross/bearings/fluid_flow_coefficients.py`` (commit 8f5834df654b9f54e28556c6fe35eac38e08c8f3),
functions ``calculate_short_stiffness_matrix`` / ``calculate_short_damping_matrix``, returning
``[kxx, kxy, kyx, kyy]`` = (W/c) [a_11, a_12, a_21, a_22] and likewise for damping; the same
expressions are in the older ``ross/fluid_flow/fluid_flow_coefficients.py``
(``calculate_analytical_stiffness_matrix`` / ``..._damping_matrix``). The expressions were
transcribed from ROSS; the book itself was not at hand, so its equation numbers and its own u/v
axis labels are not checked here. The frame stated below is what the numbers require.

Frame of the published coefficients (established by the numerical-derivative cross-check in
``test_short_bearing_reference.py``, not by assumption): index 1 is PERPENDICULAR to the load line
and index 2 is ALONG the load line, pointing AGAINST the applied load (i.e. along the static fluid
force). Precisely, with u_L the unit vector of the applied static load on the journal (e.g.
(0, -1) for gravity), the basis is

    xi_2 = -u_L,   xi_1 = xi_2 rotated by -90 deg (= u_L rotated by +90 deg),

a right-handed basis in which the journal turns from xi_1 towards xi_2, exactly like our x -> y.
This is ROSS's setup (y up, load downward, fluid force +W in y at equilibrium). Hence for a
downward load the published matrices ARE the x/y matrices: K_xx = (W/c) a_11, K_xy = (W/c) a_12,
K_yx = (W/c) a_21, K_yy = (W/c) a_22 (same for D with W/(c omega) b); for any other load
direction they are rotated with ``published_frame_to_xy``.
Note: labelling the first index "u, along the load line" would be wrong for these expressions;
the direct terms would then be swapped (check: for eps -> 0, a_11 -> 8/pi is the radial stiffness
(d F_r/de) c/W along the eccentricity, which is perpendicular to the load in that limit).
No typo was found in the transcribed formulas: with this frame they agree with central
differences of ``short_bearing_force`` to <= 4e-8 relative, entry by entry, for eps in [0.1, 0.8]
(<= 2e-8 relative to the largest entry for eps in [0.05, 0.9]); the residual is finite-difference
error.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "film_thickness",
    "short_bearing_pressure",
    "short_bearing_force",
    "short_bearing_force_grid",
    "short_bearing_load_closed_form",
    "short_bearing_coefficients_closed_form",
    "published_frame_basis",
    "published_frame_to_xy",
    "short_bearing_reference",
    "numerical_coefficients",
]

_GAUSS_NODES, _GAUSS_WEIGHTS = np.polynomial.legendre.leggauss(400)


def film_thickness(phi, e, c):
    """h(phi) = c - e_x cos(phi) - e_y sin(phi)."""
    ex, ey = e
    phi = np.asarray(phi, dtype=float)
    return c - ex * np.cos(phi) - ey * np.sin(phi)


def _source_term(phi, e, v, omega):
    """S(phi) = (omega/2) dh/dphi + dh/dt, the right-hand side of the short-bearing equation."""
    ex, ey = e
    vx, vy = v
    return 0.5 * omega * (ex * np.sin(phi) - ey * np.cos(phi)) - vx * np.cos(phi) - vy * np.sin(phi)


def short_bearing_pressure(phi, z, e, v, omega, R, c, L, mu, cavitation=True):
    """Short-bearing pressure p(phi, z) [Pa].

    p_short = (6 mu / h^3) S(phi) (z^2 - L^2/4), z in [-L/2, L/2] (z = 0 mid-plane);
    with ``cavitation=True`` returns the half-Sommerfeld pressure max(0, p_short).
    ``R`` is unused (kept for a uniform signature): in the short-bearing limit p depends on R
    only through U = omega R and x = R phi, which cancel in (U/2) dh/dx.
    """
    phi = np.asarray(phi, dtype=float)
    z = np.asarray(z, dtype=float)
    h = film_thickness(phi, e, c)
    p = 6.0 * mu / h**3 * _source_term(phi, e, v, omega) * (z**2 - 0.25 * L**2)
    return np.maximum(p, 0.0) if cavitation else p


def _check_gap(e, c):
    if np.hypot(e[0], e[1]) >= c:
        raise ValueError("eccentricity must satisfy |e| < c")


def short_bearing_force(e, v, omega, R, c, L, mu):
    """Fluid-film force on the journal [N], short bearing with half-Sommerfeld cavitation.

    F = -mu R L^3 int max(0, -S(phi))/h(phi)^3 (cos phi, sin phi) dphi   (see module docstring).

    S = A sin(phi) + B cos(phi) = rho sin(phi + alpha) with A = omega e_x/2 - v_y,
    B = -omega e_y/2 - v_x, alpha = atan2(B, A); S < 0 exactly on phi in (pi - alpha, 2 pi - alpha).
    The integrand is analytic on that interval (it vanishes at both ends, where the kinks of
    max(0, .) sit), so 400-point Gauss-Legendre quadrature on it is accurate to round-off for
    eps up to ~0.9. ``short_bearing_force_grid`` is a brute-force check of this.
    """
    e = np.asarray(e, dtype=float)
    v = np.asarray(v, dtype=float)
    _check_gap(e, c)
    A = 0.5 * omega * e[0] - v[1]
    B = -0.5 * omega * e[1] - v[0]
    if A == 0.0 and B == 0.0:
        return np.zeros(2)
    alpha = np.arctan2(B, A)
    lo, hi = np.pi - alpha, 2.0 * np.pi - alpha
    phi = 0.5 * (hi - lo) * _GAUSS_NODES + 0.5 * (hi + lo)
    w = 0.5 * (hi - lo) * _GAUSS_WEIGHTS
    g = np.maximum(-_source_term(phi, e, v, omega), 0.0) / film_thickness(phi, e, c) ** 3
    return -mu * R * L**3 * np.array([np.dot(w, g * np.cos(phi)), np.dot(w, g * np.sin(phi))])


def short_bearing_force_grid(e, v, omega, R, c, L, mu, n=20000):
    """Brute-force version of :func:`short_bearing_force`.

    Evaluates p = max(0, p_short) pointwise on a uniform periodic grid of ``n`` points in phi
    (no knowledge of where the film ruptures) and integrates with the rectangle rule; the z
    integral is analytic. Error O(n^-2) from the two kinks.
    """
    e = np.asarray(e, dtype=float)
    v = np.asarray(v, dtype=float)
    _check_gap(e, c)
    phi = np.arange(n) * (2.0 * np.pi / n)
    # int_{-L/2}^{L/2} max(0, p_short) dz = (6 mu/h^3) max(0, -S) L^3/6
    pz = mu * L**3 * np.maximum(-_source_term(phi, e, v, omega), 0.0) / film_thickness(phi, e, c) ** 3
    dphi = 2.0 * np.pi / n
    return -R * dphi * np.array([np.sum(pz * np.cos(phi)), np.sum(pz * np.sin(phi))])


def short_bearing_load_closed_form(eps, R, c, L, mu, omega):
    """Ocvirk static load capacity W [N] and attitude angle psi [rad].

    W = (mu omega R L^3/(4 c^2)) eps/(1-eps^2)^2 sqrt(pi^2 (1-eps^2) + 16 eps^2),
    psi = atan2(pi sqrt(1-eps^2), 4 eps)   (angle load line -> eccentricity, in rotation sense).
    """
    eps = float(eps)
    if not 0.0 < eps < 1.0:
        raise ValueError("eps must be in (0, 1)")
    if omega <= 0:
        raise ValueError("omega must be > 0 (project convention)")
    W = mu * omega * R * L**3 / (4.0 * c**2) * eps / (1 - eps**2) ** 2 * np.sqrt(
        np.pi**2 * (1 - eps**2) + 16 * eps**2
    )
    psi = np.arctan2(np.pi * np.sqrt(1 - eps**2), 4 * eps)
    return W, psi


def short_bearing_coefficients_closed_form(eps, R, c, L, mu, omega):
    """Published short-bearing load, attitude angle and stiffness/damping coefficients.

    Returns a dict with
      ``W`` [N], ``psi`` [rad] (see :func:`short_bearing_load_closed_form`),
      ``a``, ``b``: dimensionless 2x2 arrays (Friswell et al. 2010, sec. 5.5, via ROSS; formulas in
      the module docstring), ``K = (W/c) a`` [N/m], ``D = (W/(c omega)) b`` [N s/m],
    all in the PUBLISHED basis (xi_2 = against the load, xi_1 = xi_2 rotated by -90 deg; for a
    downward load this is our x/y frame). Use :func:`published_frame_to_xy` for other loads.
    """
    W, psi = short_bearing_load_closed_form(eps, R, c, L, mu, omega)
    e2 = eps**2
    pi2 = np.pi**2
    s = np.sqrt(1 - e2)
    h0 = 1.0 / (pi2 * (1 - e2) + 16 * e2) ** 1.5
    a = h0 * np.array(
        [
            [
                4 * (pi2 * (2 - e2) + 16 * e2),
                np.pi * (pi2 * (1 - e2) ** 2 - 16 * e2**2) / (eps * s),
            ],
            [
                -np.pi * (pi2 * (1 - e2) * (1 + 2 * e2) + 32 * e2 * (1 + e2)) / (eps * s),
                4 * (pi2 * (1 + 2 * e2) + 32 * e2 * (1 + e2) / (1 - e2)),
            ],
        ]
    )
    b12 = -8 * (pi2 * (1 + 2 * e2) - 16 * e2)
    b = h0 * np.array(
        [
            [2 * np.pi * s * (pi2 * (1 + 2 * e2) - 16 * e2) / eps, b12],
            [b12, 2 * np.pi * (pi2 * (1 - e2) ** 2 + 48 * e2) / (eps * s)],
        ]
    )
    return {"W": W, "psi": psi, "a": a, "b": b, "K": W / c * a, "D": W / (c * omega) * b}


def published_frame_basis(load_angle):
    """Matrix P whose columns are the published basis vectors (xi_1, xi_2) in x/y components.

    ``load_angle``: direction of the applied static load on the journal, angle from +x towards
    +y [rad] (gravity: -pi/2). xi_2 = -(cos, sin)(load_angle) (direction of the static fluid
    force); xi_1 = xi_2 rotated by -90 deg, so that the journal (omega > 0) turns from xi_1
    towards xi_2. For load_angle = -pi/2 this is the identity.
    """
    xi2 = -np.array([np.cos(load_angle), np.sin(load_angle)])
    xi1 = np.array([xi2[1], -xi2[0]])
    return np.column_stack([xi1, xi2])


def published_frame_to_xy(M, load_angle):
    """Transform a 2x2 coefficient matrix from the published basis to x/y: P M P^T."""
    P = published_frame_basis(load_angle)
    return P @ np.asarray(M, dtype=float) @ P.T


def short_bearing_reference(eps, load_angle, R, c, L, mu, omega):
    """Static equilibrium and linear coefficients of a short bearing, in the project's x/y frame.

    For a static load of magnitude W(eps) (closed form) acting on the journal in direction
    ``load_angle`` (rad from +x towards +y; -pi/2 = downward), returns a dict:

      ``e``   (2,) static eccentricity vector [m]: eps c (cos, sin)(load_angle + psi), i.e. the
              journal is displaced from the load line by the attitude angle psi in the sense of
              rotation (for a downward load and counter-clockwise rotation: down and to +x);
      ``F``   (2,) fluid force on the journal [N] = -W (cos, sin)(load_angle) (balances the load);
      ``K``   (2, 2) stiffness  K_ij = -dF_i/de_j [N/m];
      ``D``   (2, 2) damping    D_ij = -dF_i/dv_j [N s/m];
      ``W``, ``psi``, ``eps``, and ``K_published``/``D_published`` (published basis).

    Intended use, at small L/D (e.g. 0.05):
    ``res = JournalBearing(...).evaluate(r=ref["e"], v=(0, 0), omega=omega, a=(0, 0))`` and
    compare ``res.force``, ``res.stiffness``, ``res.damping`` with ``ref["F"]``, ``ref["K"]``,
    ``ref["D"]``. A finite-length Reynolds solution approaches these only as L/D -> 0 (and the
    Reynolds cavitation condition approaches the pi-film one in that limit), so compare with a
    tolerance, not exactly.
    """
    cf = short_bearing_coefficients_closed_form(eps, R, c, L, mu, omega)
    W, psi = cf["W"], cf["psi"]
    theta = load_angle + psi
    e = eps * c * np.array([np.cos(theta), np.sin(theta)])
    F = -W * np.array([np.cos(load_angle), np.sin(load_angle)])
    return {
        "eps": float(eps),
        "W": W,
        "psi": psi,
        "e": e,
        "F": F,
        "K": published_frame_to_xy(cf["K"], load_angle),
        "D": published_frame_to_xy(cf["D"], load_angle),
        "K_published": cf["K"],
        "D_published": cf["D"],
    }


def numerical_coefficients(e, omega, R, c, L, mu, rel_step=1e-5, force=short_bearing_force):
    """K and D by central differences of ``force`` at (e, v = 0).

    K[:, j] = -(F(e + d e_j) - F(e - d e_j)) / (2 d),          d = rel_step * c,
    D[:, j] = -(F(e, +w e_j) - F(e, -w e_j)) / (2 w),           w = rel_step * c * omega.
    """
    e = np.asarray(e, dtype=float)
    K = np.zeros((2, 2))
    D = np.zeros((2, 2))
    d = rel_step * c
    w = rel_step * c * omega
    zero = np.zeros(2)
    for j in range(2):
        ej = np.zeros(2)
        ej[j] = 1.0
        K[:, j] = -(force(e + d * ej, zero, omega, R, c, L, mu) - force(e - d * ej, zero, omega, R, c, L, mu)) / (2 * d)
        D[:, j] = -(force(e, w * ej, omega, R, c, L, mu) - force(e, -w * ej, omega, R, c, L, mu)) / (2 * w)
    return K, D
