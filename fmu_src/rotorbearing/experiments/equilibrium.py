"""Experiment 1 (paper, section 5): static equilibrium positions over speed, and the misalignment.

* :func:`equilibrium_curve` -- eq. (15) (model "A", LAVAL) or its elastic analogue (model "B") at each
  speed, by Newton continuation from the highest speed downwards (near the bearing centre Newton
  converges from the centred guess; each lower speed starts from the previous solution). Per speed:
  absolute position, position relative to the reference speed's (``rig.reference_speed_rps``, the zero
  of every measured position), and the mean coefficients of ONE bearing as the data contract defines
  them: K = (Kxx + Kyy)/2, k = (Kxy + Kyx)/2, D = (Dxx + Dyy)/2, d = (Dxy + Dyx)/2 (averaged over the two
  bearings, i.e. half of the pair's total; for the LAVAL rotor both bearings are identical).
* :func:`identify_misalignment` -- the paper's procedure: the parallel misalignment ``a`` for which
  the simulated relative equilibrium curve fits the measured one, by ``scipy.optimize.least_squares``
  with the analytic Jacobian ``d(r(Omega) - r(Omega_ref))/da`` from the implicit function theorem
  (``J_eq dq/da = sum_k T_k^T K_f,k``, since the force depends on ``r - a``), and a 95 % confidence
  interval from that Jacobian and the residual variance.

"Position" is the disk centre ``T_d q`` (for the LAVAL rotor the journal itself; for the elastic
rotor with journals symmetric about the disk it is the mean of the two journal centres).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.optimize
import scipy.stats

from ..datafolder import mean_coefficients
from ..models import EquilibriumError, EquilibriumResult, RotorBearingSystem, build_model, equilibrium, model_spec
from ..rig import TABLE_1, RigParameters

__all__ = ["EquilibriumCurve", "MisalignmentFit", "equilibrium_curve", "identify_misalignment", "mean_coefficients"]


@dataclass
class EquilibriumCurve:
    speeds_rps: np.ndarray  # (n,) in the order given
    positions: np.ndarray  # (n, 2) absolute disk/journal centre, m
    journal_positions: np.ndarray  # (n, n_bearings, 2) m
    reference_speed_rps: float
    reference_position: np.ndarray  # (2,) absolute position at the reference speed, m
    relative_positions: np.ndarray  # (n, 2) positions - reference_position, m (equilibrium.csv)
    K: np.ndarray  # (n,) N/m, mean direct stiffness of one bearing
    k: np.ndarray  # (n,) N/m, mean coupling stiffness
    D: np.ndarray  # (n,) N s/m, mean direct damping
    d: np.ndarray  # (n,) N s/m, mean coupling damping
    eccentricity_ratios: np.ndarray  # (n, n_bearings)
    misalignment_m: np.ndarray
    model: str
    equilibria: list = field(repr=False)  # EquilibriumResult per speed
    sensitivity: np.ndarray = field(repr=False)  # (n, 2, 2) d(relative position)/da

    def coefficients_table(self) -> np.ndarray:
        """Rows (speed_rps, K, k, D, d) as in coefficients.csv."""
        return np.column_stack([self.speeds_rps, self.K, self.k, self.D, self.d])

    def relative_table(self) -> np.ndarray:
        """Rows (speed_rps, x_m, y_m) as in equilibrium.csv."""
        return np.column_stack([self.speeds_rps, self.relative_positions])


def _system(rig, model, misalignment_m, speed_rps, tilt_rad, bearing_options) -> RotorBearingSystem:
    """The models' builder's system of ``model`` ("A" or "B") with the angular misalignment ``tilt_rad``."""
    tilt = np.asarray(tilt_rad, dtype=float).reshape(2)
    effects = ({"angular_misalignment": {"tilt_x_rad": float(tilt[0]), "tilt_y_rad": float(tilt[1])}}
               if np.any(tilt != 0) else {})
    return build_model(rig, model_spec(model)[0], misalignment_m, effects, speed_rps=speed_rps,
                       **bearing_options).system()


def _check_speeds(speeds_rps) -> np.ndarray:
    s = np.asarray(speeds_rps, dtype=float).reshape(-1)
    if s.size == 0 or not np.all(np.isfinite(s)) or np.any(s <= 0):
        raise ValueError(f"speeds_rps must be positive finite numbers, got {speeds_rps!r}")
    return s


def equilibrium_curve(rig: RigParameters = TABLE_1, misalignment_m=(0.0, 0.0), speeds_rps=(3.0, 100.0), model: str = "A",
                      *, reference_speed_rps: float | None = None, system: RotorBearingSystem | None = None,
                      guesses: dict | None = None, tilt_rad=(0.0, 0.0), **bearing_options) -> EquilibriumCurve:
    """Static equilibria at ``speeds_rps`` for misalignment ``a`` (model "A": eq. 15; "B": elastic rotor).

    ``guesses``: optional dict speed -> q used as Newton start (updated in place with the solutions;
    :func:`identify_misalignment` passes one to continue from the previous iterate's curve).
    ``system``: reuse a system (its misalignment is replaced by ``misalignment_m``, its speed changed).
    """
    speeds = _check_speeds(speeds_rps)
    ref = float(rig.reference_speed_rps if reference_speed_rps is None else reference_speed_rps)
    if system is None:
        system = _system(rig, model, misalignment_m, ref, tilt_rad, bearing_options)
    else:
        system.a = np.asarray(misalignment_m, dtype=float).reshape(2).copy()
    unique = sorted(set(speeds.tolist()) | {ref}, reverse=True)  # continuation from the top
    solved: dict[float, EquilibriumResult] = {}
    q_prev = None
    for s in unique:
        system.omega = 2 * math.pi * s
        guess = guesses.get(s) if guesses is not None else None
        if guess is None:
            guess = q_prev
        try:
            eq = equilibrium(system, guess)
        except EquilibriumError:
            if guess is None:
                raise
            try:  # the continuation guess may be poor (e.g. a big jump in a): restart from the centre
                eq = equilibrium(system, None)
            except EquilibriumError as exc:
                raise EquilibriumError(f"no equilibrium at {s} rev/s for a = {system.a.tolist()} m: {exc}") from exc
        solved[s] = eq
        q_prev = eq.q
        if guesses is not None:
            guesses[s] = eq.q
    rotor = system.rotor
    eqs = [solved[float(s)] for s in speeds]
    eq_ref = solved[ref]
    positions = np.array([e.disk_position for e in eqs])
    coeff = np.array([np.mean([mean_coefficients(K, D) for K, D in zip(e.stiffness, e.damping)], axis=0)
                      for e in eqs])
    S_ref = rotor.disk_port @ eq_ref.misalignment_sensitivity(system)
    sens = np.array([rotor.disk_port @ e.misalignment_sensitivity(system) - S_ref for e in eqs])
    return EquilibriumCurve(
        speeds_rps=speeds, positions=positions, journal_positions=np.array([e.journal_positions for e in eqs]),
        reference_speed_rps=ref, reference_position=eq_ref.disk_position.copy(),
        relative_positions=positions - eq_ref.disk_position, K=coeff[:, 0], k=coeff[:, 1], D=coeff[:, 2],
        d=coeff[:, 3], eccentricity_ratios=np.array([e.eccentricity_ratios for e in eqs]),
        misalignment_m=system.a.copy(), model=str(model).upper()[:1], equilibria=eqs, sensitivity=sens,
    )


@dataclass
class MisalignmentFit:
    """Result of :func:`identify_misalignment`."""

    a: np.ndarray  # (2,) identified misalignment, m
    ci95: np.ndarray  # (2,) half-widths of the 95 % confidence intervals (residual variance, t quantile), m
    covariance: np.ndarray  # (2, 2) s^2 (J^T J)^-1, m^2
    residual_rms: float  # rms of the position residuals, m
    sigma: float  # residual standard deviation s = sqrt(RSS / (n - 2)), m
    dof: int
    ci95_known_noise: np.ndarray | None  # (2,) 1.96 noise sqrt(diag (J^T J)^-1) if noise_position_m given
    success: bool
    message: str
    nfev: int
    curve: EquilibriumCurve  # simulated curve at the identified a
    residuals: np.ndarray  # (n, 2) simulated - measured relative positions, m

    def interval(self) -> np.ndarray:
        """(2, 2): rows (low, high) per component."""
        return np.column_stack([self.a - self.ci95, self.a + self.ci95])


def identify_misalignment(rig: RigParameters = TABLE_1, speeds_rps=None, measured_relative_positions=None,
                          noise_position_m: float | None = None, *, model: str = "A", a0=None,
                          reference_speed_rps: float | None = None, tilt_rad=(0.0, 0.0), **bearing_options) -> MisalignmentFit:
    """Least-squares misalignment ``a = (a_x, a_y)`` from measured relative equilibrium positions.

    ``measured_relative_positions``: (n, 2), position at each speed minus the position at the
    reference speed (``rig.reference_speed_rps``, the highest speed in the paper). The simulated
    curve is made relative in the same way. ``noise_position_m`` (one sigma per coordinate; default
    ``rig.noise_position_m``) adds the known-noise interval ``ci95_known_noise``; the main interval
    ``ci95`` uses the residual variance and Student's t with n - 2 degrees of freedom.
    ``a0``: start (default: from the lowest speed's relative position, since r -> 0 as Omega -> 0
    so that rel -> -a; scaled by 1.5 and kept inside the clearance).
    """
    speeds = _check_speeds(speeds_rps)
    meas = np.asarray(measured_relative_positions, dtype=float)
    if meas.shape != (speeds.size, 2) or not np.all(np.isfinite(meas)):
        raise ValueError(f"measured_relative_positions must be finite with shape ({speeds.size}, 2), got {meas.shape}")
    n_res = meas.size
    if n_res < 3:
        raise ValueError("need at least two speeds (three position values) to identify two parameters")
    noise = rig.noise_position_m if noise_position_m is None else noise_position_m
    c = rig.radial_clearance_m
    if a0 is None:
        a0 = -1.5 * meas[np.argmin(speeds)]
        norm = float(np.hypot(*a0))
        if norm > 0.8 * c:
            a0 = a0 * (0.8 * c / norm)
    a0 = np.asarray(a0, dtype=float).reshape(2)
    ref = float(rig.reference_speed_rps if reference_speed_rps is None else reference_speed_rps)
    system = _system(rig, model, a0, ref, tilt_rad, bearing_options)
    guesses: dict = {}
    cache: dict = {}

    def curve(a):
        key = tuple(np.asarray(a, float))
        if key not in cache:
            cache.clear()
            cache[key] = equilibrium_curve(rig, a, speeds, model, reference_speed_rps=ref, system=system,
                                           guesses=guesses)
        return cache[key]

    def fun(a):
        return (curve(a).relative_positions - meas).ravel() / c

    def jac(a):
        return curve(a).sensitivity.reshape(-1, 2) / c

    bound = 0.999 * c
    sol = scipy.optimize.least_squares(fun, a0, jac=jac, bounds=([-bound, -bound], [bound, bound]), method="trf",
                                       x_scale=np.array([c, c]), xtol=1e-14, ftol=1e-14, gtol=1e-14, max_nfev=200)
    a = sol.x
    fit_curve = equilibrium_curve(rig, a, speeds, model, reference_speed_rps=ref, system=system, guesses=guesses)
    resid = fit_curve.relative_positions - meas
    J = fit_curve.sensitivity.reshape(-1, 2)
    JtJ_inv = np.linalg.inv(J.T @ J)
    dof = n_res - 2
    rss = float(np.sum(resid**2))
    s = math.sqrt(rss / dof)
    cov = s**2 * JtJ_inv
    tq = float(scipy.stats.t.ppf(0.975, dof))
    ci = tq * np.sqrt(np.diag(cov))
    ci_noise = None
    if noise:
        ci_noise = float(scipy.stats.norm.ppf(0.975)) * float(noise) * np.sqrt(np.diag(JtJ_inv))
    return MisalignmentFit(a=a, ci95=ci, covariance=cov, residual_rms=math.sqrt(rss / n_res), sigma=s, dof=dof,
                           ci95_known_noise=ci_noise, success=bool(sol.success), message=str(sol.message),
                           nfev=int(sol.nfev), curve=fit_curve, residuals=resid)
