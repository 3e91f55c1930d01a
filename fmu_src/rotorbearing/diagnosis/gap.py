"""Observations of a measurement folder, their uncertainties, and the gap map.

Every measured number becomes one observation with a one-sigma uncertainty

    sigma^2 = sigma_noise^2 + sigma_model^2

* sigma_noise: rig.json ``noise_position_m`` (positions; for an orbit harmonic fitted to N samples of
  one block: noise / sqrt(N) per real component) and ``noise_coefficient_rel`` (times the direct
  coefficient: K for K and k, D for D and d; here the measured one, which the diagnosis replaces by the
  calibrated model's prediction, :func:`with_coefficient_noise_at`). Missing keys are estimated (positions:
  from the orbit's residual after a 1X..7X fit; coefficients: from the baseline fit's residuals) and the
  report says so.
* sigma_model: the diagnosis model's stated model-form uncertainty floor (:data:`MODEL_FLOOR`): data from
  other simulators (finer meshes, other solvers, time-domain orbits) differ from it by this much without
  any unmodelled effect, so such a difference must not be called an effect.

Gap map: standardised residuals z = (measured - model) / sigma, grouped by observable and speed range
(:data:`SPEED_RANGES`); per cell chi^2 = sum z^2 with n degrees of freedom (parameters fitted to the
data only lower it, so the test is conservative), p-values Holm-corrected over all cells at
family-wise alpha (0.01). A cell's "sigma" is the one-sided Gaussian equivalent of its p-value.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
import scipy.stats

from ..datafolder import DataFolderError
from ..harmonics import orbit_harmonics

__all__ = ["MODEL_FLOOR", "DIRECT_OF", "SPEED_RANGES", "ORBIT_OBSERVABLES", "Observations", "build_observations", "gap_map",
           "GapMap", "holm_step_down", "direct_coefficient_index", "with_coefficient_noise_at"]

#: model-form uncertainty floors (one sigma), added in quadrature to the noise
MODEL_FLOOR = {
    "position_m": 0.2e-6,  # absolute, plus ...
    "position_rel": 0.01,  # ... 1 % of the measured relative displacement
    "coefficient_rel": 0.015,  # of hypot(direct, cross) (K, k for K and k; D, d for D and d): 64x12 vs finer ~1.3 %
    "orbit_1x_rel": 0.01,  # of |1X| per real component of the 1X harmonics (linearised + correction vs time-domain)
    "orbit_nx_rel": 0.005,  # of |1X| per real component of 2X, 3X (frozen nonlinear correction)
}
#: speed ranges (rev/s) of the gap map: [lo, hi), the last one closed
SPEED_RANGES = ((0.0, 20.0), (20.0, 50.0), (50.0, math.inf))
ORBIT_OBSERVABLES = ("1X fwd", "1X bwd", "2X fwd", "2X bwd", "3X fwd", "3X bwd")
_ORBIT_ORDER = (1, 2, 3)


def range_label(lo, hi, speeds):
    s = [x for x in speeds if lo <= x < hi or (hi == math.inf and x >= lo)]
    if not s:
        return None
    a = lo if lo > 0 else min(s)
    b = hi if hi != math.inf else max(s)
    return f"{a:g}-{b:g} rev/s"


@dataclass
class Observations:
    values: np.ndarray  # (n,)
    sigma_noise: np.ndarray
    sigma_model: np.ndarray
    observable: list  # "x", "y", "K", "k", "D", "d", "1X fwd", ...
    speed: np.ndarray
    cell: list  # (observable, range label)
    fold: np.ndarray  # 0 / 1 for the held-out check
    kind: list  # "eq" | "coef" | "orbit"
    component: list  # for orbit: (block, order, "f"/"b", "re"/"im"); for eq/coef: (speed, column)
    eq_speeds: np.ndarray | None
    coef_speeds: np.ndarray | None
    orbit_speed: float | None
    orbit_blocks: list  # [(t, xy)] per block
    reference_speed: float
    notes: list = field(default_factory=list)
    estimated: dict = field(default_factory=dict)

    @property
    def n(self):
        return self.values.size

    @property
    def sigma(self):
        return np.sqrt(self.sigma_noise**2 + self.sigma_model**2)

    def _speeds_of(self, mask, kinds) -> set:
        """Speeds of the masked observations of ``kinds`` (an orbit harmonic's speed is the orbit's)."""
        sel = np.ones(self.n, bool) if mask is None else mask
        return {float(self.speed[i]) for i in np.flatnonzero(sel) if self.kind[i] in kinds}

    def speeds_needed(self, mask=None):
        """Speeds at which the masked observations need an equilibrium (relative positions: also the reference)."""
        s = self._speeds_of(mask, ("eq", "coef", "orbit"))
        if self._speeds_of(mask, ("eq",)):
            s.add(float(self.reference_speed))
        return sorted(s)

    def coefficient_speeds_needed(self, mask=None):
        """Speeds at which the masked observations need K, D (coefficients, and the orbit's speed)."""
        return sorted(self._speeds_of(mask, ("coef", "orbit")))

    def has_orbit(self):
        return self.orbit_speed is not None


def _estimate_orbit_noise(t, xy, omega):
    h = orbit_harmonics(t, xy, omega, orders=tuple(range(1, 8)))
    z = xy[:, 0] + 1j * xy[:, 1] - h["mean"]
    for n in range(1, 8):
        f, b = h[n]
        z = z - f * np.exp(1j * n * omega * t) - b * np.exp(-1j * n * omega * t)
    dof = max(2 * t.size - 30, 1)
    return float(math.sqrt(np.sum(np.abs(z) ** 2) / dof))


def build_observations(folder) -> Observations:
    rig = folder.rig
    notes = []
    estimated = {}
    vals, sn, sm, obsname, speed, cell, fold, kind, comp = [], [], [], [], [], [], [], [], []
    eq_speeds = coef_speeds = None
    orbit_speed = None
    blocks = []
    # orbit blocks first (they may give the position noise)
    if folder.orbit is not None:
        t = np.asarray(folder.orbit["t_s"], float)
        xy = np.column_stack([folder.orbit["x_m"], folder.orbit["y_m"]])
        orbit_speed = float(rig.orbit_speed_rps)
        omega = 2 * math.pi * orbit_speed
        nrev = folder.orbit_revolutions or 1
        spr = t.size // nrev
        if nrev >= 2:
            k = (nrev // 2) * spr
            blocks = [(t[:k], xy[:k]), (t[k:], xy[k:])]
        else:
            blocks = [(t, xy)]
            notes.append("orbit.csv spans one revolution: the orbit is not split for the held-out check")
    noise_pos = rig.noise_position_m
    if not noise_pos:
        if blocks:
            t, xy = folder.orbit["t_s"], np.column_stack([folder.orbit["x_m"], folder.orbit["y_m"]])
            noise_pos = _estimate_orbit_noise(np.asarray(t, float), xy, 2 * math.pi * orbit_speed)
            noise_pos = max(noise_pos, 1e-9)
            estimated["noise_position_m"] = noise_pos
            notes.append(f"rig.json has no noise_position_m: estimated {noise_pos:.3g} m from the orbit's residual "
                         "after a 1X..7X fit")
        else:
            noise_pos = 1e-6
            estimated["noise_position_m"] = noise_pos
            notes.append("rig.json has no noise_position_m and there is no orbit: assumed 1e-6 m; the "
                         "equilibrium part of the gap map is then only indicative")
    noise_rel = rig.noise_coefficient_rel
    if noise_rel is None:
        noise_rel = 0.03
        estimated["noise_coefficient_rel"] = None  # filled in by the baseline fit
        notes.append("rig.json has no noise_coefficient_rel: estimated from the baseline fit's residuals")

    def label(s):
        for lo, hi in SPEED_RANGES:
            if lo <= s < hi or (hi == math.inf and s >= lo):
                return range_label(lo, hi, all_speeds)
        return "other"

    all_speeds = []
    if folder.equilibrium is not None:
        all_speeds += list(folder.equilibrium["speed_rps"])
    if folder.coefficients is not None:
        all_speeds += list(folder.coefficients["speed_rps"])
    if folder.equilibrium is not None:
        eq = folder.equilibrium
        eq_speeds = np.asarray(eq["speed_rps"], float)
        for i, s in enumerate(eq_speeds):
            for col, name in (("x_m", "x"), ("y_m", "y")):
                v = float(eq[col][i])
                vals.append(v)
                sn.append(noise_pos)
                sm.append(MODEL_FLOOR["position_m"] + MODEL_FLOOR["position_rel"] * abs(v))
                obsname.append(name); speed.append(s); cell.append((name, label(s))); fold.append(i % 2)
                kind.append("eq"); comp.append((float(s), name))
    else:
        notes.append("equilibrium.csv missing: the misalignment rests on the coefficients and the orbit only")
    if folder.coefficients is not None:
        co = folder.coefficients
        coef_speeds = np.asarray(co["speed_rps"], float)
        for i, s in enumerate(coef_speeds):
            for col, name, direct, cross in (("K_N_per_m", "K", "K_N_per_m", "k_N_per_m"),
                                             ("k_N_per_m", "k", "K_N_per_m", "k_N_per_m"),
                                             ("D_Ns_per_m", "D", "D_Ns_per_m", "d_Ns_per_m"),
                                             ("d_Ns_per_m", "d", "D_Ns_per_m", "d_Ns_per_m")):
                ref = abs(float(co[direct][i]))
                vals.append(float(co[col][i]))
                sn.append(noise_rel * ref)
                # the floor refers to the coefficient pair's size (the direct one can pass through zero)
                sm.append(MODEL_FLOOR["coefficient_rel"] * math.hypot(ref, float(co[cross][i])))
                obsname.append(name); speed.append(s); cell.append((name, label(s))); fold.append(i % 2)
                kind.append("coef"); comp.append((float(s), name))
    if blocks:
        omega = 2 * math.pi * orbit_speed
        h_all = orbit_harmonics(np.asarray(folder.orbit["t_s"], float),
                                np.column_stack([folder.orbit["x_m"], folder.orbit["y_m"]]), omega, _ORBIT_ORDER)
        amp1 = abs(h_all[1][0]) + abs(h_all[1][1])
        olabel = f"orbit {orbit_speed:g} rev/s"
        for bi, (t, xy) in enumerate(blocks):
            h = orbit_harmonics(t, xy, omega, _ORBIT_ORDER)
            s_h = noise_pos / math.sqrt(t.size)
            for n in _ORBIT_ORDER:
                for fb, val in (("f", h[n][0]), ("b", h[n][1])):
                    oname = f"{n}X {'fwd' if fb == 'f' else 'bwd'}"
                    for part, v in (("re", val.real), ("im", val.imag)):
                        vals.append(float(v))
                        sn.append(s_h)
                        sm.append((MODEL_FLOOR["orbit_1x_rel"] if n == 1 else MODEL_FLOOR["orbit_nx_rel"]) * amp1)
                        obsname.append(oname); speed.append(orbit_speed); cell.append((oname, olabel))
                        fold.append(bi % 2); kind.append("orbit"); comp.append((bi, n, fb, part))
    else:
        notes.append("orbit.csv missing: no orbit harmonics; unbalance and third_harmonic_excitation not testable")
    if not vals:
        raise DataFolderError(f"{folder.path}: the folder holds no measurements (no equilibrium.csv, coefficients.csv or orbit.csv)")
    return Observations(values=np.array(vals), sigma_noise=np.array(sn), sigma_model=np.array(sm),
                        observable=obsname, speed=np.array(speed, float), cell=cell, fold=np.array(fold),
                        kind=kind, component=comp, eq_speeds=eq_speeds, coef_speeds=coef_speeds,
                        orbit_speed=orbit_speed, orbit_blocks=blocks, reference_speed=float(rig.reference_speed_rps),
                        notes=notes, estimated=estimated)


#: the direct coefficient of each coefficient observable (K for K and k, D for D and d)
DIRECT_OF = {"K": "K", "k": "K", "D": "D", "d": "D"}


def direct_coefficient_index(obs: Observations) -> np.ndarray:
    """For every coefficient observation the index of its direct coefficient at its speed (K for K and k, D for
    D and d: the reference of the contract's relative noise); -1 for the other observations."""
    where = {(obs.component[i][0], obs.observable[i]): i for i in range(obs.n) if obs.kind[i] == "coef"}
    out = np.full(obs.n, -1)
    for i in range(obs.n):
        if obs.kind[i] == "coef":
            out[i] = where[(obs.component[i][0], DIRECT_OF[obs.observable[i]])]
    return out


def with_coefficient_noise_at(obs: Observations, pred: np.ndarray, noise_rel: float) -> Observations:
    """``obs`` with every coefficient's noise sigma ``noise_rel`` times the *predicted* direct coefficient
    ``|pred|`` (K for K and k, D for D and d), the other sigmas unchanged.

    The rig's noise is relative to the true direct coefficient (rig-data-format.md; the virtual rig draws
    ``noise_rel * K_true * N(0, 1)``). :func:`build_observations` can only take the measured one, which holds its
    own noise: z = e / (1 + noise_rel e) for a standard normal e, so a low draw is inflated (e = -4 gives
    z = -5.3 at 6 % noise) and a direct cell's chi^2 tail is far heavier than chi^2(n) (at 6 % noise, 15 times
    the nominal rate at 4.2 sigma). A calibrated model's prediction estimates the true coefficient without
    that draw. The diagnosis calls this at the calibrated baseline and at every accepted model.
    """
    if noise_rel is None or not (math.isfinite(noise_rel) and noise_rel >= 0):
        raise ValueError(f"noise_coefficient_rel {noise_rel!r}: must be a finite number >= 0 (0: noise-free data)")
    direct = direct_coefficient_index(obs)
    co = np.flatnonzero(direct >= 0)
    ref = np.abs(np.asarray(pred, float)[direct[co]])
    if not np.all(np.isfinite(ref)):
        raise ValueError("the prediction of a direct coefficient is not finite: no noise sigma can be taken from it")
    sigma_noise = obs.sigma_noise.copy()
    sigma_noise[co] = noise_rel * ref
    return dataclasses.replace(obs, sigma_noise=sigma_noise)


@dataclass
class GapMap:
    cells: list  # dicts: observable, range, n, chi2, p, p_holm, sigma, rms_z, max_z, significant
    alpha: float
    significant: bool
    words: str
    chi2_total: float
    n_total: int

    def to_dict(self):
        return {"alpha_familywise": self.alpha, "significant": self.significant, "summary": self.words,
                "chi2_total": self.chi2_total, "n_total": self.n_total, "cells": self.cells}


def _sigma_of_p(p):
    p = min(max(p, 1e-300), 1.0)
    return float(max(0.0, scipy.stats.norm.isf(p)))


def holm_step_down(p_values, alpha):
    """Holm's step-down test (Holm 1979): ([significant], [adjusted p]) in the order of ``p_values``.

    With the p-values sorted, p_(1) <= ... <= p_(m), reject while p_(i) <= alpha / (m - i + 1) and stop at
    the first that is not; the adjusted p-value is max_{j <= i} min(1, (m - j + 1) p_(j)). The family-wise
    error rate is at most alpha whatever the dependence between the tests.
    """
    p = [float(v) for v in p_values]
    if not 0 < alpha < 1:
        raise ValueError(f"alpha must be in (0, 1), got {alpha!r}")
    if any(not 0 <= v <= 1 for v in p):
        raise ValueError(f"p-values must be in [0, 1], got {p}")
    m = len(p)
    significant, adjusted = [False] * m, [1.0] * m
    running, stop = 0.0, False
    for rank, j in enumerate(sorted(range(m), key=lambda i: p[i])):
        running = max(running, min(1.0, (m - rank) * p[j]))
        adjusted[j] = running
        stop = stop or p[j] > alpha / (m - rank)
        significant[j] = not stop
    return significant, adjusted


def gap_map(obs: Observations, z: np.ndarray, alpha=0.01, mask=None) -> GapMap:
    """Per (observable, speed range) cell: chi^2 test, Holm over all cells at family-wise ``alpha``."""
    sel = np.ones(obs.n, bool) if mask is None else mask
    keys = []
    for i in np.flatnonzero(sel):
        if obs.cell[i] not in keys:
            keys.append(obs.cell[i])
    cells = []
    for key in keys:
        idx = [i for i in np.flatnonzero(sel) if obs.cell[i] == key]
        zz = z[idx]
        chi2 = float(np.sum(zz**2))
        n = len(idx)
        p = float(scipy.stats.chi2.sf(chi2, n))
        cells.append(dict(observable=key[0], range=key[1], n=n, chi2=chi2, p=p, rms_z=float(np.sqrt(chi2 / n)),
                          max_z=float(zz[np.argmax(np.abs(zz))]), sigma=_sigma_of_p(p)))
    significant, adjusted = holm_step_down([c["p"] for c in cells], alpha)
    for c, s_, a_ in zip(cells, significant, adjusted):
        c["significant"], c["p_holm"] = s_, a_
    sig = [c for c in cells if c["significant"]]
    sig.sort(key=lambda c: -c["sigma"])
    if sig:
        words = "gap in " + "; ".join(
            f"{c['observable']} at {c['range']} ({c['sigma']:.1f} sigma, rms z {c['rms_z']:.1f}, max z {c['max_z']:+.1f})"
            for c in sig)
    else:
        worst = max(cells, key=lambda c: c["sigma"]) if cells else None
        words = "no significant gap (family-wise alpha %g)" % alpha
        if worst:
            words += f"; largest cell {worst['observable']} at {worst['range']}, {worst['sigma']:.1f} sigma before correction"
    return GapMap(cells=cells, alpha=alpha, significant=bool(sig), words=words,
                  chi2_total=float(np.sum(z[sel] ** 2)), n_total=int(sel.sum()))
