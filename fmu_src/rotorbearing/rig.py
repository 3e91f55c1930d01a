"""Rig parameters: the one place they live, and the ``rig.json`` data contract.

Table 1 of the paper (test rig of the Institute of Applied Mechanics) is
:data:`TABLE_1`; :func:`load_rig` / :func:`save_rig` read and write ``rig.json``
as defined in ``rig-data-format.md`` (copied into ``docs/rig-data-format.md``).
Every key carries its SI unit in its name.
"""
from __future__ import annotations

import json
import math
from dataclasses import MISSING, asdict, dataclass, fields
from pathlib import Path

__all__ = ["RigParameters", "TABLE_1", "RigDataError", "load_rig", "save_rig", "REQUIRED_KEYS"]


class RigDataError(ValueError):
    """A data folder or rig.json that breaks the data contract (message names file and key)."""


@dataclass(frozen=True)
class RigParameters:
    """Parameters of the rotor test rig, SI units in every name.

    The first block is the required part of ``rig.json``; the rest is optional
    there and defaults to the paper's rig (Table 1 and section 3).
    """

    rotor_mass_kg: float
    shaft_stiffness_N_per_m: float
    bearing_radius_m: float
    radial_clearance_m: float
    bearing_length_m: float
    viscosity_Pa_s: float
    density_kg_per_m3: float
    bearing_axial_positions_m: tuple[float, float]
    unbalance_kg_m: float
    orbit_speed_rps: float
    reference_speed_rps: float
    # optional keys
    supply_pressure_Pa: float = 2.5e5
    noise_position_m: float | None = None
    noise_coefficient_rel: float | None = None
    shaft_diameter_m: float = 0.015
    shaft_length_m: float = 0.60
    first_bending_frequency_dry_Hz: float = 38.6
    shaft_youngs_modulus_Pa: float = 2.1e11
    shaft_material_density_kg_per_m3: float = 7850.0
    description: str = ""

    def __post_init__(self):
        _validate(asdict(self), source="RigParameters")

    def replace(self, **changes) -> "RigParameters":
        data = asdict(self)
        unknown = set(changes) - set(data)
        if unknown:
            raise RigDataError(f"unknown rig parameter(s) {sorted(unknown)}; known: {sorted(data)}")
        data.update(changes)
        return RigParameters(**data)

    def to_dict(self) -> dict:
        data = asdict(self)
        data["bearing_axial_positions_m"] = list(self.bearing_axial_positions_m)
        return {k: v for k, v in data.items() if v is not None}

    def bearing_kwargs(self) -> dict:
        """Keyword arguments for :class:`rotorbearing.JournalBearing` (the FMU's parameter names)."""
        return dict(
            radius=self.bearing_radius_m,
            clearance=self.radial_clearance_m,
            length=self.bearing_length_m,
            viscosity=self.viscosity_Pa_s,
            density=self.density_kg_per_m3,
        )


REQUIRED_KEYS = tuple(f.name for f in fields(RigParameters) if f.default is MISSING)
_OPTIONAL_NUMBER_KEYS = (
    "supply_pressure_Pa",
    "noise_position_m",
    "noise_coefficient_rel",
    "shaft_diameter_m",
    "shaft_length_m",
    "first_bending_frequency_dry_Hz",
    "shaft_youngs_modulus_Pa",
    "shaft_material_density_kg_per_m3",
)
# keys that may be zero (a rig may have no unbalance, no supply pressure, no noise)
_MAY_BE_ZERO = {"unbalance_kg_m", "supply_pressure_Pa", "noise_position_m", "noise_coefficient_rel"}


def _check_number(key: str, value, source: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise RigDataError(f"{source}: key '{key}' must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise RigDataError(f"{source}: key '{key}' must be finite, got {value}")
    if key in _MAY_BE_ZERO:
        if value < 0:
            raise RigDataError(f"{source}: key '{key}' must be >= 0, got {value}")
    elif value <= 0:
        raise RigDataError(f"{source}: key '{key}' must be > 0, got {value}")
    return value


def _validate(data: dict, source: str) -> None:
    for key in REQUIRED_KEYS:
        if key == "bearing_axial_positions_m":
            pos = data[key]
            if not isinstance(pos, (list, tuple)) or len(pos) != 2:
                raise RigDataError(f"{source}: key '{key}' must be a list of two numbers, got {pos!r}")
            for p in pos:
                if isinstance(p, bool) or not isinstance(p, (int, float)) or not math.isfinite(p):
                    raise RigDataError(f"{source}: key '{key}' must hold finite numbers, got {pos!r}")
        else:
            _check_number(key, data[key], source)
    for key in _OPTIONAL_NUMBER_KEYS:
        if data.get(key) is not None:
            _check_number(key, data[key], source)
    clearance, radius = data["radial_clearance_m"], data["bearing_radius_m"]
    if clearance >= radius:
        raise RigDataError(
            f"{source}: radial_clearance_m = {clearance} must be smaller than bearing_radius_m = {radius}"
        )


def rig_from_dict(data: dict, source: str = "rig.json") -> RigParameters:
    """Build :class:`RigParameters` from a rig.json dictionary; extra keys are ignored."""
    if not isinstance(data, dict):
        raise RigDataError(f"{source}: top level must be a JSON object, got {type(data).__name__}")
    missing = [k for k in REQUIRED_KEYS if k not in data]
    if missing:
        raise RigDataError(f"{source}: missing required key(s) {missing}")
    known = {f.name for f in fields(RigParameters)}
    kwargs = {k: v for k, v in data.items() if k in known}
    _validate({**{k: None for k in _OPTIONAL_NUMBER_KEYS}, **kwargs}, source)
    kwargs["bearing_axial_positions_m"] = tuple(float(p) for p in kwargs["bearing_axial_positions_m"])
    return RigParameters(**kwargs)


def read_json_file(path, name: str, missing_hint: str, error=RigDataError):
    """(file, parsed JSON) of ``path`` (a file, or a folder holding ``name``); ``error`` names the file."""
    path = Path(path)
    if path.is_dir():
        path = path / name
    if not path.exists():
        raise error(f"{path}: file not found ({missing_hint})")
    try:
        return path, json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise error(f"{path}: not valid JSON ({exc})") from None


def load_rig(path) -> RigParameters:
    """Read ``rig.json`` (a file, or a data folder holding one)."""
    path, data = read_json_file(path, "rig.json", "a data folder needs rig.json")
    return rig_from_dict(data, source=str(path))


def save_rig(rig: RigParameters, path) -> Path:
    """Write ``rig.json`` (to a file path, or into a folder)."""
    path = Path(path)
    if path.is_dir():
        path = path / "rig.json"
    path.write_text(json.dumps(rig.to_dict(), indent=2) + "\n")
    return path


#: Table 1 of the paper, plus the data contract's required keys the paper does not tabulate:
#: bearing axial positions (the two bearings sit either side of the supply groove at the
#: disk), unbalance (not given in the paper: an assumed value, labelled as such in the
#: shipped folder), orbit speed 21 rev/s (experiment 2), reference speed 100 rev/s (experiment 1).
TABLE_1 = RigParameters(
    rotor_mass_kg=5.0,
    shaft_stiffness_N_per_m=295e3,
    bearing_radius_m=50e-3,
    radial_clearance_m=170e-6,
    bearing_length_m=20e-3,
    viscosity_Pa_s=0.021,
    density_kg_per_m3=880.0,
    bearing_axial_positions_m=(-0.015, 0.015),
    unbalance_kg_m=5.0e-4,  # assumed: 10 g at 50 mm, a ~10 um orbit at 21 rev/s (the paper gives no value)
    orbit_speed_rps=21.0,
    reference_speed_rps=100.0,
    supply_pressure_Pa=2.5e5,
    shaft_diameter_m=0.015,
    shaft_length_m=0.60,
    first_bending_frequency_dry_Hz=38.6,
    description="Table 1 of the paper (rotor test rig with two journal bearings); unbalance assumed.",
)
