"""The co-simulation system: which FMUs, which connections, which parameters (from a RigParameters).

One :class:`CosimSystem` is read by the masters (:mod:`.masters`) and by the SSP export
(:func:`.ssp.spec_from_system`), so both describe the same system:

    rotor      LavalRotor.fmu | ElasticRotor.fmu  (the one word ``rotor="laval" | "elastic"``)
    bearing1   JournalBearing.fmu  (z_offset = rig.bearing_axial_positions_m[0])
    bearing2   JournalBearing.fmu  (z_offset = rig.bearing_axial_positions_m[1])

    rotor.r{k}_x, r{k}_y, v{k}_x, v{k}_y      -> bearing{k}.r_x, r_y, v_x, v_y
    bearing{k}.F_x, F_y, K_ij, D_ij           -> rotor.F{k}_x, F{k}_y, K{k}_ij, D{k}_ij

and the system-level constants (set by the master as inputs): ``omega`` on all three, the
misalignment ``a`` on both bearings (``bearing{k}.a_x, a_y``; the same parallel misalignment
for both, as in :mod:`..models`), ``F_ext = 0`` on the rotor.  Swapping the rotor changes the
FMU file and its rotor parameters, never a connection.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..fmus.elastic_rotor import elastic_core, elastic_parameters, static_shape
from ..fmus.laval_rotor import laval_parameters
from ..rig import TABLE_1, RigParameters
from ..rotors import LavalRotor

__all__ = ["CosimSystem", "ROTOR_FMUS", "BEARING_FMU", "BEARING_PORT", "ROTOR_PORT"]

ROTOR_FMUS = {"laval": "LavalRotor", "elastic": "ElasticRotor"}
BEARING_FMU = "JournalBearing"
_IJ = ("xx", "xy", "yx", "yy")
#: bearing inputs fed by the rotor, and the rotor outputs they come from (format with k)
ROTOR_PORT = (("r{k}_x", "r_x"), ("r{k}_y", "r_y"), ("v{k}_x", "v_x"), ("v{k}_y", "v_y"))
#: bearing outputs fed to the rotor: (bearing output, rotor input with k)
BEARING_PORT = (("F_x", "F{k}_x"), ("F_y", "F{k}_y")) + tuple((f"K_{ij}", f"K{{k}}_{ij}") for ij in _IJ) + \
    tuple((f"D_{ij}", f"D{{k}}_{ij}") for ij in _IJ)


@dataclass
class CosimSystem:
    """Rotor + two journal bearings as FMUs.

    rig: parameters (Table 1 by default); rotor: "laval" or "elastic"; fluid_model:
    "nonlinear" (A1/B1) or "linearized" (A2/B2); misalignment_m: the bearing centre a (both
    bearings); tilt_rad: angular misalignment; speed_rps: default ``rig.orbit_speed_rps``;
    unbalance: include ``rig.unbalance_kg_m`` (else 0); models_dir: where the FMUs are;
    bearing_options: extra JournalBearing parameters (e.g. n_circumferential).
    """

    rig: RigParameters = TABLE_1
    rotor: str = "laval"
    fluid_model: str = "nonlinear"
    misalignment_m: tuple = (0.0, 0.0)
    tilt_rad: tuple = (0.0, 0.0)
    speed_rps: float | None = None
    unbalance: bool = True
    models_dir: str | os.PathLike = "models"
    n_modes: int = 12
    n_elements: int = 24
    bearing_options: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.rotor not in ROTOR_FMUS:
            raise ValueError(f"rotor must be one of {sorted(ROTOR_FMUS)}, got {self.rotor!r}")
        if self.fluid_model not in ("nonlinear", "linearized"):
            raise ValueError(f"fluid_model must be 'nonlinear' or 'linearized', got {self.fluid_model!r}")
        self.misalignment_m = tuple(float(x) for x in self.misalignment_m)
        self.tilt_rad = tuple(float(x) for x in self.tilt_rad)
        self._core = None

    # ------------------------------------------------------------------ description
    @property
    def omega(self) -> float:
        return 2 * math.pi * (self.rig.orbit_speed_rps if self.speed_rps is None else float(self.speed_rps))

    @property
    def model_name(self) -> str:
        """Paper name: A1, A2, B1, B2."""
        return ("A" if self.rotor == "laval" else "B") + ("1" if self.fluid_model == "nonlinear" else "2")

    def bearing_names(self) -> list[str]:
        return [f"bearing{k}" for k in range(1, len(self.rig.bearing_axial_positions_m) + 1)]

    def components(self) -> dict:
        """instance name -> FMU model name."""
        comps = {"rotor": ROTOR_FMUS[self.rotor]}
        comps.update({b: BEARING_FMU for b in self.bearing_names()})
        return comps

    def fmu_path(self, instance: str) -> Path:
        return Path(self.models_dir) / f"{self.components()[instance]}.fmu"

    def rotor_parameters(self) -> dict:
        """Parameters of the rotor FMU (without the initial state)."""
        if self.rotor == "laval":
            p = laval_parameters(self.rig)
        else:
            p = elastic_parameters(self.rig, self.n_modes, self.n_elements)
            p["end_rotational_stiffness_N_m_per_rad"] = self.core_rotor().end_rotational_stiffness_N_m_per_rad
        p.update(unbalance_kg_m=self.rig.unbalance_kg_m if self.unbalance else 0.0, unbalance_phase_rad=0.0,
                 fluid_model={"nonlinear": 1, "linearized": 2}[self.fluid_model])
        return p

    def bearing_parameters(self, k: int) -> dict:
        """Parameters of bearing k (0-based)."""
        p = dict(self.rig.bearing_kwargs())
        p.update(tilt_x=self.tilt_rad[0], tilt_y=self.tilt_rad[1], z_offset=float(self.rig.bearing_axial_positions_m[k]))
        p.update(self.bearing_options)
        return p

    def parameters(self) -> dict:
        """instance -> parameter dict."""
        out = {"rotor": self.rotor_parameters()}
        out.update({b: self.bearing_parameters(k) for k, b in enumerate(self.bearing_names())})
        return out

    def constant_inputs(self) -> dict:
        """instance -> inputs the master sets once (speed, misalignment, external force)."""
        out = {"rotor": {"omega": self.omega, "F_ext_x": 0.0, "F_ext_y": 0.0}}
        for b in self.bearing_names():
            out[b] = {"omega": self.omega, "a_x": self.misalignment_m[0], "a_y": self.misalignment_m[1]}
        return out

    def connections(self) -> list[tuple[str, str, str, str]]:
        """(from instance, output, to instance, input)."""
        con = []
        for k, b in enumerate(self.bearing_names(), start=1):
            con += [("rotor", src.format(k=k), b, dst) for src, dst in ROTOR_PORT]
            con += [(b, src, "rotor", dst.format(k=k)) for src, dst in BEARING_PORT]
        return con

    # ------------------------------------------------------------------ core model
    def core_rotor(self):
        """The core StructuralModel matching the rotor FMU's parameters."""
        if self._core is None:
            if self.rotor == "laval":
                self._core = LavalRotor(self.rig)
            else:
                p = elastic_parameters(self.rig, self.n_modes, self.n_elements)
                p["end_rotational_stiffness_N_m_per_rad"] = 0.0
                self._core = elastic_core(p)
        return self._core

    def initial_state_parameters(self, q, qd=None) -> dict:
        """Rotor FMU parameters that start it at generalised coordinates q (velocities qd)."""
        rotor = self.core_rotor()
        q = np.asarray(q, dtype=float).reshape(rotor.n_q)
        qd = np.zeros(rotor.n_q) if qd is None else np.asarray(qd, dtype=float).reshape(rotor.n_q)
        if self.rotor == "laval":
            return dict(r_init_x=q[0], r_init_y=q[1], v_init_x=qd[0], v_init_y=qd[1])
        p = dict(r_init_x=0.0, r_init_y=0.0, v_init_x=0.0, v_init_y=0.0)
        p.update({f"q0_{i + 1}": float(x) for i, x in enumerate(q)})
        p.update({f"qd0_{i + 1}": float(x) for i, x in enumerate(qd)})
        return p

    def centred_q(self) -> np.ndarray:
        """q with the disk at the bearing centre a (a start for the equilibrium)."""
        return static_shape(self.core_rotor(), self.misalignment_m)
