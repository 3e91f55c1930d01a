"""Fitting: predictions of every observation, frozen corrections, ``scipy.optimize.least_squares`` over the few
nonlinear parameters (its Jacobian from the base state's frozen-set parameter sensitivities, see
:meth:`.effects.DiagnosisModel.parameter_sensitivities` and :data:`JACOBIAN`), weighted linear least squares for
the linear ones.

Discretisation. The fits run on a coarse Reynolds mesh (default 16 x 3) plus a frozen correction
``prediction(fine mesh) - prediction(coarse mesh)`` computed at the current parameters on a fine mesh
(default 64 x 12). The correction is refreshed at the calibrated baseline and after every accepted
effect, and the model is refitted, so the final predictions carry the fine mesh's accuracy; the
remaining mesh error is inside the model-form floor (:data:`.gap.MODEL_FLOOR`). The mesh study that
chose these meshes (convergence is not monotonic: the cavitation boundary jumps between node lines)
is in ``docs/diagnosis.md`` ("Meshes of the fits"). Where even the fine mesh is not converged (near the
centre, e.g. a groove pressure that fills the film at high speed, or a film just short of full, where a
small cavitated zone falls between the fine mesh's nodes) the largest ``|FINE_MESH - check mesh|`` over a
coarser and a finer check mesh (:data:`CHECK_MESHES`) becomes the observation's model sigma
(:meth:`Problem.with_mesh_uncertainty`).
The coarse model's K, D are secant (central force differences, :class:`.effects.DiagnosisModel`): its
frozen-set tangent jumps when a node changes set, and a fit on a discontinuous objective stalls. A
candidate changes the coarse mesh's error (a tilt changes D), so every candidate gets its own
correction at its own fit before it is compared.

Orbit. Linearised response at the orbit speed (exact in the linear force terms) plus a frozen nonlinear
correction: the steady orbit of the nonlinear Laval model (A1, coarse mesh, eq. 14) at the current
parameters, harmonics minus the linearised harmonics of the same mesh. The steady orbit is solved directly
as a periodic orbit (trigonometric collocation, :func:`rotorbearing.models.periodic_orbit`); a time-domain
run (Radau through the start transient) is the fallback and the earlier path (:data:`ORBIT_METHOD`).
"""
from __future__ import annotations

import copy
import dataclasses
import math
import os
from dataclasses import dataclass

import numpy as np
import scipy.optimize

from .. import effects as effect_registry
from ..bearing import BearingInputError
from ..datafolder import mean_coefficients
from ..harmonics import orbit_harmonics
from ..models import EquilibriumError, RotorBearingSystem, equilibrium, periodic_orbit, simulate_orbit, unbalance_force
from ..rotors import LavalRotor
from .covariance import correlation, identified, linear_covariance, parameter_covariance
from .effects import NONLINEAR, DiagnosisModel, EquilibriumFailure

__all__ = ["Problem", "FitResult", "Corrections", "DEFAULT_MESH", "FINE_MESH", "CHECK_MESHES"]

DEFAULT_MESH = (16, 3)
FINE_MESH = (64, 12)
#: check meshes on both sides of FINE_MESH, half and twice its elements (48 x 8 = 384, 64 x 12 = 768,
#: 96 x 16 = 1536; the element ratios of the two directions swapped): the largest
#: |prediction(FINE_MESH) - prediction(check mesh)| is carried as the model's discretisation uncertainty
#: per observation (see :meth:`Problem.with_mesh_uncertainty`). The finer one is needed where the fine mesh
#: misses a small cavitated zone (a film just short of full: its K is 0 exactly, the coarser mesh's too)
CHECK_MESHES = ((48, 8), (96, 16))
_COEF_INDEX = {"K": 0, "k": 1, "D": 2, "d": 3}
#: decay of the start transient before the nonlinear orbit correction's run records (relative to its
#: start amplitude, the linearised eigenvalues' estimate): what is left is a small fraction of an orbit
#: harmonic far below the orbit noise, and the run is shorter by every revolution it does not integrate
#: (measured in docs/performance.md, "Diagnosis")
ORBIT_TRANSIENT_DECAY = 1e-3
#: how the nonlinear orbit correction solves the steady orbit: "collocation" (the periodic orbit directly,
#: :func:`rotorbearing.models.periodic_orbit`) or "time-domain" (Radau through the start transient, the
#: earlier path; also the fallback). ``ROTORBEARING_ORBIT_METHOD`` chooses it, for side-by-side benchmarks.
ORBIT_METHOD = os.environ.get("ROTORBEARING_ORBIT_METHOD", "collocation").strip().lower()
#: ``ROTORBEARING_DIAGNOSIS_SENSITIVITIES=1``: the fits' parameter Jacobian from the base state's equilibria (one
#: Newton step per column and speed, :meth:`.effects.DiagnosisModel.perturbed_state`) instead of a full solve per
#: column. Off by default: on the test suite's large groove pressure (0.6 bar, five speeds) the baseline's
#: misalignment fit near the bearing centre, where the objective is rough on the scale of the step (both
#: one-sided Jacobians differ from a central one by ~100 %), ends elsewhere with it (chi2 24888 against 20345)
#: and the case is lost (docs/performance.md, "Diagnosis", 2026-12-18)
JACOBIAN_FROM_SENSITIVITIES = os.environ.get("ROTORBEARING_DIAGNOSIS_SENSITIVITIES", "0").strip().lower() in (
    "1", "true", "yes", "on")
#: how the fits' Jacobian is made (``ROTORBEARING_JACOBIAN``): "analytic" (the default since 2026-12-25: the base
#: state's frozen-set parameter sensitivities, :meth:`.effects.DiagnosisModel.parameter_sensitivities`, one
#: kernel call of 9 states per bearing and speed for all columns, then each column from the state extrapolated
#: to first order; no solve per column) or "difference" (the earlier path: one-sided differences of full solves,
#: or of :meth:`.effects.DiagnosisModel.perturbed_state` with :data:`JACOBIAN_FROM_SENSITIVITIES`). Where the
#: sensitivities do not apply (a tangent model, an effect moving other bearing options, a film closing within
#: the secant's step) the Jacobian falls back to "difference" (docs/performance.md, "Diagnosis", 2026-12-25
#: (analytic Jacobian))
JACOBIAN = os.environ.get("ROTORBEARING_JACOBIAN", "analytic").strip().lower()
JACOBIANS = ("difference", "analytic")
#: whether the trial steps after an analytic Jacobian start their Newton at the equilibria moved to first order
#: (:meth:`.effects.DiagnosisModel.predict_equilibria`; ``ROTORBEARING_PREDICTED_STARTS=0``: at the last solve's)
PREDICTED_STARTS = os.environ.get("ROTORBEARING_PREDICTED_STARTS", "1").strip().lower() not in ("0", "false", "no", "off")
#: the analytic Jacobian's column step, relative to the parameters' finite-difference steps: its columns
#: difference an exactly linear state (no Newton tolerance in them), so the step can be small
ANALYTIC_COLUMN_STEP = 1e-3
if JACOBIAN not in JACOBIANS:
    raise ValueError(f"ROTORBEARING_JACOBIAN must be one of {JACOBIANS}, got {JACOBIAN!r}")
#: collocation points per revolution of the periodic orbit (the recorded revolution of the time-domain run
#: has as many samples)
ORBIT_SAMPLES = 64
#: how the fine mesh linearises (``ROTORBEARING_FINE_LINEARIZATION``): "tangent" (the default, the
#: data's own definition: the frozen-set derivatives, which jump when the cavitation boundary crosses a node
#: line) or "secant" (central force differences over +-``ROTORBEARING_FINE_SECANT_STEP`` of the clearance,
#: default :data:`.effects.SECANT_STEP`: continuous in the parameters). An option for measurements of the
#: fine objective's smoothness (docs/performance.md, "Diagnosis", 2026-12-25 (smooth fine model)). The check
#: meshes stay tangent: their difference from the fine mesh's tangent is the data's discretisation scatter
FINE_LINEARIZATION = os.environ.get("ROTORBEARING_FINE_LINEARIZATION", "tangent").strip().lower()
FINE_SECANT_STEP = float(os.environ.get("ROTORBEARING_FINE_SECANT_STEP", "0") or 0) or None


@dataclass(frozen=True)
class Corrections:
    """The frozen corrections of the coarse model, a value (its arrays are read-only): ``corr`` is added to
    every prediction (fine-mesh minus coarse-mesh equilibria and coefficients; the nonlinear part of the
    orbit harmonics), ``dB1`` and ``dB3`` to the 1X and 3X orbit bases (fine minus coarse mesh).
    :meth:`Problem.corrections_at` computes new ones; :meth:`Problem.fit` takes them as an argument.

    First order (optional, :meth:`Problem.first_order_corrections`): ``slopes`` (n_obs x len(slope_names)), the
    derivatives of the fine-minus-corrected-coarse prediction with respect to the nonlinear parameters
    ``slope_names`` at ``slope_at`` (their values where the corrections were computed), the linear parameters
    held at their values there. Then the correction at ``theta`` is ``corr + slopes (x - slope_at)``
    (:meth:`at`): the corrected model matches the fine model's value *and* slope at ``slope_at`` (Alexandrov,
    Dennis, Lewis & Torczon 1998, first-order consistency). Without slopes (the default) it is ``corr``."""

    corr: np.ndarray
    dB1: np.ndarray
    dB3: np.ndarray
    slopes: np.ndarray | None = None
    slope_names: tuple = ()
    slope_at: tuple = ()

    def __post_init__(self):
        for name in ("corr", "dB1", "dB3") + (("slopes",) if self.slopes is not None else ()):
            a = np.array(getattr(self, name), float)
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        object.__setattr__(self, "slope_names", tuple(self.slope_names))
        object.__setattr__(self, "slope_at", tuple(float(v) for v in self.slope_at))
        if self.slopes is not None and self.slopes.shape != (self.corr.shape[0], len(self.slope_names)):
            raise ValueError(f"slopes of shape {self.slopes.shape}, expected {(self.corr.shape[0], len(self.slope_names))}")
        if len(self.slope_at) != len(self.slope_names):
            raise ValueError("slope_at and slope_names differ in length")

    @classmethod
    def zero(cls, n_obs: int) -> "Corrections":
        """No correction (the coarse model as it is)."""
        return cls(np.zeros(n_obs), np.zeros((4, 2)), np.zeros((4, 4)))

    def at(self, theta) -> np.ndarray:
        """The additive correction at the nonlinear parameters ``theta``: ``corr`` itself without slopes (the
        zeroth-order corrections, bit for bit), else ``corr + slopes (x - slope_at)`` (a parameter missing from
        ``theta`` is taken at ``slope_at``)."""
        if self.slopes is None:
            return self.corr
        dx = np.array([float(theta.get(n, x0)) - x0 for n, x0 in zip(self.slope_names, self.slope_at)])
        return self.corr + self.slopes @ dx

    def zeroth(self) -> "Corrections":
        """These corrections without their slopes (value only)."""
        return self if self.slopes is None else Corrections(self.corr, self.dB1, self.dB3)


@dataclass
class Evaluation:
    pred: np.ndarray
    z: np.ndarray
    lin: dict
    chi2: float
    state: object = None


@dataclass
class FitResult:
    effects: tuple
    names: list
    theta: dict
    lin: dict
    chi2: float
    z: np.ndarray
    pred: np.ndarray
    cov: np.ndarray | None
    lin_cov: np.ndarray | None
    lin_names: list
    n_params: int
    n_obs: int
    nfev: int
    iterations: int
    mask: np.ndarray | None = None
    corrections: Corrections | None = None  # the corrections it was fitted with
    #: scipy.optimize.least_squares' termination: ``status`` > 0 converged (``success``), 0 the evaluation
    #: budget ran out (brief fits stop there on purpose), -1 improper input
    success: bool = True
    message: str = ""
    status: int = 1

    def stderr(self):
        """Standard errors of the nonlinear parameters: nan without a covariance, inf where the data do not
        identify a parameter (:mod:`.covariance`)."""
        if self.cov is None:
            return {n: float("nan") for n in self.names}
        return {n: float(math.sqrt(max(self.cov[i, i], 0))) for i, n in enumerate(self.names)}

    def identified(self):
        """``{name: bool}``: which nonlinear parameters the data identify (a finite variance); all True without
        a covariance (nothing says otherwise)."""
        if self.cov is None:
            return {n: True for n in self.names}
        return dict(zip(self.names, (bool(b) for b in identified(self.cov))))

    def correlation(self):
        """The nonlinear parameters' correlation matrix (:func:`.covariance.correlation`: NaN in the row and
        column of an unidentified parameter); None without a covariance."""
        return None if self.cov is None else correlation(self.cov)

    def bic(self):
        return self.chi2 + self.n_params * math.log(max(self.n_obs, 2))

    def aic(self):
        return self.chi2 + 2 * self.n_params


def nl_spec(effects):
    spec = list(NONLINEAR["baseline"])
    for e in effects:
        spec += list(NONLINEAR.get(e, ()))
    return spec


def lin_names(effects, has_orbit):
    if not has_orbit:
        return []
    names = ["u_re", "u_im"]
    for e in effects:
        names += list(effect_registry.get(e).linear_names)
    return names


class Problem:
    """Observations + diagnosis model + frozen corrections.

    The corrections and the observations' sigmas are values: :meth:`with_corrections` and
    :meth:`with_mesh_uncertainty` return a new problem that shares the models (and their counters, the
    evaluation count and the correction log) and differs in that value only; nothing changes a problem
    under its caller.
    """

    def __init__(self, obs, rig, mesh=DEFAULT_MESH, fine_mesh=FINE_MESH, nonlinear_orbit=True, linearization="secant",
                 check_mesh=CHECK_MESHES, fine_linearization=None):
        self.obs = obs
        self.rig = rig
        self.model = DiagnosisModel(rig, mesh, linearization=linearization)
        # the fine mesh gives the data's definition of K, D (tangent): the correction restores it
        self.fine = _fine_model(rig, fine_mesh, fine_linearization or FINE_LINEARIZATION) if fine_mesh and tuple(fine_mesh) != tuple(mesh) else None
        self.checks = tuple(DiagnosisModel(rig, m) for m in _meshes(check_mesh)
                            if self.fine is not None and m not in (tuple(mesh), tuple(fine_mesh)))
        self.mesh_uncertainty = np.zeros(obs.n)
        # shared by every problem derived from this one: the evaluation counter, the fine mesh's anchor
        self._shared = {"nfev": 0}
        self.nonlinear_orbit = nonlinear_orbit
        self.corrections = Corrections.zero(obs.n)
        self.correction_log = []

    # ------------------------------------------------------------------ values
    @property
    def corr(self):
        return self.corrections.corr

    @property
    def dB1(self):
        return self.corrections.dB1

    @property
    def dB3(self):
        return self.corrections.dB3

    @property
    def nfev(self):
        """Model evaluations of this problem and every problem derived from it."""
        return self._shared["nfev"]

    @nfev.setter
    def nfev(self, value):
        self._shared["nfev"] = value

    def with_corrections(self, corrections: Corrections) -> "Problem":
        """This problem with other frozen corrections (models, observations and counters shared)."""
        if corrections is self.corrections:
            return self
        if not isinstance(corrections, Corrections):
            raise TypeError(f"corrections must be a Corrections value, got {type(corrections).__name__}")
        if corrections.corr.shape != (self.obs.n,):
            raise ValueError(f"corrections for {corrections.corr.shape[0]} observations, the problem has {self.obs.n}")
        other = copy.copy(self)
        other.corrections = corrections
        return other

    def with_observations(self, obs) -> "Problem":
        """This problem with other observations of the same data (e.g. other sigmas)."""
        if obs.n != self.obs.n:
            raise ValueError(f"observations: {obs.n} given, the problem has {self.obs.n}")
        other = copy.copy(self)
        other.obs = obs
        return other

    # ------------------------------------------------------------------ predictions
    def _predict_state(self, model, state, mask):
        """Non-orbit predictions (eq, coef) of the masked observations; orbit bases."""
        obs = self.obs
        pred = np.full(obs.n, np.nan)
        ref = obs.reference_speed
        coefficients = {}  # per speed: the four mean coefficients, computed once
        for i in np.flatnonzero(mask):
            k = obs.kind[i]
            if k == "eq":
                s, name = obs.component[i]
                pred[i] = (state.r[s] - state.r[ref])[0 if name == "x" else 1]
            elif k == "coef":
                s, name = obs.component[i]
                if s not in coefficients:
                    coefficients[s] = mean_coefficients(0.5 * state.K[s], 0.5 * state.D[s])
                pred[i] = coefficients[s][_COEF_INDEX[name]]
        B1 = B3 = None
        if obs.has_orbit() and any(obs.kind[i] == "orbit" for i in np.flatnonzero(mask)):
            B1, B3 = model.orbit_bases(state, obs.orbit_speed)
        return pred, B1, B3

    def _orbit_rows(self):
        """Index of every orbit observation into the 4-vector (Re f, Im f, Re b, Im b) and its order."""
        rows = {}
        for i, c in enumerate(self.obs.component):
            if self.obs.kind[i] == "orbit":
                _, n, fb, part = c
                rows[i] = (n, (0 if fb == "f" else 2) + (0 if part == "re" else 1))
        return rows

    def evaluate(self, theta, effects, mask=None, lin_fixed=None, solve_lin=True) -> Evaluation:
        obs = self.obs
        mask = np.ones(obs.n, bool) if mask is None else mask
        state = self.model.solve(theta, obs.speeds_needed(mask), obs.coefficient_speeds_needed(mask))
        self.nfev += 1
        return self._evaluation(state, theta, effects, mask, lin_fixed, solve_lin)

    def _evaluation(self, state, theta, effects, mask, lin_fixed=None, solve_lin=True) -> Evaluation:
        """Predictions, residuals and chi^2 of the masked observations from a model state at ``theta`` (the
        linear parameters solved in it unless ``solve_lin`` is False and ``lin_fixed`` given; ``theta`` enters
        only through first-order corrections, :meth:`Corrections.at`)."""
        obs = self.obs
        corr = self.corrections.at(theta)
        pred, B1, B3 = self._predict_state(self.model, state, mask)
        pred = pred + corr
        lnames = lin_names(effects, obs.has_orbit())
        lin = dict(lin_fixed or {})
        if B1 is not None:
            B1 = B1 + self.dB1
            B3 = B3 + self.dB3
            rows = self._orbit_rows()
            idx = [i for i in rows if mask[i]]
            A = np.zeros((len(idx), len(lnames)))
            for r_, i in enumerate(idx):
                n, j = rows[i]
                if n == 1:
                    A[r_, :2] = B1[j]
                elif n == 3 and len(lnames) > 2:
                    A[r_, 2:6] = B3[j]
            w = 1.0 / obs.sigma[idx]
            y = (obs.values[idx] - corr[idx]) * w
            Aw = A * w[:, None]
            if solve_lin or not lin_fixed:
                p, *_ = np.linalg.lstsq(Aw, y, rcond=None)
                lin = dict(zip(lnames, p))
                lin["_cov"] = linear_covariance(Aw)
            else:
                p = np.array([float(lin_fixed.get(n, 0.0)) for n in lnames])
            pa = np.zeros(len(lnames))
            pa[:] = p
            pred[idx] = corr[idx] + A @ pa
        z = np.zeros(obs.n)
        z[mask] = (obs.values[mask] - pred[mask]) / obs.sigma[mask]
        return Evaluation(pred=pred, z=z, lin=lin, chi2=float(np.sum(z[mask] ** 2)), state=state)

    # ------------------------------------------------------------------ corrections
    def corrections_at(self, theta, lin, effects) -> Corrections:
        """The fine-mesh and nonlinear-orbit corrections at (theta, lin) of ``effects``, a new value."""
        obs = self.obs
        full = np.ones(obs.n, bool)
        corr = np.zeros(obs.n)
        dB1 = np.zeros((4, 2))
        dB3 = np.zeros((4, 4))
        state_c = self.model.solve(theta, obs.speeds_needed(full), obs.coefficient_speeds_needed(full))
        pc, B1c, B3c = self._predict_state(self.model, state_c, full)
        if self.fine is not None:
            self._predict_fine_guesses(state_c)
            state_f = self.fine.solve(theta, obs.speeds_needed(full))
            self._shared["fine_anchor"] = (dict(state_c.r), dict(state_f.r))
            pf, B1f, B3f = self._predict_state(self.fine, state_f, full)
            nonorb = np.array([k != "orbit" for k in obs.kind])
            corr[nonorb] = pf[nonorb] - pc[nonorb]
            if B1c is not None:
                dB1, dB3 = B1f - B1c, B3f - B3c
        if B1c is not None and self.nonlinear_orbit:
            u = complex(lin.get("u_re", 0.0), lin.get("u_im", 0.0))
            ff = complex(lin.get("ff_re", 0.0), lin.get("ff_im", 0.0))
            fb = complex(lin.get("fb_re", 0.0), lin.get("fb_im", 0.0))
            try:
                h_nl = self._nonlinear_harmonics(theta, u, ff, fb)
            except Exception as exc:  # noqa: BLE001 - a failed run leaves the linear orbit, said in the report
                self.correction_log.append(f"nonlinear orbit correction skipped: {exc}")
                h_nl = None
            if h_nl is not None:
                lin_h = {1: B1c @ np.array([u.real, u.imag]), 2: np.zeros(4),
                         3: B3c @ np.array([ff.real, ff.imag, fb.real, fb.imag])}
                for i, (n, j) in self._orbit_rows().items():
                    corr[i] = h_nl[n][j] - lin_h[n][j]
        self.correction_log.append(f"corrections refreshed at {_fmt_theta(theta)} ({'+'.join(effects) or 'baseline'})")
        return Corrections(corr, dB1, dB3)

    def first_order_corrections(self, theta, lin, effects, base: Corrections | None = None) -> Corrections:
        """The corrections at (theta, lin) of ``effects`` with their slopes (first order, :class:`Corrections`):
        ``base`` (the zeroth-order ones computed at ``theta``, :meth:`corrections_at` if None) plus, per nonlinear
        parameter of :func:`nl_spec` (the misalignment and ``effects``' nonlinear parameters), one more
        :meth:`corrections_at` one finite-difference step away (the fit's own steps, one-sided as the fit's
        Jacobian: the other side at a bound or without equilibrium). The corrections there minus ``base``'s,
        divided by the step, are ``J_F - J_C``: the fine and the coarse model's solves at the same step (each
        :meth:`corrections_at` solves both). Linear parameters (unbalance, 3X forces) are held at ``lin``:
        a column is the change of ``corr`` plus the change of ``dB1``, ``dB3`` times the unbalance and the 3X
        forces at ``lin``, so that the corrected prediction's slope in the nonlinear parameters at (theta, lin)
        is the fine model's; in the linear parameters it stays zeroth order (``dB1``, ``dB3`` frozen). A column
        with no solution on either side is zero (that direction stays zeroth order). Cost: ``len(nl_spec)``
        fine corrections (e.g. 2 for the baseline, 4 with a tilt). The fine mesh's anchor
        (:meth:`_predict_fine_guesses`) is put back to ``base``'s point afterwards."""
        effects = tuple(effects)
        if base is None:
            base = self.corrections_at(theta, lin, effects)
        anchor = self._shared.get("fine_anchor")
        n_log = len(self.correction_log)
        spec = nl_spec(effects)
        names, steps, lo, hi = self._parameter_space(spec)
        full = {**{s_[0]: s_[1] for s_ in spec}, **theta}
        x = np.array([float(full[n]) for n in names])
        G = np.zeros((self.obs.n, len(names)))
        for j, name in enumerate(names):
            column = None
            for sign in ((1.0, -1.0) if x[j] + steps[j] <= hi[j] else (-1.0,)):
                h = sign * steps[j]
                try:
                    c = self.corrections_at({**full, name: float(x[j] + h)}, lin, effects)
                except (EquilibriumFailure, EquilibriumError, BearingInputError, np.linalg.LinAlgError,
                        FloatingPointError):
                    continue
                column = self._correction_change(c, base, lin) / h
                break
            if column is not None:
                G[:, j] = column
        if anchor is not None:
            self._shared["fine_anchor"] = anchor
        del self.correction_log[n_log:]
        self.correction_log.append(f"first-order slopes of the corrections at {_fmt_theta(theta)} "
                                   f"({'+'.join(effects) or 'baseline'}; {len(names)} fine corrections)")
        return Corrections(base.corr, base.dB1, base.dB3, slopes=G, slope_names=tuple(names), slope_at=tuple(x))

    def _correction_change(self, new: Corrections, old: Corrections, lin) -> np.ndarray:
        """The change of the additive correction from ``old`` to ``new`` with the linear parameters held at
        ``lin``: ``corr``'s change, plus on the orbit rows the change of the 1X and 3X bases' corrections times
        the unbalance and the 3X forces at ``lin`` (a column of :meth:`first_order_corrections` times its step)."""
        u = np.array([lin.get("u_re", 0.0), lin.get("u_im", 0.0)], float)
        f3 = np.array([lin.get(k, 0.0) for k in ("ff_re", "ff_im", "fb_re", "fb_im")], float)
        d = new.corr - old.corr
        for i, (n, k) in self._orbit_rows().items():
            if n == 1:
                d[i] += (new.dB1[k] - old.dB1[k]) @ u
            elif n == 3:
                d[i] += (new.dB3[k] - old.dB3[k]) @ f3
        return d

    def updated_slopes(self, previous: Corrections, current: Corrections, theta, lin) -> Corrections:
        """``current`` (zeroth-order corrections at ``theta``) with slopes from ``previous``'s by one Broyden
        update (Broyden 1965, the "good" update), instead of :meth:`first_order_corrections`' fine correction per
        parameter: ``G' = G + (y - G s) s^T / (s^T s)`` in the parameters scaled by their finite-difference steps,
        with ``s`` the step from ``previous.slope_at`` to ``theta`` and ``y`` the change of the corrections (with
        the orbit bases' change times the unbalance and 3X forces at ``lin``, as a column of
        :meth:`first_order_corrections`). ``G'`` reproduces the corrections' change along ``s`` exactly and leaves
        ``G`` as it was across ``s``. Without a step (``s = 0``) the slopes are carried over."""
        if previous.slopes is None:
            raise ValueError("updated_slopes needs corrections with slopes (first_order_corrections)")
        names = previous.slope_names
        step_of = {row[0]: row[2] for rows in NONLINEAR.values() for row in rows}
        steps = np.array([step_of[n] for n in names], float)
        full = dict(zip(names, previous.slope_at)) | {n: float(v) for n, v in theta.items() if n in names}
        x = np.array([full[n] for n in names], float)
        s_scaled = (x - np.array(previous.slope_at)) / steps
        G_scaled = previous.slopes * steps
        y = self._correction_change(current, previous, lin)
        ss = float(s_scaled @ s_scaled)
        if ss > 0.0:
            G_scaled = G_scaled + np.outer(y - G_scaled @ s_scaled, s_scaled) / ss
        self.correction_log.append(f"Broyden update of the corrections' slopes at {_fmt_theta(theta)}")
        return Corrections(current.corr, current.dB1, current.dB3, slopes=G_scaled / steps, slope_names=names,
                           slope_at=tuple(x))

    def _predict_fine_guesses(self, state_c):
        """Start the fine mesh's Newton at every speed from its equilibrium at the last correction moved by as
        much as the coarse mesh's equilibrium moved since (the meshes' difference changes slowly with the
        parameters): one Newton step fewer than from the last fine equilibrium itself. Changes where Newton
        starts, not where it ends (:data:`.effects.NEWTON_TOL_M`)."""
        anchor = self._shared.get("fine_anchor")
        if anchor is None or not self.fine.reuse:
            return
        coarse_r, fine_r = anchor
        self.fine.set_guesses(dict(r={repr(s): (fine_r[s] + state_c.r[s] - coarse_r[s]).tolist()
                                      for s in state_c.r if s in coarse_r and s in fine_r}))

    def fine_anchor(self):
        """Plain data of the last correction's (coarse, fine) equilibria per speed, for :meth:`set_fine_anchor`."""
        anchor = self._shared.get("fine_anchor")
        if anchor is None:
            return None
        return [{repr(s): [float(x) for x in r] for s, r in part.items()} for part in anchor]

    def set_fine_anchor(self, data):
        """The anchor of :meth:`_predict_fine_guesses` from :meth:`fine_anchor` (e.g. of the problem a search
        task was made from)."""
        if data:
            self._shared["fine_anchor"] = tuple({float(s): np.asarray(r, float) for s, r in part.items()}
                                                for part in data)

    def with_mesh_uncertainty(self, theta) -> tuple["Problem", bool]:
        """Carry the fine mesh's discretisation error as a stated model uncertainty.

        Where the cavitated zone is small, K, k, D, d depend on where its boundary falls between node lines,
        and meshes that are all "converged" elsewhere disagree by ~10 % of K (near the centre: 64x12 vs 48x8
        vs 96x16 vs 128x16 at 100 rev/s with 0.4 bar). Just short of a full film the fine mesh can miss the
        zone altogether: its K is then 0 exactly (a full film's stiffness has no trace), and so is a coarser
        mesh's, while finer meshes resolve the zone (0.6 bar at 15 rev/s: 48x8 / 64x12 / 80x12 / 96x16 /
        128x16 / 192x24 give K = 0 / 0 / 1.1 / 1.9 / 2.2 / 1.7 kN/m). So the error is bounded from both sides:
        at the accepted model's parameters, the largest |prediction(fine) - prediction(check mesh)| over the
        check meshes (:data:`CHECK_MESHES`, one coarser and one finer) per equilibrium and coefficient
        observation becomes its model-form sigma where it exceeds the floor (sigma_model = max(floor, current,
        |difference|): never lowered, so candidates of one round are compared with the same sigmas). The check
        meshes are evaluated at the fine mesh's equilibria (:meth:`.effects.DiagnosisModel.transferred_state`:
        one bearing solve per speed). Returns (the problem with those sigmas, True if any sigma grew); this
        problem's observations are left as they are.
        """
        if not self.checks:
            return self, False
        obs = self.obs
        full = np.ones(obs.n, bool)
        state_f = self.fine.solve(theta, obs.speeds_needed(full))  # the corrections' state when theta is theirs
        pf, *_ = self._predict_state(self.fine, state_f, full)
        diff = np.zeros(obs.n)
        for check in self.checks:
            pk, *_ = self._predict_state(check, check.transferred_state(state_f), full)
            diff = np.maximum(diff, np.where(np.isfinite(pf) & np.isfinite(pk), np.abs(pf - pk), 0.0))
        grown = diff > obs.sigma_model
        other = self.with_observations(dataclasses.replace(obs, sigma_model=np.maximum(obs.sigma_model, diff)))
        other.mesh_uncertainty = np.maximum(self.mesh_uncertainty, diff)
        meshes = ", ".join(str(c.mesh) for c in self.checks)
        self.correction_log.append(f"mesh uncertainty max |{self.fine.mesh} - ({meshes})| at {_fmt_theta(theta)}: "
                                   f"{int(grown.sum())} observations above their floor")
        return other, bool(grown.any())

    def _nonlinear_harmonics(self, theta, u, ff, fb):
        """Harmonics 1-3 (Re f, Im f, Re b, Im b) of the nonlinear model's (A1, coarse mesh) steady orbit at the
        orbit speed under the unbalance ``u`` and the 3X forces ``ff``, ``fb``: the periodic orbit by
        trigonometric collocation (:func:`rotorbearing.models.periodic_orbit`, :data:`ORBIT_SAMPLES` per
        revolution); if its Newton fails, a time-domain run (Radau) through its start transient. Its bearing
        solves are counted in :attr:`bearing_solves`."""
        rig = self.rig
        speed = self.obs.orbit_speed
        omega = 2 * math.pi * speed
        pair, _ = self.model.bearings(theta)
        bearings = [b.copy() for b in pair]
        system = RotorBearingSystem(LavalRotor(rig), bearings, (theta["a_x"], theta["a_y"]), omega)

        def extra(t):
            f = u * omega**2 * np.exp(1j * omega * t) + ff * np.exp(3j * omega * t) + fb * np.exp(-3j * omega * t)
            return np.array([f.real, f.imag])

        rig0 = rig.replace(unbalance_kg_m=0.0)
        orbit = None
        try:
            if ORBIT_METHOD == "collocation":
                try:
                    orbit = periodic_orbit(system, equilibrium(system), unbalance_force(rig0, omega, extra),
                                           samples_per_revolution=ORBIT_SAMPLES)
                except (EquilibriumFailure, np.linalg.LinAlgError, BearingInputError) as exc:
                    self.correction_log.append(f"periodic orbit failed ({exc}); time-domain run instead")
            if orbit is None:
                orbit = simulate_orbit("A1", rig0, speed_rps=speed, n_revolutions_record=1,
                                       samples_per_revolution=64, extra_force=extra, system=system,
                                       transient_decay=ORBIT_TRANSIENT_DECAY)
        finally:
            self._shared["orbit_solves"] = self._shared.get("orbit_solves", 0) + system.n_force_evaluations
        times, disk = orbit.times, orbit.disk
        h = orbit_harmonics(times, disk, omega, (1, 2, 3))
        return {n: np.array([h[n][0].real, h[n][0].imag, h[n][1].real, h[n][1].imag]) for n in (1, 2, 3)}

    @property
    def bearing_solves(self) -> int:
        """Bearing solves of this problem and every problem derived from it: the coarse, fine and check
        meshes' models and the nonlinear orbit correction's runs."""
        return (self.model.n_force_evaluations + (self.fine.n_force_evaluations if self.fine is not None else 0)
                + sum(check.n_force_evaluations for check in self.checks)
                + self._shared.get("orbit_solves", 0))

    # ------------------------------------------------------------------ fitting
    def fit(self, effects, theta0, mask=None, max_iter=10, lin0=None, tol=1e-3, covariance=True,
            corrections: Corrections | None = None, jacobian_updates="full", min_gain=None, box=None,
            fixed=()) -> FitResult:
        """Weighted least squares of ``effects`` from ``theta0``: the nonlinear parameters by
        ``scipy.optimize.least_squares`` (trust-region reflective within the parameters' bounds, ``x_scale``
        their finite-difference steps, the Jacobian :func:`finite_difference_jacobian`), the linear ones
        solved exactly in every evaluation. At most ``max_iter`` accepted steps (rejected trial steps, e.g.
        into a closed film, cost one evaluation and are not counted, as the hand-written LM this replaced did
        not count them); ``success`` and ``message`` are least_squares' termination (a fit that ran out of its
        budget is not a success). The covariance
        ``(J^T J)^-1`` uses the Jacobian at the solution that least_squares computed last
        (:func:`.covariance.parameter_covariance`: an infinite variance for a parameter the data do not
        identify, never the pseudo-inverse's zero); ``covariance=False`` leaves it None. ``corrections``: the frozen corrections to fit with (None:
        this problem's); the result records them.

        ``jacobian_updates``: ``"full"`` (a finite-difference Jacobian at every accepted step) or
        ``"broyden"`` (one at the start, then rank-one updates from each accepted step,
        :func:`broyden_update`; for the brief fits of the search, which need a few descent steps, not the
        Jacobian at the optimum; the covariance's Jacobian is always a full one).

        ``min_gain`` (chi^2 units, a fit without a covariance only): the fit also ends after an accepted step
        that lowered chi^2 by less than this, at that step's point (least_squares' ``ftol`` is relative: it goes
        on while a step gains 1e-4 of chi^2).

        ``box``: ``{name: (low, high)}`` of nonlinear parameters, tighter bounds for this fit (a trust region,
        :func:`.search.corrected_fit`); the start is clipped into them.

        ``fixed``: nonlinear parameters of ``effects`` held at their ``theta0`` values (a profile: e.g. an
        effect's parameter at neutral, everything else fitted); they are not counted in ``n_params``."""
        if jacobian_updates not in JACOBIAN_UPDATES:
            raise ValueError(f"jacobian_updates must be one of {JACOBIAN_UPDATES}, got {jacobian_updates!r}")
        if corrections is not None and corrections is not self.corrections:
            return self.with_corrections(corrections).fit(effects, theta0, mask=mask, max_iter=max_iter, lin0=lin0,
                                                          tol=tol, covariance=covariance,
                                                          jacobian_updates=jacobian_updates, min_gain=min_gain,
                                                          box=box, fixed=fixed)
        effects = tuple(effects)
        spec = nl_spec(effects)
        fixed = tuple(fixed)
        if fixed:
            unknown = [n for n in fixed if n not in {s_[0] for s_ in spec} or n not in theta0]
            if unknown:
                raise ValueError(f"fixed parameters {unknown} are not nonlinear parameters of {effects} given in "
                                 f"theta0 (parameters: {[s_[0] for s_ in spec]})")
            spec = [s_ for s_ in spec if s_[0] not in fixed]
        names, steps, lo, hi = self._parameter_space(spec)
        for j, name in enumerate(names):
            if box and name in box:
                lo[j], hi[j] = max(lo[j], box[name][0]), min(hi[j], box[name][1])
        theta = dict(theta0)
        for s in spec:
            if s[0] not in theta:
                theta[s[0]] = s[1]
        x = np.clip(np.array([theta[n] for n in names], float), lo, hi)
        mask_ = np.ones(self.obs.n, bool) if mask is None else mask

        def th(xv):
            d = dict(theta)
            d.update(zip(names, map(float, xv)))
            return d

        def ev(xv):
            try:
                return self.evaluate(th(xv), effects, mask_, lin0)
            except (EquilibriumFailure, np.linalg.LinAlgError) as exc:
                return exc

        cur = ev(x)
        if isinstance(cur, Exception):
            raise EquilibriumFailure(f"the start of the fit has no equilibrium: {cur}")
        nfev0 = self.nfev
        last = {"x": x.copy(), "ev": cur}  # the latest evaluation: the Jacobian's base point

        def residuals(xv):
            if np.array_equal(last["x"], xv):
                return last["ev"].z[mask_]
            e = ev(xv)
            if isinstance(e, Exception):  # no equilibrium there: least_squares shrinks its trust region
                return np.full(int(mask_.sum()), np.inf)
            last["x"], last["ev"] = np.array(xv, float), e
            return e.z[mask_]

        jacobians = {"n": 0, "x": None, "z": None, "J": None, "updated": False}  # the last Jacobian, its point

        def column(xv, base):
            """The evaluation at the Jacobian's column point ``xv`` from the base evaluation's state
            (:meth:`.effects.DiagnosisModel.perturbed_state`); a full solve where that is not possible."""
            if not JACOBIAN_FROM_SENSITIVITIES or base.state is None:
                return ev(xv)
            try:
                state = self.model.perturbed_state(base.state, th(xv))
            except (BearingInputError, EquilibriumFailure, np.linalg.LinAlgError):
                return ev(xv)
            self.nfev += 1
            try:
                return self._evaluation(state, th(xv), effects, mask_, lin0)
            except np.linalg.LinAlgError:
                return ev(xv)

        def jacobian_at(xv, base):
            """The Jacobian at ``xv`` (``base``: the evaluation there): columns from the base state's parameter
            sensitivities with :data:`JACOBIAN` "analytic" where they apply, else :func:`column`'s."""
            if JACOBIAN == "analytic" and base.state is not None:
                J = self._analytic_jacobian(base, effects, names, steps, th, xv, lo, hi, mask_, lin0)
                if J is not None:
                    return J
            return finite_difference_jacobian(self, lambda xp: column(xp, base), xv, base, steps, lo, hi, mask_)

        def jacobian(xv):
            if jacobians["n"] >= max_iter and not covariance:  # max_iter steps accepted, nobody needs J here
                raise _BudgetSpent(None)
            if min_gain is not None and not covariance and jacobians["n"] >= 1:  # xv: an accepted step's point
                z_now = last["ev"].z[mask_] if np.array_equal(last["x"], xv) else None
                if z_now is not None and float(jacobians["z"] @ jacobians["z"] - z_now @ z_now) < min_gain:
                    raise _BudgetSpent(None, f"a step gained less than {min_gain} of chi^2")
            jacobians["n"] += 1
            base = last["ev"] if np.array_equal(last["x"], xv) else ev(xv)
            xv = np.asarray(xv, float)
            z = base.z[mask_]
            updated = jacobian_updates == "broyden" and jacobians["J"] is not None and jacobians["n"] <= max_iter
            if updated:
                J = broyden_update(jacobians["J"], xv - jacobians["x"], z - jacobians["z"], steps)
            else:  # the first one, and the covariance's
                J = jacobian_at(xv, base)
            jacobians.update(x=xv.copy(), z=z.copy(), J=J, updated=updated)
            if jacobians["n"] > max_iter:  # max_iter steps accepted: this is the covariance's Jacobian
                raise _BudgetSpent(J)
            return J

        # a step of a fine-mesh correction cycle or a start's brief fit needs a few iterations, not the
        # optimum: the budget is max_iter accepted trust-region steps (least_squares computes the Jacobian
        # at the start and after each accepted step, so the last one is the covariance's; rejected trial
        # steps cost one evaluation each and are not counted, max_nfev only bounds them). ftol: chi^2
        # units, the decisions work on differences of ~10 (BIC) and ~9 (held-out), so a relative decrease
        # below tol / 10 changes no verdict.
        x_start = x
        self.model.predict_equilibria(None)  # no Newton start from another fit's Jacobian
        while True:
            try:
                res = scipy.optimize.least_squares(residuals, x_start, jac=jacobian, bounds=(lo, hi), method="trf",
                                                   x_scale=steps, max_nfev=20 * (max_iter + 1), ftol=0.1 * tol,
                                                   xtol=1e-8, gtol=1e-10)
                x_end, status, msg, J_end = res.x, int(res.status), res.message, res.jac
            except _BudgetSpent as spent:  # max_iter steps accepted: stop at the last accepted point
                x_end, status, J_end = last["x"].copy(), 0, spent.args[0]
                msg = spent.args[1] if len(spent.args) > 1 else f"{max_iter} accepted steps (the budget)"
                break
            if not jacobians["updated"]:
                break
            # converged on a rank-one update: a termination test is trusted only on a finite-difference
            # Jacobian, so go on from there with one (the same point: no accepted step, the budget unchanged)
            jacobians.update(J=None, n=jacobians["n"] - 1)
            x_start = x_end
        self.model.predict_equilibria(None)
        x = np.clip(x_end, lo, hi)
        if not np.array_equal(last["x"], x_end):
            last["ev"] = ev(x_end)
            last["x"] = np.array(x_end, float)
        cur = last["ev"]
        it = min(jacobians["n"], max_iter)
        cov = None
        if covariance:
            if jacobians["updated"]:  # least_squares converged on a rank-one update: no covariance from that
                J_end = None
            if J_end is None:
                J_end = jacobian_at(x_end, cur)
            cov = parameter_covariance(J_end)  # inf variance where the data do not see a parameter
        lnames = [n for n in lin_names(effects, self.obs.has_orbit())]
        lin = {k: v for k, v in cur.lin.items() if k != "_cov"}
        n_params = len(names) + len(lnames)
        return FitResult(effects=effects, names=names, theta=th(x), lin=lin, chi2=cur.chi2, z=cur.z, pred=cur.pred,
                         cov=cov, lin_cov=cur.lin.get("_cov"), lin_names=lnames, n_params=n_params,
                         n_obs=int(mask_.sum()), nfev=self.nfev - nfev0, iterations=it, mask=mask,
                         corrections=self.corrections,
                         success=status > 0, message=msg, status=status)

    def _analytic_jacobian(self, base, effects, names, steps, th, x, lo, hi, mask, lin0=None):
        """d z / d x at ``x`` from the base evaluation's state and its frozen-set parameter sensitivities
        (:meth:`.effects.DiagnosisModel.parameter_sensitivities`): each column a difference of the predictions
        of the state extrapolated to first order (:meth:`.effects.DiagnosisModel.extrapolated_state`, no
        bearing solve) over :data:`ANALYTIC_COLUMN_STEP` of the parameter's step, so that it is the derivative
        of the prediction to round-off (the prediction is nonlinear in the state: the orbit's dynamic
        stiffness is inverted). None where the sensitivities do not apply or a column is exactly zero (then the
        caller differences full solves)."""
        try:
            sens = self.model.parameter_sensitivities(base.state, th(x), names, steps)
        except (ValueError, BearingInputError, RuntimeError, np.linalg.LinAlgError):
            return None
        if PREDICTED_STARTS:
            self.model.predict_equilibria(base.state, sens, names)  # the trial steps' Newton starts
        x0 = np.array(x, float)

        def extrapolated(xp):
            state = self.model.extrapolated_state(base.state, sens, th(xp), x0, xp)
            return self._evaluation(state, th(xp), effects, mask, lin0)
        try:
            J = self._jacobian(extrapolated, x0, base, ANALYTIC_COLUMN_STEP * np.asarray(steps, float), lo, hi, mask)
        except np.linalg.LinAlgError:
            return None
        if not np.all(np.any(J != 0, axis=0)):
            # a parameter the state does not see to first order here (a full film's end pressure, a tilt at
            # exactly zero): its exact derivative is 0, which leaves least_squares no step and (J^T J)^-1 no
            # variance; a difference over the fit's step sees what the parameter does across that step
            return None
        return J

    def parameter_jacobian(self, effects, theta, mask=None, sensitivities=True, analytic=False):
        """d z / d x of ``effects``' nonlinear parameters at ``theta`` (their :func:`nl_spec` order, x as in
        :meth:`fit`), the linear parameters solved at every point: columns from the base state's equilibria
        (:meth:`.effects.DiagnosisModel.perturbed_state`) or, with ``sensitivities=False``, from full solves;
        with ``analytic``, from the base state's frozen-set parameter sensitivities
        (:meth:`.effects.DiagnosisModel.parameter_sensitivities`, :data:`JACOBIAN` "analytic"). Returns
        (J, names)."""
        spec = nl_spec(tuple(effects))
        names, steps, lo, hi = self._parameter_space(spec)
        mask = np.ones(self.obs.n, bool) if mask is None else mask
        full = {**{s_[0]: s_[1] for s_ in spec}, **theta}
        x = np.array([full[n] for n in names], float)

        def th(xv):
            return {**full, **dict(zip(names, map(float, xv)))}

        base = self.evaluate(th(x), effects, mask)

        if analytic:
            J = self._analytic_jacobian(base, effects, names, steps, th, x, lo, hi, mask)
            if J is None:
                raise ValueError(f"no frozen-set sensitivities for {effects} at {theta}")
            return J, names

        def column(xv):
            if not sensitivities:
                return self.evaluate(th(xv), effects, mask)
            return self._evaluation(self.model.perturbed_state(base.state, th(xv)), th(xv), effects, mask)

        return self._jacobian(column, x, base, steps, lo, hi, mask), names

    def _parameter_space(self, spec):
        """(names, finite-difference steps, lower and upper bounds) of the nonlinear parameters of ``spec``
        (:func:`nl_spec`); the misalignment is bounded to 0.995 of the radial clearance."""
        names = [s[0] for s in spec]
        steps = np.array([s[2] for s in spec])
        lo = np.array([-np.inf if s[3] is None else s[3] for s in spec])
        hi = np.array([np.inf if s[4] is None else s[4] for s in spec])
        if names[:2] == ["a_x", "a_y"]:
            c = self.rig.radial_clearance_m
            lo[:2], hi[:2] = -0.995 * c, 0.995 * c
        return names, steps, lo, hi

    def _jacobian(self, ev, x, cur, steps, lo, hi, mask):
        """d z / d x by one-sided differences of ``steps`` (the other side at a bound or without equilibrium)."""
        J = np.zeros((int(mask.sum()), len(x)))
        for j in range(len(x)):
            h = steps[j]
            xp = x.copy()
            xp[j] = x[j] + h
            if xp[j] > hi[j]:
                xp[j] = x[j] - h
            e = ev(xp)
            if isinstance(e, Exception):
                xp[j] = x[j] - h
                e = ev(xp)
                if isinstance(e, Exception):
                    continue
            J[:, j] = (e.z[mask] - cur.z[mask]) / (xp[j] - x[j])
        # z = (y - pred)/sigma, so dz/dx = -dpred/dx / sigma: J is d z / d x -- what LM on sum z^2 needs
        return J


class _BudgetSpent(Exception):
    """Raised from the Jacobian callback to stop least_squares after the fit's budget of accepted steps."""


#: how a fit's Jacobian follows its accepted steps (:meth:`Problem.fit`)
JACOBIAN_UPDATES = ("full", "broyden")


def broyden_update(J, dx, dz, scale):
    """Broyden's rank-one update of the Jacobian ``J`` (d z / d x) after the step ``dx`` changed the residuals
    by ``dz``: the least change of ``J`` (Frobenius norm, in the variables scaled by ``scale``, the fit's
    ``x_scale``) that satisfies the secant condition ``J_new dx = dz``; ``J_new v = J v`` for every ``v``
    orthogonal to ``dx`` in the scaled metric. Returns ``J`` itself for a zero step."""
    s = np.asarray(dx, float) / scale
    ss = float(s @ s)
    if ss == 0.0 or not np.isfinite(ss):
        return J
    return J + np.outer(np.asarray(dz, float) - J @ dx, s / scale) / ss


def finite_difference_jacobian(problem, ev, x, cur, steps, lo, hi, mask):
    """The fit's Jacobian d z / d x at ``x`` (``cur``: the evaluation there): the one call site of the
    problem's finite-difference Jacobian, so that its implementation can change behind it."""
    return problem._jacobian(ev, x, cur, steps, lo, hi, mask)


def _fine_model(rig, mesh, linearization) -> DiagnosisModel:
    """The fine mesh's model, linearised as ``linearization`` says ("tangent" or "secant", the latter over
    :data:`FINE_SECANT_STEP` if set)."""
    if linearization == "tangent":
        return DiagnosisModel(rig, mesh)
    kwargs = {"secant_step": FINE_SECANT_STEP} if FINE_SECANT_STEP else {}
    return DiagnosisModel(rig, mesh, linearization=linearization, **kwargs)


def _meshes(check_mesh) -> tuple:
    """The check meshes of :class:`Problem`'s ``check_mesh``: None, one (n_circumferential, n_axial) or a
    sequence of them."""
    if not check_mesh:
        return ()
    if len(check_mesh) == 2 and all(isinstance(v, (int, np.integer)) for v in check_mesh):
        return ((int(check_mesh[0]), int(check_mesh[1])),)
    return tuple((int(m[0]), int(m[1])) for m in check_mesh)


def _fmt_theta(theta):
    units = {p.model_name: p.unit for e in effect_registry.REGISTRY.values() for p in e.nonlinear}
    parts = []
    for k, v in theta.items():
        if k.startswith("a_"):
            parts.append(f"{k}={v * 1e6:.2f}um")
        elif units.get(k) == "rad":
            parts.append(f"{k}={v * 1e3:.3f}mrad")
        elif units.get(k) == "Pa":
            parts.append(f"{k}={v / 1e5:.3f}bar")
        else:
            parts.append(f"{k}={v:.4g}")
    return ", ".join(parts)
