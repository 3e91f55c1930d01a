"""Calibrate the baseline, map the gap, try every candidate effect, decide (stepwise selection).

Decision rule (:mod:`.selection`, documented in the report and in docs/diagnosis.md):

* a candidate qualifies when, refitted together with the baseline parameters (and the effects already
  accepted), it pays by :func:`.selection.pays`: BIC = chi^2 + p ln n lower by more than
  :data:`BIC_THRESHOLD`, a significant held-out improvement (fitted on one fold -- alternate speeds and one
  half of the orbit's revolutions -- and predicting the other, both ways, above the chi^2(p_added)
  quantile at 1 - :data:`HELD_OUT_ALPHA`), a parameter beyond 2 SE of neutral, no collinearity;
* every candidate is refitted after a refresh of its own fine-mesh/nonlinear corrections at its own fit,
  so candidates are compared at fine-mesh accuracy; the qualifying candidate with the best BIC is added;
* backward elimination: after every addition each earlier accepted effect is refitted out
  (:func:`_backward_test`) and tested by the same rule given the others; the least paying one is dropped
  while any does not pay; no set of effects is visited twice. Selection stops when no candidate
  qualifies (not merely when the gap map is quiet: a fitted effect has more power than the omnibus cell
  test, e.g. the paper's tilt under a large 3X);
* rescue: when no candidate of a round comes near the data (best chi2/n > :data:`RESCUE_CHI2_PER_OBS`),
  the groove pressure is fitted again from a start that does not lean on the (collapsed) baseline
  (:func:`_rescue_fit`); the rescued fit replaces the first one only if its chi^2 is lower;
* status (:func:`.selection.verdict_status`): ``none``, ``explained`` (no significant cell left) or
  ``unexplained`` (a significant cell remains, whatever was accepted; then :mod:`.remaining` describes it);
* confounding: two qualifying candidates within :data:`CONFOUND_BIC` of each other, or whose fitted
  changes of the prediction are nearly parallel (|cos| > 0.9), are reported as confounded, with the
  observable/speed cell where their predictions differ most (the measurement that separates them).
"""
from __future__ import annotations

import math
import time

import numpy as np

from .effects import CANDIDATES, NONLINEAR, EquilibriumFailure, contract_parameters
from .fit import DEFAULT_MESH, FINE_MESH, Problem, _fmt_theta
from .gap import MODEL_FLOOR, build_observations, gap_map
from .remaining import characterised_prediction, describe_remaining, shrinkage
from .selection import (BIC_THRESHOLD, COLLINEAR, HELD_OUT_ALPHA, NEUTRAL_SE, SIGNATURE_RMS_Z, Comparison,
                        least_paying, pays, stand_ins, verdict_status)
from .selection import held_out_threshold as _held_out_thr

__all__ = ["run_diagnosis", "BIC_THRESHOLD", "HELD_OUT_ALPHA", "CONFOUND_BIC", "ALPHA"]

ALPHA = 0.01
CONFOUND_BIC = 6.0

_SEPARATE_HINTS = {
    frozenset(("viscosity_change", "groove_pressure")): (
        "the oil temperature/viscosity directly, or the film pressure at the groove-side edge; in the data, "
        "the coefficients at the highest speeds (viscosity scales K and D at all speeds, the groove pressure "
        "mostly where the film is thin)"),
    frozenset(("angular_misalignment", "viscosity_change")): (
        "the coupling damping d and the equilibrium curve at low speed (tilt changes d at 3-20 rev/s)"),
    frozenset(("angular_misalignment", "groove_pressure")): (
        "the direct damping D and d at low speed, or the axial pressure distribution"),
}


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
    """Sum over both folds of the held-out chi^2 of ``effects`` fitted on the other fold."""
    total = 0.0
    for train, test in _folds(problem.obs):
        ff = problem.fit(effects, fit.theta, mask=train, max_iter=2, covariance=False)
        ev = problem.evaluate(ff.theta, effects, mask=test, lin_fixed=ff.lin, solve_lin=False)
        total += ev.chi2
    return total


def _cells_sigma(gm):
    return {f"{c['observable']} @ {c['range']}": round(c["sigma"], 2) for c in gm.cells}


def _parameters_with_ci(effect, fit):
    """Contract parameters and 95 % half-widths (delta method for amplitude/phase)."""
    theta, lin = fit.theta, fit.lin
    vals = contract_parameters(effect, theta, lin)
    se = fit.stderr()
    ci = {}
    if effect == "angular_misalignment":
        ci = {"tilt_x_rad": 1.96 * se["tilt_x"], "tilt_y_rad": 1.96 * se["tilt_y"]}
    elif effect == "viscosity_change":
        ci = {"factor": 1.96 * se["factor"]}
    elif effect == "groove_pressure":
        ci = {"pressure_Pa": 1.96 * se["pressure"]}
    elif effect == "third_harmonic_excitation":
        C = fit.lin_cov
        names = fit.lin_names
        for key, amp, ph, sgn in (("ff", "forward_amplitude_N", "forward_phase_rad", 1),
                                  ("fb", "backward_amplitude_N", "backward_phase_rad", -1)):
            i, j = names.index(f"{key}_re"), names.index(f"{key}_im")
            re, im = lin[f"{key}_re"], lin[f"{key}_im"]
            vr, vi, cv = C[i, i], C[j, j], C[i, j]
            a2 = max(re * re + im * im, 1e-300)
            var_a = (re * re * vr + im * im * vi + 2 * re * im * cv) / a2
            var_p = (im * im * vr + re * re * vi - 2 * re * im * cv) / a2**2
            ci[amp] = 1.96 * math.sqrt(max(var_a, 0))
            ci[ph] = min(math.pi, 1.96 * math.sqrt(max(var_p, 0)))
    return {k: float(v) for k, v in vals.items()}, {k: float(v) for k, v in ci.items()}


def _baseline_summary(fit, rig):
    se = fit.stderr()
    out = {"misalignment_m": [fit.theta["a_x"], fit.theta["a_y"]],
           "misalignment_ci95_m": [1.96 * se["a_x"], 1.96 * se["a_y"]],
           "chi2": fit.chi2, "n_obs": fit.n_obs, "n_params": fit.n_params}
    if "u_re" in fit.lin:
        u = complex(fit.lin["u_re"], fit.lin["u_im"])
        C = fit.lin_cov[:2, :2]
        a2 = max(abs(u) ** 2, 1e-300)
        var_a = (u.real**2 * C[0, 0] + u.imag**2 * C[1, 1] + 2 * u.real * u.imag * C[0, 1]) / a2
        var_p = (u.imag**2 * C[0, 0] + u.real**2 * C[1, 1] - 2 * u.real * u.imag * C[0, 1]) / a2**2
        out["unbalance_kg_m"] = abs(u)
        out["unbalance_ci95_kg_m"] = 1.96 * math.sqrt(max(var_a, 0))
        out["unbalance_phase_rad"] = float(np.angle(u))
        out["unbalance_phase_ci95_rad"] = 1.96 * math.sqrt(max(var_p, 0))
        out["unbalance_rig_json_kg_m"] = rig.unbalance_kg_m
    return out


#: starting grid of each candidate's nonlinear parameters (the tilt enters evenly -- the two bearings sit
#: symmetric about the disk, so the Laval model's force sum is the same for tilt and -tilt -- and its
#: gradient vanishes at zero tilt: a fit must not start there). Viscosity and groove pressure move the
#: whole equilibrium curve, so at each of their grid points the misalignment is refitted first.
PRESCAN = {
    "angular_misalignment": [dict(tilt_x=5e-4 * math.cos(a), tilt_y=5e-4 * math.sin(a))
                             for a in (0.0, math.pi / 4, math.pi / 2, 3 * math.pi / 4)],
    "viscosity_change": [dict(factor=f) for f in (0.75, 0.9, 1.1, 1.3)],
    "groove_pressure": [dict(pressure=p) for p in (1e4, 3e4, 6e4, 1.2e5)],
}
_PRESCAN_REFIT_A = {"viscosity_change", "groove_pressure"}


def _prescan(problem, effects, c, cur):
    """Best starting point of candidate ``c`` on its grid (other parameters at the current fit)."""
    grid = PRESCAN.get(c)
    theta = dict(cur.theta)
    if not grid:
        return theta
    best, best_chi2 = None, math.inf
    others = tuple(e for e in effects if e != c)
    for g in grid:
        th = {**theta, **g}
        try:
            # a short fit from every grid point (the tilt's objective is rough on the coarse mesh: a single
            # start can stall), the misalignment only for viscosity/groove pressure
            r = problem.fit(others if c in _PRESCAN_REFIT_A else effects, th, max_iter=1, covariance=False)
            th, chi2 = r.theta, r.chi2
        except Exception:  # noqa: BLE001 - e.g. the film closes at a large tilt: skip that start
            continue
        if chi2 < best_chi2:
            best, best_chi2 = th, chi2
    if best is None:  # no grid point beats the current fit: start just off the neutral value
        best = {**theta, **grid[0]}
    return best


#: rescue (see :func:`_rescue_fit`): tried when the best candidate of a round leaves chi2/n above this
#: (the 50-case benchmark: every case whose effects the library holds reaches < 11 in round one, the
#: three groove cases > 0.5 bar stayed at 55-490)
RESCUE_CHI2_PER_OBS = 20.0
RESCUE_MESH = (24, 6)
#: the groove pressure only: a viscosity change scales the film forces without moving the curve's shape,
#: and its rescue start was measured to gain nothing on benchmark cases 4 and 14 (~50 s each)
RESCUE_EFFECTS = ("groove_pressure",)


def _rescue_fit(problem, effects, c, cur, say, cycles=3):
    """Fit candidate ``c`` (:data:`RESCUE_EFFECTS`) again from a start that does not lean on the baseline.

    When the data hold an effect that moves the whole equilibrium curve (a groove pressure above ~0.5
    bar), the baseline can only follow them by moving its misalignment far from the truth (to ~0), and
    the fine-mesh correction frozen there distorts the objective around the truth (benchmark case 4:
    chi2 at the truth 18115 with it, 3463 with none, 138 with the correction at the truth). So: grid
    start of ``c`` on a :data:`RESCUE_MESH` model with NO frozen correction (16 x 3 alone is 21 % off
    in K at 3 rev/s with 0.58 bar; 24 x 6 3.5 %), the misalignment started from the lowest-speed
    equilibrium (as the baseline) and refitted at every grid point; then ``cycles`` refreshes of the
    correction at the fit and refits on the diagnosis model.
    """
    obs, rig = problem.obs, problem.rig
    rp = Problem(obs, rig, mesh=RESCUE_MESH, fine_mesh=None, nonlinear_orbit=False)
    others = tuple(e for e in effects if e != c)
    best = None
    for g in PRESCAN[c]:
        th = {**cur.theta, **_initial_theta(obs, rig), **g}
        try:
            r = rp.fit(others, th, max_iter=3, covariance=False)
            r = rp.fit(effects, r.theta, max_iter=4, covariance=False)
        except Exception:  # noqa: BLE001 - no equilibrium from this start: skip it
            continue
        if best is None or r.chi2 < best.chi2:
            best = r
    problem.nfev += rp.nfev
    if best is None:
        raise EquilibriumFailure("no rescue start has an equilibrium")
    shown = {k: best.theta[k] for k in ("a_x", "a_y", *(s_[0] for s_ in NONLINEAR.get(c, ())))}
    say(f"  {c}: rescue start {_fmt_theta(shown)} (chi2 {best.chi2:.1f} on {RESCUE_MESH[0]}x{RESCUE_MESH[1]}, "
        "no correction)")
    f = best
    for k in range(cycles):
        f = _refit_corrected(problem, effects, f, max_iter=4, covariance=k == cycles - 1)
    return f


def _significant_parameters(fit, c, k=NEUTRAL_SE):
    """True if at least one of candidate ``c``'s parameters differs from its neutral value by > k standard errors."""
    if c == "third_harmonic_excitation":
        C = fit.lin_cov
        names = fit.lin_names
        for key in ("ff", "fb"):
            i, j = names.index(f"{key}_re"), names.index(f"{key}_im")
            v = np.array([fit.lin[f"{key}_re"], fit.lin[f"{key}_im"]])
            try:
                if float(v @ np.linalg.solve(C[np.ix_([i, j], [i, j])], v)) > (k + 1.0) ** 2:
                    return True
            except np.linalg.LinAlgError:
                return True
        return False
    se = fit.stderr()
    for name, neutral, *_ in NONLINEAR.get(c, ()):
        if abs(fit.theta[name] - neutral) > k * max(se.get(name, 0.0), 1e-300):
            return True
    return False


def _collinear(fit, current, c, limit=COLLINEAR):
    """(accepted effect, correlation) if a parameter of ``c`` is correlated beyond ``limit`` with one of an
    accepted effect's in the joint fit's covariance; else None."""
    if not current or fit.cov is None:
        return None
    own = {s_[0] for s_ in NONLINEAR.get(c, ())}
    sd = np.sqrt(np.maximum(np.diag(fit.cov), 1e-300))
    R = fit.cov / np.outer(sd, sd)
    for e in current:
        theirs = {s_[0] for s_ in NONLINEAR.get(e, ())}
        for i, ni in enumerate(fit.names):
            for j, nj in enumerate(fit.names):
                if ni in own and nj in theirs and abs(R[i, j]) > limit:
                    return e, float(R[i, j])
    return None


#: direction offsets of the tilt polish (tilt and -tilt act alike, so a half circle covers all): the near
#: ones are compared on the coarse model; the far ones only count after a comparison at fine-mesh
#: accuracy, since the correction frozen at the current model misjudges points that far away (benchmark
#: case 9: a far direction that looked better on the coarse model was worse after its own correction,
#: chi2 132 against 70; case 26: without the far ones the fit ended 63 deg off, a 9 sigma K gap left)
NEAR_TILT_DIRECTIONS = (-math.pi / 4, -math.pi / 8, math.pi / 8, math.pi / 4)
FAR_TILT_DIRECTIONS = (3 * math.pi / 8, math.pi / 2, 5 * math.pi / 8)


def _polish_tilt(problem, effects, fit, rounds=1, directions=NEAR_TILT_DIRECTIONS, magnitudes=(0.6, 0.8, 1.25, 1.6)):
    """Pattern search on the tilt (magnitude x ``magnitudes``, direction + ``directions``), then LM again: on
    the coarse mesh the cavitation set of a tilted film changes in steps, and LM can stall on the kinks."""
    best = fit
    for _ in range(rounds):
        tx, ty = best.theta["tilt_x"], best.theta["tilt_y"]
        m, phi = math.hypot(tx, ty), math.atan2(ty, tx)
        if m < 1e-5:
            m = 3e-4
        trial = [(m * f, phi) for f in magnitudes] + [(m, phi + d) for d in directions]
        cand, cand_chi2 = None, best.chi2
        for mm, pp in trial:
            th = {**best.theta, "tilt_x": mm * math.cos(pp), "tilt_y": mm * math.sin(pp)}
            try:
                chi2 = problem.evaluate(th, effects).chi2
            except Exception:  # noqa: BLE001 - film closes: skip
                continue
            if chi2 < cand_chi2:
                cand, cand_chi2 = th, chi2
        if cand is None:
            break
        new = problem.fit(effects, cand, max_iter=4, covariance=False)
        if new.chi2 >= best.chi2:
            break
        best = new
    return best


def _refit_corrected(problem, effects, fit, max_iter=3, covariance=True):
    """Refresh the corrections at ``fit`` and refit: the candidate at fine-mesh accuracy."""
    problem.refresh_corrections(fit.theta, fit.lin, effects)
    return problem.fit(effects, fit.theta, max_iter=max_iter, covariance=covariance)


def _far_tilt_check(problem, effects, fit, polished, saved):
    """Search the far tilt directions from ``polished`` (the polished coarse fit) on the same objective as
    the near ones (corrections ``saved``); a far point replaces ``fit`` (``polished`` after its own
    correction) only if it is better after ITS own correction. The problem's corrections are left at the
    returned fit."""
    kept = problem.get_corrections()
    problem.set_corrections(saved)
    far = _polish_tilt(problem, effects, polished, directions=FAR_TILT_DIRECTIONS, magnitudes=())
    if far is not polished:
        other = _refit_corrected(problem, effects, far)
        if other.chi2 < fit.chi2:
            return other
    problem.set_corrections(kept)
    return fit


def _accept(problem, current, fits, corrs, held_out_of, say):
    """The accepted model ``current``: one more correction cycle at its fit (so that the next candidates do
    not gain from it), the mesh uncertainty there, a refit with covariance, its held-out chi^2."""
    problem.set_corrections(corrs[current])
    cur = fits[current]
    problem.refresh_corrections(cur.theta, cur.lin, current)
    problem.update_mesh_uncertainty(cur.theta)
    cur = problem.fit(current, cur.theta, max_iter=3)
    fits[current] = cur
    corrs[current] = problem.get_corrections()
    held_out_of[current] = _held_out(problem, current, cur, say)
    return cur, held_out_of[current]


def _backward_test(problem, current, cur, cur_ho, e, fits, corrs, held_out_of, say):
    """Does accepted effect ``e`` still pay given the others? Fits ``current`` without ``e`` (from the
    current fit, its own corrections at its own fit, as every candidate) and compares by the forward rule
    (:func:`.selection.pays`). Returns the :class:`.selection.Comparison` (None if the reduced model fails);
    the problem's corrections are left at ``current``'s."""
    reduced = tuple(x for x in current if x != e)
    own = {s_[0] for s_ in NONLINEAR.get(e, ())}
    kept = problem.get_corrections()
    try:
        start = {k: v for k, v in cur.theta.items() if k not in own}
        f = problem.fit(reduced, start, max_iter=4, covariance=False)
        f = _refit_corrected(problem, reduced, f)
        corrs[reduced] = problem.get_corrections()
        ho = _held_out(problem, reduced, f, say)
    except Exception as exc:  # noqa: BLE001 - the reduced model has no equilibrium: e is needed, keep it
        say(f"  without {e}: failed ({exc}); kept")
        problem.set_corrections(kept)
        return None
    problem.set_corrections(kept)
    fits[reduced], held_out_of[reduced] = f, ho
    cmp = Comparison(effect=e, delta_bic=cur.bic() - f.bic(), held_out_gain=ho - cur_ho,
                     p_added=cur.n_params - f.n_params, parameters_beyond_neutral=_significant_parameters(cur, e))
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


def run_diagnosis(folder, *, mesh=DEFAULT_MESH, fine_mesh=FINE_MESH, candidates=CANDIDATES, alpha=ALPHA,
                  nonlinear_orbit=True, log=None):
    """Diagnose a :class:`~rotorbearing.datafolder.MeasurementFolder`; returns (result dict, internals)."""
    t0 = time.perf_counter()
    say = log or (lambda *_: None)
    rig = folder.rig
    obs = build_observations(folder)
    problem = Problem(obs, rig, mesh=mesh, fine_mesh=fine_mesh, nonlinear_orbit=nonlinear_orbit)
    notes = list(folder.notes) + list(obs.notes)
    cands = [c for c in candidates if c != "third_harmonic_excitation" or obs.has_orbit()]
    if len(cands) < len(candidates):
        notes.append("third_harmonic_excitation not tried: no orbit")

    # 1. baseline calibration (coarse, then with fine-mesh and nonlinear-orbit corrections, twice)
    base = problem.fit((), _initial_theta(obs, rig), max_iter=15, covariance=False)
    problem.refresh_corrections(base.theta, base.lin, ())
    base = problem.fit((), base.theta, max_iter=6)
    if "noise_coefficient_rel" in obs.estimated:
        co = [i for i in range(obs.n) if obs.kind[i] == "coef"]
        if co:
            direct = obs.sigma_noise[co] / (folder.rig.noise_coefficient_rel or 0.03)
            rel = (obs.values[co] - base.pred[co]) / direct
            est = math.sqrt(max(np.mean(rel**2) - MODEL_FLOOR["coefficient_rel"] ** 2, 1e-6))
            obs.sigma_noise[co] = est * direct
            obs.estimated["noise_coefficient_rel"] = est
            notes.append(f"noise_coefficient_rel estimated as {est:.3g} from the baseline residuals (the coefficient "
                         "part of the gap map is then not a test of the baseline, only of structure)")
            base = problem.fit((), base.theta, max_iter=4)
    if problem.update_mesh_uncertainty(base.theta):
        base = problem.fit((), base.theta, max_iter=4)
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
    corrs = {(): problem.get_corrections()}
    held_out_of = {(): cur_ho}
    visited = {frozenset()}
    while True:
        remaining = [c for c in cands if c not in current]
        if not remaining:
            break
        say(f"round {len(rounds) + 1}: trying {', '.join(remaining)} on top of {'+'.join(current) or 'the baseline'}")
        tried = []
        saved = problem.get_corrections()
        def attempt(c, rescue=False):
            """Fit candidate ``c`` on top of ``current``; its entry in ``tried`` (replaced when rescued)."""
            eff = current + (c,)
            problem.set_corrections(saved)
            try:
                if rescue:
                    f = _rescue_fit(problem, eff, c, cur, say)
                else:
                    earlier = [f_ for e_, f_ in fits.items() if e_ and e_[-1] == c]
                    if earlier:  # tried in an earlier round: warm start from that fit, no new grid scan
                        start = dict(cur.theta)
                        for k in (s_[0] for s_ in NONLINEAR.get(c, ())):
                            start[k] = earlier[-1].theta[k]
                    else:
                        start = _prescan(problem, eff, c, cur)
                    f = problem.fit(eff, start, max_iter=6, covariance=False)
                    tilted = "angular_misalignment" in eff
                    if tilted:
                        f = _polish_tilt(problem, eff, f)
                    polished = f
                    # each candidate is compared at fine-mesh accuracy: its own corrections at its own fit
                    f = _refit_corrected(problem, eff, f)
                    if tilted:
                        f = _far_tilt_check(problem, eff, f, polished, saved)
                if rescue and eff in fits and fits[eff].chi2 <= f.chi2:
                    say(f"  {c}: rescue start no better (chi2 {f.chi2:.1f} vs {fits[eff].chi2:.1f}), kept the first fit")
                    return
                corr_eff = problem.get_corrections()
                ho = _held_out(problem, eff, f, say)
            except Exception as exc:  # noqa: BLE001 - a candidate that cannot be evaluated is reported, not fatal
                if not rescue:
                    tried.append(dict(name=c, error=f"{type(exc).__name__}: {exc}"))
                say(f"  {c}: failed{' (rescue)' if rescue else ''} ({exc})")
                return
            corrs[eff] = corr_eff
            held_out_of[eff] = ho
            p_add = f.n_params - cur.n_params
            d_bic = f.bic() - cur.bic()
            red = 1.0 - ho / cur_ho if cur_ho > 0 else 0.0
            collinear = _collinear(f, current, c)
            cmp = Comparison(effect=c, delta_bic=d_bic, held_out_gain=cur_ho - ho, p_added=p_add,
                             parameters_beyond_neutral=_significant_parameters(f, c),
                             collinear_with=collinear[0] if collinear else None)
            ok, why = pays(cmp)
            if collinear:
                confounded.append(dict(effects=[collinear[0], c], delta_bic_difference=None,
                                       prediction_change_cosine=None, parameter_correlation=collinear[1],
                                       separating_measurement=_SEPARATE_HINTS.get(frozenset((collinear[0], c)), "")
                                       or "a measurement at other speeds or of the film pressure",
                                       note=f"{c} on top of {collinear[0]}: parameters correlated {collinear[1]:+.2f}, "
                                            "not separately identified by these data; not added"))
            gm = gap_map(obs, f.z, alpha)
            params, ci = _parameters_with_ci(c, f)
            entry = dict(name=c, parameters=params, parameters_ci95=ci, gap_before=_cells_sigma(gap_now),
                         gap_after=_cells_sigma(gm), gap_after_summary=gm.words, held_out_reduction=red,
                         held_out_chi2_before=cur_ho, held_out_chi2_after=ho,
                         held_out_significant=bool(cur_ho - ho > _held_out_thr(p_add)),
                         information_criterion=dict(chi2=f.chi2, aic=f.aic(), bic=f.bic(), delta_aic=f.aic() - cur.aic(),
                                                    delta_bic=d_bic, n_params=f.n_params, n_obs=f.n_obs),
                         qualifies=bool(ok), why_not=why, on_top_of=list(current),
                         misalignment_m=[f.theta["a_x"], f.theta["a_y"]], rescued=rescue)
            tried[:] = [t for t in tried if t.get("name") != c] + [entry]
            fits[eff] = f
            say(f"  {'+'.join(eff)}: dBIC {d_bic:+.1f}, held-out chi2 {cur_ho:.1f} -> {ho:.1f} (reduction {red:+.3f}) "
                f"({'qualifies' if ok else 'no: ' + why}) params {_fmt_params(params)}")

        for c in remaining:
            attempt(c)
        # rescue: when no candidate comes near the data (chi2/n > RESCUE_CHI2_PER_OBS), the baseline's
        # misalignment may have collapsed to fit an effect it lacks, and the frozen correction there spoils
        # the landscape for the effects that move the whole curve; start those again without it
        best_chi2_per_obs = min((t["information_criterion"]["chi2"] / t["information_criterion"]["n_obs"]
                                 for t in tried if "information_criterion" in t), default=math.inf)
        if best_chi2_per_obs > RESCUE_CHI2_PER_OBS and any(c in RESCUE_EFFECTS for c in remaining):
            say(f"  no candidate fits (best chi2/n {best_chi2_per_obs:.0f} > {RESCUE_CHI2_PER_OBS:.0f}): "
                f"rescue starts on the {RESCUE_MESH[0]}x{RESCUE_MESH[1]} mesh for {', '.join(RESCUE_EFFECTS)}")
            for c in remaining:
                if c in RESCUE_EFFECTS:
                    attempt(c, rescue=True)
        problem.set_corrections(saved)
        rounds.append(dict(on_top_of=list(current), tried=tried, backward=[]))
        if not current:
            candidates_out = tried
        good = sorted([t for t in tried if t.get("qualifies") and frozenset(current + (t["name"],)) not in visited],
                      key=lambda t: t["information_criterion"]["delta_bic"])
        if not good:
            break
        best = good[0]
        for other in good[1:]:
            fa, fb = fits[current + (best["name"],)], fits[current + (other["name"],)]
            da = (fa.pred - cur.pred) / obs.sigma
            db = (fb.pred - cur.pred) / obs.sigma
            ok = np.isfinite(da) & np.isfinite(db)
            cosang = float(np.dot(da[ok], db[ok]) / max(np.linalg.norm(da[ok]) * np.linalg.norm(db[ok]), 1e-300))
            close = other["information_criterion"]["delta_bic"] - best["information_criterion"]["delta_bic"] < CONFOUND_BIC
            if close or abs(cosang) > 0.9:
                cell, rms, mx = _separating_cell(problem, fa.pred, fb.pred)
                hint = _SEPARATE_HINTS.get(frozenset((best["name"], other["name"])), "")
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
        cur, cur_ho = _accept(problem, current, fits, corrs, held_out_of, say)
        gap_now = gap_map(obs, cur.z, alpha)
        say(f"added {best['name']}: remaining {gap_now.words}")
        # backward elimination: every earlier accepted effect again, given the others (the one just added
        # has passed the same rule on top of them); drop the one that pays least while any does not pay
        while len(current) > 1:
            tests = []
            for e in current[:-1] if path[-1]["action"] == "added" else current:
                t = _backward_test(problem, current, cur, cur_ho, e, fits, corrs, held_out_of, say)
                if t is not None:
                    tests.append(t)
            rounds[-1]["backward"] += [dict(effect=t.effect, given=[x for x in current if x != t.effect],
                                            delta_bic=t.delta_bic, held_out_gain=t.held_out_gain, p=t.p_added,
                                            parameters_beyond_neutral=t.parameters_beyond_neutral,
                                            pays=pays(t)[0], why_not=pays(t)[1]) for t in tests]
            drop = least_paying(tests)
            if drop is None:
                break
            reduced = tuple(x for x in current if x != drop.effect)
            if frozenset(reduced) in visited:
                say(f"  {drop.effect} no longer pays ({pays(drop)[1]}) but {'+'.join(reduced) or 'the baseline'} "
                    "was left before: kept")
                break
            path.append(dict(action="dropped", effect=drop.effect, on_top_of=list(reduced), delta_bic=drop.delta_bic,
                             held_out_gain=drop.held_out_gain, reason=pays(drop)[1]))
            current = reduced
            visited.add(frozenset(current))
            problem.set_corrections(corrs[current])
            cur, cur_ho = fits[current], held_out_of[current]
            gap_now = gap_map(obs, cur.z, alpha)
            say(f"dropped {drop.effect} ({pays(drop)[1]}): remaining {gap_now.words}")
        # no stop on a non-significant gap map alone: a fitted effect has more power than the omnibus cell
        # test (the paper's small tilt under a large 3X shows only through its fit); selection ends when
        # no candidate qualifies, whose tests guard against false alarms
    final = cur
    gap_final = gap_map(obs, final.z, alpha)
    status = verdict_status(current, gap0.significant, gap_final.significant)
    remaining_cells = describe_remaining(obs, final.pred, gap_final)
    shrink = shrinkage(obs, base, final, gap0, gap_final)
    # correlations between parameters of different accepted effects
    correlations = []
    if len(current) > 1 and final.cov is not None:
        sd = np.sqrt(np.maximum(np.diag(final.cov), 1e-300))
        R = final.cov / np.outer(sd, sd)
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
        params, ci = _parameters_with_ci(e, final)
        (stand_in_out if e in standing_in else effects_out).append(dict(name=e, parameters=params, parameters_ci95=ci))
        if e in standing_in:
            stand_in_out[-1]["gap_left_where_it_acts"] = [f"{o} at {r}" for o, r in standing_in[e]]
            say(f"{e} not named: the gap left lies where it acts ({', '.join(stand_in_out[-1]['gap_left_where_it_acts'])})")
    verdict = dict(status=status, effects=[e["name"] for e in effects_out],
                   effect_parameters={e["name"]: e["parameters"] for e in effects_out},
                   details=effects_out, possible_stand_ins=stand_in_out,
                   remaining_gap=gap_final.words if gap_final.significant else "",
                   remaining_cells=remaining_cells, gap_shrinks=shrink, selection_path=path,
                   confounded=confounded, parameter_correlations=correlations)
    words = _verdict_words(status, effects_out, gap0, gap_final, confounded, remaining_cells, shrink, stand_in_out)
    verdict["summary"] = words
    result = dict(
        folder=str(folder.path), verdict=verdict, baseline=_baseline_summary(base, rig),
        final_misalignment_m=[final.theta["a_x"], final.theta["a_y"]],
        final_misalignment_ci95_m=[1.96 * final.stderr()["a_x"], 1.96 * final.stderr()["a_y"]],
        gap_baseline=gap0.to_dict(), gap_final=gap_final.to_dict(), candidates=candidates_out, rounds=rounds,
        model=dict(rotor="Laval (model A), two JournalBearings at their axial positions", mesh=list(mesh),
                   correction_mesh=list(fine_mesh) if fine_mesh else None,
                   orbit="linearised harmonic response + frozen nonlinear correction from one A1 time-domain run"
                   if nonlinear_orbit else "linearised harmonic response",
                   model_form_floor=MODEL_FLOOR, decision=dict(selection="stepwise (forward, backward elimination)", alpha_familywise=alpha,
                                                              bic_threshold=BIC_THRESHOLD, neutral_se=NEUTRAL_SE,
                                                              held_out_alpha=HELD_OUT_ALPHA, confound_bic=CONFOUND_BIC,
                                                              rescue_chi2_per_obs=RESCUE_CHI2_PER_OBS,
                                                              rescue_mesh=list(RESCUE_MESH),
                                                              rescue_effects=list(RESCUE_EFFECTS)),
                   corrections=problem.correction_log),
        noise=dict(noise_position_m=folder.rig.noise_position_m, noise_coefficient_rel=folder.rig.noise_coefficient_rel,
                   estimated=obs.estimated),
        baseline_held_out_chi2=baseline_ho, notes=notes, runtime_s=time.perf_counter() - t0,
        model_evaluations=problem.nfev, bearing_solves=problem.model.n_force_evaluations
        + (problem.fine.n_force_evaluations if problem.fine else 0),
    )
    internals = dict(obs=obs, problem=problem, base=base, final=final, gap0=gap0, gap_final=gap_final, fits=fits,
                     characterised=characterised_prediction(obs, final.pred, gap_final))
    return result, internals


def _signature(problem, final, current, e):
    """The cells where effect ``e`` acts in the final model: those where setting its parameters to neutral
    (nothing refitted) moves the prediction by more than SIGNATURE_RMS_Z sigma, rms over the cell. Empty if
    the model without it cannot be evaluated (then it cannot be called a stand-in)."""
    others = tuple(x for x in current if x != e)
    theta = dict(final.theta)
    for name, neutral, *_ in NONLINEAR.get(e, ()):
        theta[name] = neutral
    lin = {k: (0.0 if e == "third_harmonic_excitation" and k[:2] in ("ff", "fb") else v) for k, v in final.lin.items()}
    try:
        without = problem.evaluate(theta, others if e != "third_harmonic_excitation" else current, lin_fixed=lin,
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
            f"{e['name']} (" + ", ".join(f"{k} = {v:.4g} +- {e['parameters_ci95'].get(k, float('nan')):.2g}"
                                         for k, v in e["parameters"].items()) + ")" for e in effects) + ".")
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
