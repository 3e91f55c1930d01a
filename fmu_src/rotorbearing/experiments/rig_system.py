"""The rig as an FMU system: the one place that knows which FMUs make model A or B, the rig's
parameters (Table 1) and the start equilibrium through the core models; writes the SSP.

    rs = RigSystem(rotor="laval", fluid_model="nonlinear", misalignment_m=(-0.15e-3, 0.07e-3))
    spec = rs.spec(step_size=1e-4, stop_time=0.3)          # cosim.ssp.SystemSpec, started at the equilibrium
    write_ssp("models/RotorBearingSystem.ssp", spec)       # or rs.write_ssp(path)
    run_system(spec, method="gs")                           # the generic master (rotorbearing.cosim.master)

The system (port convention: ``docs/fmu_interface.md``)::

    rotor      LavalRotor.fmu (model A) | ElasticRotor.fmu (model B)
    bearing_k  JournalBearing.fmu, z_offset = rig.bearing_axial_positions_m[k-1]

    rotor.r{k}_x, r{k}_y, v{k}_x, v{k}_y      -> bearing_k.r_x, r_y, v_x, v_y
    bearing_k.F_x, F_y, K_ij, D_ij            -> rotor.F{k}_x, F{k}_y, K{k}_ij, D{k}_ij

with the constant inputs given as parameter values: ``omega`` on all three, the misalignment
``a_x, a_y`` on both bearings (the same parallel misalignment for both, as in :mod:`..models`),
``F_ext = 0`` on the rotor; the rotor's initial state is the static equilibrium of the core
models (:func:`..models.equilibrium`), also given to the bearings as start values of their
journal-state inputs (libcosim evaluates them in initialisation mode).
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..cosim.master import BEARING_OUTPUTS, STATE_PORTS, rotor_input
from ..cosim.ssp import SystemSpec, write_container_description, write_ssp
from ..fmus._rotor import FLUID_MODEL_CODES
from ..fmus.elastic_rotor import elastic_core, elastic_parameters, static_shape
from ..fmus.laval_rotor import laval_parameters
from ..models import MODEL_SPECS, EquilibriumResult, RotorBearingModel, build_model, equilibrium
from ..rig import TABLE_1, RigParameters
from ..rotors import LavalRotor

__all__ = ["RigSystem", "ROTOR_FMUS", "BEARING_FMU", "SSP_NAME", "PAPER_MISALIGNMENT_M", "MODELS",
           "write_system_ssp", "bearing_instance"]

#: the paper's misalignment a = [-0.15 mm, 0.07 mm] (section 5, Fig. 6)
PAPER_MISALIGNMENT_M = (-0.15e-3, 0.07e-3)
ROTOR_FMUS = {"laval": "LavalRotor", "elastic": "ElasticRotor"}
BEARING_FMU = "JournalBearing"
SSP_NAME = "RotorBearingSystem"
#: paper model name -> (rotor, fluid model)
MODELS = MODEL_SPECS
#: rotor outputs recorded by importers that record connectors only (not connected)
ROTOR_OBSERVED = ("disk_x", "disk_y", "disk_v_x", "disk_v_y")
_FLUID_CODE = {name: code for code, name in FLUID_MODEL_CODES.items()}


def bearing_instance(k: int) -> str:
    """Instance name of bearing k (1-based)."""
    return f"bearing_{k}"


@dataclass
class RigSystem:
    """Rotor + two journal bearings of the rig as FMUs.

    rig: parameters (Table 1 by default); rotor: "laval" (model A) or "elastic" (model B);
    fluid_model: "nonlinear" (A1/B1) or "linearized" (A2/B2); misalignment_m: bearing centre a
    (both bearings); tilt_rad: angular misalignment; speed_rps: default ``rig.orbit_speed_rps``;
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
        if self.fluid_model not in _FLUID_CODE:
            raise ValueError(f"fluid_model must be 'nonlinear' or 'linearized', got {self.fluid_model!r}")
        self.misalignment_m = tuple(float(x) for x in self.misalignment_m)
        self.tilt_rad = tuple(float(x) for x in self.tilt_rad)
        self._core = None

    @classmethod
    def for_model(cls, model: str, **kwargs) -> "RigSystem":
        """The system of a paper model name (A1, A2, B1, B2)."""
        if model not in MODELS:
            raise ValueError(f"model must be one of {sorted(MODELS)}, got {model!r}")
        rotor, fluid = MODELS[model]
        return cls(rotor=rotor, fluid_model=fluid, **kwargs)

    # ------------------------------------------------------------------ description
    @property
    def omega(self) -> float:
        return 2 * math.pi * (self.rig.orbit_speed_rps if self.speed_rps is None else float(self.speed_rps))

    @property
    def model_name(self) -> str:
        """Paper name: A1, A2, B1, B2."""
        return ("A" if self.rotor == "laval" else "B") + ("1" if self.fluid_model == "nonlinear" else "2")

    def bearing_names(self) -> list[str]:
        return [bearing_instance(k) for k in range(1, len(self.rig.bearing_axial_positions_m) + 1)]

    def components(self) -> dict:
        """instance name -> FMU file."""
        comps = {"rotor": Path(self.models_dir) / f"{ROTOR_FMUS[self.rotor]}.fmu"}
        comps.update({b: Path(self.models_dir) / f"{BEARING_FMU}.fmu" for b in self.bearing_names()})
        return comps

    def rotor_parameters(self) -> dict:
        """Parameters of the rotor FMU (without the initial state)."""
        if self.rotor == "laval":
            p = laval_parameters(self.rig)
        else:
            p = elastic_parameters(self.rig, self.n_modes, self.n_elements)
            p["end_rotational_stiffness_N_m_per_rad"] = self.core_rotor().end_rotational_stiffness_N_m_per_rad
        p.update(unbalance_kg_m=self.rig.unbalance_kg_m if self.unbalance else 0.0, unbalance_phase_rad=0.0,
                 fluid_model=_FLUID_CODE[self.fluid_model])
        return p

    def bearing_parameters(self, k: int) -> dict:
        """Parameters of bearing k (0-based)."""
        p = dict(self.rig.bearing_kwargs())
        p.update(tilt_x=self.tilt_rad[0], tilt_y=self.tilt_rad[1], z_offset=float(self.rig.bearing_axial_positions_m[k]))
        p.update(self.bearing_options)
        return p

    def constant_inputs(self) -> dict:
        """instance -> inputs that stay constant (speed, misalignment, external force)."""
        out = {"rotor": {"omega": self.omega, "F_ext_x": 0.0, "F_ext_y": 0.0}}
        for b in self.bearing_names():
            out[b] = {"omega": self.omega, "a_x": self.misalignment_m[0], "a_y": self.misalignment_m[1]}
        return out

    def connections(self) -> list[tuple[str, str, str, str]]:
        """(start instance, output, end instance, input), by the port convention."""
        con = []
        for k, b in enumerate(self.bearing_names(), start=1):
            con += [("rotor", r.format(k=k), b, bi) for r, bi in STATE_PORTS]
            con += [(b, o, "rotor", rotor_input(o, k)) for o in BEARING_OUTPUTS]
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

    def core_model(self) -> RotorBearingModel:
        """The core model of this system (the models' builder: the same rotor and bearing parameters as
        the FMUs, the tilt as the registry's angular misalignment)."""
        tilt = {"tilt_x_rad": self.tilt_rad[0], "tilt_y_rad": self.tilt_rad[1]}
        effects = {"angular_misalignment": tilt} if any(self.tilt_rad) else {}
        return build_model(self.rig, self.core_rotor(), self.misalignment_m, effects,
                           speed_rps=self.omega / (2 * math.pi), fluid=self.fluid_model, **self.bearing_options)

    def core_equilibrium(self) -> EquilibriumResult:
        """Static equilibrium with the core models (same rotor and bearing parameters as the FMUs)."""
        return equilibrium(self.core_model().system(self.omega))

    def centred_q(self) -> np.ndarray:
        """q with the disk at the bearing centre a."""
        return static_shape(self.core_rotor(), self.misalignment_m)

    def initial_state_parameters(self, q, qd=None) -> dict:
        """Rotor FMU parameters that start it at generalised coordinates q (velocities qd)."""
        rotor = self.core_rotor()
        q = np.asarray(q, dtype=float).reshape(rotor.n_q)
        qd = np.zeros(rotor.n_q) if qd is None else np.asarray(qd, dtype=float).reshape(rotor.n_q)
        if self.rotor == "laval":
            return dict(r_init_x=float(q[0]), r_init_y=float(q[1]), v_init_x=float(qd[0]), v_init_y=float(qd[1]))
        p = dict(r_init_x=0.0, r_init_y=0.0, v_init_x=0.0, v_init_y=0.0)
        p.update({f"q0_{i + 1}": float(x) for i, x in enumerate(q)})
        p.update({f"qd0_{i + 1}": float(x) for i, x in enumerate(qd)})
        return p

    def parameters(self, q0=None, qd0=None) -> dict:
        """instance -> every value the SSP binds (parameters, constant inputs, start state)."""
        consts = self.constant_inputs()
        out = {"rotor": {**self.rotor_parameters(), **consts["rotor"], **self.initial_state_parameters(q0, qd0)}}
        rotor = self.core_rotor()
        q0 = np.asarray(q0, dtype=float)
        qd = np.zeros_like(q0) if qd0 is None else np.asarray(qd0, dtype=float)
        for k, b in enumerate(self.bearing_names()):
            T = rotor.bearing_ports[k]
            r, v = T @ q0, T @ qd
            out[b] = {**self.bearing_parameters(k), **consts[b],
                      "r_x": float(r[0]), "r_y": float(r[1]), "v_x": float(v[0]), "v_y": float(v[1])}
        for p in out.values():  # plain Python scalars (ints stay ints: Integer parameters)
            for name, v in p.items():
                p[name] = int(v) if isinstance(v, (int, np.integer)) and not isinstance(v, bool) else float(v)
        return out

    # ------------------------------------------------------------------ the SSP
    def spec(self, step_size: float = 1e-4, stop_time: float = 0.3, start: str = "equilibrium", q0=None,
             qd0=None) -> SystemSpec:
        """The :class:`~..cosim.ssp.SystemSpec`, started at the core equilibrium (``start="equilibrium"``),
        at the bearing centre (``"centred"``) or at ``q0``/``qd0`` (``start="q0"``)."""
        if start == "equilibrium":
            q0 = self.core_equilibrium().q
        elif start == "centred":
            q0 = self.centred_q()
        elif start != "q0":
            raise ValueError(f"start must be 'equilibrium', 'centred' or 'q0', got {start!r}")
        return SystemSpec(
            name=SSP_NAME, components=self.components(), parameters=self.parameters(q0, qd0),
            connections=self.connections(), step_size=float(step_size), stop_time=float(stop_time),
            observed={"rotor": list(ROTOR_OBSERVED)},
            description=f"model {self.model_name}: {ROTOR_FMUS[self.rotor]} in two {BEARING_FMU} FMUs (rotorbearing)")

    def write_ssp(self, path, **spec_kwargs) -> Path:
        return write_ssp(path, self.spec(**spec_kwargs))


def write_system_ssp(out_dir="models", model: str = "A1", verbose: bool = True, **kwargs) -> Path:
    """Write ``<out_dir>/RotorBearingSystem.ssp`` (the paper's misalignment, started at the
    equilibrium) and the same system as fmucontainer's JSON, ``<out_dir>/RotorBearingSystem.json``."""
    kwargs.setdefault("misalignment_m", PAPER_MISALIGNMENT_M)
    spec_kwargs = {k: kwargs.pop(k) for k in ("step_size", "stop_time", "start") if k in kwargs}
    spec = RigSystem.for_model(model, models_dir=out_dir, **kwargs).spec(**spec_kwargs)
    path = write_ssp(Path(out_dir) / f"{SSP_NAME}.ssp", spec)
    json_path = write_container_description(Path(out_dir) / f"{SSP_NAME}.json", spec)
    if verbose:
        print(f"written: {path}, {json_path}")
    return path
