"""Virtual test rig: synthetic measurement folders from a TRUTH model (paper, section 5).

    from rotorbearing.virtual_rig import generate
    generate("out/none")                                             # the baseline rig
    generate("out/tilt", effect="angular_misalignment", params={"tilt_x_rad": 2e-3})
    generate("out/paper", effect={"angular_misalignment": {"tilt_x_rad": 2e-3},
                                  "third_harmonic_excitation": {"backward_amplitude_N": 4.0}})

    rotorbearing virtual-rig --out DIR --effect angular_misalignment \
        --param tilt_x_rad=2e-3 --effect third_harmonic_excitation --param backward_amplitude_N=4 --seed 1

Truth model: the models' builder (:func:`.models.build_model`): the Laval rotor (eq. 14,
``m r'' + c r = F_f,1 + F_f,2 + F_ext``, the preload cancelling gravity) or, with ``rotor="elastic"``
(``--rotor elastic``), model B's modal elastic rotor (eq. 19), on two journal bearings, each a
:class:`~.bearing.JournalBearing` at its own axial position (so that an angular misalignment makes
them differ), with nonlinear fluid forces on a Reynolds mesh of :data:`TRUTH_MESH` elements
(see :func:`mesh_study`: its discretisation error in the coefficients is ~0.3 % or less at 3 rev/s, well below the
default 3 % coefficient noise, while the paper's 16 x 3 mesh is off by up to ~9 %).

What a folder holds (``docs/rig-data-format.md``): rig.json (with the noise levels and a
description saying the data are synthetic -- the effect itself is NOT in the description,
so a folder can serve as a blind benchmark), equilibrium.csv and coefficients.csv at
:data:`DEFAULT_SPEEDS`, orbit.csv at ``rig.orbit_speed_rps`` computed in the time domain
(Radau, from the equilibrium, transient run out), and truth.json.

Effects: the registry :mod:`rotorbearing.effects` (the contract's vocabulary -- angular_misalignment,
third_harmonic_excitation, viscosity_change, groove_pressure -- and any effect registered there);
:data:`EFFECTS` lists each with its neutral parameters. Each enters the truth model as its entry
says: as JournalBearing options (tilt, viscosity, groove pressure) or as a force on the disk (3X).

Several effects at once: pass a list of names or a dict ``{name: {param: value}}``.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import effects as effect_registry
from .bearing import JournalBearing
from .datafolder import mean_coefficients, write_folder
from .models import EquilibriumResult, RotorBearingSystem, build_model, equilibrium, integrate_orbit
from .rig import TABLE_1, RigParameters

__all__ = [
    "EFFECTS",
    "DEFAULT_SPEEDS",
    "NOISE_POSITION_M",
    "NOISE_COEFFICIENT_REL",
    "TRUTH_MESH",
    "ORBIT_MESH",
    "VirtualRigError",
    "TruthModel",
    "GenerationReport",
    "normalize_effects",
    "generate",
    "mesh_study",
    "main_virtual_rig",
]

class _NeutralParameters(Mapping):
    """Live view of the registry: effect name -> {parameter: neutral value}, ``"none"`` first."""

    def __getitem__(self, name):
        if name == "none":
            return {}
        if name not in effect_registry.REGISTRY:
            raise KeyError(name)
        return effect_registry.REGISTRY[name].neutral

    def __iter__(self):
        return iter(("none", *effect_registry.names()))

    def __len__(self):
        return 1 + len(effect_registry.REGISTRY)


#: effect name -> parameter names with their neutral (no-effect) defaults (read from the registry)
EFFECTS: Mapping[str, dict[str, float]] = _NeutralParameters()

#: speeds of equilibrium.csv and coefficients.csv (rev/s), 3 .. 100 as in the paper's Figs. 6 and 7
DEFAULT_SPEEDS = (3, 4, 5, 6, 8, 10, 12, 15, 20, 25, 30, 40, 50, 60, 70, 80, 90, 100)

#: the rig's noise (standard deviations written into rig.json): positions (m), coefficients (relative)
NOISE_POSITION_M = 1e-6
NOISE_COEFFICIENT_REL = 0.03

#: Reynolds mesh of the truth model's equilibria and coefficients (circumferential x axial
#: elements per bearing), from :func:`mesh_study`
TRUTH_MESH = (128, 16)
#: Reynolds mesh of the truth model's orbit integration (thousands of force evaluations): at
#: 21 rev/s its orbit differs from the 128 x 16 one by < 0.07 um (noise: 1 um)
ORBIT_MESH = (64, 12)

#: the paper's misalignment a = [-0.15 mm, 0.07 mm] (section 5, Fig. 6)
PAPER_MISALIGNMENT_M = (-0.15e-3, 0.07e-3)


class VirtualRigError(effect_registry.EffectError):
    """Bad generator input (unknown effect or parameter, ...); the message lists the valid ones."""


# ---------------------------------------------------------------------------------------------
# effects
# ---------------------------------------------------------------------------------------------
def _valid_effects_text() -> str:
    return effect_registry.valid_text()


def _check_params(name: str, params: dict) -> dict:
    try:
        return effect_registry.check_parameters(name, params)
    except effect_registry.EffectError as exc:
        raise VirtualRigError(str(exc)) from None


def normalize_effects(effect="none", params=None) -> dict[str, dict[str, float]]:
    """``{name: {param: value}}`` (all parameters filled in) from the forms :func:`generate` accepts.

    effect: a name, a list of names, or a dict ``{name: params}``. params: for a single name,
    its parameters; for a list, a dict ``{name: params}``. ``"none"`` is dropped.
    """
    if isinstance(effect, str):
        spec = {effect: params or {}}
    elif isinstance(effect, dict):
        if params:
            raise VirtualRigError("give the parameters inside the effect dict, not also as params")
        spec = dict(effect)
    else:
        names = list(effect)
        params = params or {}
        stray = set(params) - set(names)
        if stray:
            raise VirtualRigError(f"params for effect(s) {sorted(stray)} that are not in the effect list {names}")
        spec = {n: params.get(n, {}) for n in names}
    out = {}
    for name, p in spec.items():
        if name not in EFFECTS:
            raise VirtualRigError(f"unknown effect '{name}'; valid: {_valid_effects_text()}")
        if name == "none":
            if p:
                raise VirtualRigError("effect 'none' takes no parameters")
            continue
        if not isinstance(p, dict):
            raise VirtualRigError(f"parameters of effect '{name}' must be a dict, got {p!r}")
        out[name] = _check_params(name, p)
    return out


def _truth_dict(effects: dict, misalignment) -> dict:
    a = [float(misalignment[0]), float(misalignment[1])]
    if not effects:
        return {"effect": "none", "parameters": {}, "misalignment_m": a}
    if len(effects) == 1:
        (name, p), = effects.items()
        return {"effect": name, "parameters": dict(p), "misalignment_m": a}
    return {"effect": list(effects), "parameters": {n: dict(p) for n, p in effects.items()}, "misalignment_m": a}


# ---------------------------------------------------------------------------------------------
# truth model
# ---------------------------------------------------------------------------------------------
class TruthModel:
    """The rig's rotor on its two bearings, each at its axial position, with the effects applied: the
    models' builder (:func:`.models.build_model`), its Newton and its orbit ODE.

    rotor: ``"laval"`` (model A, the default), ``"elastic"`` (model B's modal rotor) or a built
    :class:`~.rotors.StructuralModel`. Positions are the disk centre's (for the Laval rotor the
    journal's); stiffness and damping are the PAIR's (the sum over both bearings).
    """

    def __init__(self, rig: RigParameters = TABLE_1, effects: dict | None = None,
                 misalignment_m=PAPER_MISALIGNMENT_M, mesh=TRUTH_MESH, rotor="laval"):
        self.rig = rig
        self.effects = normalize_effects(effects if effects is not None else {})
        self.mesh = (int(mesh[0]), int(mesh[1]))
        self.model = build_model(rig, rotor, misalignment_m, self.effects, self.mesh)
        self.rotor = self.model.rotor
        self.bearings = self.model.bearings
        self.a = self.model.misalignment_m
        self._systems: dict = {}
        self.n_force_evaluations = 0
        self._counted = 0  # force evaluations of the systems already in n_force_evaluations

    def system(self, omega) -> RotorBearingSystem:
        """The rotor on the two bearings at speed ``omega`` (rad/s): the models' system, with its
        mirror shortcut (one bearing evaluated when the two are mirror images)."""
        omega = float(omega)
        if omega not in self._systems:
            self._systems[omega] = self.model.system(omega)
        return self._systems[omega]

    def _count(self):
        total = sum(s.n_force_evaluations for s in self._systems.values())
        self.n_force_evaluations += total - self._counted
        self._counted = total

    # fluid forces of both bearings
    def fluid(self, q, v, omega, linearize=True):
        """Sum over both bearings at the rotor state (q, q') (Laval rotor: q = r): force (2,), stiffness
        (2, 2), damping (2, 2) (None if not linearize)."""
        res = self.system(omega).bearing_results(q, v, linearize=linearize)
        self._count()
        F = sum(x.force for x in res)
        if not linearize:
            return F, None, None
        return F, sum(x.stiffness for x in res), sum(x.damping for x in res)

    def equilibrium(self, speed_rps, q0=None, tol=1e-13, max_iter=60) -> EquilibriumResult:
        """Static equilibrium (eq. 15, or eq. 19 at rest) by the models' Newton (:func:`.models.equilibrium`),
        converged to a step below ``tol`` (m), from ``q0`` (default: centred);
        :class:`.models.EquilibriumError` if it does not converge."""
        system = self.system(2 * np.pi * float(speed_rps))
        try:
            return equilibrium(system, None if q0 is None else np.array(q0, dtype=float),
                               tol=tol / system.clearance, max_iter=max_iter)
        finally:
            self._count()

    def orbit(self, speed_rps, t_eval, eq: EquilibriumResult, transient_revolutions=3, rtol=1e-6, method="BDF",
              progress=None):
        """Time-domain orbit (nonlinear fluid forces: the models' :class:`.models.OrbitODE` with the
        unbalance and the effects' external forces, :func:`.models.integrate_orbit`) at t_eval, started
        at rest at the equilibrium ``eq`` at t = -transient_revolutions / speed. Returns the disk
        positions (n, 2) and the solver result. ``progress(t)``, if given, is called with the time of
        every right-hand-side evaluation."""
        system = self.system(2 * np.pi * float(speed_rps))
        # the state is the absolute q (origin 0), so rtol also covers the equilibrium offset
        ode = self.model.orbit_ode(system, eq, origin=np.zeros(system.n_q))
        t0 = -transient_revolutions / float(speed_rps)
        try:
            sol = integrate_orbit(ode, (t0, float(t_eval[-1])), t_eval, method=method, rtol=rtol, atol_rel=rtol,
                                  first_step=1e-3 / float(speed_rps), progress=progress)
        finally:
            self._count()
        return (ode.q0 + sol.y[:system.n_q].T) @ system.rotor.disk_port.T, sol


# ---------------------------------------------------------------------------------------------
# generator
# ---------------------------------------------------------------------------------------------
@dataclass
class GenerationReport:
    """What :func:`generate` did (noise-free truth values included, for tests and scoring)."""

    path: Path
    truth: dict
    speeds: np.ndarray
    equilibrium_abs: np.ndarray  # (n, 2) noise-free absolute equilibrium positions, m
    reference_position: np.ndarray  # (2,) noise-free equilibrium at reference_speed_rps
    coefficients: np.ndarray  # (n, 4) noise-free K, k, D, d of one bearing
    orbit_t: np.ndarray | None = None
    orbit_rel: np.ndarray | None = None  # (n, 2) noise-free orbit minus reference position
    orbit_periodicity_m: float | None = None  # max |x(t) - x(t - T)| over the last revolution
    mesh: tuple = TRUTH_MESH
    orbit_mesh: tuple | None = None
    seconds: float = 0.0
    force_evaluations: int = 0
    timings: dict = field(default_factory=dict)


def _description(rig, effects, mesh, seed, noise_pos, noise_rel, orbit_spec, extra="", rotor="laval"):
    rotor_text = "Laval rotor" if rotor == "laval" else "elastic rotor (beam FE, Ritz modes)"
    text = (
        "SYNTHETIC data (not measured): generated by rotorbearing.virtual_rig.generate "
        f"(truth model: {rotor_text} + two Reynolds-FE journal bearings with nonlinear fluid forces, "
        f"{mesh[0]}x{mesh[1]} elements per bearing; orbit by time integration from the equilibrium, "
        f"{orbit_spec}; seed {seed}; Gaussian noise {noise_pos:g} m on positions and {noise_rel:g} "
        f"relative on coefficients). The unmodelled effect(s) and the misalignment are recorded in "
        f"truth.json only, which a diagnosis must not read."
    )
    return text + (" " + extra if extra else "")


def _progress_bar(iterable, verbose, desc, unit, total=None):
    """A progress bar on stderr (tqdm) for the command line; silent when not ``verbose``."""
    from tqdm import tqdm

    return tqdm(iterable, total=total, desc=desc, unit=unit, disable=not verbose, file=sys.stderr,
                mininterval=1.0, leave=True, bar_format="{desc}: {n:g}/{total_fmt} {unit} [{elapsed}<{remaining}]"
                if iterable is None else None)


def generate(out_dir, effect="none", params=None, misalignment_m=PAPER_MISALIGNMENT_M, seed=0,
             rig: RigParameters = TABLE_1, *, speeds=DEFAULT_SPEEDS, noise_position_m=NOISE_POSITION_M,
             noise_coefficient_rel=NOISE_COEFFICIENT_REL, orbit=True, orbit_revolutions=4, samples_per_revolution=64,
             transient_revolutions=3, mesh=TRUTH_MESH, orbit_mesh=ORBIT_MESH, orbit_rtol=1e-6,
             orbit_method=None, description=None,
             description_extra="", write_truth=True, verbose=False, rotor="laval") -> GenerationReport:
    """Write a synthetic measurement folder to ``out_dir``; returns a :class:`GenerationReport`.

    effect/params: see :func:`normalize_effects` (e.g. ``effect="groove_pressure",
    params={"pressure_Pa": 1e5}`` or ``effect={"angular_misalignment": {...}, ...}``).
    speeds: equilibrium/coefficient speeds (rev/s, strictly increasing). The orbit is at
    ``rig.orbit_speed_rps`` over ``orbit_revolutions`` whole revolutions of
    ``samples_per_revolution`` samples, t = 0 when the unbalance points along +x, after
    ``transient_revolutions`` of run-out from rest at the equilibrium (the last run-out
    revolution is compared with the first sampled one: ``report.orbit_periodicity_m``).
    Equilibria and coefficients use ``mesh``, the orbit ``orbit_mesh``. All positions are
    relative to the (noise-free) equilibrium at ``rig.reference_speed_rps``; noise is
    i.i.d. Gaussian (``seed``), written into rig.json as the contract defines.
    rotor: the truth model's rotor, ``"laval"`` or ``"elastic"`` (positions are the disk centre's).
    orbit_method: solve_ivp's method (default BDF for the Laval rotor, Radau for the elastic one, whose
    lightly damped higher modes force BDF to small steps: :mod:`.models`).
    """
    t_start = time.perf_counter()
    effects = normalize_effects(effect, params)
    speeds = np.asarray(speeds, dtype=float)
    if speeds.ndim != 1 or speeds.size < 1 or np.any(np.diff(speeds) <= 0) or np.any(speeds <= 0):
        raise VirtualRigError(f"speeds must be positive and strictly increasing, got {speeds.tolist()}")
    if noise_position_m < 0 or noise_coefficient_rel < 0:
        raise VirtualRigError("noise levels must be >= 0")
    if rotor not in ("laval", "elastic"):
        raise VirtualRigError(f"rotor must be 'laval' or 'elastic', got {rotor!r}")
    if orbit_method is None:
        orbit_method = "BDF" if rotor == "laval" else "Radau"
    model = TruthModel(rig, effects, misalignment_m, mesh, rotor=rotor)
    rng = np.random.default_rng(seed)
    timings = {}

    # experiment 1: equilibria and coefficients, continuation from high to low speed
    t1 = time.perf_counter()
    all_speeds = sorted(set(speeds.tolist()) | {float(rig.reference_speed_rps)}, reverse=True)
    sol = {}
    q = None
    for s in _progress_bar(all_speeds, verbose, "virtual-rig: equilibria and coefficients", "speed"):
        sol[s] = model.equilibrium(s, q0=q)
        q = sol[s].q
    ref = sol[float(rig.reference_speed_rps)].disk_position
    eq_abs = np.array([sol[s].disk_position for s in speeds])
    # the contract's coefficients are those of ONE bearing: half the pair's
    coef = np.array([mean_coefficients(0.5 * sum(sol[s].stiffness), 0.5 * sum(sol[s].damping)) for s in speeds])
    timings["equilibria_s"] = time.perf_counter() - t1

    eq_rel = eq_abs - ref
    eq_noisy = eq_rel + noise_position_m * rng.standard_normal(eq_rel.shape)
    sig = noise_coefficient_rel * np.column_stack([coef[:, 0], coef[:, 0], coef[:, 2], coef[:, 2]])
    coef_noisy = coef + np.abs(sig) * rng.standard_normal(coef.shape)

    report = GenerationReport(path=Path(out_dir), truth=_truth_dict(effects, misalignment_m), speeds=speeds,
                              equilibrium_abs=eq_abs, reference_position=ref, coefficients=coef,
                              mesh=model.mesh)
    orbit_table = None
    orbit_spec = "no orbit"
    if orbit:
        t2 = time.perf_counter()
        f = float(rig.orbit_speed_rps)
        n = int(orbit_revolutions) * int(samples_per_revolution)
        if n < 4 or transient_revolutions < 1:
            raise VirtualRigError("need orbit_revolutions * samples_per_revolution >= 4 and transient_revolutions >= 1")
        T = 1.0 / f
        t = np.arange(n) * (T / samples_per_revolution)
        # the last run-out revolution before t = 0 is sampled too, to check that the transient has died out
        t_pre = t[:samples_per_revolution] - T
        omodel = model if tuple(orbit_mesh) == model.mesh else TruthModel(rig, effects, misalignment_m, orbit_mesh,
                                                                          rotor=model.model.rotor)
        near = sol[f].q if f in sol else sol[float(speeds[np.argmin(np.abs(speeds - f))])].q
        orbit_start = omodel.equilibrium(f, q0=near)
        t0_orbit = -transient_revolutions * T
        with _progress_bar(None, verbose, f"virtual-rig: orbit at {f:g} rev/s (time integration)", "rev",
                           total=transient_revolutions + orbit_revolutions) as bar:
            def advance(t_now):
                done = round(min((t_now - t0_orbit) / T, bar.total), 1)
                if done > bar.n:
                    bar.update(done - bar.n)
            pos, _ = omodel.orbit(f, np.concatenate([t_pre, t]), orbit_start,
                                  transient_revolutions=transient_revolutions, rtol=orbit_rtol, method=orbit_method,
                                  progress=advance if verbose else None)
            bar.update(bar.total - bar.n)
        model.n_force_evaluations += omodel.n_force_evaluations if omodel is not model else 0
        pre, pos = pos[:samples_per_revolution], pos[samples_per_revolution:]
        report.orbit_mesh = omodel.mesh
        report.orbit_periodicity_m = float(np.max(np.abs(pos[:samples_per_revolution] - pre)))
        report.orbit_t = t
        report.orbit_rel = pos - ref
        orbit_noisy = report.orbit_rel + noise_position_m * rng.standard_normal(pos.shape)
        orbit_table = np.column_stack([t, orbit_noisy])
        orbit_spec = (f"{orbit_revolutions} revolutions x {samples_per_revolution} samples at {f:g} rev/s after "
                      f"{transient_revolutions} revolutions of run-out, {orbit_method} on a {orbit_mesh[0]}x"
                      f"{orbit_mesh[1]} mesh")
        timings["orbit_s"] = time.perf_counter() - t2

    if description is None:
        description = _description(rig, effects, model.mesh, seed, noise_position_m, noise_coefficient_rel,
                                   orbit_spec, description_extra, rotor)
    rig_out = rig.replace(noise_position_m=float(noise_position_m), noise_coefficient_rel=float(noise_coefficient_rel),
                          description=description)
    write_folder(out_dir, rig_out,
                 equilibrium=np.column_stack([speeds, eq_noisy]),
                 coefficients=np.column_stack([speeds, coef_noisy]),
                 orbit=orbit_table,
                 truth=report.truth if write_truth else None)
    report.seconds = time.perf_counter() - t_start
    report.force_evaluations = model.n_force_evaluations
    report.timings = timings
    if verbose:
        print(f"wrote {out_dir} in {report.seconds:.1f} s ({model.n_force_evaluations} bearing evaluations)")
    return report


# ---------------------------------------------------------------------------------------------
# mesh study
# ---------------------------------------------------------------------------------------------
def mesh_study(speed_rps=3.0, meshes=((16, 3), (32, 6), (64, 12), TRUTH_MESH), reference_mesh=(384, 32),
               rig: RigParameters = TABLE_1, misalignment_m=PAPER_MISALIGNMENT_M, equilibrium_mesh=None):
    """Coefficients at ``speed_rps`` on several meshes against a finer reference mesh.

    All meshes are evaluated at one state, the equilibrium on ``equilibrium_mesh`` (default: the
    reference mesh; one bearing, no effect), so only the bearing's discretisation differs. Errors are relative to the direct coefficient,
    as the contract's noise is (K for K and k, D for D and d). Returns a list of dicts.
    """
    r = TruthModel(rig, {}, misalignment_m, (32, 6)).equilibrium(speed_rps).q
    eq_mesh = reference_mesh if equilibrium_mesh is None else equilibrium_mesh
    if tuple(eq_mesh) != (32, 6):
        r = TruthModel(rig, {}, misalignment_m, eq_mesh).equilibrium(speed_rps, q0=r).q
    omega = 2 * np.pi * speed_rps
    rows = []
    ref = None
    for mesh in list(meshes) + [reference_mesh]:
        b = JournalBearing(**rig.bearing_kwargs(), n_circumferential=mesh[0], n_axial=mesh[1])
        t0 = time.perf_counter()
        res = b.evaluate(r, [0, 0], omega, misalignment_m)
        dt = time.perf_counter() - t0
        K, D = res.stiffness, res.damping
        vals = np.array(mean_coefficients(K, D))
        rows.append(dict(mesh=tuple(mesh), K=vals[0], k=vals[1], D=vals[2], d=vals[3], force=res.force.copy(),
                         seconds=dt))
        if tuple(mesh) == tuple(reference_mesh):
            ref = rows[-1]
    for row in rows:
        row["err_rel"] = {
            "K": (row["K"] - ref["K"]) / ref["K"], "k": (row["k"] - ref["k"]) / ref["K"],
            "D": (row["D"] - ref["D"]) / ref["D"], "d": (row["d"] - ref["d"]) / ref["D"],
        }
        row["max_err_rel"] = max(abs(v) for v in row["err_rel"].values())
    return rows


# ---------------------------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------------------------
class _EffectAction(argparse.Action):
    def __call__(self, parser, namespace, value, option_string=None):
        effects = getattr(namespace, "effects", None) or []
        if option_string == "--effect":
            if value not in EFFECTS:
                parser.error(f"unknown effect '{value}'; valid: {_valid_effects_text()}")
            if any(name == value for name, _ in effects):
                parser.error(f"effect '{value}' given twice")
            effects.append((value, {}))
        else:  # --param KEY=VALUE, for the effect given before it
            if not effects:
                parser.error(f"--param {value}: give --effect NAME before its parameters")
            name, params = effects[-1]
            if "=" not in value:
                parser.error(f"--param {value}: expected KEY=VALUE")
            key, text = (s.strip() for s in value.split("=", 1))
            valid = EFFECTS[name]
            if key not in valid:
                parser.error(f"effect '{name}' has no parameter '{key}'; valid: {list(valid) if valid else 'none'}")
            try:
                params[key] = float(text)
            except ValueError:
                parser.error(f"--param {value}: '{text}' is not a number")
        namespace.effects = effects


def _parser():
    p = argparse.ArgumentParser(
        prog="rotorbearing virtual-rig",
        description="Write a synthetic rig measurement folder (docs/rig-data-format.md) from the truth model. "
                    "All values in SI units; the noise is Gaussian, independent per value, drawn from --seed.",
        epilog="effects and their parameters: " + _valid_effects_text(),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--out", required=True, help="output folder (created; files of the same name are replaced)")
    p.add_argument("--effect", action=_EffectAction, metavar="NAME", help="an unmodelled effect (repeatable)")
    p.add_argument("--param", action=_EffectAction, metavar="KEY=VALUE",
                   help="a parameter of the --effect given before it, SI units as in its name (repeatable)")
    p.add_argument("--seed", type=int, default=0, help="seed of the measurement noise")
    p.add_argument("--misalignment-m", type=float, nargs=2, default=PAPER_MISALIGNMENT_M, metavar=("AX", "AY"),
                   help="parallel misalignment a (bearing centre), m")
    p.add_argument("--unbalance-kg-m", type=float, default=None,
                   help="unbalance m_u e_u in kg m (None: rig unbalance_kg_m of Table 1)")
    p.add_argument("--noise-position-m", type=float, default=NOISE_POSITION_M,
                   help="one-sigma noise of every position (equilibrium and orbit), m")
    p.add_argument("--noise-coefficient-rel", type=float, default=NOISE_COEFFICIENT_REL,
                   help="one-sigma noise of every coefficient, relative to the direct one at that speed (K or D)")
    p.add_argument("--mesh", default=f"{TRUTH_MESH[0]}x{TRUTH_MESH[1]}",
                   help="truth mesh NCxNA (circumferential x axial elements) for equilibria and coefficients")
    p.add_argument("--orbit-mesh", default=f"{ORBIT_MESH[0]}x{ORBIT_MESH[1]}",
                   help="mesh NCxNA of the orbit's time integration")
    p.add_argument("--speeds", default=None,
                   help="comma-separated speeds in rev/s (None: " + ",".join(f"{s:g}" for s in DEFAULT_SPEEDS) + ")")
    p.add_argument("--note", default="", help="text appended to rig.json's description")
    p.add_argument("--rotor", choices=("laval", "elastic"), default="laval",
                   help="rotor of the truth model: Laval (model A) or the modal elastic rotor (model B)")
    p.add_argument("--no-truth", action="store_true", help="do not write truth.json")
    p.add_argument("--no-orbit", action="store_true", help="do not write orbit.csv")
    p.add_argument("--orbit-revolutions", type=int, default=4, help="whole revolutions recorded in orbit.csv")
    p.add_argument("--samples-per-revolution", type=int, default=64, help="orbit samples per revolution")
    p.set_defaults(effects=[])
    return p


def main_virtual_rig(argv=None) -> int:
    parser = _parser()
    ns = parser.parse_args(argv)
    meshes = []
    for opt, text in (("--mesh", ns.mesh), ("--orbit-mesh", ns.orbit_mesh)):
        try:
            nc, na = (int(v) for v in text.lower().split("x"))
        except ValueError:
            parser.error(f"{opt} {text}: expected NCxNA, e.g. 128x16")
        meshes.append((nc, na))
    speeds = DEFAULT_SPEEDS if ns.speeds is None else [float(s) for s in ns.speeds.split(",")]
    rig = TABLE_1 if ns.unbalance_kg_m is None else TABLE_1.replace(unbalance_kg_m=ns.unbalance_kg_m)
    effect = {name: params for name, params in ns.effects} or "none"
    try:
        report = generate(ns.out, effect=effect, misalignment_m=tuple(ns.misalignment_m), seed=ns.seed, rig=rig,
                          speeds=speeds, noise_position_m=ns.noise_position_m,
                          noise_coefficient_rel=ns.noise_coefficient_rel, mesh=meshes[0], orbit_mesh=meshes[1], write_truth=not ns.no_truth,
                          orbit=not ns.no_orbit, description_extra=ns.note, verbose=True, orbit_revolutions=ns.orbit_revolutions,
                          samples_per_revolution=ns.samples_per_revolution, rotor=ns.rotor)
    except VirtualRigError as exc:
        parser.error(str(exc))
    print(f"timings {report.timings}; orbit periodicity residual {report.orbit_periodicity_m} m")
    return 0


if __name__ == "__main__":
    sys.exit(main_virtual_rig())
