"""Profile-likelihood intervals of one parameter, free of any model: what the data say where the objective is
not quadratic (a plateau, where the data bound a parameter on one side only).

The profile of parameter x is chi^2_p(x) = min over the other parameters of chi^2 with x held, and its rise
``rise(x) = chi^2_p(x) - chi^2_min``. The 95 % profile-likelihood interval is {x : rise(x) <= chi^2(1) at
0.95 = 3.84} (Wilks; in the quadratic limit it is the Wald interval x_hat +- 1.96 SE exactly). Where the
rise stays below 3.84 up to the parameter's bound, the data give only a one-sided interval on that side
(e.g. a groove pressure at which the film is full at every speed: any larger pressure changes nothing, so
"pressure >= X" is all the data say).

:func:`profile_interval` keeps the Wald end point of a side where the profile is quadratic there (its rise at
the Wald end point is within :data:`QUADRATIC_RTOL` of 3.84: then the two intervals agree to a few % of the
half-width) and otherwise finds the profile's end point by a bracketed root search on the signed root of the
rise (linear in x in the quadratic limit, so the search's first secant step is exact there).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import scipy.optimize
import scipy.stats

__all__ = ["CHI2_95", "QUADRATIC_RTOL", "Interval", "profile_interval", "parameter_words"]

#: the 95 % quantile of chi^2 with one degree of freedom (1.96^2)
CHI2_95 = float(scipy.stats.chi2.isf(0.05, 1))
#: a side's Wald end point stands when the profile's rise there is within this fraction of CHI2_95 (a rise of
#: 3.84 (1 +- 0.2) is a root of 1.96 (1 +- 0.1): the profile's end point lies within ~10 % of the half-width)
QUADRATIC_RTOL = 0.2
#: the root search stops when the rise is within this fraction of CHI2_95, or after MAX_PROFILE_POINTS rises
ROOT_RTOL = 0.05
MAX_PROFILE_POINTS = 12


@dataclass(frozen=True)
class Interval:
    """A 95 % interval: ``lower``/``upper`` (None: open on that side up to the parameter's bound, the data do not
    bound it there), ``method`` ("Wald" or "profile likelihood") and the profile rises evaluated (x, rise)."""

    lower: float | None
    upper: float | None
    method: str
    points: tuple = ()

    @property
    def sided(self) -> str:
        if self.lower is None and self.upper is None:
            return "unbounded"
        if self.lower is None:
            return "upper bound"
        if self.upper is None:
            return "lower bound"
        return "two-sided"

    def to_json(self) -> dict:
        return dict(lower=self.lower, upper=self.upper, method=self.method, sided=self.sided)


def profile_interval(rise, estimate: float, half_width: float, lower_bound: float, upper_bound: float,
                     threshold: float = CHI2_95) -> Interval:
    """The 95 % interval of a parameter at ``estimate`` with Wald ``half_width`` (1.96 SE; inf or nan where the
    SE is unbounded), inside [``lower_bound``, ``upper_bound``] (finite), from ``rise(x)`` (the profile's chi^2
    rise at x >= 0, see the module docstring). Wald where both sides' Wald end points hold (within
    :data:`QUADRATIC_RTOL`), else the profile's end points, None on a side whose rise stays below
    ``threshold`` up to the bound. Costs 2 rises where the profile is quadratic, up to
    2 + 2 :data:`MAX_PROFILE_POINTS` elsewhere."""
    if not (math.isfinite(lower_bound) and math.isfinite(upper_bound)) or not lower_bound <= estimate <= upper_bound:
        raise ValueError(f"estimate {estimate!r} must lie inside finite bounds [{lower_bound!r}, {upper_bound!r}]")
    if not threshold > 0:
        raise ValueError(f"threshold must be > 0, got {threshold!r}")
    points = []

    def r(x):
        v = max(float(rise(x)), 0.0)
        points.append((float(x), v))
        return v

    ends, wald = [], True
    for side, bound in ((-1.0, lower_bound), (1.0, upper_bound)):
        hw = half_width if half_width is not None and math.isfinite(half_width) else math.inf
        w = estimate + side * hw
        clipped = not (lower_bound < w < upper_bound)
        w = min(max(w, lower_bound), upper_bound)
        if w == estimate:  # the estimate sits on this bound: nothing lies beyond it
            ends.append(estimate)
            wald = wald and not clipped
            continue
        rw = r(w)
        if not clipped and abs(rw - threshold) <= QUADRATIC_RTOL * threshold:
            ends.append(w)
            continue
        wald = False
        if rw < threshold:  # the profile rises slower than the Wald one: look further out, up to the bound
            if clipped:
                ends.append(None)
                continue
            rb = r(bound)
            if rb < threshold:
                ends.append(None)
                continue
            ends.append(_crossing(r, w, rw, bound, rb, threshold))
        else:
            ends.append(_crossing(r, estimate, 0.0, w, rw, threshold))
    method = "Wald" if wald else "profile likelihood"
    return Interval(lower=ends[0], upper=ends[1], method=method, points=tuple(points))


class _Close(Exception):
    """Raised inside the root search when a rise lies within ROOT_RTOL of the threshold (its x is the answer)."""


def _crossing(r, x_in, r_in, x_out, r_out, threshold):
    """x between ``x_in`` (rise ``r_in`` < threshold) and ``x_out`` (rise ``r_out`` >= threshold) where the rise
    crosses ``threshold``: Brent's method on g = sqrt(rise) - sqrt(threshold) (linear in x in the quadratic
    limit, piecewise linear at a plateau's edge), stopped as soon as a rise lies within :data:`ROOT_RTOL` of
    ``threshold`` or after :data:`MAX_PROFILE_POINTS` rises (then the last point inside the bracket's far
    side, where the rise exceeds the threshold: the interval errs on the wide side)."""
    sqrt_t = math.sqrt(threshold)
    seen = {x_in: r_in, x_out: r_out}

    def g(x):
        if x not in seen:
            seen[x] = r(x)
            if abs(seen[x] - threshold) <= ROOT_RTOL * threshold:
                raise _Close(x)
        return math.sqrt(seen[x]) - sqrt_t

    try:
        scipy.optimize.brentq(g, x_in, x_out, xtol=1e-9 * abs(x_out - x_in), maxiter=MAX_PROFILE_POINTS,
                              full_output=True, disp=False)
    except _Close as close:
        return float(close.args[0])
    # not within ROOT_RTOL: the point nearest x_in of those whose rise exceeds the threshold
    return float(min((x for x, v in seen.items() if v >= threshold), key=lambda x: abs(x - x_in)))


def parameter_words(detail: dict, name: str) -> str:
    """One parameter of a verdict's effect (``detail``: ``parameters``, ``parameters_ci95`` and, since the profile
    intervals, ``parameters_interval95``) in words: ``name = v +- half-width`` where its interval is Wald's
    ("not identified" where its half-width is infinite or ``parameters_identified`` says False: diagnosis.json
    holds such a half-width as null), else the profile likelihood's interval, one-sided where the data bound it
    on one side only."""
    v = detail["parameters"][name]
    iv = (detail.get("parameters_interval95") or {}).get(name)
    if not iv or iv.get("method") == "Wald":
        hw = detail.get("parameters_ci95", {}).get(name)
        if hw == math.inf or (detail.get("parameters_identified") or {}).get(name) is False:
            return f"{name} = {v:.4g} (not identified by the data: unbounded standard error)"
        return f"{name} = {v:.4g} +- {float('nan') if hw is None else hw:.2g}"
    lo, hi = iv.get("lower"), iv.get("upper")
    if lo is not None and hi is not None:
        return f"{name} = {v:.4g} (95 %: {lo:.4g} to {hi:.4g}, profile likelihood)"
    if lo is not None:
        return f"{name} >= {lo:.4g} (95 %, profile likelihood; not bounded above by the data, fitted {v:.4g})"
    if hi is not None:
        return f"{name} <= {hi:.4g} (95 %, profile likelihood; not bounded below by the data, fitted {v:.4g})"
    return f"{name} = {v:.4g} (not bounded by the data within its search bounds, profile likelihood)"
