"""Finite-difference Jacobian columns that stay slopes where the coarse model is rough.

Why. The coarse model's outputs are piecewise smooth in the parameters: the Reynolds LCP's cavitation set
changes whenever a node crosses the film/cavitation boundary, and each change puts a kink into the force
and so into the secant K, D (:class:`.effects.DiagnosisModel`). Near the bearing centre (e.g. a groove
pressure that fills the film at high speed, where the direct stiffness passes through zero and its sigma is
only the model floor) those kinks lie 0.05-1 um apart in the misalignment, closer than the fits' 0.4 um
step, and the fit ends on one of them (docs/diagnosis.md, "Fits where the coarse model is rough"). There a
one-sided difference is the slope of one side only: the forward and the backward column differ by
36-150 %, and which side a Jacobian sees (a round-off of the kernel, the implicit-function option) decides
where the fit goes.

The rule (:func:`robust_column`): a column is the central difference ``(z(x + h) - z(x - h)) / 2h``, whose
error is that of the mean slope over [x - h, x + h]. Its two halves, the forward and the backward
difference, measure the roughness at that scale: ``rho = |fwd - bwd| / (|fwd| + |bwd|)`` (norms over the
observations), 0 for a linear function, ~h |f''| / |f'| for a smooth one, 1 where the two sides slope in
opposite directions. Where ``rho`` exceeds :data:`ROUGH`, the step grows by :data:`STEP_GROWTH` (at most
:data:`MAX_GROWTHS` times, within the bounds) so that the difference spans several kinks and becomes the
slope of the objective at the scale that matters for a fit; the column kept is the one of the smallest
``rho``. At a genuine kink no step makes the sides agree, and the central difference is then the mean of
the two one-sided slopes, the same from either side and for either way of computing a column.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ROUGH", "STEP_GROWTH", "MAX_GROWTHS", "FLAT_Z", "Column", "robust_column", "roughness"]

#: roughness above which a column's step grows: the forward and backward halves differ by more than
#: ~1/3 of their mean (a smooth function at the registry's steps: < 0.05, docs/diagnosis.md)
ROUGH = 0.2
#: factor of each step growth
STEP_GROWTH = 4.0
#: at most this many growths (16 x the registry's step: 6.4 um of misalignment, 0.8 mrad of tilt)
MAX_GROWTHS = 2
#: a side whose residuals all change by less than this (in sigma) is flat at that step: solver noise, not a
#: slope (the equilibria's Newton tolerance, 1e-10 m, moves residuals by up to ~1e-4 sigma: measured 1.2e-4
#: on the test suite's large groove pressure, docs/diagnosis.md). Where the model does not depend on a
#: parameter at all (a groove pressure while the film is full everywhere) a one-sided difference is round-off
#: divided by the step, and least_squares, dividing by that, takes a huge step along it; a flat column is
#: zero, so the fit leaves that parameter where it is, and the step grows in case the slope starts further out.
FLAT_Z = 1e-3


@dataclass(frozen=True)
class Column:
    """One Jacobian column: ``values`` (d z / d x_j), the ``step`` it was taken with, its ``roughness``
    (:func:`roughness`; NaN for a one-sided column) and the number of ``evaluations`` it cost."""

    values: np.ndarray
    step: float
    roughness: float
    evaluations: int


def roughness(forward, backward) -> float:
    """|fwd - bwd| / (|fwd| + |bwd|) of two one-sided difference columns: 0 linear, 1 opposite slopes."""
    forward, backward = np.asarray(forward, float), np.asarray(backward, float)
    scale = np.linalg.norm(forward) + np.linalg.norm(backward)
    return float(np.linalg.norm(forward - backward) / scale) if scale > 0 else 0.0


def robust_column(z_at, x, j, z0, step, lo=-np.inf, hi=np.inf, rough=ROUGH, growth=STEP_GROWTH,
                  max_growths=MAX_GROWTHS, flat=FLAT_Z) -> Column | None:
    """d z / d x_j at ``x`` by the rule of the module docstring.

    ``z_at(xp)``: the residual vector at ``xp`` (in sigma), or None where the model has no solution there; ``z0``
    = ``z_at(x)``. A step at which both sides change no residual by more than ``flat`` is grown like a rough
    one; flat at the largest step, the column is zero (roughness 0). Where one side is outside [lo, hi] or
    has no solution, the column is the one-sided difference of the other side (no roughness measured, the
    step is not grown). Returns None if neither side can be evaluated.
    """
    if not step > 0:
        raise ValueError(f"the finite-difference step of parameter {j} must be positive, got {step!r}")
    if not (growth > 1 and max_growths >= 0 and rough > 0):
        raise ValueError(f"growth must be > 1, max_growths >= 0 and rough > 0; got {growth}, {max_growths}, {rough}")
    z0 = np.asarray(z0, float)
    lo, hi = np.broadcast_to(np.asarray(lo, float), np.shape(x)), np.broadcast_to(np.asarray(hi, float), np.shape(x))
    best, evaluations, h = None, 0, float(step)
    for _ in range(max_growths + 1):
        sides = {}
        for sign in (1.0, -1.0):
            xp = np.array(x, float)
            xp[j] = x[j] + sign * h
            if lo[j] <= xp[j] <= hi[j]:
                z = z_at(xp)
                evaluations += 1
                if z is not None:
                    sides[sign] = (np.asarray(z, float) - z0) / (sign * h)
        if len(sides) < 2:
            if best is not None:  # a larger step left the bounds or the solutions: keep the last central one
                return Column(best.values, best.step, best.roughness, evaluations)
            if not sides:
                return None
            (values,) = sides.values()
            if float(np.max(np.abs(values))) * h < flat:
                values = np.zeros_like(z0)
            return Column(values, h, float("nan"), evaluations)
        if max(float(np.max(np.abs(d))) * h for d in sides.values()) < flat:
            if best is None:
                best = Column(np.zeros_like(z0), h, 0.0, evaluations)
            h *= growth
            continue
        rho = roughness(sides[1.0], sides[-1.0])
        if best is None or not np.any(best.values) or rho < best.roughness:
            best = Column(0.5 * (sides[1.0] + sides[-1.0]), h, rho, evaluations)
        if rho <= rough:
            break
        h *= growth
    return Column(best.values, best.step, best.roughness, evaluations)
