"""The common "structural model" interface shared by both rotor models.

Both rotors of the paper are linear, undamped, non-gyroscopic structures

    M q'' + C q = f,      f = sum_k T_k^T F_k + T_d^T F_ext          (eqs. 14 and 19)

written in generalised coordinates ``q`` (``n_q`` of them). Everything the
bearings, the ODE code, the FMUs and the masters need is expressed through
*ports*: a port ``T`` is a ``2 x n_q`` matrix that maps ``q`` to the ``(x, y)``
position of a point of the rotor in the inertial frame (x horizontal, y up,
origin at the undeformed shaft centre). Because the maps are linear, the same
port maps ``q'`` to that point's velocity, and by virtual work ``T^T F`` is the
generalised force of a force ``F = (F_x, F_y)`` acting at that point.

* ``bearing_ports[k]``: journal centre of bearing ``k`` (bearings ordered as
  ``rig.bearing_axial_positions_m``);
* ``disk_port``: disk centre (``r`` of the paper), where ``F_ext`` acts
  (e.g. unbalance).

Gravity does not appear: it is cancelled by the constant preload of the
external pressure support, ``F_p = -F_g`` (paper, section 4).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
import scipy.linalg

__all__ = ["StructuralModel"]


def _frozen(a, shape=None, name="array") -> np.ndarray:
    a = np.array(a, dtype=float)
    if shape is not None and a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite")
    a.setflags(write=False)
    return a


class StructuralModel:
    """Linear structural model ``M q'' + C q = f`` with bearing and disk ports.

    Attributes
    ----------
    n_q : int
        number of generalised coordinates.
    mass_matrix, stiffness_matrix : (n_q, n_q) arrays
        ``M`` and ``C`` (symmetric, ``M`` positive definite). Read-only.
    bearing_ports : list of (2, n_q) arrays
        ``T_bearing[k]``: ``q -> (x, y)`` of bearing ``k``'s journal centre.
    disk_port : (2, n_q) array
        ``T_disk``: ``q -> (x, y)`` of the disk centre.
    """

    def __init__(self, mass_matrix, stiffness_matrix, bearing_ports: Sequence, disk_port):
        M = np.asarray(mass_matrix, dtype=float)
        if M.ndim != 2 or M.shape[0] != M.shape[1] or M.shape[0] < 1:
            raise ValueError(f"mass_matrix must be square, got shape {M.shape}")
        n = M.shape[0]
        self.n_q: int = n
        self.mass_matrix = _frozen(M, (n, n), "mass_matrix")
        self.stiffness_matrix = _frozen(stiffness_matrix, (n, n), "stiffness_matrix")
        self.bearing_ports = [_frozen(T, (2, n), f"bearing_ports[{k}]") for k, T in enumerate(bearing_ports)]
        self.disk_port = _frozen(disk_port, (2, n), "disk_port")
        self._mass_factor = scipy.linalg.cho_factor(self.mass_matrix)

    # --- kinematics (ports) -------------------------------------------------
    @property
    def n_bearings(self) -> int:
        return len(self.bearing_ports)

    def positions(self, q) -> list[np.ndarray]:
        """(x, y) of every bearing's journal centre; also velocities when given ``q'``."""
        q = np.asarray(q, dtype=float)
        return [T @ q for T in self.bearing_ports]

    def disk_position(self, q) -> np.ndarray:
        """(x, y) of the disk centre (``r``); also its velocity when given ``q'``."""
        return self.disk_port @ np.asarray(q, dtype=float)

    # --- forces -------------------------------------------------------------
    def generalized_force(self, bearing_forces, F_ext=None) -> np.ndarray:
        """``f = sum_k T_bearing[k]^T F_k + T_disk^T F_ext`` (right-hand side of eqs. 14, 19).

        ``bearing_forces``: one (F_x, F_y) per bearing, in bearing order;
        ``F_ext``: force on the disk centre (None = zero).
        """
        forces = [np.asarray(F, dtype=float) for F in bearing_forces]
        if len(forces) != self.n_bearings:
            raise ValueError(f"expected {self.n_bearings} bearing forces, got {len(forces)}")
        f = np.zeros(self.n_q)
        for T, F in zip(self.bearing_ports, forces):
            f += T.T @ F
        if F_ext is not None:
            f += self.disk_port.T @ np.asarray(F_ext, dtype=float)
        return f

    def acceleration(self, q, bearing_forces, F_ext=None) -> np.ndarray:
        """``q'' = M^-1 (f - C q)``."""
        rhs = self.generalized_force(bearing_forces, F_ext) - self.stiffness_matrix @ np.asarray(q, dtype=float)
        return scipy.linalg.cho_solve(self._mass_factor, rhs)

    # --- derived quantities -------------------------------------------------
    def eigenfrequencies_Hz(self) -> np.ndarray:
        """Undamped eigenfrequencies of ``M q'' + C q = 0``, ascending (each bending
        frequency appears twice: x and y plane)."""
        try:  # M x = mu C x, mu = 1/omega^2: accurate lowest frequencies (C positive definite)
            mu = scipy.linalg.eigh(self.mass_matrix, self.stiffness_matrix, eigvals_only=True)
            w = 1.0 / np.sqrt(mu[::-1])
        except np.linalg.LinAlgError:  # C singular (e.g. free rotor)
            w2 = scipy.linalg.eigh(self.stiffness_matrix, self.mass_matrix, eigvals_only=True)
            w = np.sqrt(np.clip(w2, 0.0, None))
        return w / (2 * np.pi)

    @property
    def first_bending_frequency_Hz(self) -> float:
        return float(self.eigenfrequencies_Hz()[0])

    def static_compliance_at_disk(self) -> np.ndarray:
        """2x2 static compliance ``T_d C^-1 T_d^T`` at the disk centre [m/N]."""
        return self.disk_port @ np.linalg.solve(self.stiffness_matrix, self.disk_port.T)

    @property
    def static_stiffness_at_disk_N_per_m(self) -> float:
        """Force at the disk centre per unit disk deflection (x direction; y is identical)."""
        return float(1.0 / self.static_compliance_at_disk()[0, 0])
