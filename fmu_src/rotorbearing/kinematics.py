"""Joint kinematics of the cylindrical bearing (paper eqs. 2 and 8-12), evaluated pointwise.

All functions accept numpy arrays (real, or complex for complex-step sensitivities)
and broadcast over points of the film.  Notation as in the paper's Fig. 3:
R1 journal radius, R2 bearing (shell) radius, phi the circumferential angle
measured from the bearing frame's x axis towards y, y = R2 * phi.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class FilmKinematics:
    """Local film quantities at points of the film (paper eqs. 2, 9-12)."""

    h: np.ndarray  # film thickness h = h2 - h1
    v1: np.ndarray  # tangential velocity of the journal surface (v2 = 0)
    dh_dt: np.ndarray  # squeeze term of eq. (2)
    normal_x: np.ndarray  # journal normal at P1 times dA_journal / dA_film (see film_kinematics)
    normal_y: np.ndarray


def local_eccentricity(e_x, e_y, cos_phi, sin_phi):
    """Eq. (8): eccentricity in the local frame (F_x radial, F_y tangential)."""
    e_r = e_x * cos_phi + e_y * sin_phi
    e_t = -e_x * sin_phi + e_y * cos_phi
    return e_r, e_t


def film_kinematics(e_x, e_y, de_x, de_y, omega, cos_phi, sin_phi, R1, R2) -> FilmKinematics:
    """Local heights, velocities and squeeze term of the film (eqs. 2 and 8-12).

    e = journal centre C1 minus bearing centre C2 (bearing frame), de its time
    derivative, omega the journal's angular speed; the bearing is fixed (u2 = v2 = 0).

    h1 = e_r + sqrt(R1^2 - e_t^2)                         (9)
    h2 = R2                                               (10)
    u1 = omega e_t + de_x cos(phi) + de_y sin(phi)         (11)
    v1 = omega sqrt(R1^2 - e_t^2) - de_x sin(phi) + de_y cos(phi)   (12, square root corrected)
    dh/dt = -u1 + v1 dh1/dy, with dh1/dy = (1/R2) dh1/dphi (2)

    The force of eq. (13) acts on the journal surface: F = -int p n1 dA1.  Written over the
    film coordinates (y = R2 phi, z), n1 dA1 = (h1 n - dh1/dphi t) / R2 dy dz, i.e. the journal's
    unit normal (P1 - C1)/R1 times the area ratio h1 R1 / (s R2), s = sqrt(R1^2 - e_t^2).  With
    this weight a uniform pressure exerts exactly no net force (a closed surface), whatever e.
    """
    e_r, e_t = local_eccentricity(e_x, e_y, cos_phi, sin_phi)
    s = np.sqrt(R1 * R1 - e_t * e_t)
    h1 = e_r + s
    # d e_r/d phi = e_t, d e_t/d phi = -e_r  =>  d h1/d phi = e_t + e_t e_r / s
    dh1_dy = (e_t + e_t * e_r / s) / R2
    u1 = omega * e_t + de_x * cos_phi + de_y * sin_phi
    v1 = omega * s - de_x * sin_phi + de_y * cos_phi
    dh_dt = -u1 + v1 * dh1_dy
    # n1 dA1 / (dy dz) = (h1 n - dh1/dphi t) / R2 with n = (cos, sin), t = (-sin, cos)
    dh1_dphi = dh1_dy * R2
    normal_x = (h1 * cos_phi + dh1_dphi * sin_phi) / R2
    normal_y = (h1 * sin_phi - dh1_dphi * cos_phi) / R2
    return FilmKinematics(h=R2 - h1, v1=v1, dh_dt=dh_dt, normal_x=normal_x, normal_y=normal_y)
