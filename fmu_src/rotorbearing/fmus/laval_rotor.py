"""LavalRotor FMU: model A of the paper (eq. 14; A1 "nonlinear", A2 "linearized", eq. 18).

    m r'' + c r = F_1 + F_2 + F_ext + F_unb          (F_p = -F_g cancelled, as in the paper)

``q = r`` (disk = both journals, every port the identity).  Ports, fluid models and the exact
(matrix exponential) step are described in :mod:`._rotor`.  The initial state is
``r(t0) = (r_init_x, r_init_y)``, ``r'(t0) = (v_init_x, v_init_y)``; the master sets the
equilibrium there.
"""
from __future__ import annotations

import numpy as np

from ..rig import TABLE_1
from ..rotors import LavalRotor
from ._framework import parameter
from ._rotor import RotorSlaveBase, port_variables

__all__ = ["LavalRotorSlave", "laval_rig", "laval_parameters"]


def laval_rig(p, base=TABLE_1):
    """RigParameters of the FMU's parameter dict (the core model the master uses must match)."""
    return base.replace(rotor_mass_kg=p["rotor_mass_kg"], shaft_stiffness_N_per_m=p["shaft_stiffness_N_per_m"])


def laval_parameters(rig) -> dict:
    """FMU parameters (rotor part) for a RigParameters."""
    return dict(rotor_mass_kg=rig.rotor_mass_kg, shaft_stiffness_N_per_m=rig.shaft_stiffness_N_per_m)


class LavalRotorSlave(RotorSlaveBase):
    model_name = "LavalRotor"
    model_description = ("LAVAL rotor m r'' + c r = F_1 + F_2 + F_ext + unbalance (paper eq. 14), exact step with "
                         "the bearings' interface Jacobians (nonlinear) or frozen linearised forces (eq. 18)")
    experiment = (0.0, 0.1, 1e-3)
    variables = port_variables() + (
        parameter("rotor_mass_kg", TABLE_1.rotor_mass_kg, "kg", "rotor mass m"),
        parameter("shaft_stiffness_N_per_m", TABLE_1.shaft_stiffness_N_per_m, "N/m", "shaft stiffness c at the disk"),
        parameter("r_init_x", 0.0, "m", "initial disk (journal) position x"),
        parameter("r_init_y", 0.0, "m", "initial disk (journal) position y"),
        parameter("v_init_x", 0.0, "m/s", "initial disk (journal) velocity x"),
        parameter("v_init_y", 0.0, "m/s", "initial disk (journal) velocity y"),
    )

    def structure(self, p):
        try:
            rig = laval_rig(p)
        except Exception as e:  # RigDataError is a ValueError; anything else: report as invalid too
            raise ValueError(str(e)) from None
        return LavalRotor(rig)

    def initial_state(self, s, p):
        return np.array([p["r_init_x"], p["r_init_y"]]), np.array([p["v_init_x"], p["v_init_y"]])
