"""Calibrate the baseline, map the gap, try every candidate effect, decide (stepwise selection).

Decision rule (:mod:`.selection`, documented in the report and in docs/diagnosis.md):

* a candidate qualifies when, refitted together with the baseline parameters (and the effects already
  accepted), it pays by :func:`.selection.pays`: BIC = chi^2 + p ln n lower by more than
  :data:`BIC_THRESHOLD`, a significant held-out improvement (fitted on one fold -- alternate speeds and one
  half of the orbit's revolutions -- and predicting the other, both ways, above the chi^2(p_added)
  quantile at 1 - :data:`HELD_OUT_ALPHA`), a parameter beyond 2 SE of neutral (for a nonlinear parameter in
  its profile-likelihood form, :func:`_profile_rise`, where the other rules pass), no collinearity (a
  correlation beyond 0.9 with an accepted effect's parameter, unless, with :data:`.selection.IDENTIFIABILITY`
  "profile", neither can take the other's place: :func:`_identifiability_tested`);
* every candidate's parameters are searched globally (:func:`.search.fit_candidate`: many starts on the
  coarse model, directions around the full circle, sizes log-spaced over their bounds, the end points
  clustered into basins, the best basins refined with their own fine-mesh/nonlinear corrections), so
  candidates are compared at fine-mesh accuracy in their best basin; the qualifying candidate with the
  best BIC is added;
* backward elimination: after every addition each earlier accepted effect is refitted out
  (:func:`_backward_test`) and tested by the same rule given the others; the least paying one is dropped
  while any does not pay; no set of effects is visited twice. Selection stops when no candidate
  qualifies (not merely when the gap map is quiet: a fitted effect has more power than the omnibus cell
  test, e.g. the paper's tilt under a large 3X);
* status (:func:`.selection.verdict_status`): ``none``, ``explained`` (no significant cell left) or
  ``unexplained`` (a significant cell remains, whatever was accepted; then :mod:`.remaining` describes it);
* confounding: two qualifying candidates within :data:`CONFOUND_BIC` of each other, or whose fitted
  changes of the prediction are nearly parallel (|cos| > 0.9), are reported as confounded, with the
  observable/speed cell where their predictions differ most (the measurement that separates them).
"""
from __future__ import annotations

import dataclasses
import math
import os
import time

import numpy as np

from .. import effects as effect_registry
from ..bearing import BearingInputError
from .covariance import identified, variances_of
from .effects import NONLINEAR, EquilibriumFailure, contract_parameters
from .fit import DEFAULT_MESH, FINE_MESH, Problem
from .gap import MODEL_FLOOR, build_observations, direct_coefficient_index, gap_map, with_coefficient_noise_at
from .profile import Interval, parameter_words, profile_interval
from .search import DEAD_START_ERRORS, FINE_FIT_MAX_ITER, FINE_STAGE, MANAGED_STAGES, corrected_fit, fit_candidate
from .result import DiagnosisResult, Round, Verdict
from .remaining import characterised_prediction, describe_remaining, shrinkage
from .selection import (BIC_THRESHOLD, COLLINEAR, CONFOUND_BIC, HELD_OUT_ALPHA, NEUTRAL_SE, SIGNATURE_RMS_Z,
                        IDENTIFIABILITY, Comparison, backward_step, best_addition, beyond_neutral, complex_beyond_neutral,
                        complex_wald_statistic,
                        are_confounded, identified_apart, neutral_threshold, pays, profile_beyond_neutral, size_decides,
                        stand_ins, verdict_status)
from .selection import held_out_threshold as _held_out_thr

__all__ = ["run_diagnosis", "candidate_names", "BIC_THRESHOLD", "HELD_OUT_ALPHA", "CONFOUND_BIC", "ALPHA"]

ALPHA = 0.01
#: ``ROTORBEARING_FINAL_POLISH``: "none" (the default: the selected model's fit as the selection left it) or
#: "firstorder" (the selected model refitted by :data:`POLISH_CYCLES` first-order correction cycles,
#: :func:`.search.corrected_fit` stage "firstorder", toward the fine model's own optimum; the selection itself is
#: unchanged, so is every comparison it made). Meant for a smooth fine model (``ROTORBEARING_FINE_LINEARIZATION=
#: secant``): docs/performance.md, "2026-12-25 (smooth fine model)"
FINAL_POLISH = os.environ.get("ROTORBEARING_FINAL_POLISH", "none").strip().lower()
if FINAL_POLISH not in ("none", "firstorder"):
    raise ValueError(f"ROTORBEARING_FINAL_POLISH must be 'none' or 'firstorder', got {FINAL_POLISH!r}")
POLISH_CYCLES = 6


def candidate_names(candidates=None, has_orbit=True):
    """The candidate effects: ``candidates`` or, if None, every effect registered now (read at call time,
    so an effect registered after import is a candidate), without those that act on the orbit only when
    the folder has none."""
    names = effect_registry.names() if candidates is None else tuple(candidates)
    return [c for c in names if has_orbit or not effect_registry.get(c).needs_orbit()]




def _initial_theta(obs, rig):
    c = rig.radial_clearance_m
    if obs.eq_speeds is not None:
        i = int(np.argmin(obs.eq_speeds))
        x = obs.values[2 * i]
        y = obs.values[2 * i + 1]
        a0 = -1.2 * np.array([x, y])
        n = float(np.hypot(*a0))
        if n > 0.9 * c:
            a0 *= 0.9 * c / n
        if n < 0.05 * c:
            a0 = np.array([-0.5 * c, 0.2 * c])
    else:
        a0 = np.array([-0.5 * c, 0.2 * c])
    return {"a_x": float(a0[0]), "a_y": float(a0[1])}


def _folds(obs):
    f = obs.fold
    return [(f != k, f == k) for k in (0, 1) if np.any(f == k) and np.any(f != k)]


def _held_out(problem, effects, fit, log):
    """Sum over both folds of the held-out chi^2 of ``effects`` fitted on the other fold (with ``fit``'s
    corrections)."""
    total = 0.0
    if fit.corrections is not None:
        problem = problem.with_corrections(fit.corrections)
    for train, test in _folds(problem.obs):
        ff = problem.fit(effects, fit.theta, mask=train, max_iter=2, covariance=False)
        ev = problem.evaluate(ff.theta, effects, mask=test, lin_fixed=ff.lin, solve_lin=False)
        total += ev.chi2
    return total


def _cells_sigma(gm):
    return {f"{c['observable']} @ {c['range']}": round(c["sigma"], 2) for c in gm.cells}


def _parameters_with_ci(effect, fit):
    """Contract parameters, 95 % half-widths and which of them the data identify: 1.96 SE of the nonlinear
    parameters; for the parameters converted from linear ones (the registry's ``from_linear``, e.g. amplitude
    and phase) the delta method on the linear parameters' covariance (:func:`_linear_ci95`). A parameter the
    data do not identify (:mod:`.covariance`) has an infinite half-width (null in diagnosis.json; an angle's
    is pi) and ``identified`` False."""
    entry = effect_registry.get(effect)
    vals = contract_parameters(effect, fit.theta, fit.lin)
    se = fit.stderr()
    seen = fit.identified()
    ci = {p.name: 1.96 * se[p.model_name] for p in entry.nonlinear}
    ident = {p.name: seen[p.model_name] for p in entry.nonlinear}
    if entry.linear_names:
        lin_ci, lin_ident = _linear_ci95(entry, fit.lin, fit.lin_names, fit.lin_cov)
        ci.update(lin_ci)
        ident.update(lin_ident)
    return {k: float(v) for k, v in vals.items()}, {k: float(v) for k, v in ci.items()}, ident


def _linear_ci95(entry, lin, names, cov):
    """95 % half-widths of ``entry.from_linear(lin)`` by the delta method, G C G^T with G the central
    difference Jacobian of the conversion (:func:`_conversion_jacobian`; :func:`.covariance.variances_of`:
    infinite where G weighs a parameter the data do not identify, judged also at the unidentified parameters
    moved off zero, where a conversion like |z| has a kink and G's column is 0); an angle (unit rad) wraps, and
    its half-width is at most pi. Returns ({name: half-width}, {name: identified})."""
    idx = [names.index(n) for n in entry.linear_names]
    C = np.asarray(cov, float)[np.ix_(idx, idx)]
    x0 = np.array([float(lin[n]) for n in entry.linear_names])
    units = {p.name: p.unit for p in entry.parameters}
    keys = list(entry.from_linear(dict(zip(entry.linear_names, x0))))
    var = variances_of(_conversion_jacobian(entry, x0, keys, units), C)
    unseen = ~identified(C)
    if np.any(unseen):  # their values are arbitrary (the data do not fix them): 0 from lstsq's minimum norm
        x1 = np.where(unseen & (x0 == 0), 1.0, x0)
        var[np.any(_conversion_jacobian(entry, x1, keys, units)[:, unseen] != 0, axis=1)] = math.inf
    out, ident = {}, {}
    for i, k in enumerate(keys):
        half = 1.96 * math.sqrt(max(float(var[i]), 0.0))
        out[k] = min(math.pi, half) if units.get(k) == "rad" else half
        ident[k] = math.isfinite(half)
    return out, ident


def _conversion_jacobian(entry, x0, keys, units):
    """Central differences (step 1e-7 of the largest |x0|) of ``entry.from_linear``'s ``keys`` at the linear
    parameters ``x0``; an angle's difference (unit rad) wrapped to (-pi, pi]."""
    scale = max(float(np.max(np.abs(x0))), 1e-300)
    G = np.zeros((len(keys), len(x0)))
    for j in range(len(x0)):
        h = 1e-7 * scale
        up, dn = x0.copy(), x0.copy()
        up[j] += h
        dn[j] -= h
        fu = entry.from_linear(dict(zip(entry.linear_names, up)))
        fd = entry.from_linear(dict(zip(entry.linear_names, dn)))
        for i, k in enumerate(keys):
            d = fu[k] - fd[k]
            if units.get(k) == "rad":
                d = (d + math.pi) % (2 * math.pi) - math.pi
            G[i, j] = d / (2 * h)
    return G


def _baseline_summary(fit, rig):
    se = fit.stderr()
    out = {"misalignment_m": [fit.theta["a_x"], fit.theta["a_y"]],
           "misalignment_ci95_m": [1.96 * se["a_x"], 1.96 * se["a_y"]],
           "chi2": fit.chi2, "n_obs": fit.n_obs, "n_params": fit.n_params}
    if "u_re" in fit.lin:
        u = complex(fit.lin["u_re"], fit.lin["u_im"])
        C = fit.lin_cov[:2, :2]
        a2 = max(abs(u) ** 2, 1e-300)
        if np.all(identified(C)):
            var_a = (u.real**2 * C[0, 0] + u.imag**2 * C[1, 1] + 2 * u.real * u.imag * C[0, 1]) / a2
            var_p = (u.imag**2 * C[0, 0] + u.real**2 * C[1, 1] - 2 * u.real * u.imag * C[0, 1]) / a2**2
        else:  # an unidentified component (:mod:`.covariance`): inf where the gradient weighs it, no 0 * inf
            grad = np.array([[u.real / math.sqrt(a2), u.imag / math.sqrt(a2)], [-u.imag / a2, u.real / a2]])
            var_a, var_p = variances_of(grad, C)  # of |u| and of its phase
        out["unbalance_kg_m"] = abs(u)
        out["unbalance_ci95_kg_m"] = 1.96 * math.sqrt(max(var_a, 0))
        out["unbalance_phase_rad"] = float(np.angle(u))
        out["unbalance_phase_ci95_rad"] = 1.96 * math.sqrt(max(var_p, 0))
        out["unbalance_rig_json_kg_m"] = rig.unbalance_kg_m
    return out


def _significant_parameters(fit, c, k=NEUTRAL_SE, rise=None):
    """True if at least one of candidate ``c``'s parameters differs from its neutral value by > k standard
    errors: its nonlinear parameters by the profile's chi^2 ``rise`` at neutral (:func:`_profile_rise`,
    :func:`.selection.profile_beyond_neutral`) if given, else by the Wald rule (:func:`.selection.beyond_neutral`);
    its linear parameters, pairs ``<stem>_re``/``<stem>_im`` of complex amplitudes with neutral 0, each by
    :func:`.selection.complex_beyond_neutral`."""
    entry = effect_registry.get(c)
    for stem in _complex_stems(entry.linear_names):
        i, j = fit.lin_names.index(f"{stem}_re"), fit.lin_names.index(f"{stem}_im")
        if complex_beyond_neutral([fit.lin[f"{stem}_re"], fit.lin[f"{stem}_im"]], fit.lin_cov[np.ix_([i, j], [i, j])], k):
            return True
    if entry.linear_names and not entry.nonlinear:
        return False
    if rise is not None:
        return profile_beyond_neutral(rise, len(NONLINEAR.get(c, ())), k)
    neutral = {name: v for name, v, *_ in NONLINEAR.get(c, ())}
    return beyond_neutral(fit.theta, fit.stderr(), neutral, k)


#: what a model evaluation or fit raises where the parameters have no solution (no equilibrium, a closed film)
_NO_SOLUTION = (EquilibriumFailure, np.linalg.LinAlgError, BearingInputError)


def _profile_chi2(problem, effects, starts, fixed):
    """chi^2 of ``effects`` with the parameters ``fixed`` held at their values in ``starts`` (the same in every
    start) and every other parameter fitted (at most FINE_FIT_MAX_ITER steps, the problem's corrections), from
    the start with the lower chi^2; inf if no start has an equilibrium. The model's warm starts are put back
    afterwards (:meth:`.effects.DiagnosisModel.warm_state`): where the size test does not change a decision,
    every later number is the same as without it."""
    warm = problem.model.warm_state()
    try:
        return _profile_chi2_from(problem, effects, starts, fixed)
    finally:
        problem.model.restore_warm_state(warm)


def _profile_chi2_from(problem, effects, starts, fixed):
    best = None
    for theta in starts:
        try:
            chi2 = problem.evaluate(theta, effects).chi2
        except _NO_SOLUTION:
            continue
        if best is None or chi2 < best[0]:
            best = (chi2, theta)
    if best is None:
        return math.inf
    try:
        return problem.fit(effects, best[1], fixed=fixed, max_iter=FINE_FIT_MAX_ITER, covariance=False).chi2
    except _NO_SOLUTION:
        return best[0]


def _profile_rise(problem, fit, c, nested_theta):
    """The size test's likelihood-ratio form (:func:`.selection.profile_beyond_neutral`): chi^2 with ``c``'s
    nonlinear parameters at neutral (jointly) and every other parameter refitted, with ``fit``'s own
    corrections, minus ``fit``'s chi^2 (``fit``: of S + c). Two starts, the fit's point and the nested model's
    (``nested_theta``, S's fit: the profile at neutral of a parameter that moved the misalignment far, a large
    groove pressure, lies near S's), the better one fitted."""
    neutral = {name: v for name, v, *_ in NONLINEAR.get(c, ())}
    starts = [{**fit.theta, **neutral}, {**fit.theta, **dict(nested_theta), **neutral}]
    p = problem.with_corrections(fit.corrections)
    return max(_profile_chi2(p, fit.effects, starts, tuple(neutral)) - fit.chi2, 0.0)


def _size_record(fit, c, rise, nested_chi2):
    """What the size test saw (the tried entry's ``size_test``): each nonlinear parameter's Wald statistic
    |estimate - neutral| / SE and, where computed, the profile's chi^2 rise at neutral and its threshold; the
    chi^2 gain over the nested model's own fit (with its own corrections), which differs from the rise by what
    the corrections gave."""
    se = fit.stderr()
    spec = NONLINEAR.get(c, ())
    wald = {name: abs(fit.theta[name] - v) / se[name] if se.get(name) else math.inf for name, v, *_ in spec}
    return dict(method="Wald" if rise is None else "profile likelihood", wald_z=wald, threshold_z=NEUTRAL_SE,
                profile_chi2_rise=rise, profile_threshold=neutral_threshold(len(spec)) if spec else None,
                complex_wald_z=_complex_wald(fit, c), complex_threshold_z=NEUTRAL_SE + 1.0,
                chi2_gain_over_nested_fit=nested_chi2 - fit.chi2)


def _complex_wald(fit, c) -> dict:
    """sqrt(v^T C^-1 v) of each complex amplitude of ``c``'s linear parameters (neutral 0), the statistic
    :func:`.selection.complex_beyond_neutral` compares with its radius; None where the fit has no covariance or it
    is singular."""
    out = {}
    for stem in _complex_stems(effect_registry.get(c).linear_names):
        names = [f"{stem}_re", f"{stem}_im"]
        if fit.lin_cov is None or any(n not in fit.lin_names for n in names):
            out[stem] = None
            continue
        idx = [fit.lin_names.index(n) for n in names]
        stat = complex_wald_statistic([fit.lin[n] for n in names], np.asarray(fit.lin_cov)[np.ix_(idx, idx)])
        out[stem] = math.sqrt(max(stat, 0.0)) if math.isfinite(stat) else None
    return out


def _size_tested(cmp, problem, fit, c, nested):
    """``cmp`` with the size test in its profile form where it decides (:func:`.selection.size_decides`) and
    ``c`` has nonlinear parameters; returns (comparison, the size record)."""
    rise = None
    if NONLINEAR.get(c, ()) and size_decides(cmp):
        rise = _profile_rise(problem, fit, c, nested.theta)
        cmp = dataclasses.replace(cmp, parameters_beyond_neutral=_significant_parameters(fit, c, rise=rise),
                                  size_test="profile likelihood")
    return cmp, _size_record(fit, c, rise, nested.chi2)


def _identifiability_tested(cmp, problem, fit, c, nested, collinear, fits):
    """The identifiability rule in its likelihood-ratio form (:func:`.selection.identified_apart`) for candidate
    ``c`` whose parameters correlate beyond COLLINEAR with accepted effect ``collinear[0]``'s in ``fit`` (of S +
    c; ``nested``: S's fit). Where every other rule but the size test passes, the size test's profile (``c`` at
    neutral, :func:`_size_tested`) and the correlated effect's (it at neutral, ``c`` and the rest refitted, from
    the fit's point and from the model without it if it was fitted, :func:`_profile_rise`) decide; else the
    correlation does, as before. Returns (comparison, size record, identifiability record or None)."""
    other, rho = collinear
    trial, size = _size_tested(dataclasses.replace(cmp, collinear_with=None), problem, fit, c, nested)
    own_rise = size.get("profile_chi2_rise")
    if own_rise is None:  # another rule fails, or c has no nonlinear parameters: the correlation decides (no
        # profile was computed, so ``cmp`` keeps its Wald flag and ``size`` is the Wald record)
        return cmp, size, None
    without = fits.get(tuple(x for x in fit.effects if x != other))
    other_rise = _profile_rise(problem, fit, other, (without or fit).theta)
    n_own, n_other = len(NONLINEAR.get(c, ())), len(NONLINEAR.get(other, ()))
    apart = identified_apart(own_rise, n_own, other_rise, n_other)
    record = dict(correlated_with=other, correlation=rho, method="profile likelihood", own_rise=own_rise,
                  own_threshold=neutral_threshold(n_own), other_rise=other_rise, other_threshold=neutral_threshold(n_other),
                  separated=bool(apart))
    return (trial if apart else dataclasses.replace(trial, collinear_with=other)), size, record


def _parameter_intervals(problem, fit, e, half_widths):
    """95 % intervals of effect ``e``'s nonlinear parameters in ``fit`` (:func:`.profile.profile_interval`: the
    Wald one where the profile is quadratic, else the profile likelihood's, one-sided where the profile does not
    rise by 3.84 within the parameter's search bounds); its linear ones keep the delta method's (Wald).
    ``{contract name: Interval.to_json()}``."""
    p = problem.with_corrections(fit.corrections)
    out = {}
    entry = effect_registry.get(e)
    for par, (name, _, _, lo, hi) in zip(entry.nonlinear, NONLINEAR.get(e, ())):
        est = float(fit.theta[name])
        hw = half_widths.get(par.name, math.inf)
        if lo is None or hi is None:  # no finite bounds to search within: the Wald interval
            out[par.name] = _wald_interval(est, hw)
            continue

        def rise(x, name=name):
            return _profile_chi2(p, fit.effects, [{**fit.theta, name: float(x)}], (name,)) - fit.chi2

        try:
            out[par.name] = profile_interval(rise, est, hw, float(lo), float(hi)).to_json()
        except (ValueError, FloatingPointError, ZeroDivisionError) as exc:  # e.g. an estimate outside its bounds
            out[par.name] = {**_wald_interval(est, hw), "note": f"profile not computed: {exc}"}
    for k, hw in half_widths.items():
        if k not in out:
            v = contract_parameters(e, fit.theta, fit.lin)[k]
            out[k] = _wald_interval(v, hw)
    return out


def _wald_interval(value, half_width):
    """The Wald interval ``value +- half_width`` in the verdict's interval form (:meth:`.profile.Interval.to_json`);
    unbounded (both ends None) where the half-width is not finite (a parameter the data do not identify)."""
    if not math.isfinite(half_width):
        return Interval(lower=None, upper=None, method="Wald").to_json()
    return Interval(lower=value - half_width, upper=value + half_width, method="Wald").to_json()


def _complex_stems(linear_names):
    """``("ff_re", "ff_im", "fb_re", "fb_im")`` -> ``["ff", "fb"]`` (the registry's convention for linear
    parameters: the real and imaginary parts of complex amplitudes)."""
    stems = []
    for n in linear_names:
        stem, part = n.rsplit("_", 1)
        if part not in ("re", "im"):
            raise ValueError(f"linear parameter {n!r}: expected <stem>_re or <stem>_im")
        if stem not in stems:
            stems.append(stem)
    return stems


def _collinear(fit, current, c, limit=COLLINEAR):
    """(accepted effect, correlation) if a parameter of ``c`` is correlated beyond ``limit`` with one of an
    accepted effect's in the joint fit's covariance; else None."""
    if not current or fit.cov is None:
        return None
    own = {s_[0] for s_ in NONLINEAR.get(c, ())}
    R = fit.correlation()  # NaN for a parameter the data do not identify: never collinear
    for e in current:
        theirs = {s_[0] for s_ in NONLINEAR.get(e, ())}
        for i, ni in enumerate(fit.names):
            for j, nj in enumerate(fit.names):
                if ni in own and nj in theirs and abs(R[i, j]) > limit:
                    return e, float(R[i, j])
    return None


def _coefficient_noise_at(problem, pred):
    """``problem`` with the coefficients' noise sigmas at the predicted direct coefficients ``pred``
    (:func:`.gap.with_coefficient_noise_at`; the noise level is rig.json's or the baseline's estimate). The
    measured coefficient holds its own noise draw, which makes a sigma taken from it too small exactly where the
    draw is low, and a cell's chi^2 tail too heavy at doubled noise (docs/diagnosis.md, "Noise sigmas of the
    coefficients"). Every candidate of one round is compared with the same sigmas: this is called at the
    calibrated baseline and at each accepted model only."""
    obs = problem.obs
    if not np.any(direct_coefficient_index(obs) >= 0):
        return problem
    rel = obs.estimated.get("noise_coefficient_rel", problem.rig.noise_coefficient_rel)
    return problem.with_observations(with_coefficient_noise_at(obs, pred, rel))


def _reweighted(problem, fit):
    """``fit`` refitted under ``problem``'s new sigmas; with the managed fine stage (:data:`.search.FINE_STAGE`)
    one correction cycle from its point, whose corrections were computed there (:func:`.search.corrected_fit`),
    so that its chi2 stays the fine model's at its point."""
    if FINE_STAGE not in MANAGED_STAGES:  # the plain stage: a refit with the corrections it had
        return problem.fit(fit.effects, fit.theta, max_iter=4, corrections=fit.corrections)
    return corrected_fit(problem, fit.effects, fit, cycles=1, max_iter=4, covariance=True, start=fit.corrections)


def _accept(problem, current, fits, held_out_of, say):
    """The accepted model ``current``: the mesh uncertainty and the coefficients' noise sigmas
    (:func:`_coefficient_noise_at`) at its fit, its correction cycles to the fixed
    point (so that the next candidates do not gain from them, :func:`.search.corrected_fit`) with the
    covariance, its held-out chi^2. Returns (the problem with the widened sigmas, the fit, its held-out chi^2)."""
    cur = fits[current]
    problem, _ = problem.with_mesh_uncertainty(cur.theta)
    problem = _coefficient_noise_at(problem, cur.pred)
    # every fit in ``fits`` carries the corrections computed at its own point (fit_candidate, corrected_fit)
    cur = corrected_fit(problem, current, cur, max_iter=3, covariance=True,
                        start=cur.corrections if FINE_STAGE in MANAGED_STAGES else None)
    fits[current] = cur
    held_out_of[current] = _held_out(problem, current, cur, say)
    return problem, cur, held_out_of[current]


def _backward_test(problem, current, cur, cur_ho, e, fits, held_out_of, say):
    """Does accepted effect ``e`` still pay given the others? Fits ``current`` without ``e`` (from the
    current fit and its corrections, then with its own corrections at its own fit, as every candidate) and
    compares by the forward rule (:func:`.selection.pays`). Returns the :class:`.selection.Comparison`
    (None if the reduced model fails)."""
    reduced = tuple(x for x in current if x != e)
    own = {s_[0] for s_ in NONLINEAR.get(e, ())}
    try:
        start = {k: v for k, v in cur.theta.items() if k not in own}
        f = problem.fit(reduced, start, max_iter=4, covariance=False, corrections=cur.corrections)
        f = corrected_fit(problem, reduced, f, max_iter=3, covariance=True)
        ho = _held_out(problem, reduced, f, say)
    except Exception as exc:  # noqa: BLE001 - the reduced model has no equilibrium: e is needed, keep it
        say(f"  without {e}: failed ({exc}); kept")
        return None
    fits[reduced], held_out_of[reduced] = f, ho
    cmp = Comparison(effect=e, delta_bic=cur.bic() - f.bic(), held_out_gain=ho - cur_ho,
                     p_added=cur.n_params - f.n_params, parameters_beyond_neutral=_significant_parameters(cur, e))
    cmp, _ = _size_tested(cmp, problem, cur, e, f)
    ok, why = pays(cmp)
    say(f"  {e} given {'+'.join(reduced)}: dBIC {cmp.delta_bic:+.1f}, held-out gain {cmp.held_out_gain:.1f} "
        f"({'still pays' if ok else 'no longer pays: ' + why})")
    return cmp


def _fmt_params(params):
    return ", ".join(f"{k} = {v:.4g}" for k, v in params.items())


def _separating_cell(problem, pa, pb):
    obs = problem.obs
    d = np.abs(pa - pb) / obs.sigma
    cells = {}
    for i, v in enumerate(d):
        if np.isfinite(v):
            cells.setdefault(obs.cell[i], []).append(v)
    best = max(cells.items(), key=lambda kv: math.sqrt(np.mean(np.square(kv[1]))))
    return best[0], float(math.sqrt(np.mean(np.square(best[1])))), float(np.max(best[1]))


def run_diagnosis(folder, *, mesh=DEFAULT_MESH, fine_mesh=FINE_MESH, candidates=None, alpha=ALPHA,
                  nonlinear_orbit=True, log=None):
    """Diagnose a :class:`~rotorbearing.datafolder.MeasurementFolder`; returns (:class:`.result.DiagnosisResult`,
    internals: the observations, the problem and the fits, for the report's plots). ``candidates``: the
    effects to try (None: every registered effect, read now)."""
    t0 = time.perf_counter()
    say = log or (lambda *_: None)
    rig = folder.rig
    obs = build_observations(folder)
    problem = Problem(obs, rig, mesh=mesh, fine_mesh=fine_mesh, nonlinear_orbit=nonlinear_orbit)
    notes = list(folder.notes) + list(obs.notes)
    offered = candidate_names(candidates)
    cands = candidate_names(offered, obs.has_orbit())
    notes += [f"{c} not tried: no orbit" for c in offered if c not in cands]

    # 1. baseline calibration (coarse, then with fine-mesh and nonlinear-orbit corrections to their fixed point)
    base = problem.fit((), _initial_theta(obs, rig), max_iter=15, covariance=False)
    base = corrected_fit(problem, (), base, max_iter=6, covariance=True)
    direct_of = direct_coefficient_index(obs)
    co = np.flatnonzero(direct_of >= 0)
    if co.size and "noise_coefficient_rel" in obs.estimated:
        direct = np.abs(base.pred[direct_of[co]])
        ok = direct > 0  # a full film's K is 0 exactly: its coefficients carry no relative noise to estimate
        rel = (obs.values[co[ok]] - base.pred[co[ok]]) / direct[ok]
        est = math.sqrt(max(np.mean(rel**2) - MODEL_FLOOR["coefficient_rel"] ** 2, 1e-6))
        obs = dataclasses.replace(obs, estimated={**obs.estimated, "noise_coefficient_rel": est})
        notes.append(f"noise_coefficient_rel estimated as {est:.3g} from the baseline residuals (the coefficient "
                     "part of the gap map is then not a test of the baseline, only of structure)")
    if co.size:  # the coefficients' noise is relative to the true direct coefficient: take the calibrated model's
        problem = _coefficient_noise_at(problem.with_observations(obs), base.pred)
        obs = problem.obs
        base = _reweighted(problem, base)
    problem, grown = problem.with_mesh_uncertainty(base.theta)
    obs = problem.obs
    if grown:
        base = _reweighted(problem, base)
    say(f"baseline: a = ({base.theta['a_x'] * 1e6:.2f}, {base.theta['a_y'] * 1e6:.2f}) um, chi2 = {base.chi2:.1f} "
        f"over {obs.n} observations ({time.perf_counter() - t0:.1f} s)")
    gap0 = gap_map(obs, base.z, alpha)
    say("gap: " + gap0.words)

    # 2./3./4. candidates, stepwise selection (forward, then backward elimination after every addition)
    current = ()
    cur = base
    cur_ho = _held_out(problem, current, cur, say)
    baseline_ho = cur_ho
    candidates_out = []
    rounds = []
    confounded = []
    path = []
    gap_now = gap0
    fits = {(): base}
    held_out_of = {(): cur_ho}
    visited = {frozenset()}
    searched = []  # one record per global search (candidate, round, starts, basins, cost)
    while True:
        remaining = [c for c in cands if c not in current]
        if not remaining:
            break
        say(f"round {len(rounds) + 1}: trying {', '.join(remaining)} on top of {'+'.join(current) or 'the baseline'}")
        tried = []
        comparisons = {}  # candidate -> its selection.Comparison on top of current
        at_current = problem.with_corrections(cur.corrections)  # every candidate starts from these corrections

        def attempt(c):
            """Fit candidate ``c`` on top of ``current`` by its global search; its entry in ``tried``."""
            eff = current + (c,)
            try:
                start = dict(cur.theta)
                earlier = [f_ for e_, f_ in fits.items() if e_ and e_[-1] == c]
                if earlier:  # tried in an earlier round: that fit's parameters are one more start
                    for k in (s_[0] for s_ in NONLINEAR.get(c, ())):
                        start[k] = earlier[-1].theta[k]
                f, sres = fit_candidate(at_current, folder.path, current, c, start)
                if sres is not None:
                    searched.append(dict(candidate=c, on_top_of=list(current), n_starts=sres.n_starts,
                                         n_fits=sres.n_fits, basins=len(sres.basins), refined=sres.n_refined,
                                         bearing_solves=sres.bearing_solves, runtime_s=sres.runtime_s))
                    say(f"  {c}: {len(sres.basins)} basin(s) from {sres.n_fits}/{sres.n_starts} starts "
                        f"({sres.runtime_s:.0f} s)")
                ho = _held_out(problem, eff, f, say)
            except Exception as exc:  # noqa: BLE001 - a candidate that cannot be evaluated is reported, not fatal
                tried.append(dict(name=c, error=f"{type(exc).__name__}: {exc}"))
                say(f"  {c}: failed ({exc})")
                return
            held_out_of[eff] = ho
            p_add = f.n_params - cur.n_params
            d_bic = f.bic() - cur.bic()
            red = 1.0 - ho / cur_ho if cur_ho > 0 else 0.0
            collinear = _collinear(f, current, c)
            cmp = Comparison(effect=c, delta_bic=d_bic, held_out_gain=cur_ho - ho, p_added=p_add,
                             parameters_beyond_neutral=_significant_parameters(f, c),
                             collinear_with=collinear[0] if collinear else None)
            if collinear and IDENTIFIABILITY == "profile":
                cmp, size, apart = _identifiability_tested(cmp, problem, f, c, cur, collinear, fits)
                if apart and apart["separated"]:
                    say(f"  {c}: parameters correlated {collinear[1]:+.2f} with {collinear[0]}'s, but neither takes the "
                        f"other's place (chi2 rise {apart['own_rise']:.1f} with {c} at neutral, "
                        f"{apart['other_rise']:.1f} with {collinear[0]} at neutral)")
                    collinear = None
            else:
                cmp, size = _size_tested(cmp, problem, f, c, cur)
                apart = None
            ok, why = pays(cmp)
            comparisons[c] = cmp
            if collinear:
                confounded.append(dict(effects=[collinear[0], c], delta_bic_difference=None,
                                       prediction_change_cosine=None, parameter_correlation=collinear[1],
                                       separating_measurement=effect_registry.separating_measurement(collinear[0], c)
                                       or "a measurement at other speeds or of the film pressure",
                                       note=f"{c} on top of {collinear[0]}: parameters correlated {collinear[1]:+.2f}, "
                                            "not separately identified by these data; not added"))
            gm = gap_map(obs, f.z, alpha)
            params, ci, ident = _parameters_with_ci(c, f)
            entry = dict(name=c, parameters=params, parameters_ci95=ci, parameters_identified=ident, gap_before=_cells_sigma(gap_now),
                         gap_after=_cells_sigma(gm), gap_after_summary=gm.words, held_out_reduction=red,
                         held_out_chi2_before=cur_ho, held_out_chi2_after=ho,
                         held_out_significant=bool(cur_ho - ho > _held_out_thr(p_add)),
                         information_criterion=dict(chi2=f.chi2, aic=f.aic(), bic=f.bic(), delta_aic=f.aic() - cur.aic(),
                                                    delta_bic=d_bic, n_params=f.n_params, n_obs=f.n_obs),
                         qualifies=bool(ok), why_not=why, on_top_of=list(current), size_test=size,
                         misalignment_m=[f.theta["a_x"], f.theta["a_y"]], **({"identifiability": apart} if apart else {}))
            tried[:] = [t for t in tried if t.get("name") != c] + [entry]
            fits[eff] = f
            say(f"  {'+'.join(eff)}: dBIC {d_bic:+.1f}, held-out chi2 {cur_ho:.1f} -> {ho:.1f} (reduction {red:+.3f}) "
                f"({'qualifies' if ok else 'no: ' + why}) params {_fmt_params(params)}")

        for c in remaining:
            attempt(c)
        rounds.append(dict(on_top_of=list(current), tried=tried, backward=[]))
        if not current:
            candidates_out = tried
        ranked = best_addition([comparisons[t["name"]] for t in tried if t["name"] in comparisons], current, visited)
        if not ranked:
            break
        entry_of = {t["name"]: t for t in tried}
        best = entry_of[ranked[0].effect]
        for other in (entry_of[c.effect] for c in ranked[1:]):
            fa, fb = fits[current + (best["name"],)], fits[current + (other["name"],)]
            da = (fa.pred - cur.pred) / obs.sigma
            db = (fb.pred - cur.pred) / obs.sigma
            ok = np.isfinite(da) & np.isfinite(db)
            cosang = float(np.dot(da[ok], db[ok]) / max(np.linalg.norm(da[ok]) * np.linalg.norm(db[ok]), 1e-300))
            if are_confounded(other["information_criterion"]["delta_bic"] - best["information_criterion"]["delta_bic"], cosang):
                cell, rms, mx = _separating_cell(problem, fa.pred, fb.pred)
                hint = effect_registry.separating_measurement(best["name"], other["name"])
                confounded.append(dict(
                    effects=[best["name"], other["name"]], delta_bic_difference=other["information_criterion"]["delta_bic"]
                    - best["information_criterion"]["delta_bic"], prediction_change_cosine=cosang,
                    separating_measurement=f"{cell[0]} at {cell[1]} (the two fitted models differ there by rms "
                                           f"{rms:.1f} sigma, max {mx:.1f} sigma)" + (f"; also: {hint}" if hint else "")))
        path.append(dict(action="added", effect=best["name"], on_top_of=list(current),
                         delta_bic=best["information_criterion"]["delta_bic"],
                         held_out_gain=best["held_out_chi2_before"] - best["held_out_chi2_after"], reason="qualifies"))
        current = current + (best["name"],)
        visited.add(frozenset(current))
        problem, cur, cur_ho = _accept(problem, current, fits, held_out_of, say)
        obs = problem.obs
        gap_now = gap_map(obs, cur.z, alpha)
        say(f"added {best['name']}: remaining {gap_now.words}")
        # backward elimination: every earlier accepted effect again, given the others (the one just added
        # has passed the same rule on top of them); drop the one that pays least while any does not pay
        while len(current) > 1:
            tests = []
            for e in current[:-1] if path[-1]["action"] == "added" else current:
                t = _backward_test(problem, current, cur, cur_ho, e, fits, held_out_of, say)
                if t is not None:
                    tests.append(t)
            rounds[-1]["backward"] += [dict(effect=t.effect, given=[x for x in current if x != t.effect],
                                            delta_bic=t.delta_bic, held_out_gain=t.held_out_gain, p=t.p_added,
                                            parameters_beyond_neutral=t.parameters_beyond_neutral,
                                            size_test=t.size_test,
                                            pays=pays(t)[0], why_not=pays(t)[1]) for t in tests]
            dropped, why = backward_step(tests, current, visited)
            if dropped is None:
                if tests and not all(pays(t)[0] for t in tests):
                    say("  " + why)
                break
            drop = next(t for t in tests if t.effect == dropped)
            reduced = tuple(x for x in current if x != dropped)
            path.append(dict(action="dropped", effect=drop.effect, on_top_of=list(reduced), delta_bic=drop.delta_bic,
                             held_out_gain=drop.held_out_gain, reason=why))
            current = reduced
            visited.add(frozenset(current))
            cur, cur_ho = fits[current], held_out_of[current]
            gap_now = gap_map(obs, cur.z, alpha)
            say(f"dropped {drop.effect} ({pays(drop)[1]}): remaining {gap_now.words}")
        # no stop on a non-significant gap map alone: a fitted effect has more power than the omnibus cell
        # test (the paper's small tilt under a large 3X shows only through its fit); selection ends when
        # no candidate qualifies, whose tests guard against false alarms
    final = _polished(problem, current, cur, say) if FINAL_POLISH == "firstorder" else cur
    gap_final = gap_map(obs, final.z, alpha)
    status = verdict_status(current, gap0.significant, gap_final.significant)
    remaining_cells = describe_remaining(obs, final.pred, gap_final)
    shrink = shrinkage(obs, base, final, gap0, gap_final)
    # correlations between parameters of different accepted effects
    correlations = []
    if len(current) > 1 and final.cov is not None:
        R = final.correlation()  # NaN (never reported) for a parameter the data do not identify
        for i, ni in enumerate(final.names):
            for j, nj in enumerate(final.names):
                if j > i and abs(R[i, j]) > 0.9:
                    correlations.append(dict(parameters=[ni, nj], correlation=float(R[i, j])))
    standing_in = {}
    if status == "unexplained" and current:
        remaining_set = {(c["observable"], c["range"]) for c in gap_final.cells if c["significant"]}
        standing_in = stand_ins({e: _signature(problem, final, current, e) for e in current}, remaining_set)
    effects_out, stand_in_out = [], []
    for e in current:
        params, ci, ident = _parameters_with_ci(e, final)
        (stand_in_out if e in standing_in else effects_out).append(dict(
            name=e, parameters=params, parameters_ci95=ci, parameters_identified=ident, parameters_interval95=_parameter_intervals(problem, final, e, ci)))
        if e in standing_in:
            stand_in_out[-1]["gap_left_where_it_acts"] = [f"{o} at {r}" for o, r in standing_in[e]]
            say(f"{e} not named: the gap left lies where it acts ({', '.join(stand_in_out[-1]['gap_left_where_it_acts'])})")
    words = _verdict_words(status, effects_out, gap0, gap_final, confounded, remaining_cells, shrink, stand_in_out)
    verdict = Verdict(status=status, effects=[e["name"] for e in effects_out],
                      effect_parameters={e["name"]: e["parameters"] for e in effects_out},
                      details=effects_out, possible_stand_ins=stand_in_out,
                      remaining_gap=gap_final.words if gap_final.significant else "",
                      remaining_cells=remaining_cells, gap_shrinks=shrink, selection_path=path,
                      confounded=confounded, parameter_correlations=correlations, summary=words)
    result = DiagnosisResult(
        folder=str(folder.path), verdict=verdict, baseline=_baseline_summary(base, rig),
        final_misalignment_m=[final.theta["a_x"], final.theta["a_y"]],
        final_misalignment_ci95_m=[1.96 * final.stderr()["a_x"], 1.96 * final.stderr()["a_y"]],
        gap_baseline=gap0, gap_final=gap_final, candidates=candidates_out,
        rounds=tuple(Round(on_top_of=r["on_top_of"], tried=r["tried"], backward=r["backward"]) for r in rounds),
        model=dict(rotor="Laval (model A), two JournalBearings at their axial positions", mesh=list(mesh),
                   correction_mesh=list(fine_mesh) if fine_mesh else None,
                   orbit="linearised harmonic response + frozen nonlinear correction from the A1 model's steady orbit"
                   if nonlinear_orbit else "linearised harmonic response",
                   model_form_floor=MODEL_FLOOR, decision=dict(selection="stepwise (forward, backward elimination)", alpha_familywise=alpha,
                                                              bic_threshold=BIC_THRESHOLD, neutral_se=NEUTRAL_SE,
                                                              held_out_alpha=HELD_OUT_ALPHA, confound_bic=CONFOUND_BIC,
                                                              identifiability=IDENTIFIABILITY, collinear=COLLINEAR,
                                                              search="global multi-start (diagnosis.search)"),
                   corrections=problem.correction_log),
        noise=dict(noise_position_m=folder.rig.noise_position_m, noise_coefficient_rel=folder.rig.noise_coefficient_rel,
                   estimated=obs.estimated),
        baseline_held_out_chi2=baseline_ho, notes=notes, runtime_s=time.perf_counter() - t0,
        model_evaluations=problem.nfev, bearing_solves=problem.bearing_solves + sum(x["bearing_solves"] for x in searched),
        search=searched,
    )
    internals = dict(obs=obs, problem=problem, base=base, final=final, gap0=gap0, gap_final=gap_final, fits=fits,
                     characterised=characterised_prediction(obs, final.pred, gap_final))
    return result, internals


def _polished(problem, effects, fit, say):
    """``fit`` (of ``effects``) refitted by first-order correction cycles (:data:`FINAL_POLISH`), which start from
    the fine model's chi^2 at ``fit``'s point and accept only decreases of it; ``fit`` itself where they find no
    equilibrium. The slopes are used from the first refit on: at the plain stage's fixed point a zeroth-order refit
    does not move."""
    try:
        polished = corrected_fit(problem, effects, fit, cycles=POLISH_CYCLES, max_iter=FINE_FIT_MAX_ITER,
                                 covariance=True, stop_early=True, stage="firstorder", first_order_within=None)
    except DEAD_START_ERRORS as exc:
        say(f"final polish (first order): no equilibrium ({exc}); the selection's fit kept")
        return fit
    say(f"final polish (first order): fine chi2 {polished.chi2:.2f} (the selection's fit: {fit.chi2:.2f}, its own "
        "corrections)")
    return polished


def _signature(problem, final, current, e):
    """The cells where effect ``e`` acts in the final model: those where setting its parameters to neutral
    (nothing refitted) moves the prediction by more than SIGNATURE_RMS_Z sigma, rms over the cell. Empty if
    the model without it cannot be evaluated (then it cannot be called a stand-in)."""
    others = tuple(x for x in current if x != e)
    theta = dict(final.theta)
    for name, neutral, *_ in NONLINEAR.get(e, ()):
        theta[name] = neutral
    linear = effect_registry.get(e).linear_names
    lin = {k: (0.0 if k in linear else v) for k, v in final.lin.items()}
    try:  # an effect with linear parameters keeps them in the model, at zero
        without = problem.with_corrections(final.corrections).evaluate(theta, current if linear else others, lin_fixed=lin,
                                   solve_lin=False)
    except Exception:  # noqa: BLE001 - no equilibrium without it
        return set()
    obs = problem.obs
    dz = (final.pred - without.pred) / obs.sigma
    dz = np.where(np.isfinite(dz), dz, 0.0)
    cells = {}
    for i, key in enumerate(obs.cell):
        cells.setdefault(key, []).append(dz[i])
    return {key for key, v in cells.items() if math.sqrt(np.mean(np.square(v))) > SIGNATURE_RMS_Z}


def _verdict_words(status, effects, gap0, gap_final, confounded, remaining_cells, shrink, stand_in=()):
    if status == "none":
        return "No unmodelled effect: the calibrated baseline fits every observable within noise (" + gap0.words + ")."
    parts = []
    if effects:
        parts.append(("Effects that explain the gap: " if status == "explained" else "Effects accepted: ") + "; ".join(
            f"{e['name']} (" + ", ".join(parameter_words(e, k) for k in e["parameters"]) + ")" for e in effects) + ".")
    parts.append("Baseline " + gap0.words + ".")
    if effects or stand_in:
        parts.append(shrink["words"])
    for e in stand_in:
        parts.append(f"Not named although the selection rule accepted it: {e['name']} ("
                     + ", ".join(f"{k} = {v:.4g}" for k, v in e["parameters"].items())
                     + f"); the gap left lies where it acts ({', '.join(e['gap_left_where_it_acts'])}), so it may "
                     "stand in for physics the candidates lack.")
    if status == "unexplained":
        parts.append("Remaining " + gap_final.words + ": no candidate explains it. What remains, and the shape of "
                     "the missing physics: " + " | ".join(c["words"] for c in remaining_cells) + ".")
    for c in confounded:
        parts.append(f"Confounded: {c['effects'][0]} vs {c['effects'][1]}; separate them by {c['separating_measurement']}.")
    return " ".join(parts)
