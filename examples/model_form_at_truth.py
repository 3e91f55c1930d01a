"""The diagnosis's own prediction at a generated folder's TRUE parameters: is there a model-form gap at the truth?

    python examples/model_form_at_truth.py FOLDER [--noise-free] [--fit] [--extra-mesh 128x16] [--json OUT.json]
    python examples/model_form_at_truth.py FOLDER OUT_DIR --twin    # FOLDER's noise-free twin (from its truth.json)
    python examples/model_form_at_truth.py OUT_DIR --benchmark-case S I COMBINATIONS [--twin]
        # case I of `rotorbearing blind-benchmark --seed S --combinations COMBINATIONS` (its generation settings and
        # noise seed S + I: the benchmark's folder, bit for bit), or with --twin its noise-free twin; writes and stops
    python examples/model_form_at_truth.py - --table A.json A_nf.json ...   # markdown tables of --json outputs

Evaluates the diagnosis's model (:class:`rotorbearing.diagnosis.fit.Problem`: coarse 16x3 with its frozen
corrections) at the truth of ``FOLDER`` (truth.json: misalignment, effects) and prints the gap map there (the
diagnosis's family-wise Holm rule, :func:`rotorbearing.diagnosis.gap.gap_map`), chi^2 / n and per observable the
largest |z|. The parameters are set as follows:

* nonlinear (a_x, a_y and the effects' model parameters): the truth's (``Effect.to_model``);
* linear (unbalance u, 3X forces ff, fb): the truth's (``u = unbalance_kg_m`` of rig.json, real: t = 0 when the
  unbalance points along +x; ``ff = Ff exp(i phi_f)``, ``fb = Fb exp(-i phi_b)``), printed as "lin fixed"; and,
  as every diagnosis evaluation does, solved by weighted least squares given the rest ("lin solved");
* corrections: :meth:`Problem.corrections_at` at the truth (fine mesh 64x12 minus coarse 16x3, and the nonlinear
  orbit correction at the true u and 3X forces): at their own point the corrected coarse model IS the fine mesh's
  prediction for equilibria and coefficients;
* sigmas: as at an accepted model of the diagnosis: the model floors (:data:`.gap.MODEL_FLOOR`), the mesh
  uncertainty of the check meshes at the truth (:meth:`Problem.with_mesh_uncertainty`; the diagnosis takes the
  maximum over its baseline and every accepted model, so its sigmas are at least these), the coefficients' noise
  relative to the predicted direct coefficient (:func:`.gap.with_coefficient_noise_at`).

``--noise-free``: FOLDER is a noise-free twin (rig.json noise 0): the sigmas are those of the benchmark's noise
(:data:`rotorbearing.virtual_rig.NOISE_POSITION_M`, ``NOISE_COEFFICIENT_REL``, or ``--noise-position-m``,
``--noise-coefficient-rel``), so z is the model-form bias in units of the sigma the diagnosis states for the noisy
folder. For each cell it also prints the expected significance with unit-variance noise (chi^2 = n + lambda, lambda
the twin's chi^2) and the probability that such noise + this bias makes the cell significant at the first Holm step
(noncentral chi^2); both overstate the noise, whose share of sigma is below 1 where the floors are stated
(:func:`false_alarms` draws it as it is, for the whole folder).

``--fit``: also the fit of the true effects started at the truth, as the diagnosis makes an accepted model
(:func:`fit_from_truth`: what a perfect search would end with). ``--extra-mesh NCxNA``: also that mesh's prediction
at the truth against the fine mesh (e.g. 128x16, the virtual rig's default truth mesh).

Decomposition (coefficient cells): the data mesh's own prediction (the benchmark's truth mesh
:data:`rotorbearing.diagnosis.blind.GEN_MESH`, same kernel, at the truth) splits ``data - prediction`` into noise
(``data - data mesh``, zero for a twin: a check of this script) and the meshes' difference
(``data mesh - fine mesh``), which is compared with the stated sigma_model (floor and check meshes).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import scipy.stats

from rotorbearing import effects as registry
from rotorbearing.datafolder import read_folder, read_truth, truth_effects
from rotorbearing.diagnosis import blind, limit_blas_threads
from rotorbearing.diagnosis.decide import ALPHA
from rotorbearing.diagnosis.effects import DiagnosisModel
from rotorbearing.diagnosis.fit import Problem
from rotorbearing.diagnosis.gap import MODEL_FLOOR, build_observations, direct_coefficient_index, gap_map, with_coefficient_noise_at
from rotorbearing.virtual_rig import NOISE_COEFFICIENT_REL, NOISE_POSITION_M

def true_parameters(truth: dict, rig):
    """(effects, theta, lin) of a truth dict: the diagnosis's nonlinear and linear parameters at the truth."""
    eff = truth_effects(truth)
    order = [n for n in registry.names() if n in eff]  # the registry's order (a diagnosis names them in any)
    a = truth["misalignment_m"]
    theta = {"a_x": float(a[0]), "a_y": float(a[1])}
    for name in order:
        theta.update(registry.get(name).to_model(eff[name]))
    lin = {"u_re": float(rig.unbalance_kg_m), "u_im": 0.0}
    for name in order:
        entry = registry.get(name)
        if entry.linear_names:
            if entry.to_linear is None:
                raise SystemExit(f"effect {name!r} is fitted as linear amplitudes {entry.linear_names} but its "
                                 "registry entry has no to_linear: its truth cannot be set")
            lin.update(entry.to_linear({**entry.neutral, **eff[name]}))
    return tuple(order), theta, lin


def problem_at_truth(folder, effects, theta, lin, noise_rel):
    """The diagnosis's problem with its corrections and sigmas at the truth (see the module docstring)."""
    obs = build_observations(folder)
    problem = Problem(obs, folder.rig)
    problem = problem.with_corrections(problem.corrections_at(theta, lin, effects))
    first = problem.evaluate(theta, effects, lin_fixed=lin, solve_lin=False)
    problem, _ = problem.with_mesh_uncertainty(theta)
    if np.any(direct_coefficient_index(problem.obs) >= 0):
        problem = problem.with_observations(with_coefficient_noise_at(problem.obs, first.pred, noise_rel))
    return problem


def data_mesh_prediction(problem, theta, mesh):
    """Equilibrium and coefficient predictions of the data's own mesh at ``theta`` (NaN for the orbit)."""
    model = DiagnosisModel(problem.rig, mesh)
    full = np.ones(problem.obs.n, bool)
    state = model.solve(theta, problem.obs.speeds_needed(full))
    pred, *_ = problem._predict_state(model, state, full)
    return pred


def cell_rows(gm, noise_free, n_cells):
    rows = []
    for c in gm.cells:
        r = dict(observable=c["observable"], range=c["range"], n=c["n"], chi2=c["chi2"], sigma=c["sigma"],
                 rms_z=c["rms_z"], max_z=c["max_z"], significant=c["significant"])
        if noise_free:  # the bias as a noncentrality: what noise + this bias gives
            n, lam = c["n"], c["chi2"]
            r["sigma_with_noise"] = float(max(0.0, scipy.stats.norm.isf(scipy.stats.chi2.sf(n + lam, n))))
            thr = scipy.stats.chi2.isf(ALPHA / n_cells, n)
            r["p_flagged_first_step"] = float(scipy.stats.ncx2.sf(thr, n, lam)) if lam > 0 else ALPHA / n_cells
        rows.append(r)
    return rows


def false_alarms(obs, bias, draws=20000, seed=1):
    """The gap map's family-wise false-alarm rate at the truth when the rig's noise is added to the noise-free
    twin's residuals ``bias`` (z units): z = bias + (sigma_noise / sigma) e, e standard normal per observation
    (the data's noise; the floors and the mesh uncertainty are stated, not drawn). A folder has a significant cell
    under Holm iff its smallest p-value is <= alpha / m. The same draws with bias 0 give the rate of a perfect
    model. The linear parameters' refit to the noise (unbalance, 3X) is not redone: it would lower the orbit
    cells' chi^2, so the rates are upper bounds there."""
    keys = list(dict.fromkeys(obs.cell))
    index = np.array([keys.index(c) for c in obs.cell])
    n = np.bincount(index, minlength=len(keys))
    r = obs.sigma_noise / obs.sigma
    out = {}
    first = np.zeros(len(keys))
    for label, b in (("bias", np.asarray(bias, float)), ("zero", np.zeros(obs.n))):
        rng = np.random.default_rng(seed)  # the same draws for both: the difference is the bias's
        hits = 0
        for start in range(0, draws, 2000):
            k = min(2000, draws - start)
            z = b + r * rng.standard_normal((k, obs.n))
            chi2 = np.zeros((k, len(keys)))
            np.add.at(chi2.T, index, (z**2).T)
            p = scipy.stats.chi2.sf(chi2, n)
            sig = p.min(axis=1) <= ALPHA / len(keys)
            hits += int(sig.sum())
            if label == "bias":
                np.add.at(first, p.argmin(axis=1)[sig], 1)
        out[f"rate_{label}"] = hits / draws
    top = sorted(((f"{keys[j][0]} {keys[j][1]}", first[j] / draws) for j in range(len(keys)) if first[j]),
                 key=lambda kv: -kv[1])[:3]
    return dict(draws=draws, rate_bias=out["rate_bias"], rate_zero=out["rate_zero"], top_cells=top)


def fit_from_truth(problem, effects, theta, lin):
    """The fit of the true effects from the truth, as the diagnosis makes an accepted model's (a coarse fit with the
    corrections at the truth, the correction cycles, the mesh uncertainty and the coefficients' noise sigmas at its
    point, the cycles again with the covariance: :func:`.decide._accept`); what a perfect search would end with."""
    from rotorbearing.diagnosis.search import corrected_fit

    fit = problem.fit(effects, theta, max_iter=10, lin0=lin, covariance=False)
    fit = corrected_fit(problem, effects, fit, max_iter=3, covariance=False)
    problem, _ = problem.with_mesh_uncertainty(fit.theta)
    problem = problem.with_observations(with_coefficient_noise_at(problem.obs, fit.pred,
                                                                  problem.rig.noise_coefficient_rel))
    fit = corrected_fit(problem, effects, fit, max_iter=3, covariance=True)
    gm = gap_map(problem.obs, fit.z, ALPHA)
    se = fit.stderr()
    moves = {n: float((fit.theta[n] - theta[n]) / se[n]) if se[n] > 0 else float("nan") for n in fit.names}
    if "tilt_x" in moves and (fit.theta["tilt_x"] * theta["tilt_x"] + fit.theta["tilt_y"] * theta["tilt_y"]) < 0:
        moves.update({n: float((fit.theta[n] + theta[n]) / se[n]) for n in ("tilt_x", "tilt_y")})  # the sign is not seen
    # the fine model at the truth under the fit's sigmas: corrections refreshed at the truth (the fit's chi2 is the
    # fine model's at its point, up to its last cycle)
    at_truth = problem.with_corrections(problem.corrections_at(theta, lin, effects))
    chi2_truth = at_truth.evaluate(theta, effects).chi2
    lin_fit = {k: v for k, v in fit.lin.items() if k != "_cov"}
    chi2_fit_fine = problem.with_corrections(problem.corrections_at(fit.theta, lin_fit, effects)).evaluate(
        fit.theta, effects).chi2
    print(f"\n[fit from the truth] chi2 {fit.chi2:.1f}, {chi2_fit_fine:.1f} with the corrections refreshed at its point "
          f"(the truth under the same sigmas, corrections at the truth: {chi2_truth:.1f}); {gm.words}")
    print("  moves from the truth in SE: " + ", ".join(f"{n} {v:+.2f}" for n, v in moves.items()))
    return dict(chi2=fit.chi2, chi2_fine_at_fit=chi2_fit_fine, chi2_truth_same_sigmas=chi2_truth, words=gm.words, significant=gm.significant,
                cells=[{k: c[k] for k in ("observable", "range", "n", "chi2", "sigma", "significant")} for c in gm.cells],
                moves_se=moves, theta={k: float(v) for k, v in fit.theta.items()})


def family_max(obs, z):
    out = {}
    for i in range(obs.n):
        fam = obs.kind[i]
        key = obs.observable[i] if fam != "orbit" else obs.observable[i].split()[0]
        if abs(z[i]) > abs(out.get(key, (0.0,))[0]):
            out[key] = (float(z[i]), float(obs.speed[i]))
    return out


def decompose(problem, ev, data_pred, cells, extra_pred=None):
    """Per coefficient / equilibrium observation of ``cells``: data, predictions, sigmas (in units of the scale:
    hypot(direct, cross) for coefficients, um for positions)."""
    obs = problem.obs
    out = []
    for i in range(obs.n):
        if obs.kind[i] == "orbit" or obs.cell[i] not in cells:
            continue
        s, name = obs.component[i]
        if obs.kind[i] == "coef":
            j = [k for k in range(obs.n) if obs.kind[k] == "coef" and obs.component[k][0] == s]
            vals = {obs.observable[k]: ev.pred[k] for k in j}
            d, c = ("K", "k") if name in ("K", "k") else ("D", "d")
            scale = math.hypot(vals[d], vals[c])
        else:
            scale = 1e-6
        out.append(dict(obs=name, speed=float(s), range=obs.cell[i][1], scale=scale, data=float(obs.values[i]), fine=float(ev.pred[i]),
                        data_mesh=float(data_pred[i]), z=float(ev.z[i]),
                        extra_mesh=None if extra_pred is None else float(extra_pred[i]),
                        sigma_noise=float(obs.sigma_noise[i]), sigma_model=float(obs.sigma_model[i]),
                        mesh_unc=float(problem.mesh_uncertainty[i]), sigma=float(obs.sigma[i])))
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("folder")
    p.add_argument("out_dir", nargs="?", help="with --twin: the twin's folder")
    p.add_argument("--twin", action="store_true", help="write FOLDER's noise-free twin to OUT_DIR and stop")
    p.add_argument("--noise-free", action="store_true")
    p.add_argument("--noise-position-m", type=float, default=NOISE_POSITION_M)
    p.add_argument("--noise-coefficient-rel", type=float, default=NOISE_COEFFICIENT_REL)
    p.add_argument("--json", help="write the numbers here")
    p.add_argument("--benchmark-case", nargs=3, metavar=("S", "I", "COMBINATIONS"),
                   help="write case I of the blind benchmark's seed S and COMBINATIONS to the folder given "
                        "(noise seed S + I; with --twin noise-free) and stop")
    p.add_argument("--table", nargs="+", metavar="JSON", help="print markdown tables of --json outputs (a folder's "
                   "and its twin's: NAME.json and NAME_nf.json) and stop; FOLDER is then a label")
    p.add_argument("--extra-mesh", type=lambda t: tuple(int(v) for v in t.lower().split("x")), default=None,
                   help="NCxNA: also the prediction of this mesh at the truth (e.g. 128x16, the virtual rig's default "
                        "truth mesh), against the fine mesh")
    p.add_argument("--fit", action="store_true", help="also the diagnosis's fit of the true effects started at the "
                   "truth (a perfect search): its gap map and its parameters' moves from the truth in standard errors")
    ns = p.parse_args(argv)
    if ns.table:
        return print_tables(ns.table)
    limit_blas_threads()
    if ns.benchmark_case:
        return _write_benchmark_case(*ns.benchmark_case, ns.folder, ns.twin)
    truth = read_truth(ns.folder)
    if ns.twin:
        rig = read_folder(ns.folder).rig
        _generate(ns.out_dir, truth_effects(truth), truth["misalignment_m"], 0, True, rig)
        print(f"wrote the noise-free twin of {ns.folder} to {ns.out_dir}")
        return 0
    t0, c0 = time.perf_counter(), time.process_time()
    folder = read_folder(ns.folder)
    if ns.noise_free:
        folder = dataclasses.replace(folder, rig=folder.rig.replace(noise_position_m=ns.noise_position_m,
                                                                    noise_coefficient_rel=ns.noise_coefficient_rel))
    rig = folder.rig
    effects, theta, lin = true_parameters(truth, rig)
    problem = problem_at_truth(folder, effects, theta, lin, rig.noise_coefficient_rel)
    obs = problem.obs
    ev_fixed = problem.evaluate(theta, effects, lin_fixed=lin, solve_lin=False)
    ev_solved = problem.evaluate(theta, effects)
    data_pred = data_mesh_prediction(problem, theta, blind.GEN_MESH)
    extra_pred = data_mesh_prediction(problem, theta, ns.extra_mesh) if ns.extra_mesh else None
    report = dict(folder=str(ns.folder), noise_free=ns.noise_free, effects=list(effects),
                  theta={k: float(v) for k, v in theta.items()}, lin_true=lin,
                  lin_solved={k: float(v) for k, v in ev_solved.lin.items() if k != "_cov"})
    print(f"{ns.folder}: truth {'+'.join(effects) or 'none'}; a = ({theta['a_x'] * 1e6:.2f}, {theta['a_y'] * 1e6:.2f}) um; "
          + ", ".join(f"{k}={v:.4g}" for k, v in theta.items() if not k.startswith("a_"))
          + ("; noise-free twin, sigmas at noise %g m / %g rel" % (ns.noise_position_m, ns.noise_coefficient_rel)
             if ns.noise_free else ""))
    for label, ev in (("lin fixed", ev_fixed), ("lin solved", ev_solved)):
        gm = gap_map(obs, ev.z, ALPHA)
        rows = cell_rows(gm, ns.noise_free, len(gm.cells))
        fam = family_max(obs, ev.z)
        report[label] = dict(chi2=ev.chi2, n=obs.n, words=gm.words, cells=rows, family_max_z=fam)
        print(f"\n[{label}] chi2/n = {ev.chi2:.1f}/{obs.n} = {ev.chi2 / obs.n:.2f}; {gm.words}")
        print("  largest |z| per observable: " + ", ".join(f"{k} {v[0]:+.1f} ({v[1]:g})" for k, v in fam.items()))
        if label == "lin fixed" or ns.noise_free:
            print(f"  {'cell':<22} {'n':>3} {'chi2':>7} {'sigma':>6} {'rms z':>6} {'max z':>6}"
                  + ("  sig+noise P(flag)" if ns.noise_free else "") + "  significant")
            for r in rows:
                print(f"  {r['observable'] + ' ' + r['range']:<22} {r['n']:>3} {r['chi2']:7.1f} {r['sigma']:6.2f} "
                      f"{r['rms_z']:6.2f} {r['max_z']:+6.2f}"
                      + (f"  {r['sigma_with_noise']:9.2f} {r['p_flagged_first_step']:6.3f}" if ns.noise_free else "")
                      + f"  {'YES' if r['significant'] else ''}")
    report["observations"] = dict(cell=[list(c) for c in obs.cell], z_fixed=ev_fixed.z.tolist(),
                                  z_solved=ev_solved.z.tolist(), noise_share=(obs.sigma_noise / obs.sigma).tolist())
    if ns.noise_free:
        mc = false_alarms(obs, ev_solved.z)
        report["false_alarms"] = mc
        print(f"\n  folders with a significant cell (Holm {ALPHA:g}) when the rig's noise is added to this bias "
              f"({mc['draws']} draws, lin solved): {100 * mc['rate_bias']:.2f} %; without the bias {100 * mc['rate_zero']:.2f} %"
              "; most often " + ", ".join(f"{k} {100 * v:.2f} %" for k, v in mc["top_cells"]))
    cells = {(o, r) for o, r in obs.cell if o in ("D", "d", "K", "k")}
    dec = decompose(problem, ev_fixed, data_pred, cells, extra_pred)
    report["decomposition"] = dec
    print("\n  coefficient observations (per cent of hypot(direct, cross)): data - fine, data - data mesh "
          f"{blind.GEN_MESH}, data mesh - fine; sigma_noise, sigma_model (floor / check meshes), z")
    for r in dec:
        if r["obs"] not in ("D", "K") or r["speed"] < 20:
            continue
        sc = 100.0 / r["scale"]
        print(f"  {r['obs']} {r['speed']:5g}  {sc * (r['data'] - r['fine']):+6.2f} {sc * (r['data'] - r['data_mesh']):+6.2f} "
              f"{sc * (r['data_mesh'] - r['fine']):+6.2f}   noise {sc * r['sigma_noise']:5.2f} model {sc * r['sigma_model']:5.2f}"
              f" (mesh {sc * r['mesh_unc']:5.2f})  z {r['z']:+5.2f}"
              + (f"   {ns.extra_mesh} - fine {sc * (r['extra_mesh'] - r['fine']):+6.2f}" if ns.extra_mesh else ""))
    if ns.fit:
        report["fit_from_truth"] = fit_from_truth(problem, effects, theta, lin)
    report["bearing_solves"] = int(problem.bearing_solves)
    report["cpu_s"] = time.process_time() - c0
    print(f"\n{problem.bearing_solves} bearing solves (diagnosis model), {time.process_time() - c0:.1f} s CPU, "
          f"{time.perf_counter() - t0:.1f} s wall")
    if ns.json:
        Path(ns.json).write_text(json.dumps(report, indent=1, default=float))
    return 0


def _truth_words(rep):
    t = rep["theta"]
    parts = []
    if "tilt_x" in t:
        parts.append(f"tilt {math.hypot(t['tilt_x'], t['tilt_y']) * 1e3:.2f} mrad")
    if "pressure" in t:
        parts.append(f"groove {t['pressure'] / 1e5:.2f} bar")
    if "factor" in t:
        parts.append(f"visc x{t['factor']:.3f}")
    if "ff_re" in rep["lin_true"]:
        parts.append(f"3X {abs(complex(rep['lin_true']['fb_re'], rep['lin_true']['fb_im'])):.1f} N")
    return ", ".join(parts) or "none"


def _cell(rep, obs, rng_prefix):
    return next((c for c in rep["lin solved"]["cells"] if c["observable"] == obs and c["range"].startswith(rng_prefix)),
                None)


def print_tables(paths):
    """Markdown tables of this script's --json outputs: per folder the noisy folder's gap map at the truth and its
    noise-free twin's bias; then, over the twins, the largest |data mesh - fine mesh| per coefficient cell in
    units of the stated sigma_model, of the floor alone, and of the full sigma."""
    reps = {Path(p).stem: json.loads(Path(p).read_text()) for p in paths}
    names = sorted(n for n in reps if not n.endswith("_nf"))
    print("| folder | truth | chi2/n at truth | significant cells at truth | largest cell (sigma) | D 50-100 (sigma) "
          "| twin: chi2/n | twin: largest bias cell, lambda / n | twin: D 50-100 lambda / n | twin: max abs z "
          "| twin + noise: P(folder flagged) (bias 0) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for n in names:
        r = reps[n]
        lf = r["lin solved"]
        sig = [c for c in lf["cells"] if c["significant"]]
        big = max(lf["cells"], key=lambda c: c["sigma"])
        d = _cell(r, "D", "50")
        row = [n, _truth_words(r), f"{lf['chi2'] / lf['n']:.2f}",
               "; ".join(f"{c['observable']} {c['range']} {c['sigma']:.1f}" for c in sig) or "none",
               f"{big['observable']} {big['range']} {big['sigma']:.1f}", f"{d['sigma']:.1f}" if d else "-"]
        t = reps.get(n + "_nf")
        if t:
            tf = t["lin solved"]
            worst = max(tf["cells"], key=lambda c: c["chi2"] / c["n"])
            zmax = max(tf["family_max_z"].items(), key=lambda kv: abs(kv[1][0]))
            dt = next(c for c in tf["cells"] if c["observable"] == "D" and c["range"].startswith("50"))
            fa = t.get("false_alarms")
            row += [f"{tf['chi2'] / tf['n']:.2f}", f"{worst['observable']} {worst['range']}: {worst['chi2']:.1f} / {worst['n']}",
                    f"{dt['chi2']:.2f} / {dt['n']}", f"{zmax[0]} {zmax[1][0]:+.1f} at {zmax[1][1]:g} rev/s",
                    f"{100 * fa['rate_bias']:.2f} % ({100 * fa['rate_zero']:.2f} %)" if fa else "-"]
        else:
            row += ["-"] * 5
        print("| " + " | ".join(row) + " |")
    fits = [(n, reps[n]) for n in names if "fit_from_truth" in reps[n]]
    if fits:
        print("\nThe fit of the true effects started at the truth (`--fit`), under its own sigmas: chi^2 as the diagnosis "
              "has it (plain cycles), the fine model's at its point, the truth's; significant cells; the largest move "
              "from the truth")
        print("| folder | truth | chi2 fit | fine at fit | truth | fine at fit - truth | significant cells at the fit "
              "| largest cell | D 50-100 (sigma) | largest move (SE) |")
        print("|---|---|---|---|---|---|---|---|---|---|")
        for n, r in fits:
            f = r["fit_from_truth"]
            sig = [c for c in f["cells"] if c["significant"]]
            big = max(f["cells"], key=lambda c: c["sigma"])
            d = next((c for c in f["cells"] if c["observable"] == "D" and c["range"].startswith("50")), None)
            mv = max(f["moves_se"].items(), key=lambda kv: abs(kv[1]) if kv[1] == kv[1] else -1)
            print(f"| {n} | {_truth_words(r)} | {f['chi2']:.1f} | {f['chi2_fine_at_fit']:.1f} | "
                  f"{f['chi2_truth_same_sigmas']:.1f} | {f['chi2_fine_at_fit'] - f['chi2_truth_same_sigmas']:+.1f} | "
                  + ("; ".join(f"{c['observable']} {c['range']} {c['sigma']:.1f}" for c in sig) or "none")
                  + f" | {big['observable']} {big['range']} {big['sigma']:.1f} | {d['sigma']:.1f} | {mv[0]} {mv[1]:+.2f} |")
    twins = [reps[n] for n in sorted(reps) if n.endswith("_nf")]
    if not twins:
        return 0
    print("\nOver the noise-free twins, per coefficient cell: the largest |data mesh - fine mesh| as a multiple of the "
          "stated sigma_model (floor and check meshes), of the floor alone, of the check meshes' spread, and of the whole "
          "sigma (noise too); the folder and speed of the first")
    print("| cell | / sigma_model | / floor | / check meshes | / sigma | where |")
    print("|---|---|---|---|---|---|")
    cells = {}
    for t in twins:
        for d in t["decomposition"]:
            gap = abs(d["data_mesh"] - d["fine"])
            key = (d["obs"], d["range"])
            row = [gap / d["sigma_model"], gap / (MODEL_FLOOR["coefficient_rel"] * d["scale"]),
                   gap / max(d["mesh_unc"], 1e-300), gap / d["sigma"]]
            where = f"{Path(t['folder']).name}, {d['speed']:g}"
            old = cells.get(key)
            if old is None:
                cells[key] = row + [where]
            else:
                cells[key] = [max(a, b) for a, b in zip(row, old[:4])] + [where if row[0] > old[0] else old[4]]
    for (o, rg), v in sorted(cells.items(), key=lambda kv: ("KkDd".index(kv[0][0]), float(kv[0][1].split("-")[0]))):
        print(f"| {o} {rg} | {v[0]:.2f} | {v[1]:.2f} | {v[2]:.2f} | {v[3]:.2f} | {v[4]} |")
    mc = [(Path(t["folder"]).name, t["false_alarms"]) for t in twins if "false_alarms" in t]
    if mc:
        print("\nFalse alarms at the truth (noise drawn onto each twin's bias, lin solved, 20,000 draws): "
              f"rate with the bias {min(m['rate_bias'] for _, m in mc) * 100:.2f}-{max(m['rate_bias'] for _, m in mc) * 100:.2f} %,"
              f" without {min(m['rate_zero'] for _, m in mc) * 100:.2f}-{max(m['rate_zero'] for _, m in mc) * 100:.2f} %; "
              "largest: " + ", ".join(f"{n} {m['rate_bias'] * 100:.2f} % ({m['top_cells'][0][0] if m['top_cells'] else '-'})"
                                      for n, m in sorted(mc, key=lambda x: -x[1]["rate_bias"])[:3]))
    return 0


def _generate(out, effects, a, seed, noise_free, rig=None):
    """A folder with the blind benchmark's generation settings (:func:`.blind.run_case`)."""
    from rotorbearing.virtual_rig import TABLE_1, generate
    noise = dict(noise_position_m=0.0, noise_coefficient_rel=0.0) if noise_free else {}
    generate(out, effect=effects or "none", misalignment_m=a, seed=seed, rig=rig or TABLE_1, mesh=blind.GEN_MESH,
             orbit_mesh=blind.GEN_ORBIT_MESH, speeds=blind.GEN_SPEEDS, **noise)


def _write_benchmark_case(seed, index, combinations, out, noise_free):
    seed, index = int(seed), int(index)
    effects, a = blind.draw_case(seed + index, index, blind.case_types(combinations=combinations))
    _generate(out, effects, a, seed + index, noise_free)
    print(f"wrote case {index} of seed {seed} ({combinations}{', noise-free' if noise_free else ''}): "
          f"{'+'.join(effects) or 'none'} to {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
