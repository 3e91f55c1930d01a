"""Model A: the LAVAL rotor (paper, section 4, eq. 14).

    m r'' + c r = F_f,1 + F_f,2 + F_ext            (eq. 14 with F_p = -F_g)

``r = (x, y)`` is the disk (journal) centre in the inertial frame whose origin is
the undeformed shaft centre; the paper writes ``2 F_f`` because its two bearings
are identical and both see the same position ``r``. Here each bearing's force is
kept separate so that the Laval and the elastic rotor share one interface
(:class:`~.structural.StructuralModel`): ``q = r``, ``n_q = 2``, and every port
(both bearings and the disk) is the 2x2 identity.

``m`` is ``rig.rotor_mass_kg``, ``c`` is ``rig.shaft_stiffness_N_per_m``
(Table 1: 5 kg and 295 kN/m, identified from the dry first bending frequency
38.6 Hz: ``c = m (2 pi f)^2``).
"""
from __future__ import annotations

import numpy as np

from ..rig import TABLE_1, RigParameters
from .structural import StructuralModel

__all__ = ["LavalRotor"]


def _positive(name: str, value) -> float:
    value = float(value)
    if not np.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a positive finite number, got {value}")
    return value


class LavalRotor(StructuralModel):
    """LAVAL rotor, eq. (14): ``M = m I``, ``C = c I``, ports = identity."""

    def __init__(self, rig: RigParameters = TABLE_1):
        self.rig = rig
        self.mass_kg = _positive("rotor_mass_kg", rig.rotor_mass_kg)
        self.stiffness_N_per_m = _positive("shaft_stiffness_N_per_m", rig.shaft_stiffness_N_per_m)
        eye = np.eye(2)
        n_bearings = len(rig.bearing_axial_positions_m)
        super().__init__(
            mass_matrix=self.mass_kg * eye,
            stiffness_matrix=self.stiffness_N_per_m * eye,
            bearing_ports=[eye] * n_bearings,
            disk_port=eye,
        )

    def __repr__(self) -> str:
        return f"LavalRotor(m={self.mass_kg} kg, c={self.stiffness_N_per_m} N/m)"
