"""Monolithic reference models of the paper (section 4): A1, A2, B1, B2 as plain ODEs, no FMI.

    A1  LAVAL rotor, nonlinear fluid forces            m r'' + c r = F_f,1 + F_f,2 + F_ext      (eq. 14)
    A2  LAVAL rotor, forces linearised at r_bar        m r'' + (c + 2K_f)(r - r_bar) + 2D_f r' = F_ext  (eq. 18)
    B1  elastic rotor (12 Ritz modes), nonlinear       M q'' + C q = T_1^T F_f,1 + T_2^T F_f,2 + T_d^T F_ext  (eq. 19)
    B2  elastic rotor, linearised at q_bar             M q'' + (C + sum T^T K_f T)(q - q_bar) + sum T^T D_f T q' = T_d^T F_ext  (eq. 20)

Everything is written for a :class:`~.rotors.StructuralModel` (``M``, ``C``, ports ``T_k``)
plus one :class:`~.bearing.JournalBearing` per bearing port, so A and B share all code.
Bearing ``k`` sees the journal at ``r_k = T_k q`` (velocity ``T_k q'``) and the bearing
centre at the (common, parallel) misalignment ``a``; its eccentricity is ``r_k - a``.
Gravity is cancelled by the constant preload (``F_p = -F_g``) and does not appear.

Equilibrium (eq. 15 and its elastic analogue)
    R(q) = C q - sum_k T_k^T F_k(T_k q, 0, Omega, a) = 0,
    dR/dq = C + sum_k T_k^T K_f,k T_k                      (K_f = -dF/dr, exact for the frozen cavitation set)
solved by damped Newton with step limiting (no journal may move more than ``max_step`` clearances per
iteration nor leave ``max_eccentricity`` of the clearance) and backtracking on the residual norm.

Time integration: ``scipy.integrate.solve_ivp`` with an implicit method, ``rtol = 1e-6`` and an
absolute tolerance per state component that means 1e-6 of the clearance at the rotor's ports
(positions) and 1e-6 of clearance * Omega (velocities); the state is measured from the equilibrium
(or from another ``origin``: the virtual rig's truth orbit integrates the absolute state).
Default method: Radau (implicit Runge-Kutta, order 5, A- and L-stable). BDF (the family of the
paper's ode15s) works for the LAVAL rotor but not well for the elastic one: the higher bending and
tilting modes are only lightly damped by the bearings, their eigenvalues sit close to the imaginary
axis, where BDF of order 3..5 is not stable, so BDF is forced to small steps and low orders -- very
likely the reason for the paper's large B1/B2 times in Table 2.
The Jacobian is analytic: constant for A2/B2; for A1/B1 it is built from K_f, D_f of each bearing
evaluated at the state the integrator asks for (BDF asks rarely: it reuses the Jacobian over
many steps, so the cost is dominated by the force-only evaluations of the right-hand side).
The default transient (:func:`transient_revolutions`) is the linearised free vibration's decay to
1e-6. Measured costs, decay rates and the BDF/Radau comparison: ``docs/performance.md``
("Monolithic models").

The mirror shortcut: when two bearings are identical or mirror images in z (same parameters up to
z_offset -> -z_offset with the film edges' pressures swapped, no tilt) and sit on the same port
(the LAVAL rotor: both ports are the identity), their forces are equal and are computed once (the
paper's ``2 F_f``); the elastic rotor's two journals move differently and cost two evaluations.
The one model builder, :func:`build_model` (rotor, misalignment, effects of the registry
:mod:`.effects`, mesh, speed, fluid model), makes every model of the package: A1, A2, B1, B2, the
virtual rig's truth model, the diagnosis model and the start equilibrium of the FMU system; its
bearings come from :func:`build_bearings`, its disk forces (unbalance and the effects' external
forces) from :func:`unbalance_force`, and all of them solve with the one Newton (:func:`equilibrium`)
and integrate the one ODE (:class:`OrbitODE`, :func:`integrate_orbit`).

Periodic orbits (:func:`periodic_orbit`): the steady orbit of the same equations under a force of the
rotor's period, solved directly by trigonometric collocation (harmonic balance on sampled states:
spectral time derivatives, Newton with the bearings' K_f, D_f at every sample), without a transient.
"""
from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
import scipy.integrate
import scipy.linalg

from . import effects as effect_registry
from .bearing import BearingInputError, BearingResult, JournalBearing
from .harmonics import orbit_metrics
from .rig import TABLE_1, RigParameters
from .rotors import ElasticRotor, LavalRotor, StructuralModel

__all__ = [
    "MODEL_NAMES",
    "RotorBearingSystem",
    "EquilibriumResult",
    "EquilibriumError",
    "equilibrium",
    "ROTORS",
    "FLUID_MODELS",
    "MODEL_SPECS",
    "model_spec",
    "RotorBearingModel",
    "build_model",
    "build_bearings",
    "unbalance_force",
    "OrbitODE",
    "harmonic_response",
    "linear_modes",
    "transient_revolutions",
    "OrbitResult",
    "integrate_orbit",
    "simulate_orbit",
    "PeriodicOrbit",
    "periodic_orbit",
]

MODEL_NAMES = ("A1", "A2", "B1", "B2")
ROTORS = ("laval", "elastic")
FLUID_MODELS = ("nonlinear", "linearized")
#: paper model name -> (rotor, fluid model)
MODEL_SPECS = {"A1": ("laval", "nonlinear"), "A2": ("laval", "linearized"), "B1": ("elastic", "nonlinear"),
               "B2": ("elastic", "linearized")}


class EquilibriumError(RuntimeError):
    """The static equilibrium could not be found (the message says where and why)."""


# ----------------------------------------------------------------------------- system
def _operating_point(misalignment_m, omega) -> tuple[np.ndarray, float]:
    """(a, omega) of a system, checked: two finite numbers (m) and a finite speed (rad/s)."""
    a = np.asarray(misalignment_m, dtype=float).reshape(-1)
    if a.size != 2 or not np.all(np.isfinite(a)):
        raise ValueError(f"misalignment_m must be two finite numbers, got {misalignment_m!r}")
    omega = float(omega)
    if not math.isfinite(omega):
        raise ValueError(f"omega must be finite, got {omega}")
    return a, omega


class RotorBearingSystem:
    """A rotor structural model with one journal bearing per bearing port, at fixed speed.

    Parameters
    ----------
    rotor : StructuralModel (``LavalRotor`` or ``ElasticRotor``)
    bearings : one :class:`JournalBearing` per ``rotor.bearing_ports`` (distinct instances:
        each keeps its own warm-start active set)
    misalignment_m : (a_x, a_y), the bearing centre (the same for both bearings), m
    omega : rotor speed, rad/s
    """

    def __init__(self, rotor: StructuralModel, bearings: Sequence[JournalBearing], misalignment_m, omega: float):
        bearings = list(bearings)
        if len(bearings) != rotor.n_bearings:
            raise ValueError(f"rotor has {rotor.n_bearings} bearing ports but {len(bearings)} bearings were given")
        if len({id(b) for b in bearings}) != len(bearings):
            raise ValueError("use one JournalBearing instance per bearing (each keeps its own warm start)")
        a, omega = _operating_point(misalignment_m, omega)
        self.rotor = rotor
        self.bearings = bearings
        self.a = a
        self.omega = omega
        self.clearance = min(b.clearance for b in bearings)
        # bearings whose force is identical to an earlier one's: same port, same parameters, no tilt
        self._source = list(range(len(bearings)))
        for k in range(len(bearings)):
            for j in range(k):
                if self._source[j] == j and self._same(j, k):
                    self._source[k] = j
                    break
        self.n_force_evaluations = 0  # bearing evaluations actually computed (diagnostics)

    def _same(self, j, k) -> bool:
        """Bearing k's force equals bearing j's: the same port and, without tilt, the same bearing or its
        mirror image in z (the bearing at -z with the two film edges' pressures swapped)."""
        bj, bk = self.bearings[j], self.bearings[k]
        if not np.array_equal(self.rotor.bearing_ports[j], self.rotor.bearing_ports[k]):
            return False
        if np.any(bj.tilt != 0) or np.any(bk.tilt != 0) or bj.film_start_angle != bk.film_start_angle:
            return False
        pj, pk = dict(bj.parameters), dict(bk.parameters)
        zj, zk = pj.pop("z_offset"), pk.pop("z_offset")
        if pj == pk:
            return True
        mirrored = dict(pk, p_end_1=pk["p_end_2"], p_end_2=pk["p_end_1"])
        return zj == -zk and pj == mirrored

    def at(self, omega: float, misalignment_m) -> "RotorBearingSystem":
        """This rotor on the same bearings at another speed and misalignment: a new system that shares the
        rotor, the bearing instances (their warm starts) and the mirror shortcut's sources, which depend on
        neither (what the constructor would give, without its comparisons of the bearings)."""
        a, omega = _operating_point(misalignment_m, omega)
        other = copy.copy(self)
        other.a, other.omega, other.n_force_evaluations = a, omega, 0
        return other

    @property
    def force_sources(self) -> tuple[int, ...]:
        """Per bearing, the index of the bearing whose evaluation gives its force (itself, or an
        identical or mirrored bearing on the same port: the mirror shortcut)."""
        return tuple(self._source)

    @property
    def n_q(self) -> int:
        return self.rotor.n_q

    @property
    def speed_rps(self) -> float:
        return self.omega / (2 * math.pi)

    def journal_states(self, q, qdot=None):
        """[(r_k, v_k)] of every bearing's journal."""
        q = np.asarray(q, dtype=float)
        qdot = np.zeros_like(q) if qdot is None else np.asarray(qdot, dtype=float)
        return [(T @ q, T @ qdot) for T in self.rotor.bearing_ports]

    def bearing_results(self, q, qdot=None, linearize=True) -> list[BearingResult]:
        """Evaluate every bearing at the journal states of (q, q'); BearingInputError if a film closes."""
        states = self.journal_states(q, qdot)
        results: list = [None] * len(self.bearings)
        for k, (r, v) in enumerate(states):
            s = self._source[k]
            if s != k:
                results[k] = results[s]
                continue
            results[k] = self.bearings[k].evaluate(r, v, self.omega, self.a, linearize=linearize)
            self.n_force_evaluations += 1
        return results

    def fluid_forces(self, q, qdot=None) -> list[np.ndarray]:
        return [res.force for res in self.bearing_results(q, qdot, linearize=False)]

    def generalized_fluid_forces(self, q_points, qdot_points) -> np.ndarray:
        """``sum_k T_k^T F_k`` at several states (rows of ``q_points``, ``qdot_points``), each bearing's
        solves one after the other (:meth:`JournalBearing.forces`; the mirror shortcut as in
        :meth:`bearing_results`): ``(n, n_q)``, the same numbers as :meth:`fluid_forces` state by state."""
        q_points = np.asarray(q_points, dtype=float).reshape(-1, self.n_q)
        qdot_points = np.asarray(qdot_points, dtype=float).reshape(q_points.shape)
        forces = []
        total = np.zeros_like(q_points)
        for k, T in enumerate(self.rotor.bearing_ports):
            s = self._source[k]
            if s == k:
                forces.append(self.bearings[k].forces(q_points @ T.T, qdot_points @ T.T, self.omega, self.a))
                self.n_force_evaluations += q_points.shape[0]
            else:
                forces.append(forces[s])
            total += forces[k] @ T
        return total

    def generalized_fluid_force(self, results) -> np.ndarray:
        return self.rotor.generalized_force([res.force for res in results])

    def fluid_matrices(self, results):
        """Generalised fluid stiffness and damping ``sum T^T K_k T``, ``sum T^T D_k T`` (n_q x n_q)."""
        n = self.n_q
        Kq, Dq = np.zeros((n, n)), np.zeros((n, n))
        for T, res in zip(self.rotor.bearing_ports, results):
            Kq += T.T @ res.stiffness @ T
            Dq += T.T @ res.damping @ T
        return Kq, Dq

    def centred_guess(self) -> np.ndarray:
        """q whose journals all sit at the bearing centre a (minimum-strain-energy solution)."""
        T = np.vstack(self.rotor.bearing_ports)
        Cinv_Tt = np.linalg.solve(self.rotor.stiffness_matrix, T.T)
        target = np.tile(self.a, self.rotor.n_bearings)
        lam, *_ = np.linalg.lstsq(T @ Cinv_Tt, target, rcond=None)
        return Cinv_Tt @ lam

    def max_eccentricity_ratio(self, q) -> float:
        """Largest |r_k - a| / clearance_k over the bearings (mid-plane)."""
        return max(float(np.hypot(*(r - self.a))) / b.clearance
                   for (r, _), b in zip(self.journal_states(q), self.bearings))

    def __repr__(self) -> str:
        return (f"RotorBearingSystem({type(self.rotor).__name__}, {len(self.bearings)} bearings, "
                f"a={self.a.tolist()} m, {self.speed_rps:.6g} rev/s)")


def build_bearings(rig: RigParameters = TABLE_1, effects: dict | None = None, mesh=None,
                   **bearing_options) -> list[JournalBearing]:
    """The rig's bearings, one :class:`JournalBearing` per ``rig.bearing_axial_positions_m`` (its
    ``z_offset``), with ``effects`` ({name: full contract parameters}, the registry
    :mod:`.effects`) applied, on ``mesh`` = (n_circumferential, n_axial) elements if given;
    ``bearing_options`` override the rig's bearing keyword arguments for every bearing."""
    base = {**rig.bearing_kwargs(), **bearing_options}
    if mesh is not None:
        base.update(n_circumferential=int(mesh[0]), n_axial=int(mesh[1]))
    return [JournalBearing(**effect_registry.bearing_options(effects or {}, base, z))
            for z in rig.bearing_axial_positions_m]


def model_spec(model: str) -> tuple[str, str]:
    """(rotor, fluid) of a paper model name: "A1" -> ("laval", "nonlinear"), ..., "B2" -> ("elastic",
    "linearized"); a bare letter "A" or "B" means its nonlinear model."""
    name = str(model).upper()
    if name in ("A", "B"):
        name += "1"
    if name not in MODEL_SPECS:
        raise ValueError(f"model must be 'A' (LAVAL) or 'B' (elastic) or one of {MODEL_NAMES}, got {model!r}")
    return MODEL_SPECS[name]


class RotorBearingModel:
    """One model of the rig, as :func:`build_model` makes it: the rotor, its bearings with the effects,
    the misalignment, the fluid model and the forces on the disk.

    ``system(omega, misalignment_m)`` puts the rotor on the bearings at a speed (the same bearing
    instances every time, so their warm starts carry over from speed to speed); :func:`equilibrium`
    solves it; ``orbit_ode(system, eq)`` is its equation of motion (eq. 14 / 18 / 19 / 20) with the
    unbalance and the effects' external forces on the disk (:func:`unbalance_force`).
    """

    def __init__(self, rig: RigParameters, rotor: StructuralModel, bearings: Sequence[JournalBearing],
                 misalignment_m, effects: dict, fluid: str, speed_rps: float):
        self.rig = rig
        self.rotor = rotor
        self.bearings = list(bearings)
        self.misalignment_m = np.asarray(misalignment_m, dtype=float).reshape(2)
        self.effects = effects
        self.fluid = fluid
        self.speed_rps = float(speed_rps)

    @property
    def name(self) -> str:
        """The paper's name: A1, A2 (Laval rotor), B1, B2 (any other structural model)."""
        return ("A" if isinstance(self.rotor, LavalRotor) else "B") + ("2" if self.linear else "1")

    @property
    def linear(self) -> bool:
        """True for the linearised fluid model (A2, B2)."""
        return self.fluid == "linearized"

    def system(self, omega: float | None = None, misalignment_m=None) -> RotorBearingSystem:
        """The rotor on the model's bearings at ``omega`` (rad/s; default the model's speed) and
        ``misalignment_m`` (default the model's)."""
        omega = 2 * math.pi * self.speed_rps if omega is None else float(omega)
        a = self.misalignment_m if misalignment_m is None else misalignment_m
        return RotorBearingSystem(self.rotor, self.bearings, a, omega)

    def disk_force(self, omega: float, extra: Callable | None = None) -> Callable:
        """F_ext(t) on the disk at ``omega``: the unbalance plus the effects' external forces (plus ``extra(t)``)."""
        return unbalance_force(self.rig, omega, extra, self.effects)

    def orbit_ode(self, system: RotorBearingSystem, eq: "EquilibriumResult", origin=None,
                  extra: Callable | None = None) -> "OrbitODE":
        """The model's :class:`OrbitODE` about ``eq`` with the disk forces of :meth:`disk_force`."""
        return OrbitODE(system, eq, self.disk_force(system.omega, extra), linear=self.linear, origin=origin)

    def __repr__(self) -> str:
        return (f"RotorBearingModel({self.name}, {type(self.rotor).__name__}, effects {sorted(self.effects)}, "
                f"a={self.misalignment_m.tolist()} m, {self.speed_rps:.6g} rev/s)")


def build_model(rig: RigParameters = TABLE_1, rotor: str | StructuralModel = "laval", misalignment_m=(0.0, 0.0),
                effects: dict | None = None, mesh=None, speed_rps: float | None = None, fluid: str = "nonlinear",
                *, n_modes: int = 12, **bearing_options) -> RotorBearingModel:
    """The package's one model builder: models A1, A2, B1, B2, the virtual rig's truth model and the
    diagnosis model are all this.

    rotor: ``"laval"`` (model A, eq. 14), ``"elastic"`` (model B, ``n_modes`` Ritz modes, eq. 19) or a
    built :class:`~.rotors.StructuralModel` (reused: the elastic one's modes cost a beam FE eigenproblem).
    effects: ``{name: parameters}`` of the registry :mod:`.effects` (parameters not given are neutral;
    checked against their bounds). mesh: (n_circumferential, n_axial) elements per bearing.
    speed_rps: the default speed of ``system()`` (default ``rig.orbit_speed_rps``). fluid:
    ``"nonlinear"`` (A1, B1) or ``"linearized"`` (A2, B2: forces linearised at the equilibrium).
    ``bearing_options`` override the rig's JournalBearing keyword arguments for every bearing.
    """
    if fluid not in FLUID_MODELS:
        raise ValueError(f"fluid must be one of {FLUID_MODELS}, got {fluid!r}")
    if isinstance(rotor, str):
        if rotor not in ROTORS:
            raise ValueError(f"rotor must be one of {ROTORS} or a StructuralModel, got {rotor!r}")
        rotor = LavalRotor(rig) if rotor == "laval" else ElasticRotor(rig, n_modes=n_modes)
    elif not isinstance(rotor, StructuralModel):
        raise ValueError(f"rotor must be one of {ROTORS} or a StructuralModel, got {rotor!r}")
    effects = {name: effect_registry.check_parameters(name, params) for name, params in (effects or {}).items()}
    speed = rig.orbit_speed_rps if speed_rps is None else float(speed_rps)
    if not math.isfinite(speed):
        raise ValueError(f"speed_rps must be finite, got {speed_rps!r}")
    bearings = build_bearings(rig, effects, mesh, **bearing_options)
    return RotorBearingModel(rig, rotor, bearings, misalignment_m, effects, fluid, speed)


# ----------------------------------------------------------------------------- equilibrium
@dataclass
class EquilibriumResult:
    """Static equilibrium of a :class:`RotorBearingSystem` (eq. 15 / eq. 19 with q' = 0)."""

    q: np.ndarray  # generalised coordinates
    journal_positions: list  # r_k = T_k q per bearing, m
    disk_position: np.ndarray  # T_d q, m
    forces: list  # F_k per bearing, N
    stiffness: list  # K_f,k per bearing, N/m
    damping: list  # D_f,k per bearing, N s/m
    bearing_results: list  # full BearingResult per bearing
    stiffness_q: np.ndarray  # sum T^T K_k T
    damping_q: np.ndarray  # sum T^T D_k T
    jacobian: np.ndarray  # dR/dq = C + stiffness_q
    residual_norm: float  # |C q - sum T^T F_k|, N (generalised)
    force_scale: float  # |C q| + |sum T^T F|, for relative checks
    iterations: int

    @property
    def eccentricity_ratios(self) -> list:
        return [res.eccentricity_ratio for res in self.bearing_results]

    def misalignment_sensitivity(self, system: RotorBearingSystem) -> np.ndarray:
        """d q / d a (n_q x 2): R(q, a) = 0 with dF/da = +K_f gives J dq = sum T^T K_k da."""
        rhs = sum(T.T @ K for T, K in zip(system.rotor.bearing_ports, self.stiffness))
        return np.linalg.solve(self.jacobian, rhs)


def equilibrium(system: RotorBearingSystem, q0=None, *, tol: float = 1e-12, max_iter: int = 60,
                max_step: float = 0.25, max_eccentricity: float = 0.995,
                residual_rtol: float = 1e-9) -> EquilibriumResult:
    """Solve ``C q = sum_k T_k^T F_k(T_k q, 0, Omega, a)`` by Newton with the analytic Jacobian.

    The package's one equilibrium Newton (the virtual rig's truth model, the diagnosis model and
    models A and B all call it). q0: starting guess (e.g. the previous speed's solution --
    continuation); default: the journals at the bearing centre. Converged when the journal update
    (the one just taken, or the next Newton step) is below ``tol`` clearances and the residual below
    ``residual_rtol`` of the force scale. Raises :class:`EquilibriumError` with the residual when
    it does not converge: never a result that is not an equilibrium.
    """
    rotor = system.rotor
    C = rotor.stiffness_matrix
    c_ref = system.clearance
    ports = rotor.bearing_ports
    q = system.centred_guess() if q0 is None else np.array(q0, dtype=float).reshape(rotor.n_q)

    def evaluate(qq):
        res = system.bearing_results(qq, None, linearize=True)
        f = system.generalized_fluid_force(res)
        R = C @ qq - f
        scale = float(np.linalg.norm(C @ qq) + np.linalg.norm(f))
        return res, R, scale

    if system.max_eccentricity_ratio(q) >= max_eccentricity:
        raise EquilibriumError(f"starting guess has eccentricity ratio {system.max_eccentricity_ratio(q):.4g} "
                               f">= {max_eccentricity}; {system!r}")
    try:
        res, R, scale = evaluate(q)
    except BearingInputError as exc:
        raise EquilibriumError(f"bearing rejects the starting guess: {exc}") from exc
    last_msg = ""
    for it in range(1, max_iter + 1):
        Kq, _ = system.fluid_matrices(res)
        J = C + Kq
        try:
            dq = -np.linalg.solve(J, R)
        except np.linalg.LinAlgError as exc:
            raise EquilibriumError(f"singular equilibrium Jacobian at iteration {it}: {exc}") from exc
        # step limiting: journal moves of at most max_step clearances ...
        moves = [float(np.hypot(*(T @ dq))) for T in ports]
        if max(moves) / c_ref <= tol and float(np.linalg.norm(R)) <= residual_rtol * max(scale, 1e-300):
            break  # converged at q: the next step would move no journal by more than tol
        alpha = min(1.0, max_step * c_ref / max(max(moves), 1e-300))
        # ... and journals stay inside max_eccentricity of the clearance
        for T, b in zip(ports, system.bearings):
            e0 = T @ q - system.a
            de = T @ dq
            lim = max_eccentricity * b.clearance
            # largest s in (0, alpha] with |e0 + s de| <= lim (quadratic in s)
            A2, B2, C2 = de @ de, 2 * e0 @ de, e0 @ e0 - lim**2
            if A2 > 0 and (e0 + alpha * de) @ (e0 + alpha * de) > lim**2:
                disc = max(B2 * B2 - 4 * A2 * C2, 0.0)
                alpha = min(alpha, 0.9 * (-B2 + math.sqrt(disc)) / (2 * A2))
        R_norm = float(np.linalg.norm(R))
        step_ok = False
        for _ in range(30):  # backtracking on the residual norm
            q_try = q + alpha * dq
            try:
                res_t, R_t, scale_t = evaluate(q_try)
            except BearingInputError as exc:
                last_msg = str(exc)
                alpha *= 0.5
                continue
            if np.linalg.norm(R_t) <= (1 - 1e-4 * alpha) * R_norm or R_norm <= residual_rtol * scale:
                step_ok = True
                break
            alpha *= 0.5
        if not step_ok:
            raise EquilibriumError(f"Newton line search failed at iteration {it} (|R| = {R_norm:.3e} N, "
                                   f"scale {scale:.3e} N) for {system!r}. {last_msg}")
        q, res, R, scale = q_try, res_t, R_t, scale_t
        journal_step = alpha * max(moves) / c_ref
        if journal_step <= tol and float(np.linalg.norm(R)) <= residual_rtol * max(scale, 1e-300):
            break  # (every exit checks the residual: a tiny step alone is no equilibrium)
    else:
        raise EquilibriumError(f"Newton did not converge in {max_iter} iterations (|R| = {np.linalg.norm(R):.3e} N, "
                               f"last journal step {journal_step:.3e} clearances) for {system!r}")
    Kq, Dq = system.fluid_matrices(res)
    return EquilibriumResult(
        q=q, journal_positions=[T @ q for T in ports], disk_position=rotor.disk_position(q),
        forces=[r_.force for r_ in res], stiffness=[r_.stiffness for r_ in res], damping=[r_.damping for r_ in res],
        bearing_results=res, stiffness_q=Kq, damping_q=Dq, jacobian=C + Kq,
        residual_norm=float(np.linalg.norm(R)), force_scale=scale, iterations=it,
    )


# ----------------------------------------------------------------------------- dynamics
def unbalance_force(rig: RigParameters, omega: float, extra: Callable | None = None,
                    effects: dict | None = None) -> Callable:
    """F_ext(t) on the disk: the unbalance ``m_u e_u Omega^2 (cos Omega t, sin Omega t)``, plus the
    external forces of ``effects`` (the registry's ``add_external_force``, e.g. the 3X force), plus
    ``extra(t)`` if given."""
    amp = rig.unbalance_kg_m * omega**2
    effects = effects or {}

    def F(t):
        f = amp * np.exp(1j * omega * t)
        if effects:
            f = effect_registry.external_force(effects, t, omega, f)
        f = np.array([np.real(f), np.imag(f)])
        if extra is not None:
            f = f + np.asarray(extra(t), dtype=float)
        return f

    return F


class OrbitODE:
    """First-order ODE of model A1/A2/B1/B2 for ``solve_ivp``, state ``y = (q - q_bar, q')``.

    The state is measured from the static equilibrium ``q_bar`` (``eq.q``): the same ODE as in
    ``(q, q')``, but the tolerances then refer to the vibration, not to the (much larger)
    equilibrium offset, and round-off does not eat the small orbit.
    ``linear=False`` (A1, B1): the bearings' nonlinear force at every right-hand-side call;
    ``linear=True`` (A2, B2): ``F_k = F0_k - K_k (r_k - r0_k) - D_k r_k'`` around ``eq`` (eqs. 16, 18, 20).
    ``origin``: measure the state from this q instead (``y = (q - origin, q')``; ``origin = 0`` is the
    absolute state, whose relative tolerance then also covers the equilibrium offset).
    """

    def __init__(self, system: RotorBearingSystem, eq: EquilibriumResult, F_ext: Callable | None, linear: bool,
                 origin=None):
        self.system, self.eq, self.F_ext, self.linear = system, eq, F_ext, linear
        rotor = system.rotor
        n = rotor.n_q
        self.n = n
        self.Minv = np.linalg.inv(rotor.mass_matrix)
        self.C = np.array(rotor.stiffness_matrix)
        self.Td = rotor.disk_port
        self.nfev_rhs = 0
        self.njev = 0
        if origin is None:
            self.q0 = eq.q.copy()
            self.f0 = system.rotor.generalized_force(eq.forces)  # = C q_bar at the equilibrium
        else:
            self.q0 = np.array(origin, dtype=float).reshape(n)
            self.f0 = self.C @ self.q0
        self.y_bar = np.concatenate([eq.q - self.q0, np.zeros(n)])  # the equilibrium in the state
        if linear:
            A = np.zeros((2 * n, 2 * n))
            A[:n, n:] = np.eye(n)
            A[n:, :n] = -self.Minv @ (self.C + eq.stiffness_q)
            A[n:, n:] = -self.Minv @ eq.damping_q
            self.A = A

    def rhs(self, t, y):
        self.nfev_rhs += 1
        n = self.n
        dq, qd = y[:n], y[n:]
        if self.linear:
            dy = self.A @ (y - self.y_bar)
        else:
            res = self.system.bearing_results(self.q0 + dq, qd, linearize=False)
            f = self.system.generalized_fluid_force(res)
            dy = np.empty(2 * n)
            dy[:n] = qd
            # f0 = C q0 (about the equilibrium: up to its residual); subtracting it keeps the small terms exact
            dy[n:] = self.Minv @ ((f - self.f0) - self.C @ dq)
        if self.F_ext is not None:
            dy[n:] += self.Minv @ (self.Td.T @ self.F_ext(t))
        return dy

    def jac(self, t, y):
        self.njev += 1
        if self.linear:
            return self.A
        n = self.n
        res = self.system.bearing_results(self.q0 + y[:n], y[n:], linearize=True)
        Kq, Dq = self.system.fluid_matrices(res)
        J = np.zeros((2 * n, 2 * n))
        J[:n, n:] = np.eye(n)
        J[n:, :n] = -self.Minv @ (self.C + Kq)
        J[n:, n:] = -self.Minv @ Dq
        return J

    def atol(self, rel: float = 1e-6) -> np.ndarray:
        """Per-component absolute tolerance: ``rel`` clearance at the ports for positions, times Omega for velocities.

        A generalised coordinate q_i moves the ports by |T[:, i]| per unit; its scale is the clearance
        divided by the largest such participation (for the LAVAL rotor simply the clearance).
        """
        rotor = self.system.rotor
        ports = list(rotor.bearing_ports) + [rotor.disk_port]
        part = np.max(np.stack([np.hypot(T[0], T[1]) for T in ports]), axis=0)
        part = np.maximum(part, 1e-12 * part.max())
        pos = rel * self.system.clearance / part
        return np.concatenate([pos, pos * abs(self.system.omega)])


def harmonic_response(system: RotorBearingSystem, eq: EquilibriumResult, force_amplitude: complex | np.ndarray):
    """Steady response of the linearised model (eq. 18 / 20) to a disk force ``Re(F_hat e^{i Omega t})``.

    Solves ``(C + K_q - Omega^2 M + i Omega D_q) q_hat = T_d^T F_hat`` algebraically; returns q_hat
    (complex n_q vector, ``q(t) = q_bar + Re(q_hat e^{i Omega t})``). The unbalance has
    ``F_hat = m_u e_u Omega^2 (1, -i)``.
    """
    rotor, W = system.rotor, system.omega
    Z = rotor.stiffness_matrix + eq.stiffness_q - W**2 * rotor.mass_matrix + 1j * W * eq.damping_q
    return np.linalg.solve(Z, rotor.disk_port.T @ np.asarray(force_amplitude, dtype=complex))


def linear_modes(system: RotorBearingSystem, eq: EquilibriumResult) -> np.ndarray:
    """Eigenvalues (1/s) of the linearised model (eq. 18 / 20), sorted by frequency."""
    ode = OrbitODE(system, eq, None, linear=True)
    lam = np.linalg.eigvals(ode.A)
    return lam[np.argsort(np.abs(lam.imag))]


def transient_revolutions(system: RotorBearingSystem, eq: EquilibriumResult, decay: float = 1e-6,
                          max_frequency_factor: float = 20.0) -> float:
    """Revolutions for the free vibration of the linearised system to decay by ``decay``.

    Considers the modes up to ``max_frequency_factor`` x the speed (faster modes are strongly damped
    by the implicit integrator and hardly excited by a 1X force); raises ValueError if one is unstable.
    """
    lam = linear_modes(system, eq)
    W = abs(system.omega)
    sel = lam[np.abs(lam.imag) <= max_frequency_factor * W] if np.any(np.abs(lam.imag) <= max_frequency_factor * W) else lam
    sigma = -sel.real
    if np.any(sigma <= 0):
        raise ValueError(f"linearised system is unstable at {system.speed_rps:.4g} rev/s: eigenvalue(s) "
                         f"{sel[sigma <= 0]} -- no steady unbalance orbit")
    return float(math.log(1 / decay) / sigma.min() * W / (2 * math.pi))


def integrate_orbit(ode: OrbitODE, t_span, t_eval, y0=None, *, method: str = "Radau", rtol: float = 1e-6,
                    atol_rel: float = 1e-6, analytic_jacobian: bool = True, first_step: float | None = None,
                    progress: Callable | None = None):
    """Integrate ``ode`` over ``t_span`` with ``scipy.integrate.solve_ivp`` (implicit ``method``, the
    absolute tolerance :meth:`OrbitODE.atol` of ``atol_rel``), output at ``t_eval``; ``y0`` default:
    at rest at the equilibrium. ``progress(t)``, if given, is called at every right-hand side.
    Returns solve_ivp's solution; RuntimeError if it fails."""
    y0 = ode.y_bar.copy() if y0 is None else np.asarray(y0, dtype=float)
    rhs = ode.rhs
    if progress is not None:
        def rhs(t, y):
            progress(t)
            return ode.rhs(t, y)
    options = {} if first_step is None else {"first_step": float(first_step)}
    sol = scipy.integrate.solve_ivp(rhs, tuple(t_span), y0, method=method, t_eval=t_eval, rtol=rtol,
                                    atol=ode.atol(atol_rel), jac=ode.jac if analytic_jacobian else None, **options)
    if not sol.success:
        raise RuntimeError(f"orbit integration ({method}) failed at t = {sol.t[-1]:.6g} s for {ode.system!r}: "
                           f"{sol.message}")
    return sol


@dataclass
class OrbitResult:
    """Steady unbalance orbit of one model over whole revolutions (t = 0: unbalance along +x)."""

    model: str
    speed_rps: float
    times: np.ndarray  # (n,) s, from 0 over n_revolutions_record revolutions (endpoint excluded)
    disk: np.ndarray  # (n, 2) disk centre, m (absolute: inertial frame)
    journals: np.ndarray  # (n_bearings, n, 2) journal centres, m
    q: np.ndarray  # (n, n_q) generalised coordinates
    equilibrium: EquilibriumResult
    run_time_s: float  # time.perf_counter around solve_ivp only
    setup_time_s: float  # equilibrium + linearisation before integrating
    nfev: int  # right-hand-side evaluations (solve_ivp's count, incl. finite differences if any)
    njev: int  # Jacobian evaluations
    nlu: int
    n_bearing_evaluations: int  # bearing solves during the integration
    n_revolutions_transient: float
    n_revolutions_record: int
    samples_per_revolution: int
    periodicity_error: float  # max |orbit(last rev) - orbit(rev before)| / semi-major axis (nan if 1 rev)
    method: str
    start: str
    transient_estimate_revolutions: float  # from the linearised eigenvalues (decay 1e-6)
    message: str = ""

    @property
    def positions(self) -> np.ndarray:
        """The disk (journal) centre r, the paper's orbit."""
        return self.disk

    @property
    def equilibrium_position(self) -> np.ndarray:
        return self.equilibrium.disk_position

    def last_revolution(self):
        n = self.samples_per_revolution
        return self.times[-n:] - self.times[-n], self.disk[-n:]


def simulate_orbit(model_name: str, rig: RigParameters = TABLE_1, misalignment_m=(0.0, 0.0), speed_rps: float | None = 21.0,
                   n_revolutions_transient: float | None = None, n_revolutions_record: int = 2, *,
                   samples_per_revolution: int = 128, start: str = "equilibrium", method: str = "Radau",
                   rtol: float = 1e-6, atol_rel: float = 1e-6, analytic_jacobian: bool = True,
                   extra_force: Callable | None = None, system: RotorBearingSystem | None = None,
                   rotor: StructuralModel | None = None, eq: EquilibriumResult | None = None,
                   transient_decay: float = 1e-6, effects: dict | None = None, **bearing_options) -> OrbitResult:
    """Steady unbalance orbit of model A1, A2, B1 or B2.

    The state starts at the static equilibrium (``start="equilibrium"``: the unbalance switches on at
    t = 0 and the free vibration it starts decays through the bearing damping) or at the linearised
    model's steady harmonic response (``start="harmonic"``: then only the nonlinear part of the
    transient is left, far shorter for A1/B1 and none at all for A2/B2). The integration runs
    ``n_revolutions_transient`` revolutions (default: the linearised eigenvalues' estimate for a decay
    of ``transient_decay``, rounded up to whole revolutions) and records ``n_revolutions_record``
    whole revolutions after that, sampled uniformly, with times shifted so that t = 0 is an instant at
    which the unbalance points along +x. ``periodicity_error`` compares the last two recorded
    revolutions. The model is :func:`build_model`'s (``effects``, ``rotor``, ``bearing_options``), or
    ``system`` if given (then ``effects`` only add their external forces).
    """
    name = str(model_name).upper()
    if name not in MODEL_NAMES:
        raise ValueError(f"model_name must be one of {MODEL_NAMES}, got {model_name!r}")
    if start not in ("equilibrium", "harmonic"):
        raise ValueError(f"start must be 'equilibrium' or 'harmonic', got {start!r}")
    if int(n_revolutions_record) < 1:
        raise ValueError("n_revolutions_record must be >= 1")
    n_rec = int(n_revolutions_record)
    t_setup = time.perf_counter()
    rotor_kind, fluid = model_spec(name)
    if system is None:
        model = build_model(rig, rotor_kind if rotor is None else rotor, misalignment_m, effects,
                            speed_rps=speed_rps, fluid=fluid, **bearing_options)
        system, effects = model.system(), model.effects
    elif effects:
        effects = {n: effect_registry.check_parameters(n, p) for n, p in effects.items()}
    if eq is None:
        eq = equilibrium(system)
    linear = fluid == "linearized"
    W = system.omega
    F_ext = unbalance_force(rig, W, extra_force, effects)
    ode = OrbitODE(system, eq, F_ext, linear=linear)
    try:
        estimate = transient_revolutions(system, eq, transient_decay)
    except ValueError:
        estimate = float("nan")
    if n_revolutions_transient is None:
        if not math.isfinite(estimate):
            raise ValueError("linearised system unstable: give n_revolutions_transient explicitly")
        n_tr = float(math.ceil(estimate)) if start == "equilibrium" else float(max(2, math.ceil(estimate / 3)))
    else:
        n_tr = float(n_revolutions_transient)
    n = system.n_q
    y0 = np.zeros(2 * n)  # deviation from the equilibrium, velocity
    if start == "harmonic":
        q_hat = harmonic_response(system, eq, rig.unbalance_kg_m * W**2 * np.array([1.0, -1.0j]))
        y0 = np.concatenate([q_hat.real, (1j * W * q_hat).real])
    period = 2 * math.pi / W
    n_tr_whole = math.ceil(n_tr)  # the record starts at a whole revolution (unbalance along +x)
    t0_rec = n_tr_whole * period
    n_samp = n_rec * samples_per_revolution
    t_eval = t0_rec + period * np.arange(n_samp) / samples_per_revolution
    t_end = t0_rec + n_rec * period
    setup_time = time.perf_counter() - t_setup
    n_eval_before = system.n_force_evaluations
    t_run = time.perf_counter()
    sol = integrate_orbit(ode, (0.0, t_end), t_eval, y0, method=method, rtol=rtol, atol_rel=atol_rel,
                          analytic_jacobian=analytic_jacobian)
    run_time = time.perf_counter() - t_run
    qs = eq.q + sol.y[:n].T
    rotor_ = system.rotor
    disk = qs @ rotor_.disk_port.T
    journals = np.stack([qs @ T.T for T in rotor_.bearing_ports])
    periodicity = float("nan")
    if n_rec >= 2:
        spr = samples_per_revolution
        last, prev = disk[-spr:], disk[-2 * spr:-spr]

        semi = orbit_metrics(sol.t[-spr:] - sol.t[-spr], last, W).semi_major
        periodicity = float(np.max(np.hypot(*(last - prev).T)) / semi) if semi > 0 else float("nan")
    return OrbitResult(
        model=name, speed_rps=system.speed_rps, times=sol.t - t0_rec, disk=disk, journals=journals, q=qs,
        equilibrium=eq, run_time_s=run_time, setup_time_s=setup_time, nfev=int(sol.nfev), njev=int(sol.njev),
        nlu=int(sol.nlu), n_bearing_evaluations=system.n_force_evaluations - n_eval_before,
        n_revolutions_transient=float(n_tr_whole), n_revolutions_record=n_rec,
        samples_per_revolution=samples_per_revolution, periodicity_error=periodicity, method=method, start=start,
        transient_estimate_revolutions=estimate, message=sol.message,
    )


# ----------------------------------------------------------------------------- periodic orbits
@dataclass
class PeriodicOrbit:
    """Steady periodic orbit of model A1/B1 at the samples ``times`` of one revolution (t = 0: the force's
    own time origin, e.g. the unbalance along +x)."""

    times: np.ndarray  # (n,) s, uniform over one revolution, endpoint excluded
    q: np.ndarray  # (n, n_q) generalised coordinates
    disk: np.ndarray  # (n, 2) disk centre, m
    iterations: int  # Newton iterations
    n_bearing_evaluations: int  # bearing solves (each with K_f, D_f)
    step_norm: float  # last Newton step, largest over samples and coordinates, in clearances


def spectral_derivative_matrices(n: int) -> tuple[np.ndarray, np.ndarray]:
    """(D1, D2): exact first and second derivatives, per unit of the angle Omega t, of the trigonometric
    interpolant through ``n`` uniform samples of one period (the odd-derivative Nyquist term dropped)."""
    k = np.fft.fftfreq(n, 1.0 / n)
    ik = 1j * k
    if n % 2 == 0:
        ik[n // 2] = 0.0
    E = np.fft.fft(np.eye(n), axis=0)
    return np.real(np.fft.ifft(ik[:, None] * E, axis=0)), np.real(np.fft.ifft(-(k**2)[:, None] * E, axis=0))


def periodic_orbit(system: RotorBearingSystem, eq: EquilibriumResult, F_ext: Callable, *,
                   samples_per_revolution: int = 64, tol: float = 1e-8, max_iter: int = 20) -> PeriodicOrbit:
    """The steady orbit of the nonlinear model (A1/B1: ``M q'' + C q = sum T^T F_k + T_d^T F_ext(t)``, eqs. 14,
    19) when ``F_ext`` has the rotor's period 2 pi / Omega (1X and its harmonics): trigonometric collocation.

    The unknowns are q at ``samples_per_revolution`` uniform instants of one revolution; q' and q'' are the
    spectral derivatives of their trigonometric interpolant, and the equations of motion hold at every
    sample. Newton from the linearised model's steady response (eq. 18 / 20), with the Jacobian from each
    sample's K_f, D_f (the frozen cavitation set's exact derivatives); converged when no coordinate moves by
    more than ``tol`` clearances. What a time integration of the same equations approaches after its
    transient, without the transient: the cost is ``samples_per_revolution`` bearing solves per iteration.
    Raises :class:`EquilibriumError` if Newton does not converge, ``BearingInputError`` if a film closes.
    """
    n_s = int(samples_per_revolution)
    if n_s < 8:
        raise ValueError(f"samples_per_revolution must be >= 8, got {samples_per_revolution}")
    rotor = system.rotor
    n = rotor.n_q
    W = system.omega
    times = 2 * math.pi / W * np.arange(n_s) / n_s
    D1, D2 = spectral_derivative_matrices(n_s)
    D1, D2 = W * D1, W**2 * D2
    M, C = np.asarray(rotor.mass_matrix), np.asarray(rotor.stiffness_matrix)
    f0 = rotor.generalized_force(eq.forces)  # = C q_bar up to the equilibrium's residual
    f_ext = np.stack([rotor.disk_port.T @ np.asarray(F_ext(t), float) for t in times])
    eye_s = np.eye(n_s)
    inertia = np.kron(D2, M) + np.kron(eye_s, C)
    velocity = np.kron(D1, np.eye(n))
    linear = inertia + np.kron(eye_s, eq.stiffness_q) + np.kron(eye_s, eq.damping_q) @ velocity
    Y = np.linalg.solve(linear, f_ext.ravel()).reshape(n_s, n)  # q - q_bar of the linearised model
    evaluations0 = system.n_force_evaluations
    step = math.inf
    for it in range(1, max_iter + 1):
        Yd = D1 @ Y
        R = (D2 @ Y) @ M.T + Y @ C.T - f_ext
        Kb = np.zeros((n_s * n, n_s * n))
        Db = np.zeros_like(Kb)
        for k in range(n_s):
            res = system.bearing_results(eq.q + Y[k], Yd[k], linearize=True)
            R[k] -= system.generalized_fluid_force(res) - f0
            sl = slice(k * n, (k + 1) * n)
            Kb[sl, sl], Db[sl, sl] = system.fluid_matrices(res)
        try:
            dY = np.linalg.solve(inertia + Kb + Db @ velocity, -R.ravel()).reshape(n_s, n)
        except np.linalg.LinAlgError as exc:
            raise EquilibriumError(f"periodic orbit: singular collocation Jacobian at iteration {it}: {exc}") from exc
        Y = Y + dY
        step = float(np.max(np.abs(dY))) / system.clearance
        if step <= tol:
            break
    else:
        raise EquilibriumError(f"periodic orbit: Newton did not converge in {max_iter} iterations (last step "
                               f"{step:.3e} clearances) for {system!r}")
    q = eq.q + Y
    return PeriodicOrbit(times=times, q=q, disk=q @ rotor.disk_port.T, iterations=it,
                         n_bearing_evaluations=system.n_force_evaluations - evaluations0, step_norm=step)
