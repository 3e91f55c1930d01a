"""The diagnosis model: Laval rotor (model A) on the rig's two bearings, with every candidate effect
implemented in the physics (not as a curve fit).

Parameters (``theta``, a dict) of the nonlinear part: ``a_x``, ``a_y`` -- the parallel misalignment (m),
always fitted (experiment 1) -- and the ``model_name`` of every nonlinear parameter of the effect registry
(:mod:`rotorbearing.effects`: ``tilt_x``, ``tilt_y`` of angular_misalignment, ``factor`` of viscosity_change,
``pressure`` of groove_pressure, ...). Each effect enters the two bearings as its registry entry says.

Linear parameters (solved by weighted linear least squares inside every evaluation, "variable
projection"): the complex unbalance ``u`` (kg m, nuisance: magnitude and phase of the 1X forcing) and,
for third_harmonic_excitation, the complex 3X force amplitudes ``ff`` (forward) and ``fb`` (backward)
with F_x + i F_y = ff e^{3 i Omega t} + fb e^{-3 i Omega t} (ff = Ff e^{i phi_f}, fb = Fb e^{-i phi_b}).

Orbit harmonics come from the linearised rotor model at the orbit speed (the paper's A2,
``(c + K - w^2 m + i w D) r_hat = F_hat`` with the pair's K, D), which is exact for the response
that is linear in the force; what the nonlinear film adds (2X, mean shift, a little 1X/3X) is taken
from the nonlinear model's (A1) steady orbit at the calibrated parameters and kept as a frozen
correction (see :mod:`.fit`).
"""
from __future__ import annotations

import math
import os
from collections import OrderedDict
from collections.abc import Mapping

import numpy as np

from .. import effects as effect_registry
from ..bearing import BearingInputError, JournalBearing
from ..models import EquilibriumError, RotorBearingSystem, build_model, equilibrium
from ..rotors import LavalRotor
from ..rig import RigParameters

__all__ = ["NONLINEAR", "DiagnosisModel", "ModelState", "harmonic_basis",
           "contract_parameters", "EquilibriumFailure", "reuse_enabled"]

#: the fitted misalignment, the one nonlinear parameter set every model has (m)
BASELINE = (("a_x", None, 0.4e-6, None, None), ("a_y", None, 0.4e-6, None, None))


def nonlinear_spec(effect: str) -> tuple:
    """(model name, neutral value, finite-difference step, lower, upper) of an effect's nonlinear parameters."""
    if effect == "baseline":
        return BASELINE
    return tuple((p.model_name, p.neutral, p.fd_step, *p.search_bounds) for p in effect_registry.get(effect).nonlinear)


class _NonlinearView(Mapping):
    """Live view ``{"baseline": ..., effect: nonlinear_spec(effect)}`` of the registry."""

    def __getitem__(self, name):
        if name != "baseline" and name not in effect_registry.REGISTRY:
            raise KeyError(name)
        return nonlinear_spec(name)

    def __iter__(self):
        return iter(("baseline", *effect_registry.names()))

    def __len__(self):
        return 1 + len(effect_registry.REGISTRY)


#: nonlinear model parameters per effect: (name, neutral value, finite-difference step, lower, upper)
NONLINEAR: Mapping[str, tuple] = _NonlinearView()


#: the diagnosis's equilibrium is no failure of the model's: the one Newton's error
EquilibriumFailure = EquilibriumError

#: Newton step tolerance of the diagnosis's equilibria, m (6e-7 of the clearance: far below the 1 um
#: position noise and the 0.4 um fit steps), and the residual it allows, relative to the force scale
#: (what is left after a step of that size: ~ step / |r|)
NEWTON_TOL_M = 1e-10
NEWTON_RESIDUAL_RTOL = 1e-5


class ModelState:
    """Equilibria of one parameter set: per speed r (2,), pair stiffness K (2, 2), pair damping D (2, 2) (the
    model's linearisation at ``coefficient_speeds``, the tangent elsewhere), and the equilibrium Newton's
    tangent pair stiffness ``K_tangent`` (its Jacobian is ``c + K_tangent``) per speed."""

    def __init__(self, theta, r, K, D, K_tangent=None, coefficient_speeds=None):
        self.theta, self.r, self.K, self.D = dict(theta), r, K, D
        self.K_tangent = K_tangent if K_tangent is not None else {}
        self.coefficient_speeds = frozenset(r) if coefficient_speeds is None else frozenset(coefficient_speeds)


def reuse_enabled() -> bool:
    """Whether diagnosis models reuse warm starts across parameter sets and stop refinement cycles at their
    fixed point (default); ``ROTORBEARING_DIAGNOSIS_REUSE=0`` gives the earlier path, for side-by-side
    benchmarks (``rotorbearing bench diagnosis``)."""
    return os.environ.get("ROTORBEARING_DIAGNOSIS_REUSE", "1").strip().lower() not in ("0", "false", "no", "off")


#: half-width of the secant linearisation: position step / radial clearance (the velocity step is this
#: times the clearance times Omega, so that both perturb the film by about as much)
SECANT_STEP = 0.01


class DiagnosisModel:
    """Laval rotor, two JournalBearings with ``mesh`` = (n_circumferential, n_axial) elements each.

    ``linearization``: how K, D at an equilibrium are computed.

    * ``"tangent"`` -- JournalBearing's exact derivatives with the cavitation set frozen (eq. 17), what
      the virtual rig reports. On a coarse mesh they jump whenever a node enters or leaves the
      cavitated set (16x3: d by up to 14 % at 40 rev/s for a 0.02 mrad change of tilt), which makes a
      fit's objective discontinuous in the parameters;
    * ``"secant"`` -- central differences of the (continuous) force over +-:data:`SECANT_STEP` of the
      clearance: continuous in every parameter, the same as the tangent to O(step^2) wherever the set
      does not change. The fits use it on the coarse mesh; the frozen fine-mesh correction
      (tangent on the fine mesh minus secant on the coarse one, see :mod:`.fit`) restores the data's
      definition at the correction point.
    """

    def __init__(self, rig: RigParameters, mesh=(16, 3), linearization="tangent", secant_step=SECANT_STEP):
        if linearization not in ("tangent", "secant"):
            raise ValueError(f"linearization must be 'tangent' or 'secant', got {linearization!r}")
        if not 0 < secant_step < 0.5:
            raise ValueError(f"secant_step is a fraction of the clearance in (0, 0.5), got {secant_step!r}")
        self.linearization = linearization
        self.secant_step = float(secant_step)
        self.rig = rig
        self.mesh = (int(mesh[0]), int(mesh[1]))
        self.m = rig.rotor_mass_kg
        self.c = rig.shaft_stiffness_N_per_m
        self.positions = tuple(float(z) for z in rig.bearing_axial_positions_m)
        self.rotor = LavalRotor(rig)
        self._bearings: OrderedDict = OrderedDict()
        # memos of the Python around every bearing call (a diagnosis asks for a system ~10^5 times):
        # theta's effect values -> the key of _bearings, and (model, omega, a) -> its RotorBearingSystem
        self._effects_keys: dict = {}
        self._parameter_names: tuple = ((), ())
        self._systems: OrderedDict = OrderedDict()
        self._guess: dict = {}
        self._active: dict = {}  # per speed: each bearing's cavitation set at the last equilibrium there
        self.reuse = reuse_enabled()
        self._states: OrderedDict = OrderedDict()  # the last few solved states (see :meth:`solve`)
        self._prediction = None  # (theta, names, r, sensitivities) of :meth:`predict_equilibria`
        self.n_state_reuses = 0
        self.n_force_evaluations = 0

    # -- bearings ------------------------------------------------------------------------------
    def effect_parameters(self, theta) -> dict:
        """{effect: contract parameters} of every registered effect with a nonlinear parameter, from ``theta``
        (neutral where ``theta`` has none, moved into the parameter's closed physical bounds)."""
        out = {}
        for effect in effect_registry.REGISTRY.values():
            if effect.nonlinear:
                out[effect.name] = {**effect.neutral, **{
                    p.name: p.clip(float(theta.get(p.model_name, p.neutral))) for p in effect.nonlinear}}
        return out

    def _effects_key(self, theta):
        """The key of :attr:`_bearings` for ``theta``: its effects' contract parameters
        (:meth:`effect_parameters`), memoised on ``theta``'s values of the registry's nonlinear parameters."""
        registered = tuple(effect_registry.REGISTRY)
        if self._parameter_names[0] != registered:
            self._parameter_names = (registered, tuple(p.model_name for e in effect_registry.REGISTRY.values()
                                                       for p in e.nonlinear))
            self._effects_keys.clear()
        values = tuple(theta.get(n) for n in self._parameter_names[1])
        key = self._effects_keys.get(values)
        if key is None:
            effects = self.effect_parameters(theta)
            key = tuple((name, tuple(p.values())) for name, p in effects.items())
            if len(self._effects_keys) > 4096:
                self._effects_keys.clear()
            self._effects_keys[values] = key
        return key

    def _model(self, theta):
        """(the models' builder's Laval model with ``theta``'s effects, True if its bearings are mirror
        images), cached."""
        key = self._effects_key(theta)
        if key in self._bearings:
            self._bearings.move_to_end(key)
            return self._bearings[key]
        model = build_model(self.rig, self.rotor, effects=self.effect_parameters(theta), mesh=self.mesh)
        template = model.system(0.0)
        self._bearings[key] = (model, template.force_sources == (0, 0), template)
        while len(self._bearings) > 12:
            self._bearings.popitem(last=False)
        return self._bearings[key]

    def bearings(self, theta):
        """(the pair of JournalBearings of ``theta``'s effects, True if they are mirror images), cached."""
        model, mirror, _ = self._model(theta)
        return model.bearings, mirror

    def system(self, theta, omega) -> RotorBearingSystem:
        """The Laval rotor on ``theta``'s bearings at misalignment (a_x, a_y), speed ``omega`` (rad/s); the same
        object for the same model, speed and misalignment (a system holds no state but its counter
        ``n_force_evaluations``, which is zeroed here: callers read it after their solves)."""
        model, _, template = self._model(theta)
        key = (id(model), float(omega), float(theta["a_x"]), float(theta["a_y"]))
        hit = self._systems.get(key)
        if hit is not None and hit[0] is model:
            self._systems.move_to_end(key)
            hit[1].n_force_evaluations = 0
            return hit[1]
        system = template.at(omega, (theta["a_x"], theta["a_y"]))
        self._systems[key] = (model, system)
        while len(self._systems) > 64:
            self._systems.popitem(last=False)
        return system

    def fluid(self, theta, r, omega, linearize=True):
        """Pair force (2,), stiffness and damping (2, 2 each; None if not ``linearize``) at r, at rest."""
        system = self.system(theta, omega)
        res = system.bearing_results(r, None, linearize=linearize)
        self.n_force_evaluations += system.n_force_evaluations
        F = sum(x.force for x in res)
        if not linearize:
            return F, None, None
        return F, sum(x.stiffness for x in res), sum(x.damping for x in res)

    def secant_coefficients(self, theta, r, omega):
        """Pair K, D by central differences of the force (see the class docstring): 8 force solves per bearing,
        one :meth:`JournalBearing.forces` call each (the four velocity states share the film at r, and one whose
        start set is the film's last set costs a back-substitution; every state counts as a bearing solve)."""
        system = self.system(theta, omega)
        # the 8 states in the order (+r_x, -r_x, +v_x, -v_x, +r_y, -r_y, +v_y, -v_y), one batch per bearing
        q, qd, h_r, h_v = self._secant_states(r, omega)
        F = system.generalized_fluid_forces(q[1:], qd[1:]).reshape(2, 4, 2)
        self.n_force_evaluations += system.n_force_evaluations
        K = -np.column_stack([(F[j, 0] - F[j, 1]) / (2 * h_r) for j in range(2)])
        D = -np.column_stack([(F[j, 2] - F[j, 3]) / (2 * h_v) for j in range(2)])
        return K, D

    # -- equilibria ----------------------------------------------------------------------------
    def _set_warm_start(self, theta, speed):
        """Start every bearing's LCP from its cavitation set at the last equilibrium at ``speed`` (rev/s).

        The set changes little between parameter sets at one speed and much between speeds, so this saves
        pivoting steps over starting from whatever speed the bearing solved last; the LCP's solution is
        unique (A is a P-matrix), so the warm start changes the number of steps, never the answer.
        """
        sets = self._active.get(speed) if self.reuse else None
        if sets is None:
            return
        pair, _ = self.bearings(theta)
        for bearing, active in zip(pair, sets):
            if active is not None and active.shape == (bearing.ops.n_free,):
                bearing.warm_start = active.copy()

    def _keep_warm_start(self, theta, speed):
        pair, _ = self.bearings(theta)
        self._active[speed] = [None if b.warm_start is None else b.warm_start.copy() for b in pair]

    def warm_state(self):
        """The Newton starts, cavitation sets and solved states the next solves start from (for
        :meth:`restore_warm_state`): a side computation between two fits (the size test's and the intervals'
        profile fits) then leaves no trace in the later fits, whose Newton iterations would otherwise start
        elsewhere and end ~NEWTON_TOL_M apart, enough to move a fit's path within its tolerance."""
        return (dict(self._guess), {s: list(sets) for s, sets in self._active.items()}, self._states.copy())

    def restore_warm_state(self, state):
        """Put back what :meth:`warm_state` returned."""
        guess, active, states = state
        self._guess, self._active, self._states = dict(guess), {s: list(v) for s, v in active.items()}, states.copy()

    def guesses(self) -> dict:
        """Plain data of the warm starts (equilibria and cavitation sets per speed), for :meth:`set_guesses`."""
        if not self.reuse:
            return {}
        # the sets as bool arrays: the sweep layer encodes an array in one call (a list of bools, element by
        # element: 2 million calls in a diagnosis), and set_guesses reads either
        return dict(r={repr(s): [float(x) for x in r] for s, r in self._guess.items()},
                    active={repr(s): [None if a is None else np.array(a, bool) for a in sets]
                            for s, sets in self._active.items()})

    def set_guesses(self, data: dict | None):
        """Warm starts from :meth:`guesses` (e.g. of the model a search task was made from)."""
        if not data:
            return
        self._guess.update({float(s): np.asarray(r, float) for s, r in data.get("r", {}).items()})
        self._active.update({float(s): [None if a is None else np.asarray(a, bool) for a in sets]
                             for s, sets in data.get("active", {}).items()})

    def _newton(self, theta, omega, r0):
        """The models' Newton (:func:`rotorbearing.models.equilibrium`) to a step below :data:`NEWTON_TOL_M`."""
        system = self.system(theta, omega)
        try:
            eq = equilibrium(system, r0, tol=NEWTON_TOL_M / system.clearance, residual_rtol=NEWTON_RESIDUAL_RTOL)
        finally:
            self.n_force_evaluations += system.n_force_evaluations
        return eq.q, eq.stiffness_q, eq.damping_q

    def solve(self, theta, speeds, coefficient_speeds=None) -> ModelState:
        """Equilibria at ``speeds`` (rev/s), continuation from the highest speed, warm-started.

        K, D of the state come from the model's linearisation at ``coefficient_speeds`` (default: all);
        elsewhere they are Newton's tangent ones (the secant costs 8 force solves per bearing).
        The last few states are kept: a fit starts where the previous one ended and a correction refresh
        solves where the fit stands, so the same parameters come back (the state is returned as it was).
        """
        coefficient_speeds = set(float(x) for x in (speeds if coefficient_speeds is None else coefficient_speeds))
        key = (tuple(sorted((k, float(v)) for k, v in theta.items())), tuple(sorted(set(float(x) for x in speeds))),
               tuple(sorted(coefficient_speeds)))
        if self.reuse and key in self._states:
            self._states.move_to_end(key)
            self.n_state_reuses += 1
            return self._states[key]
        state = self._solve(theta, speeds, coefficient_speeds)
        if self.reuse:
            self._states[key] = state
            while len(self._states) > 4:
                self._states.popitem(last=False)
        return state

    def _solve(self, theta, speeds, coefficient_speeds) -> ModelState:
        r_out, K_out, D_out, Kt_out = {}, {}, {}, {}
        prev = None
        a = np.array([theta["a_x"], theta["a_y"]])
        for s in sorted(set(float(x) for x in speeds), reverse=True):
            omega = 2 * math.pi * s
            guesses = [g for g in (self._predicted_equilibrium(theta, s), self._guess.get(s), prev, a) if g is not None]
            last = None
            for g in guesses:
                self._set_warm_start(theta, s)
                try:
                    r, K, D = self._newton(theta, omega, g)
                    break
                except (EquilibriumFailure, np.linalg.LinAlgError, BearingInputError) as exc:
                    last = exc
            else:
                raise EquilibriumFailure(f"no equilibrium at {s} rev/s for {theta}: {last}")
            self._guess[s] = r
            self._keep_warm_start(theta, s)
            prev = r
            Kt_out[s] = K
            if self.linearization == "secant" and s in coefficient_speeds:
                try:
                    K, D = self.secant_coefficients(theta, r, omega)
                except BearingInputError:  # within the step of the wall: keep the tangent ones
                    pass
            r_out[s], K_out[s], D_out[s] = r, K, D
        return ModelState(theta, r_out, K_out, D_out, Kt_out, set(coefficient_speeds) & set(r_out))

    # -- parameter sensitivities ------------------------------------------------------------------
    def predict_equilibria(self, state: ModelState | None, sensitivities=None, names=()):
        """Start the next solves' Newton at ``state``'s equilibria moved to first order by ``sensitivities``
        (:meth:`parameter_sensitivities` with respect to ``names``): at parameters that differ from
        ``state.theta`` only in ``names`` the start is ``r + dr (x - x0)``, an O(|x - x0|^2) guess instead of
        the last solve's O(|x - x_last|), so Newton needs about one iteration less (a fit's trial steps after
        its analytic Jacobian). ``state=None`` clears it. The start only changes where Newton begins; its
        tolerance decides the answer."""
        if state is None or sensitivities is None:
            self._prediction = None
            return
        self._prediction = (dict(state.theta), tuple(names), state.r, sensitivities)

    def _predicted_equilibrium(self, theta, speed):
        """The start of :meth:`predict_equilibria` at ``speed`` for ``theta``, or None where it does not apply."""
        prediction = self._prediction
        if prediction is None:
            return None
        theta0, names, r0, sens = prediction
        if speed not in r0 or theta.keys() != theta0.keys():
            return None
        for key, value in theta.items():
            if key not in names and value != theta0[key]:
                return None
        dx = np.array([float(theta[n]) - float(theta0[n]) for n in names])
        return r0[speed] + sens[speed][0] @ dx

    def perturbed_state(self, state: ModelState, theta) -> ModelState:
        """The state at the nearby parameters ``theta`` from ``state``'s equilibria, without a Newton solve
        of its own: at every speed one Newton step of the equilibrium at ``theta`` from ``state``'s r,
        with ``state``'s Jacobian (the implicit function theorem, first order:
        ``r' = r - (c + K_t)^-1 (c r - F(r; theta))``, one force solve per bearing), then K, D at r' by the
        model's linearisation (the secant's 8 force solves at ``state``'s coefficient speeds, the tangent
        elsewhere). For the fits' parameter Jacobian (:meth:`.fit.Problem.fit`): a column
        ``(prediction(perturbed_state) - prediction(state)) / h`` differs from a finite difference of full
        solves by O(h) (the r of a full solve and r' differ by O(h^2)), as the finite difference differs
        from the derivative; it needs no Newton iterations. Raises ``BearingInputError`` if a film closes.
        """
        r_out, K_out, D_out = {}, {}, {}
        for s in sorted(state.r, reverse=True):
            omega = 2 * math.pi * s
            r = state.r[s]
            self._set_warm_start(theta, s)
            F, _, _ = self.fluid(theta, r, omega, linearize=False)
            r_new = self._newton_step(r, F, state.K_tangent[s])
            if self.linearization == "secant" and s in state.coefficient_speeds:
                K, D = self.secant_coefficients(theta, r_new, omega)
            else:
                _, K, D = self.fluid(theta, r_new, omega)
            r_out[s], K_out[s], D_out[s] = r_new, K, D
        return ModelState(theta, r_out, K_out, D_out, None, state.coefficient_speeds)

    def _bearing_inputs(self, theta) -> list:
        """Per bearing, the JournalBearing keyword arguments ``theta``'s effects give it (as
        :func:`rotorbearing.models.build_bearings` builds them)."""
        base = dict(self.rig.bearing_kwargs(), n_circumferential=self.mesh[0], n_axial=self.mesh[1])
        effects = self.effect_parameters(theta)
        return [effect_registry.bearing_options(effects, base, z) for z in self.positions]

    def _input_derivatives(self, theta, names, steps) -> np.ndarray:
        """d(bearing input)/d(theta[name]) per bearing: (n_bearings, len(names), 5) over the inputs
        (tilt_x, tilt_y, viscosity, p_end_1, p_end_2), by a difference of the effects' bearing options over
        ``steps`` (exact: the options are linear in the parameters, e.g. viscosity = nominal x factor). The
        misalignment a_x, a_y is not a bearing input (it is handled as -d/dr). Raises ValueError (the caller
        then differences full solves) if a parameter moves any other option, moves none (it acts elsewhere),
        or belongs to an effect with an external force: the frozen-set sensitivities cover none of these."""
        keys = JournalBearing.DERIVATIVE_DIRECTIONS[4:]
        base = self._bearing_inputs(theta)
        out = np.zeros((len(base), len(names), len(keys)))
        owner = {p.model_name: e for e in effect_registry.REGISTRY.values() for p in e.nonlinear}
        for j, (name, h) in enumerate(zip(names, steps)):
            if name in ("a_x", "a_y"):
                continue
            if name in owner and owner[name].add_external_force is not None:
                raise ValueError(f"{name} also acts through an external force: no frozen-set sensitivity")
            moved = self._bearing_inputs({**theta, name: float(theta[name]) + float(h)})
            for k, (b0, b1) in enumerate(zip(base, moved)):
                other = [key for key in set(b0) | set(b1) if key not in keys and b0.get(key) != b1.get(key)]
                if other:
                    raise ValueError(f"{name} moves bearing option(s) {other}: no frozen-set sensitivity")
                out[k, j] = [(b1.get(key, 0.0) - b0.get(key, 0.0)) / float(h) for key in keys]
            if not np.any(out[:, j]):
                raise ValueError(f"{name} moves no bearing input here: no frozen-set sensitivity")
        return out

    def parameter_sensitivities(self, state: ModelState, theta, names, steps) -> dict:
        """Derivatives of ``state`` (this secant model's equilibria at ``theta``) with respect to the nonlinear
        parameters ``names``: per speed ``(dr (2, p), dK (2, 2, p), dD (2, 2, p))``, from the frozen-set linear
        algebra of the equilibrium's and the secant's force solves (:meth:`JournalBearing.force_derivatives`,
        one kernel call of 9 states per bearing and speed) instead of one full solve per parameter:

        * equilibrium ``c r = F(r; theta)``: ``dr/dtheta = (c + K_t)^-1 dF/dtheta`` (implicit function theorem,
          K_t = -dF/dr at r, the first state);
        * secant K, D (:meth:`secant_coefficients`): the same central differences of the 8 states' force
          derivatives, each state moved by dr as well.

        dK, dD are zero at speeds whose K, D are not the secant's (not in ``state.coefficient_speeds``: no
        observation uses them there). ``steps``: the parameters' finite-difference steps (for the effects'
        bearing options, :meth:`_input_derivatives`). Raises ValueError where these sensitivities do not apply
        (tangent model, an effect moving other bearing options), BearingInputError if a state's film closes."""
        if self.linearization != "secant":
            raise ValueError("parameter_sensitivities differentiates the secant K, D: this model's linearization "
                             f"is {self.linearization!r}")
        names = list(names)
        p = len(names)
        dinputs = self._input_derivatives(theta, names, steps)  # (n_bearings, p, 5)
        da = np.zeros((2, p))  # d a / d theta
        for j, name in enumerate(names):
            if name in ("a_x", "a_y"):
                da["xy".index(name[-1]), j] = 1.0
        # the kernel's directions: position and velocity (4), the tilt (6), the viscosity (7), the end pressures (9)
        moved = np.flatnonzero(np.any(dinputs != 0, axis=(0, 1)))
        directions = (4, 6, 6, 7, 9, 9)[1 + int(moved.max())] if moved.size else 4
        out = {}
        for s in sorted(state.r, reverse=True):
            out[s] = self._sensitivities_at(theta, s, state.r[s], s in state.coefficient_speeds, dinputs, da,
                                            directions)
        return out

    def _secant_states(self, r, omega):
        """The equilibrium r and the secant's 8 states (+r_x, -r_x, +v_x, -v_x, +r_y, -r_y, +v_y, -v_y) as
        (positions (9, 2), velocities (9, 2)), the order of :meth:`secant_coefficients`; and h_r, h_v."""
        h_r = self.secant_step * self.rig.radial_clearance_m
        h_v = h_r * max(abs(omega), 1.0)
        q, qd = [r], [np.zeros(2)]
        for j in range(2):
            e = np.zeros(2)
            e[j] = 1.0
            q += [r + e * h_r, r - e * h_r, r, r]
            qd += [np.zeros(2), np.zeros(2), e * h_v, -e * h_v]
        return np.array(q), np.array(qd), h_r, h_v

    def _sensitivities_at(self, theta, speed, r, secant, dinputs, da, directions):
        """(dr, dK, dD) of :meth:`parameter_sensitivities` at one speed: the pair's force derivatives at the
        equilibrium r (and, if ``secant``, at the secant's 8 states) with respect to the common shift q of the
        states and to the parameters at fixed q (``dinputs``: the bearing inputs' moves, ``da``: the
        misalignment's), then the implicit function theorem and the secant's differences."""
        omega = 2 * math.pi * speed
        q, qd, h_r, h_v = self._secant_states(r, omega)
        if not secant:
            q, qd = q[:1], qd[:1]
        p = da.shape[1]
        system = self.system(theta, omega)
        self._set_warm_start(theta, speed)
        dF_dq = np.zeros((len(q), 2, 2))  # d F_pair / d q (the states' common shift), per state
        dF_dth = np.zeros((len(q), 2, p))  # d F_pair / d theta at fixed q
        solved = {}
        for k, T in enumerate(system.rotor.bearing_ports):
            src = system.force_sources[k]
            if src == k:
                solved[k] = system.bearings[k].force_derivatives(q @ T.T, qd @ T.T, omega, system.a, directions,
                                                                 velocity=False)[1]
                self.n_force_evaluations += len(q)
                g = solved[k]
            else:
                g = _mirrored_derivatives(solved[src], system.bearings[src], system.bearings[k])
            dr_rows = g[:, 0:2, :]  # (n, 2 dirs, 2 comps): dF_k/dr_k
            dF_dq += np.einsum("ca,nic,ib->nab", T, dr_rows, T)
            # at fixed q: the bearing inputs' moves, and the misalignment's (e0 = r - a: -d/dr)
            dk = np.einsum("nic,pi->ncp", g[:, 4:9, :], dinputs[k]) - np.einsum("nic,ip->ncp", dr_rows, da)
            dF_dth += np.einsum("ca,ncp->nap", T, dk)
        K_t = -dF_dq[0]
        dr = np.linalg.solve(self.c * np.eye(2) + K_t, dF_dth[0])
        dK = np.zeros((2, 2, p))
        dD = np.zeros((2, 2, p))
        if secant:
            dF_total = dF_dth + np.einsum("nab,bp->nap", dF_dq, dr)  # (9, 2, p)
            for j in range(2):
                base = 1 + 4 * j
                dK[:, j, :] = -(dF_total[base] - dF_total[base + 1]) / (2 * h_r)
                dD[:, j, :] = -(dF_total[base + 2] - dF_total[base + 3]) / (2 * h_v)
        return dr, dK, dD

    def extrapolated_state(self, state: ModelState, sensitivities: dict, theta, x0, x) -> ModelState:
        """The state at ``theta`` to first order from ``state`` (at the parameters x0) and its
        :meth:`parameter_sensitivities`: ``r + dr (x - x0)``, ``K + dK (x - x0)``, ``D + dD (x - x0)`` per speed.
        No bearing solve: the fits' Jacobian columns (:meth:`.fit.Problem.fit` with ``JACOBIAN == "analytic"``)."""
        dx = np.asarray(x, float) - np.asarray(x0, float)
        r_out, K_out, D_out = {}, {}, {}
        for s, r in state.r.items():
            dr, dK, dD = sensitivities[s]
            r_out[s] = r + dr @ dx
            K_out[s] = state.K[s] + dK @ dx
            D_out[s] = state.D[s] + dD @ dx
        return ModelState(theta, r_out, K_out, D_out, None, state.coefficient_speeds)

    def transferred_state(self, state: ModelState) -> ModelState:
        """This model's state at ``state``'s parameters from another mesh's converged equilibria: at every
        speed one linearised solve at that mesh's r, then one Newton step of this model's equilibrium with
        this model's tangent, ``r' = r + (c + K)^-1 (F(r) - c r)`` (the meshes' equilibria differ by far less
        than the clearance, 0.01-0.06 um on a full film's onset, so the step is exact to first order in the
        meshes' force difference). K, D are this model's linearisation at ``state``'s r (tangent models
        only). One bearing solve per speed instead of a Newton's 3-5: the check meshes of
        :meth:`.fit.Problem.with_mesh_uncertainty`."""
        if self.linearization != "tangent":
            raise ValueError("transferred_state gives tangent K, D: this model's linearization is "
                             f"{self.linearization!r}")
        theta = state.theta
        r_out, K_out, D_out = {}, {}, {}
        for s in sorted(state.r, reverse=True):
            omega = 2 * math.pi * s
            r = state.r[s]
            F, K, D = self.fluid(theta, r, omega)
            r_out[s] = self._newton_step(r, F, K)
            K_out[s], D_out[s] = K, D
        return ModelState(theta, r_out, K_out, D_out, None, state.coefficient_speeds)

    def _newton_step(self, r, F, K):
        """One Newton step of the equilibrium ``c r = F(r)`` from ``r`` with the fluid stiffness ``K``:
        ``r + (c + K)^-1 (F - c r)``."""
        return r + np.linalg.solve(self.c * np.eye(2) + K, F - self.c * r)

    # -- linear orbit response -----------------------------------------------------------------
    def dynamic_stiffness(self, state: ModelState, speed, order=1):
        omega = 2 * math.pi * speed
        w = order * omega
        return (self.c - w**2 * self.m) * np.eye(2) + state.K[speed] + 1j * w * state.D[speed]

    def orbit_bases(self, state: ModelState, speed):
        """Real matrices B1 (4 x 2), B3 (4 x 4): harmonics (Re f, Im f, Re b, Im b) of the orbit per unit
        of (Re u, Im u) [kg m] and of (Re ff, Im ff, Re fb, Im fb) [N]."""
        omega = 2 * math.pi * speed
        Z1 = self.dynamic_stiffness(state, speed, 1)
        Z3 = self.dynamic_stiffness(state, speed, 3)
        B1 = np.column_stack([harmonic_basis(Z1, omega**2 * u * np.array([1, -1j])) for u in (1.0, 1j)])
        cols = [harmonic_basis(Z3, f * np.array([1, -1j])) for f in (1.0, 1j)]
        cols += [harmonic_basis(Z3, np.conj(f) * np.array([1, 1j])) for f in (1.0, 1j)]
        return B1, np.column_stack(cols)


def _mirrored_derivatives(dF, source, bearing):
    """:meth:`JournalBearing.force_derivatives` of ``bearing`` from those of ``source``, whose force it equals
    (:attr:`RotorBearingSystem.force_sources`): the same for the same bearing; for its mirror image in z (the
    bearing at -z_offset with the end pressures swapped, no tilt) the tilt acts as -tilt on the source and
    p_end_1 as the source's p_end_2."""
    if bearing.z_offset == source.z_offset and bearing.p_end == source.p_end:
        return dF
    out = dF.copy()
    out[:, 4:6] = -dF[:, 4:6]
    out[:, 7], out[:, 8] = dF[:, 8], dF[:, 7]
    return out


def harmonic_basis(Z, F_hat):
    """Forward/backward (Re f, Im f, Re b, Im b) of z = x + i y for r(t) = Re(r_hat e^{i w t}), Z r_hat = F_hat."""
    rh = np.linalg.solve(Z, F_hat)
    f = (rh[0] + 1j * rh[1]) / 2
    b = (np.conj(rh[0]) + 1j * np.conj(rh[1])) / 2
    return np.array([f.real, f.imag, b.real, b.imag])


def contract_parameters(effect: str, theta: dict, lin: dict, cov_theta: dict | None = None) -> dict:
    """The data contract's parameters of ``effect`` from the model parameters (the registry's conversion)."""
    if effect not in effect_registry.REGISTRY:
        raise KeyError(effect)
    return effect_registry.get(effect).from_model(theta, lin)
