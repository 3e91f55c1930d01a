"""What remains after the accepted effects: where, how large in physical units, its trend with speed, and a
generic characterisation fitted to the residual (the shape of the missing physics, not a cause).

Generic characterisations, one per significant cell of the final gap map (weighted least squares on the
cell's residuals r = measured - model with the observations' sigmas):

* equilibrium x or y: a free shift of the relative position in the cell's speed range (um);
* K, k, D, d: a free correction in the cell's speed range proportional to the model's direct coefficient
  (K for K and k, D for D and d), in % of it;
* an orbit harmonic (order nX, forward or backward whirl): a free complex harmonic of the disk orbit
  (amplitude in um, phase in rad; one value over all orbit blocks).

Trend with speed: over every speed of the cell's observable (all ranges), the residual in the units above
fitted as a + b log10(speed / rev/s) (b: per decade of speed, with its standard error), where there are
at least three speeds.

How far the gap shrinks (:func:`shrinkage`): chi^2 over all observations before and after, the per-cell
sigma before and after, and in physical units the rms residual of the equilibria (um), of the
coefficients (% of the direct one) and of the orbit (the rms over a revolution of measured minus model
orbit, from its 1X..3X harmonics by Parseval, um).
"""
from __future__ import annotations

import math

import numpy as np

from .gap import DIRECT_OF as _DIRECT, direct_coefficient_index

__all__ = ["describe_remaining", "shrinkage", "characterised_prediction"]

_CROSS = {"K": "k", "k": "k", "D": "d", "d": "d"}


def _direct_values(obs, pred, idx):
    """The model's direct coefficient (K or D) at the speed of every coefficient observation in ``idx``."""
    return np.asarray(pred)[direct_coefficient_index(obs)[np.asarray(idx, int)]]


def _pair_sizes(obs, pred, idx):
    """hypot(direct, cross) of the model's coefficient pair (K, k or D, d) at the speed of every coefficient
    observation in ``idx``: the scale of the model floor (:data:`.gap.MODEL_FLOOR`), which stays finite where
    the direct coefficient passes through zero (a full film at the bearing centre has K = 0)."""
    where = {obs.component[i]: i for i in range(obs.n) if obs.kind[i] == "coef"}
    return np.array([math.hypot(pred[where[(obs.component[i][0], _DIRECT[obs.observable[i]])]],
                                pred[where[(obs.component[i][0], _CROSS[obs.observable[i]])]]) for i in idx])


def _wls_scale(r, basis, sigma):
    """Weighted least squares of r = c * basis: (c, standard error of c, chi^2 after)."""
    w = 1.0 / sigma**2
    den = float(np.sum(w * basis**2))
    c = float(np.sum(w * r * basis)) / den
    return c, 1.0 / math.sqrt(den), float(np.sum(((r - c * basis) / sigma) ** 2))


def _trend(speeds, values, sigmas):
    """(slope per decade, its SE) of values ~ a + b log10(speed), weighted; None below three speeds."""
    if len(set(speeds)) < 3:
        return None
    X = np.column_stack([np.ones(len(speeds)), np.log10(speeds)])
    w = 1.0 / np.asarray(sigmas) ** 2
    H = X.T @ (X * w[:, None])
    b = np.linalg.solve(H, X.T @ (w * np.asarray(values)))
    return float(b[1]), float(math.sqrt(np.linalg.inv(H)[1, 1]))


def _unit(kind, observable):
    if kind == "eq":
        return "um", 1e6
    if kind == "coef":
        return f"% of {_DIRECT[observable]}", 100.0
    return "um", 1e6


def _cell_residual(obs, pred, idx):
    """(values, sigmas) of the residual in the characterisation's basis for the observations ``idx``:
    positions as they are, coefficients divided by the model's direct coefficient."""
    r = obs.values[idx] - pred[idx]
    s = obs.sigma[idx]
    if obs.kind[idx[0]] == "coef":
        d = np.abs(_direct_values(obs, pred, idx))
        return r / d, s / d
    return r, s


def _characterise(obs, pred, key):
    """The free characterisation of one cell: dict (JSON-ready) and the corrected predictions by index."""
    idx = [i for i in range(obs.n) if obs.cell[i] == key]
    kind = obs.kind[idx[0]]
    r = obs.values[idx] - pred[idx]
    s = obs.sigma[idx]
    chi2_before = float(np.sum((r / s) ** 2))
    unit, scale = _unit(kind, key[0])
    out = dict(observable=key[0], range=key[1], kind=kind, n=len(idx), chi2_before=chi2_before)
    if kind == "orbit":
        order, direction = int(key[0][0]), ("forward" if key[0].endswith("fwd") else "backward")
        re = [i for i in idx if obs.component[i][3] == "re"]
        im = [i for i in idx if obs.component[i][3] == "im"]
        zr = (obs.values[re] - pred[re]) + 1j * (obs.values[im] - pred[im])
        w = 1.0 / obs.sigma[re] ** 2
        h = complex(np.sum(w * zr) / np.sum(w))
        se = 1.0 / math.sqrt(float(np.sum(w)))
        corr = {}
        for i in re:
            corr[i] = pred[i] + h.real
        for i in im:
            corr[i] = pred[i] + h.imag
        chi2_after = float(sum(((obs.values[i] - corr[i]) / obs.sigma[i]) ** 2 for i in idx))
        out.update(harmonic_order=order, whirl=direction, free_harmonic_amplitude_m=abs(h),
                   free_harmonic_amplitude_se_m=se, free_harmonic_phase_rad=float(np.angle(h)), chi2_after=chi2_after,
                   words=f"{key[0]} at {key[1]} (harmonic order {order}, {direction} whirl): a free {order}X {direction} "
                         f"orbit harmonic of {abs(h) * 1e6:.2f} +- {se * 1e6:.2f} um at phase {np.angle(h):+.2f} rad "
                         f"takes the cell's chi2 from {chi2_before:.1f} to {chi2_after:.1f} (n = {len(idx)})")
        return out, corr
    if kind == "coef":
        basis = np.abs(_direct_values(obs, pred, idx))
    else:
        basis = np.ones(len(idx))
    c, se, chi2_after = _wls_scale(r, basis, s)
    corr = {i: pred[i] + c * b for i, b in zip(idx, basis)}
    speeds = [float(obs.speed[i]) for i in idx]
    per_speed = [dict(speed_rps=sp, residual=float(v) * scale, sigma=float(sg) * scale)
                 for sp, v, sg in zip(speeds, *_cell_residual(obs, pred, idx))]
    same = [i for i in range(obs.n) if obs.kind[i] == kind and obs.observable[i] == key[0]]
    vals, sig = _cell_residual(obs, pred, same)
    trend = _trend([float(obs.speed[i]) for i in same], vals * scale, sig * scale)
    what = "shift of the relative position" if kind == "eq" else f"correction proportional to {_DIRECT[key[0]]}"
    res_words = ", ".join(f"{p['residual']:+.2f}" for p in per_speed)
    at_words = ", ".join(f"{p['speed_rps']:g}" for p in per_speed)
    words = (f"{key[0]} at {key[1]}: measured - model {res_words} {unit} at {at_words} rev/s; a free {what} of "
             f"{c * scale:+.2f} +- {se * scale:.2f} {unit} in this range takes the cell's chi2 from {chi2_before:.1f} "
             f"to {chi2_after:.1f} (n = {len(idx)})")
    if trend is not None:
        words += f"; trend over all speeds {trend[0]:+.2f} +- {trend[1]:.2f} {unit} per decade of speed"
    out.update(unit=unit, free_correction=c * scale, free_correction_se=se * scale, chi2_after=chi2_after,
               per_speed=per_speed, trend_per_decade=None if trend is None else trend[0],
               trend_per_decade_se=None if trend is None else trend[1], words=words)
    return out, corr


def describe_remaining(obs, pred, gap):
    """Every significant cell of ``gap`` (the gap map of ``pred``) described and characterised (a list of
    dicts, strongest first)."""
    cells = sorted((c for c in gap.cells if c["significant"]), key=lambda c: -c["sigma"])
    out = []
    for c in cells:
        d, _ = _characterise(obs, pred, (c["observable"], c["range"]))
        d["sigma"] = c["sigma"]
        out.append(d)
    return out


def characterised_prediction(obs, pred, gap):
    """``pred`` plus the free characterisation of every significant cell of ``gap`` (for the plots)."""
    out = np.array(pred, float)
    for c in gap.cells:
        if c["significant"]:
            _, corr = _characterise(obs, pred, (c["observable"], c["range"]))
            for i, v in corr.items():
                out[i] = v
    return out


def _rms_physical(obs, pred):
    """rms residual of equilibria (m), of coefficients (fraction of their pair's size, hypot(direct, cross)),
    orbit rms difference (m)."""
    eq = [i for i in range(obs.n) if obs.kind[i] == "eq"]
    co = [i for i in range(obs.n) if obs.kind[i] == "coef"]
    orb = [i for i in range(obs.n) if obs.kind[i] == "orbit"]
    out = {}
    if eq:
        out["equilibrium_rms_m"] = float(np.sqrt(np.mean((obs.values[eq] - pred[eq]) ** 2)))
    if co:
        rel = (obs.values[co] - pred[co]) / _pair_sizes(obs, pred, co)
        out["coefficient_rms_rel"] = float(np.sqrt(np.mean(rel**2)))
    if orb:
        blocks = sorted({obs.component[i][0] for i in orb})
        # Parseval: the mean square of sum_h (f_h e^{i h w t} + b_h e^{-i h w t}) over a revolution is sum |.|^2
        ms = [sum((obs.values[i] - pred[i]) ** 2 for i in orb if obs.component[i][0] == b) for b in blocks]
        out["orbit_rms_m"] = float(math.sqrt(np.mean(ms)))
    return out


def shrinkage(obs, base, final, gap0, gap_final):
    """How far the gap shrinks from the baseline to the final model (JSON-ready dict with ``words``)."""
    before, after = _rms_physical(obs, base.pred), _rms_physical(obs, final.pred)
    cells = []
    after_cells = {(c["observable"], c["range"]): c for c in gap_final.cells}
    for c in gap0.cells:
        a = after_cells.get((c["observable"], c["range"]))
        cells.append(dict(observable=c["observable"], range=c["range"], sigma_before=c["sigma"],
                          sigma_after=None if a is None else a["sigma"], significant_before=c["significant"],
                          significant_after=None if a is None else a["significant"]))
    n = gap0.n_total
    parts = [f"chi2 {gap0.chi2_total:.1f} -> {gap_final.chi2_total:.1f} over {n} observations "
             f"(chi2/n {gap0.chi2_total / max(n, 1):.2f} -> {gap_final.chi2_total / max(n, 1):.2f}; noise alone gives ~1)"]
    if "equilibrium_rms_m" in before:
        parts.append(f"equilibrium rms residual {before['equilibrium_rms_m'] * 1e6:.2f} -> "
                     f"{after['equilibrium_rms_m'] * 1e6:.2f} um")
    if "coefficient_rms_rel" in before:
        parts.append(f"coefficients rms residual {before['coefficient_rms_rel'] * 100:.1f} -> "
                     f"{after['coefficient_rms_rel'] * 100:.1f} % of the coefficient pair's size (hypot of direct and cross)")
    if "orbit_rms_m" in before:
        parts.append(f"orbit (1X-3X) rms difference over a revolution {before['orbit_rms_m'] * 1e6:.2f} -> "
                     f"{after['orbit_rms_m'] * 1e6:.2f} um")
    moved = [c for c in cells if c["significant_before"] or c["significant_after"]]
    if moved:
        parts.append("cells " + ", ".join(f"{c['observable']} at {c['range']} {c['sigma_before']:.1f} -> "
                                          f"{c['sigma_after']:.1f} sigma" for c in moved))
    return dict(chi2_before=gap0.chi2_total, chi2_after=gap_final.chi2_total, n_obs=n, before=before, after=after,
                cells=cells, words="How far the gap shrinks, baseline -> final model: " + "; ".join(parts) + ".")
