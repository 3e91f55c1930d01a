"""The effect registry: one :class:`Effect` entry per effect of the data contract's vocabulary.

An effect is something the rig may do that the paper's model A does not (``docs/rig-data-format.md``,
"truth.json"). Its entry says everything the package needs to know about it:

* its name and its parameters (:class:`Parameter`: unit, neutral value, physical bounds, and for the
  diagnosis the model parameter, its finite-difference step, its search bounds and typical starts);
* how it enters the physics: ``bearing_options(params, z_m, options)`` changes the keyword
  arguments of the :class:`~rotorbearing.bearing.JournalBearing` at axial position ``z_m``
  (tilt, viscosity, groove pressure, ...), ``add_external_force(params, t_s, omega, force)``
  returns ``force`` plus the effect's force on the disk (N, complex ``F_x + i F_y``);
* which observables it acts on (:data:`OBSERVABLES`);
* for effects the diagnosis fits as linear amplitudes (the 3X force): the names of those linear
  parameters, pairs ``<stem>_re``, ``<stem>_im`` of complex amplitudes (neutral 0), and
  ``from_linear(lin)``, their conversion to the contract's parameters, and (optional) ``to_linear(params)``,
  its inverse (the linear parameters of a known truth);
* for the blind benchmark (:class:`BenchmarkSize`): the effect's size measure, how a random instance of
  a given size is drawn, the benchmark's size range and the error measures of a diagnosed instance;
* ``separated_from``: for another effect whose signature resembles this one's, the measurement that
  tells them apart (the diagnosis reports it when the two are confounded; :func:`separating_measurement`).

The virtual rig (truth model, ``--effect``), the diagnosis model and its fits read this registry;
``docs/adding_an_effect.md`` shows how an effect is added (one :func:`register` call plus its tests).
This module imports nothing of the package (numpy only): it describes effects, the layers above apply them.
"""
from __future__ import annotations

import cmath
import math
import numbers
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Callable, Iterator

import numpy as np

__all__ = [
    "OBSERVABLES",
    "Parameter",
    "BenchmarkSize",
    "SearchAxis",
    "Effect",
    "EffectError",
    "VOCABULARY",
    "REGISTRY",
    "register",
    "unregister",
    "registered",
    "get",
    "names",
    "valid_text",
    "check_parameters",
    "bearing_options",
    "external_force",
    "benchmark_effects",
    "BENCHMARK_MIX",
    "separating_measurement",
]

#: observables an effect can act on (the files and harmonics of a measurement folder)
OBSERVABLES = ("equilibrium", "coefficients", "orbit_1x", "orbit_3x")


class EffectError(ValueError):
    """Unknown effect or parameter, or a parameter outside its bounds; the message lists the valid ones."""


@dataclass(frozen=True)
class Parameter:
    """One parameter of an effect, under its data-contract name (the unit is in the name).

    ``lower``/``upper``: physical bounds (None: unbounded); ``lower_open``: the lower bound itself is
    invalid (a viscosity factor of 0). The diagnosis fits the parameter as ``model_name`` (None: not
    a nonlinear model parameter, e.g. the 3X amplitudes, fitted as linear ones) with a forward
    finite-difference step ``fd_step`` inside ``search_bounds``.
    """

    name: str
    unit: str
    neutral: float
    lower: float | None = None
    upper: float | None = None
    lower_open: bool = False
    model_name: str | None = None
    fd_step: float | None = None
    search_bounds: tuple[float | None, float | None] = (None, None)
    description: str = ""

    def check(self, effect: str, value) -> float:
        """``value`` as a float, or :class:`EffectError` naming the value and the bound."""
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise EffectError(f"effect '{effect}': parameter '{self.name}' must be a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise EffectError(f"effect '{effect}': parameter '{self.name}' must be finite, got {value}")
        if self.lower is not None and (value <= self.lower if self.lower_open else value < self.lower):
            op = ">" if self.lower_open else ">="
            raise EffectError(f"effect '{effect}': {self.name} must be {op} {self.lower:g}, got {value:g}")
        if self.upper is not None and value > self.upper:
            raise EffectError(f"effect '{effect}': {self.name} must be <= {self.upper:g}, got {value:g}")
        return value

    def clip(self, value: float) -> float:
        """``value`` moved into the closed physical bounds (an open bound is left to the physics to reject)."""
        if self.lower is not None and not self.lower_open:
            value = max(self.lower, value)
        if self.upper is not None:
            value = min(self.upper, value)
        return value


@dataclass(frozen=True)
class BenchmarkSize:
    """What the blind benchmark knows about an effect (``diagnosis/blind.py`` names no effect).

    ``size(params)``: the size of an instance (contract parameters), >= 0, in ``unit``;
    ``draw(rng, low, high)``: contract parameters of a random instance whose size is uniform in
    ``[low, high]`` (a given size s: ``low == high == s``), the other parameters as ``draw_text`` says;
    ``size_range``: the benchmark's range of sizes; ``display``: (factor, unit) for tables;
    ``relative_error(true, est)``: the diagnosed instance's error relative to the true size (default
    ``|size(est) - size(true)| / size(true)``); ``vector_error(true, est)``: optional error of the whole
    parameter vector relative to the true size, up to the effect's symmetries.
    """

    measure: str
    unit: str
    size: Callable[[dict], float]
    draw: Callable[[np.random.Generator, float, float], dict]
    size_range: tuple[float, float]
    draw_text: str = ""
    display: tuple[float, str] = (1.0, "")
    relative_error: Callable[[dict, dict], float] | None = None
    vector_error: Callable[[dict, dict], float] | None = None

    def __post_init__(self):
        low, high = self.size_range
        if not 0 < low <= high:
            raise EffectError(f"benchmark size range must satisfy 0 < low <= high, got {self.size_range}")

    def error(self, true: dict, est: dict) -> float:
        """The diagnosed instance's error relative to the true size."""
        if self.relative_error is not None:
            return float(self.relative_error(true, est))
        t = self.size(true)
        return float(abs(self.size(est) - t) / max(t, 1e-300))

    def shown(self, size: float) -> str:
        """``size`` in the display unit, e.g. ``1.2 mrad``."""
        factor, unit = self.display
        return f"{size / factor:.3g} {unit or self.unit}".strip()


def _no_bearing_change(params: dict, z_m: float, options: dict) -> None:
    return None


@dataclass(frozen=True)
class SearchAxis:
    """Where the diagnosis's global search (``diagnosis/search.py``) starts for some of an effect's fitted
    parameters (their model names). ``kind`` "size": one positive parameter, ``n`` starts log-spaced over
    [``low``, ``high``], ``basin_scale`` the basin radius on ln(value) (None: the search's default);
    ``kind`` "direction": a pair (x, y) = m (cos phi, sin phi), ``n`` magnitudes log-spaced over
    [``low``, ``high``] times ``n_directions`` directions around the full circle, ``period`` the direction's
    symmetry (pi: the pair and its negative act alike). Bounds: where the rig keeps an equilibrium at every
    speed, inside the parameters' ``search_bounds``."""

    kind: str
    names: tuple[str, ...]
    low: float
    high: float
    n: int = 5
    n_directions: int = 0
    period: float = 2 * math.pi
    basin_scale: float | None = None

    def __post_init__(self):
        if self.kind not in ("size", "direction"):
            raise EffectError(f"search axis kind must be 'size' or 'direction', got {self.kind!r}")
        if len(self.names) != (1 if self.kind == "size" else 2):
            raise EffectError(f"a {self.kind} search axis takes {1 if self.kind == 'size' else 2} names, got {self.names}")
        if not 0 < self.low < self.high:
            raise EffectError(f"search axis {self.names}: need 0 < low < high, got {self.low:g}, {self.high:g}")
        if self.n < 1 or (self.kind == "direction" and self.n_directions < 1):
            raise EffectError(f"search axis {self.names}: needs at least one start per axis")


@dataclass(frozen=True)
class Effect:
    """One effect of the vocabulary (see the module docstring)."""

    name: str
    parameters: tuple[Parameter, ...]
    observables: tuple[str, ...]
    description: str
    bearing_options: Callable[[dict, float, dict], None] = _no_bearing_change
    add_external_force: Callable[[dict, float, float, complex], complex] | None = None
    starts: tuple[dict, ...] = ()
    linear_names: tuple[str, ...] = ()
    from_linear: Callable[[dict], dict] | None = None
    to_linear: Callable[[dict], dict] | None = None
    mirror_symmetric: Callable[[dict], bool] = field(default=lambda params: True)
    benchmark: BenchmarkSize | None = None
    separated_from: dict = field(default_factory=dict)
    #: the global search's start axes over the fitted nonlinear parameters (empty: the effect enters the fit
    #: linearly, or is fitted from the current point only)
    search: tuple[SearchAxis, ...] = ()

    def __post_init__(self):
        unknown = set(self.observables) - set(OBSERVABLES)
        if unknown:
            raise EffectError(f"effect '{self.name}': unknown observables {sorted(unknown)}; valid: {OBSERVABLES}")
        if bool(self.linear_names) != (self.from_linear is not None):
            raise EffectError(f"effect '{self.name}': linear_names and from_linear go together")
        if self.to_linear is not None and not self.linear_names:
            raise EffectError(f"effect '{self.name}': to_linear needs linear_names")

    @property
    def neutral(self) -> dict[str, float]:
        """The contract parameters at their no-effect values."""
        return {p.name: p.neutral for p in self.parameters}

    @property
    def nonlinear(self) -> tuple[Parameter, ...]:
        """The parameters the diagnosis fits as nonlinear model parameters."""
        return tuple(p for p in self.parameters if p.model_name is not None)

    def needs_orbit(self) -> bool:
        """True if the effect acts on the orbit only (a folder without orbit.csv cannot show it)."""
        return all(o.startswith("orbit") for o in self.observables)

    def from_model(self, theta: dict, lin: dict | None = None) -> dict[str, float]:
        """The contract parameters from the diagnosis model's ``theta`` (nonlinear) and ``lin`` (linear)."""
        out = {p.name: float(theta[p.model_name]) for p in self.nonlinear}
        if self.from_linear is not None:
            out.update(self.from_linear(lin or {}))
        return out

    def to_model(self, params: dict) -> dict[str, float]:
        """The diagnosis model's nonlinear parameters from contract ``params`` (neutral where missing)."""
        full = {**self.neutral, **params}
        return {p.model_name: float(full[p.name]) for p in self.nonlinear}


# ---------------------------------------------------------------------------------------------
# the vocabulary of the data contract
# ---------------------------------------------------------------------------------------------
def _tilt(params, z_m, options):
    options["tilt_x"] = float(params["tilt_x_rad"])
    options["tilt_y"] = float(params["tilt_y_rad"])


def _viscosity(params, z_m, options):
    options["viscosity"] = options["viscosity"] * params["factor"]


def _groove(params, z_m, options):
    # the groove side is the film edge facing the disk centre (z = 0)
    options["p_end_2" if z_m < 0 else "p_end_1"] = params["pressure_Pa"]


def _third_force(params, t_s, omega, f):
    if params["forward_amplitude_N"] or params["backward_amplitude_N"]:
        f = f + params["forward_amplitude_N"] * np.exp(1j * (3 * omega * t_s + params["forward_phase_rad"]))
        f = f + params["backward_amplitude_N"] * np.exp(-1j * (3 * omega * t_s + params["backward_phase_rad"]))
    return f


def _third_from_linear(lin):
    ff = complex(lin["ff_re"], lin["ff_im"])
    fb = complex(lin["fb_re"], lin["fb_im"])
    return {"forward_amplitude_N": abs(ff), "forward_phase_rad": float(cmath.phase(ff)),
            "backward_amplitude_N": abs(fb), "backward_phase_rad": float(-cmath.phase(fb))}


def _third_to_linear(params):
    """The inverse of :func:`_third_from_linear`: ff = Ff e^{i phi_f}, fb = Fb e^{-i phi_b}."""
    ff = params["forward_amplitude_N"] * cmath.exp(1j * params["forward_phase_rad"])
    fb = params["backward_amplitude_N"] * cmath.exp(-1j * params["backward_phase_rad"])
    return {"ff_re": ff.real, "ff_im": ff.imag, "fb_re": fb.real, "fb_im": fb.imag}


def _tilt_size(params):
    return float(math.hypot(params.get("tilt_x_rad", 0.0), params.get("tilt_y_rad", 0.0)))


def _tilt_draw(rng, low, high):
    m, phi = rng.uniform(low, high), rng.uniform(0, 2 * math.pi)
    return {"tilt_x_rad": m * math.cos(phi), "tilt_y_rad": m * math.sin(phi)}


def _tilt_vector_error(true, est):
    # |tilt_est -+ tilt_true| / |tilt_true|: the sign is not identifiable (the bearings sit symmetric about the disk)
    t = np.array([true.get("tilt_x_rad", 0.0), true.get("tilt_y_rad", 0.0)])
    e = np.array([est["tilt_x_rad"], est["tilt_y_rad"]])
    return float(min(np.linalg.norm(e - t), np.linalg.norm(e + t)) / max(np.linalg.norm(t), 1e-12))


def _third_draw(rng, low, high):
    fb = rng.uniform(low, high)
    return {"backward_amplitude_N": fb, "backward_phase_rad": rng.uniform(-math.pi, math.pi),
            "forward_amplitude_N": fb * rng.uniform(0, 0.3), "forward_phase_rad": rng.uniform(-math.pi, math.pi)}


def _viscosity_draw(rng, low, high):
    return {"factor": 1.0 + rng.choice([-1, 1]) * rng.uniform(low, high)}


def _viscosity_error(true, est):
    # of factor - 1 with its sign: a change of the wrong sign is an error larger than the change
    return float(abs(est["factor"] - true["factor"]) / max(abs(true["factor"] - 1), 1e-12))


VOCABULARY = (
    Effect(
        name="angular_misalignment",
        parameters=(
            Parameter("tilt_x_rad", "rad", 0.0, model_name="tilt_x", fd_step=5e-5, search_bounds=(-5e-3, 5e-3),
                      description="journal tilt about y: e_x(z) = e_x + tilt_x z"),
            Parameter("tilt_y_rad", "rad", 0.0, model_name="tilt_y", fd_step=5e-5, search_bounds=(-5e-3, 5e-3),
                      description="journal tilt about x: e_y(z) = e_y + tilt_y z"),
        ),
        # tilt and -tilt act alike on the symmetric pair and the gradient vanishes at 0: start off it
        starts=tuple({"tilt_x": 5e-4 * math.cos(a), "tilt_y": 5e-4 * math.sin(a)}
                     for a in (0.0, math.pi / 4, math.pi / 2, 3 * math.pi / 4)),
        observables=("equilibrium", "coefficients", "orbit_1x"),
        description="e(z) = e + tilt z over both bearings, z from the disk centre (JournalBearing tilt_x, "
                    "tilt_y with z_offset = the bearing's axial position)",
        bearing_options=_tilt,
        mirror_symmetric=lambda params: params["tilt_x_rad"] == 0 and params["tilt_y_rad"] == 0,
        # 3 mrad over the bearings' axial positions takes most of the clearance; a tilt and its negative act alike
        search=(SearchAxis("direction", ("tilt_x", "tilt_y"), 4e-4, 3e-3, n=2, n_directions=7, period=math.pi),),
        # its effect on equilibria and coefficients grows as tilt^2: below ~0.8 mrad it is within the rig's noise
        benchmark=BenchmarkSize(measure="tilt magnitude |tilt|", unit="rad", size=_tilt_size, draw=_tilt_draw,
                                size_range=(1.0e-3, 2.0e-3), draw_text="direction uniform", display=(1e-3, "mrad"),
                                vector_error=_tilt_vector_error),
        separated_from={
            "viscosity_change": "the coupling damping d and the equilibrium curve at low speed (tilt changes d "
                                "at 3-20 rev/s)",
            "groove_pressure": "the direct damping D and d at low speed, or the axial pressure distribution",
        },
    ),
    Effect(
        name="third_harmonic_excitation",
        parameters=(
            Parameter("forward_amplitude_N", "N", 0.0, lower=0.0),
            Parameter("forward_phase_rad", "rad", 0.0),
            Parameter("backward_amplitude_N", "N", 0.0, lower=0.0),
            Parameter("backward_phase_rad", "rad", 0.0),
        ),
        observables=("orbit_3x",),
        description="F_x + i F_y = Ff e^{i(3 Omega t + phi_f)} + Fb e^{-i(3 Omega t + phi_b)} on the disk",
        add_external_force=_third_force,
        linear_names=("ff_re", "ff_im", "fb_re", "fb_im"),
        from_linear=_third_from_linear,
        to_linear=_third_to_linear,
        benchmark=BenchmarkSize(measure="backward amplitude", unit="N",
                                size=lambda params: float(params["backward_amplitude_N"]), draw=_third_draw,
                                size_range=(4.0, 12.0), draw_text="forward amplitude [0, 0.3] x backward, phases uniform"),
    ),
    Effect(
        name="viscosity_change",
        parameters=(
            Parameter("factor", "1", 1.0, lower=0.0, lower_open=True, model_name="factor", fd_step=1e-3,
                      search_bounds=(0.3, 3.0), description="true / nominal viscosity"),
        ),
        starts=tuple({"factor": f} for f in (0.75, 0.9, 1.1, 1.3)),
        observables=("equilibrium", "coefficients", "orbit_1x"),
        description="the film's viscosity is factor times the nominal one (JournalBearing viscosity)",
        bearing_options=_viscosity,
        # 0.5-2: an oil 20-30 K warmer or colder
        search=(SearchAxis("size", ("factor",), 0.5, 2.0, n=5, basin_scale=math.log(1.05)),),
        benchmark=BenchmarkSize(measure="|factor - 1|", unit="1", size=lambda params: float(abs(params["factor"] - 1)),
                                draw=_viscosity_draw, size_range=(0.10, 0.25), draw_text="sign random",
                                display=(0.01, "%"), relative_error=_viscosity_error),
        separated_from={
            "groove_pressure": "the oil temperature/viscosity directly, or the film pressure at the groove-side "
                               "edge; in the data, the coefficients at the highest speeds (viscosity scales K "
                               "and D at all speeds, the groove pressure mostly where the film is thin)",
        },
    ),
    Effect(
        name="groove_pressure",
        parameters=(
            Parameter("pressure_Pa", "Pa", 0.0, lower=0.0, model_name="pressure", fd_step=1e3,
                      search_bounds=(0.0, 1e6), description="gauge pressure at the groove-side film edge"),
        ),
        starts=tuple({"pressure": p} for p in (1e4, 3e4, 6e4, 1.2e5)),
        observables=("equilibrium", "coefficients", "orbit_1x"),
        description="pressure at the groove-side film edge of both bearings (the edge facing the disk "
                    "centre: p_end_2 for a bearing at negative z, p_end_1 at positive z)",
        bearing_options=_groove,
        # 0.05-2 bar
        search=(SearchAxis("size", ("pressure",), 5e3, 2e5, n=5),),
        benchmark=BenchmarkSize(measure="groove pressure", unit="Pa", size=lambda params: float(params["pressure_Pa"]),
                                draw=lambda rng, low, high: {"pressure_Pa": rng.uniform(low, high)},
                                size_range=(0.2e5, 0.6e5), display=(1e5, "bar")),
    ),
)

#: name -> :class:`Effect`, in registration order (the vocabulary first)
REGISTRY: dict[str, Effect] = {e.name: e for e in VOCABULARY}

#: the blind benchmark's standard mix of case types (case i is of type i mod 10): `none` twice, every single
#: effect, three pairs and the tilt alone a second time; the order of the names in a type is the order of the draws
BENCHMARK_MIX = (
    ("none",), ("angular_misalignment",), ("third_harmonic_excitation",), ("viscosity_change",), ("groove_pressure",),
    ("none",), ("angular_misalignment", "third_harmonic_excitation"), ("viscosity_change", "angular_misalignment"),
    ("groove_pressure", "third_harmonic_excitation"), ("angular_misalignment",),
)


def register(effect: Effect) -> Effect:
    """Add ``effect`` to the registry (its name must be new, and its model parameter names too)."""
    if effect.name in REGISTRY or effect.name == "none":
        raise EffectError(f"effect '{effect.name}' is already registered")
    taken = {p.model_name for e in REGISTRY.values() for p in e.nonlinear} | {"a_x", "a_y"}
    clash = taken & {p.model_name for p in effect.nonlinear}
    if clash:
        raise EffectError(f"effect '{effect.name}': model parameter names {sorted(clash)} are already used")
    REGISTRY[effect.name] = effect
    return effect


def unregister(name: str) -> Effect:
    """Remove a registered effect (the contract's vocabulary stays)."""
    if name in {e.name for e in VOCABULARY}:
        raise EffectError(f"effect '{name}' belongs to the data contract's vocabulary and cannot be removed")
    if name not in REGISTRY:
        raise EffectError(f"effect '{name}' is not registered; registered: {names()}")
    return REGISTRY.pop(name)


@contextmanager
def registered(effect: Effect) -> Iterator[Effect]:
    """``with registered(e): ...`` -- ``e`` is in the registry inside the block only (for tests)."""
    register(effect)
    try:
        yield effect
    finally:
        REGISTRY.pop(effect.name, None)


def get(name: str) -> Effect:
    """The registered effect ``name``, or :class:`EffectError` listing the valid ones."""
    try:
        return REGISTRY[name]
    except KeyError:
        raise EffectError(f"unknown effect '{name}'; valid: {valid_text()}") from None


def names() -> tuple[str, ...]:
    """Registered effect names, the vocabulary first."""
    return tuple(REGISTRY)


def valid_text() -> str:
    """``none(-); angular_misalignment(tilt_x_rad, tilt_y_rad); ...`` for error and help texts."""
    items = ["none(-)"] + [f"{e.name}({', '.join(p.name for p in e.parameters)})" for e in REGISTRY.values()]
    return "; ".join(items)


def check_parameters(name: str, params: dict | None) -> dict[str, float]:
    """All parameters of effect ``name``: the given ones checked against their bounds, the rest neutral."""
    effect = get(name)
    valid = {p.name: p for p in effect.parameters}
    out = effect.neutral
    for key, value in (params or {}).items():
        if key not in valid:
            raise EffectError(f"effect '{name}' has no parameter '{key}'; valid: {list(valid) if valid else 'none'}")
        out[key] = valid[key].check(name, value)
    return out


def bearing_options(effects: dict, base: dict, z_m: float) -> dict:
    """JournalBearing keyword arguments at axial position ``z_m``: ``base`` (the rig's, with
    ``z_offset = z_m``) changed by every effect of ``effects`` ({name: full contract parameters})."""
    options = dict(base, z_offset=float(z_m))
    for name, params in effects.items():
        get(name).bearing_options(params, float(z_m), options)
    return options


def external_force(effects: dict, t_s: float, omega: float, force: complex = 0j) -> complex:
    """``force`` plus the effects' external forces on the disk at time ``t_s`` (N, ``F_x + i F_y``)."""
    for name, params in effects.items():
        add = get(name).add_external_force
        if add is not None:
            force = add(params, t_s, omega, force)
    return force


def benchmark_effects() -> tuple[str, ...]:
    """Registered effects the blind benchmark can draw (those with a :class:`BenchmarkSize`), in registry order."""
    return tuple(name for name, e in REGISTRY.items() if e.benchmark is not None)
def separating_measurement(a: str, b: str) -> str:
    """What tells effects ``a`` and ``b`` apart, from either entry's ``separated_from`` ('' if neither says)."""
    return get(a).separated_from.get(b) or get(b).separated_from.get(a) or ""
