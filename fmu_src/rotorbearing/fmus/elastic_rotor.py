"""ElasticRotor FMU: model B of the paper (eq. 19; B1 "nonlinear", B2 "linearized", eq. 20).

    M q'' + C q = T_1^T F_1 + T_2^T F_2 + T_d^T (F_ext + F_unb)

Beam-FE shaft with a rigid disk, reduced to ``n_modes`` Ritz modes (12 by default), see
:class:`~..rotors.ElasticRotor`.  Same ports as LavalRotor.fmu (see :mod:`._rotor`).

Initial state: ``q(t0) = q_s(r_init) + (q0_1 .. q0_n)`` and likewise for ``q'``, where
``q_s(r)`` is the static deflection under a force on the disk that puts the disk at ``r``
(``q_s = C^-1 T_d^T f`` with ``T_d q_s = r``).  For the symmetric rig (equal bearings at
+-z on the rigid disk) that *is* the coupled equilibrium shape; in general the master passes
the equilibrium ``q_bar`` in ``q0_*`` (and ``r_init = 0``).  Modal coordinates are mass
normalised (unit ``m.kg^0.5``; declared as "1" since they are not a physical quantity).
"""
from __future__ import annotations

import numpy as np

from ..rig import TABLE_1
from ..rotors import ElasticRotor
from ._framework import parameter
from ._rotor import RotorSlaveBase, port_variables

__all__ = ["ElasticRotorSlave", "elastic_rig", "elastic_parameters", "MAX_MODES"]

MAX_MODES = 12
_RIG_KEYS = ("rotor_mass_kg", "shaft_diameter_m", "shaft_length_m", "shaft_youngs_modulus_Pa",
             "shaft_material_density_kg_per_m3", "first_bending_frequency_dry_Hz", "bearing_radius_m",
             "radial_clearance_m")


def elastic_rig(p, base=TABLE_1):
    """RigParameters of the FMU's parameter dict (the core model the master uses must match)."""
    return base.replace(**{k: p[k] for k in _RIG_KEYS},
                        bearing_axial_positions_m=(p["bearing_axial_position_1_m"], p["bearing_axial_position_2_m"]))


def elastic_parameters(rig, n_modes=12, n_elements=24) -> dict:
    """FMU parameters (rotor part) for a RigParameters."""
    p = {k: getattr(rig, k) for k in _RIG_KEYS}
    p.update(bearing_axial_position_1_m=rig.bearing_axial_positions_m[0],
             bearing_axial_position_2_m=rig.bearing_axial_positions_m[1], n_modes=int(n_modes),
             n_elements=int(n_elements))
    return p


def elastic_core(p) -> ElasticRotor:
    """The core rotor model for the FMU parameter dict ``p``."""
    k_t = p["end_rotational_stiffness_N_m_per_rad"]
    if not k_t >= 0:
        raise ValueError(f"end_rotational_stiffness_N_m_per_rad must be >= 0 (0 = tune), got {k_t!r}")
    if not 2 <= p["n_modes"] <= MAX_MODES:
        raise ValueError(f"n_modes must be an even integer in [2, {MAX_MODES}], got {p['n_modes']!r}")
    try:
        rig = elastic_rig(p)
    except Exception as e:
        raise ValueError(str(e)) from None
    return ElasticRotor(rig, n_modes=p["n_modes"], n_elements=p["n_elements"],
                        end_rotational_stiffness_N_m_per_rad=None if k_t == 0 else k_t)


def static_shape(rotor, r) -> np.ndarray:
    """q with T_d q = r: static deflection under a disk force."""
    G = np.linalg.solve(rotor.stiffness_matrix, rotor.disk_port.T)  # n x 2
    f = np.linalg.solve(rotor.disk_port @ G, np.asarray(r, dtype=float))
    return G @ f


class ElasticRotorSlave(RotorSlaveBase):
    model_name = "ElasticRotor"
    model_description = ("Elastic rotor (Bernoulli beam FE + rigid disk, Ritz modes) M q'' + C q = T_1^T F_1 + "
                         "T_2^T F_2 + T_d^T (F_ext + unbalance) (paper eq. 19), exact step with interface "
                         "Jacobians (nonlinear) or frozen linearised forces (eq. 20)")
    experiment = (0.0, 0.1, 1e-3)
    variables = port_variables() + (
        parameter("rotor_mass_kg", TABLE_1.rotor_mass_kg, "kg", "rotor mass (shaft + disk)"),
        parameter("shaft_diameter_m", TABLE_1.shaft_diameter_m, "m", "shaft diameter"),
        parameter("shaft_length_m", TABLE_1.shaft_length_m, "m", "shaft length between the end supports"),
        parameter("shaft_youngs_modulus_Pa", TABLE_1.shaft_youngs_modulus_Pa, "Pa", "Young's modulus of the shaft"),
        parameter("shaft_material_density_kg_per_m3", TABLE_1.shaft_material_density_kg_per_m3, "kg/m3",
                  "density of the shaft (and disk) material"),
        parameter("first_bending_frequency_dry_Hz", TABLE_1.first_bending_frequency_dry_Hz, "Hz",
                  "dry first bending frequency the end supports' rotational springs are tuned to"),
        parameter("end_rotational_stiffness_N_m_per_rad", 0.0, "N.m",
                  "rotational spring at each end support (N m/rad); 0 = tune to first_bending_frequency_dry_Hz"),
        parameter("bearing_radius_m", TABLE_1.bearing_radius_m, "m", "bearing radius (disk outer radius + clearance)"),
        parameter("radial_clearance_m", TABLE_1.radial_clearance_m, "m", "radial clearance of the bearings"),
        parameter("bearing_axial_position_1_m", TABLE_1.bearing_axial_positions_m[0], "m",
                  "axial position of bearing 1 from the disk centre"),
        parameter("bearing_axial_position_2_m", TABLE_1.bearing_axial_positions_m[1], "m",
                  "axial position of bearing 2 from the disk centre"),
        parameter("n_modes", 12, None, "number of Ritz modes in all (even, half per bending plane, <= 12)", type=int),
        parameter("n_elements", 24, None, "number of beam elements along the shaft", type=int),
        parameter("r_init_x", 0.0, "m", "initial disk position x (static deflection shape)"),
        parameter("r_init_y", 0.0, "m", "initial disk position y (static deflection shape)"),
        parameter("v_init_x", 0.0, "m/s", "initial disk velocity x (static deflection shape)"),
        parameter("v_init_y", 0.0, "m/s", "initial disk velocity y (static deflection shape)"),
    ) + tuple(parameter(f"q0_{i}", 0.0, "1", f"initial modal coordinate {i} (added to the r_init shape; m.kg^0.5)")
              for i in range(1, MAX_MODES + 1)) + tuple(
        parameter(f"qd0_{i}", 0.0, "1", f"initial modal velocity {i} (added to the v_init shape; m.kg^0.5/s)")
        for i in range(1, MAX_MODES + 1))

    def structure(self, p):
        return elastic_core(p)

    def initial_state(self, s, p):
        n = s.n_q
        extra = [p[f"q0_{i}"] for i in range(n + 1, MAX_MODES + 1)] + [p[f"qd0_{i}"] for i in range(n + 1, MAX_MODES + 1)]
        if any(x != 0 for x in extra):
            raise ValueError(f"q0_i / qd0_i for i > n_modes = {n} must be 0")
        q0 = static_shape(s, (p["r_init_x"], p["r_init_y"])) + np.array([p[f"q0_{i}"] for i in range(1, n + 1)])
        qd0 = static_shape(s, (p["v_init_x"], p["v_init_y"])) + np.array([p[f"qd0_{i}"] for i in range(1, n + 1)])
        return q0, qd0
