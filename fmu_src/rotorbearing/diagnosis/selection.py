"""The decision rule of the stepwise selection, free of any model: does an effect pay, given the others?

An effect E "pays" on top of a set S (forward: adding E to S; backward: keeping E in S + E) when all of

* BIC: BIC(S + E) - BIC(S) < -:data:`BIC_THRESHOLD` (BIC = chi^2 + p ln n; 10 is "very strong" evidence);
* held-out: chi^2_held-out(S) - chi^2_held-out(S + E) exceeds the chi^2(p_E) quantile at
  1 - :data:`HELD_OUT_ALPHA` (each model fitted on one fold, alternate speeds and orbit halves, and
  scored on the other, both ways);
* size: at least one of E's parameters lies more than :data:`NEUTRAL_SE` standard errors from its
  neutral value in the fit of S + E (otherwise the gain came from elsewhere, e.g. a refreshed correction),
  in its likelihood-ratio (profile) form for E's nonlinear parameters (:func:`profile_beyond_neutral`): the
  chi^2 of S + E with E's nonlinear parameters held at neutral and everything else refitted, with S + E's
  corrections, rises over S + E's by more than :func:`neutral_threshold` (``NEUTRAL_SE^2`` = 4 for one
  parameter, ``(NEUTRAL_SE + 1)^2`` = 9 for two, as :func:`complex_beyond_neutral`). In the quadratic limit
  the rise is the Wald statistic (estimate - neutral)^T C^-1 (estimate - neutral), so for one parameter the
  rule is the Wald one there; off it (a plateau, where the data bound a parameter on one side only and the
  Wald SE is unbounded) it still measures what the effect itself gains. A complex amplitude (linear
  parameters, for which the model is linear and the Wald statistic is the likelihood ratio at the fitted
  nonlinear parameters) keeps :func:`complex_beyond_neutral`;
* identifiability: no parameter of E correlates beyond :data:`COLLINEAR` with one of S's in that fit -- or, with
  the likelihood-ratio form (:data:`IDENTIFIABILITY` "profile", :func:`identified_apart`), where one does, neither
  effect can take the other's place: the chi^2 of S + E rises beyond :func:`neutral_threshold` both with E's
  nonlinear parameters at neutral (everything else refitted: the size test's profile) and with the correlated
  effect's at neutral (everything else, E too, refitted). The correlation is the quadratic limit's measure of
  whether S takes up E's signature (there the profile with S refitted already carries it: its rise is
  (estimate / marginal SE)^2, the marginal SE widened by the correlation); off it (a groove pressure that acts in a
  full film only through a tilt: the two trade off near the fit, but neither does anything alone) a correlation
  beyond 0.9 can sit beside rises of thousands.

The selection (:func:`rotorbearing.diagnosis.decide.run_diagnosis`) adds the qualifying candidate with the
lowest BIC, then tests every earlier accepted effect again given the others by the same rule and drops
the one that pays least while any does not pay; a set of effects is never visited twice.

When a significant cell remains, the model lacks something, and the selection rule can accept an effect
that only stands in for it (a viscosity change takes up part of a tilt's signature when the tilt is not a
candidate). So an unexplained verdict names an accepted effect only if none of the remaining significant
cells lies in its own signature. The signature is the cells where removing it from the final model (its
parameters at neutral, nothing refitted) moves the prediction by more than :data:`SIGNATURE_RMS_Z`
standard uncertainties, rms over the cell: where it acts visibly. A gap left there is one that effect has
had its chance to explain. The others are reported apart as possible stand-ins (:func:`stand_ins`).

The status (:func:`verdict_status`) is ``none`` when nothing was accepted and the baseline's gap map has
no significant cell, ``explained`` when effects were accepted and the final gap map has no significant
cell, and ``unexplained`` whenever a significant cell remains -- never ``explained`` with one.
"""
from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass

import numpy as np
import scipy.stats

__all__ = ["BIC_THRESHOLD", "HELD_OUT_ALPHA", "NEUTRAL_SE", "COLLINEAR", "SIGNATURE_RMS_Z", "CONFOUND_BIC",
           "CONFOUND_COSINE", "Comparison", "held_out_threshold", "pays", "least_paying", "stand_ins", "verdict_status",
           "beyond_neutral", "complex_beyond_neutral", "complex_wald_statistic", "neutral_threshold", "profile_beyond_neutral", "size_decides",
           "best_addition", "backward_step", "are_confounded", "identified_apart", "IDENTIFIABILITY",
           "IDENTIFIABILITY_FORMS"]

BIC_THRESHOLD = 10.0
HELD_OUT_ALPHA = 0.01
NEUTRAL_SE = 2.0
COLLINEAR = 0.9
#: two qualifying candidates whose BIC differ by less than this are reported as confounded ...
CONFOUND_BIC = 6.0
#: ... and so are two whose fitted changes of the prediction are nearly parallel (|cos| above this)
CONFOUND_COSINE = 0.9
#: an effect acts on a cell when it moves the cell's predictions by more than this, rms in units of sigma
SIGNATURE_RMS_Z = 1.0
#: ``ROTORBEARING_IDENTIFIABILITY``: how the identifiability rule decides where a candidate's parameter correlates
#: beyond COLLINEAR with an accepted effect's: ``"correlation"`` (refused) or ``"profile"`` (refused unless
#: :func:`identified_apart`; docs/diagnosis.md, "2026-12-25 (branch pairpath)")
IDENTIFIABILITY_FORMS = ("correlation", "profile")
IDENTIFIABILITY = os.environ.get("ROTORBEARING_IDENTIFIABILITY", "profile").strip().lower()
if IDENTIFIABILITY not in IDENTIFIABILITY_FORMS:
    raise ValueError(f"ROTORBEARING_IDENTIFIABILITY={IDENTIFIABILITY!r}: must be one of {', '.join(IDENTIFIABILITY_FORMS)}")


def held_out_threshold(p_added: int) -> float:
    """chi^2(p_added) quantile at 1 - HELD_OUT_ALPHA: the held-out gain a p-parameter effect must exceed."""
    if p_added < 1:
        raise ValueError(f"an effect adds at least one parameter, got p_added = {p_added}")
    return float(scipy.stats.chi2.isf(HELD_OUT_ALPHA, p_added))


@dataclass(frozen=True)
class Comparison:
    """Model S + E against the nested model S (the numbers the rule needs, nothing else)."""

    effect: str
    delta_bic: float  # BIC(S + E) - BIC(S)
    held_out_gain: float  # chi2_held-out(S) - chi2_held-out(S + E)
    p_added: int  # parameters E adds
    parameters_beyond_neutral: bool  # some parameter of E more than NEUTRAL_SE standard errors from neutral
    collinear_with: str | None = None  # an effect of S whose parameters correlate beyond COLLINEAR with E's
    size_test: str = "Wald"  # how parameters_beyond_neutral was decided: "Wald" or "profile likelihood"


def pays(c: Comparison) -> tuple[bool, str]:
    """(True, "") if ``c.effect`` pays on top of the others; else (False, every reason it does not)."""
    reasons = []
    if not c.delta_bic < -BIC_THRESHOLD:
        reasons.append(f"dBIC {c.delta_bic:+.1f} not below -{BIC_THRESHOLD:g}")
    thr = held_out_threshold(c.p_added)
    if not c.held_out_gain > thr:
        reasons.append(f"held-out gain {c.held_out_gain:.1f} not above {thr:.1f} (chi2 quantile, {c.p_added} "
                       f"parameter{'s' if c.p_added > 1 else ''})")
    if not c.parameters_beyond_neutral:
        reasons.append(f"parameters within {NEUTRAL_SE:g} SE of neutral ({c.size_test})")
    if c.collinear_with:
        reasons.append(f"parameters correlated beyond {COLLINEAR:g} with {c.collinear_with}'s")
    return (not reasons), "; ".join(reasons)


def size_decides(c: Comparison) -> bool:
    """True if the size test decides ``c``: every other condition of :func:`pays` holds (the profile form of
    the size test costs a fit per parameter, so it is computed only then)."""
    return pays(dataclasses.replace(c, parameters_beyond_neutral=True))[0]


def least_paying(comparisons):
    """The comparison to drop in a backward step: among those that do not pay, the one with the highest
    dBIC (the least evidence for keeping it); None if every effect pays."""
    failing = [c for c in comparisons if not pays(c)[0]]
    if not failing:
        return None
    return max(failing, key=lambda c: (c.delta_bic, -c.held_out_gain))


def verdict_status(accepted, baseline_gap_significant: bool, final_gap_significant: bool) -> str:
    """``none`` / ``explained`` / ``unexplained`` (see the module docstring)."""
    if final_gap_significant:
        return "unexplained"
    if not accepted:
        return "unexplained" if baseline_gap_significant else "none"
    return "explained"


def stand_ins(signatures: dict, remaining: set) -> dict:
    """Accepted effects that may stand in for missing physics: ``{effect: sorted overlapping cells}`` for every
    effect whose signature (a set of cells, see the module docstring) holds a remaining significant cell."""
    return {e: sorted(cells & remaining) for e, cells in signatures.items() if cells & remaining}


def beyond_neutral(estimates: dict, stderr: dict, neutral: dict, k: float = NEUTRAL_SE) -> bool:
    """True if at least one parameter ``name`` of ``neutral`` has ``|estimates[name] - neutral[name]| >
    k stderr[name]`` (a zero or missing standard error counts as a tiny one: any departure is beyond; an infinite
    one, a parameter the data do not identify (:mod:`.covariance`), is never beyond, nor is a nan one)."""
    return any(abs(estimates[n] - v) > k * max(stderr.get(n, 0.0) or 0.0, 1e-300) for n, v in neutral.items())


def complex_beyond_neutral(value, cov, k: float = NEUTRAL_SE) -> bool:
    """Is the complex amplitude ``value`` = (re, im), neutral 0, with 2 x 2 covariance ``cov``, beyond ``k``
    standard errors of zero? The Wald statistic ``v^T C^-1 v`` against ``(k + 1)^2`` (a radius one
    standard error wider than a single parameter's, for the two dimensions); a singular covariance
    (zero variance in some direction) counts as beyond, an unbounded component (:mod:`.covariance`) carries no
    precision (:func:`complex_wald_statistic`)."""
    return complex_wald_statistic(value, cov) > (k + 1.0) ** 2


def complex_wald_statistic(value, cov) -> float:
    """``v^T C^-1 v`` of the complex amplitude ``value`` = (re, im), neutral 0, with 2 x 2 covariance ``cov``;
    infinite where the covariance is singular. A component with infinite variance (not identified,
    :mod:`.covariance`: zero precision) drops out: the statistic is the identified components' alone (0 if
    neither is identified), so an unbounded standard error never makes the amplitude beyond neutral."""
    v = np.asarray(value, float)
    cov = np.asarray(cov, float)
    ok = np.isfinite(np.diag(cov))
    if not np.all(ok):
        v, cov = v[ok], cov[np.ix_(ok, ok)]
        if v.size == 0:
            return 0.0
    try:
        return float(v @ np.linalg.solve(cov, v))
    except np.linalg.LinAlgError:
        return math.inf


def neutral_threshold(n_parameters: int, k: float = NEUTRAL_SE) -> float:
    """The chi^2 rise beyond which a vector of ``n_parameters`` parameters of one effect lies beyond neutral: ``k^2``
    for one (the Wald rule's k SE, squared), ``(k + 1)^2`` for two (:func:`complex_beyond_neutral`'s radius one SE
    wider for the two dimensions: a tilt's two components are a 2-D vector with neutral 0, like an amplitude)."""
    if n_parameters == 1:
        return k * k
    if n_parameters == 2:
        return (k + 1.0) ** 2
    raise ValueError(f"no size threshold for an effect with {n_parameters} nonlinear parameters (1 or 2 are defined)")


def identified_apart(own_rise: float, own_n: int, other_rise: float, other_n: int, k: float = NEUTRAL_SE) -> bool:
    """The identifiability rule's likelihood-ratio form for a candidate E whose parameters correlate beyond
    COLLINEAR with those of an accepted effect S' in the fit of S + E: True if neither can take the other's place,
    i.e. the chi^2 of S + E rises beyond :func:`neutral_threshold` both with E's ``own_n`` nonlinear parameters at
    neutral (``own_rise``, everything else refitted) and with S''s ``other_n`` at neutral (``other_rise``, E refitted
    too). In the quadratic limit each rise is its effect's Wald statistic with the marginal covariance, which the
    correlation already widens; a nan rise counts as not beyond (:func:`profile_beyond_neutral`)."""
    return profile_beyond_neutral(own_rise, own_n, k) and profile_beyond_neutral(other_rise, other_n, k)


def profile_beyond_neutral(chi2_rise: float, n_parameters: int, k: float = NEUTRAL_SE) -> bool:
    """The likelihood-ratio form of the size test: True if ``chi2_rise`` (chi^2 with the effect's
    ``n_parameters`` nonlinear parameters at neutral and everything else refitted, minus chi^2 at the fit) exceeds
    :func:`neutral_threshold`. In the quadratic limit the rise is the Wald statistic v^T C^-1 v of the
    parameters' departure v from neutral (for one parameter ((estimate - neutral) / SE)^2, the square of what
    :func:`beyond_neutral` compares with ``k``); an infinite rise (no equilibrium at neutral) counts as beyond,
    a nan one as not."""
    return float(chi2_rise) > neutral_threshold(n_parameters, k)


def best_addition(comparisons, current, visited):
    """The forward step: among ``comparisons`` of candidates on top of ``current`` (a tuple of effects),
    those that pay and whose set ``current + (effect,)`` was not visited before, sorted by dBIC (best
    first). The first is added; the others are checked for confounding with it (:func:`confounded`)."""
    good = [c for c in comparisons if pays(c)[0] and frozenset(tuple(current) + (c.effect,)) not in visited]
    return sorted(good, key=lambda c: c.delta_bic)


def backward_step(comparisons, current, visited):
    """The backward step after an addition: ``(effect to drop, reason)``, or ``(None, reason)`` when every
    effect still pays, or when the set left after dropping the least paying one (:func:`least_paying`) was
    visited before (then the selection keeps it: no set is visited twice, so the selection ends)."""
    drop = least_paying(comparisons)
    if drop is None:
        return None, "every accepted effect still pays"
    reduced = frozenset(e for e in current if e != drop.effect)
    if reduced in visited:
        return None, f"{drop.effect} no longer pays ({pays(drop)[1]}) but the set without it was left before: kept"
    return drop.effect, pays(drop)[1]


def are_confounded(delta_bic_difference: float, prediction_change_cosine: float) -> bool:
    """Two qualifying candidates are confounded when their dBIC differ by less than :data:`CONFOUND_BIC`
    or their fitted changes of the prediction are nearly parallel (|cos| > :data:`CONFOUND_COSINE`)."""
    return delta_bic_difference < CONFOUND_BIC or abs(prediction_change_cosine) > CONFOUND_COSINE
