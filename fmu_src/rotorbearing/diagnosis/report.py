"""diagnosis.json, diagnosis.md and the plots (matplotlib, Agg backend)."""
from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from ..outputs import staged_output
from .result import DiagnosisResult

__all__ = ["write_report"]


def _plots(out: Path, result, internals):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    obs = internals["obs"]
    # --- gap map heat maps (baseline and final)
    for key, gm, title in (("gap_map.png", internals["gap0"], "baseline"),
                           ("gap_map_final.png", internals["gap_final"], "after " + ("+".join(result.verdict.effects) or "baseline"))):
        rows = []
        for c in gm.cells:
            if c["observable"] not in rows:
                rows.append(c["observable"])
        cols = []
        for c in gm.cells:
            if c["range"] not in cols:
                cols.append(c["range"])
        M = np.full((len(rows), len(cols)), np.nan)
        sig = np.zeros_like(M, dtype=bool)
        for c in gm.cells:
            i, j = rows.index(c["observable"]), cols.index(c["range"])
            M[i, j] = c["sigma"]
            sig[i, j] = c["significant"]
        fig, ax = plt.subplots(figsize=(1.8 + 1.6 * len(cols), 0.45 * len(rows) + 1.5))
        im = ax.imshow(M, cmap="magma_r", vmin=0, vmax=max(6.0, np.nanmax(M) if np.isfinite(M).any() else 6), aspect="auto")
        for i in range(len(rows)):
            for j in range(len(cols)):
                if np.isfinite(M[i, j]):
                    ax.text(j, i, f"{M[i, j]:.1f}" + ("*" if sig[i, j] else ""), ha="center", va="center",
                            color="white" if M[i, j] > 3 else "black", fontsize=8)
        ax.set_xticks(range(len(cols)), cols, rotation=20, fontsize=8)
        ax.set_yticks(range(len(rows)), rows, fontsize=8)
        fig.colorbar(im, ax=ax, label="gap (sigma equivalent of the cell's chi^2)")
        ax.set_title(f"gap map, {title} (* significant, Holm alpha {gm.alpha:g})", fontsize=9)
        fig.tight_layout()
        fig.savefig(out / key, dpi=110)
        plt.close(fig)
        files.append(key)
    # --- curves: measured vs baseline vs corrected
    base, final = internals["base"], internals["final"]
    characterised = internals["characterised"]
    panels = [("eq", "x"), ("eq", "y"), ("coef", "K"), ("coef", "k"), ("coef", "D"), ("coef", "d")]
    fig, axes = plt.subplots(2, 3, figsize=(13, 7))
    for ax, (kind, name) in zip(axes.ravel(), panels):
        idx = [i for i in range(obs.n) if obs.kind[i] == kind and obs.observable[i] == name]
        if not idx:
            ax.set_visible(False)
            continue
        s = obs.speed[idx]
        scale = 1e6 if kind == "eq" else 1.0
        ax.errorbar(s, obs.values[idx] * scale, yerr=obs.sigma[idx] * scale, fmt="o", ms=3, color="k", label="measured")
        ax.plot(s, base.pred[idx] * scale, "-", color="tab:blue", label="baseline")
        if result.verdict.effects:
            ax.plot(s, final.pred[idx] * scale, "--", color="tab:red", label="+" + "+".join(result.verdict.effects))
        free = [k for k, i in enumerate(idx) if characterised[i] != final.pred[i]]
        if free:  # the free characterisation of a remaining significant cell: the shape of the missing physics
            ax.plot(s[free], characterised[np.array(idx)[free]] * scale, "s", mfc="none", color="tab:green",
                    label="+ free correction (remaining gap)")
        ax.set_xscale("log")
        ax.set_xlabel("speed, rev/s")
        ax.set_ylabel({"x": "x rel, um", "y": "y rel, um", "K": "K, N/m", "k": "k, N/m", "D": "D, N s/m",
                       "d": "d, N s/m"}[name])
        ax.grid(alpha=0.3)
    legend = {}  # one legend for all panels, below them, so that it covers no data
    for ax in axes.ravel():
        for handle, label in zip(*ax.get_legend_handles_labels()):
            legend.setdefault(label, handle)
    fig.legend(legend.values(), legend.keys(), loc="lower center", ncol=len(legend), fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    fig.savefig(out / "curves.png", dpi=110)
    plt.close(fig)
    files.append("curves.png")
    # --- orbit: measured vs harmonics of baseline and corrected model (about the orbit centre)
    if obs.has_orbit():
        w = 2 * math.pi * obs.orbit_speed
        t = np.linspace(0, 2 * math.pi / w, 256)
        fig, ax = plt.subplots(figsize=(5.5, 5.5))
        allxy = np.concatenate([b[1] for b in obs.orbit_blocks])
        ax.plot((allxy[:, 0] - allxy[:, 0].mean()) * 1e6, (allxy[:, 1] - allxy[:, 1].mean()) * 1e6, ".", ms=2,
                color="k", label="measured")
        orbit_free = any(characterised[i] != final.pred[i] for i in range(obs.n) if obs.kind[i] == "orbit")
        for pred, style, lab in ((base.pred, "-", "baseline"), (final.pred, "--", "+" + "+".join(result.verdict.effects)),
                                 (characterised, ":", "+ free harmonic (remaining gap)")):
            if pred is final.pred and not result.verdict.effects:
                continue
            if pred is characterised and not orbit_free:
                continue
            z = np.zeros_like(t, dtype=complex)
            for i in range(obs.n):
                if obs.kind[i] == "orbit" and obs.component[i][0] == 0:
                    _, n, fb, part = obs.component[i]
                    v = pred[i] * (1 if part == "re" else 1j)
                    z += v * np.exp((1j if fb == "f" else -1j) * n * w * t)
            ax.plot(z.real * 1e6, z.imag * 1e6, style, label=lab)
        ax.set_aspect("equal")
        ax.set_xlabel("x - mean, um")
        ax.set_ylabel("y - mean, um")
        ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2, frameon=False)
        ax.set_title(f"orbit at {obs.orbit_speed:g} rev/s", fontsize=9)
        fig.tight_layout()
        fig.savefig(out / "orbit.png", dpi=110)
        plt.close(fig)
        files.append("orbit.png")
    return files


def _pm(half_width, fmt, scale=1.0):
    """``+- half-width`` (times ``scale``, formatted ``fmt``); "(not identified)" where diagnosis.json holds null or
    the value is infinite: a parameter the data do not identify (:mod:`.covariance`)."""
    if half_width is None or half_width == math.inf:
        return "(not identified)"
    return f"+- {half_width * scale:{fmt}}"


def _size_words(size):
    """The size test a candidate met (``decide._size_record``), in words for the candidates table: the profile
    likelihood's chi^2 rise at neutral against its threshold where it decided (the Wald +- of the same row is then
    not the interval that counts: off the quadratic regime it can be far too wide, e.g. on the groove pressure's
    plateau), else the largest Wald statistic |estimate - neutral| / SE against its threshold, or for an effect with
    complex amplitudes only (the 3X forces) the largest amplitude's 2-D Wald radius sqrt(v^T C^-1 v) against its
    threshold (:func:`.selection.complex_beyond_neutral`)."""
    if not size:
        return ""
    if size.get("profile_chi2_rise") is not None:
        return f"profile: chi^2 rise {size['profile_chi2_rise']:.1f} at neutral (needs > {size['profile_threshold']:g})"
    z = [v for v in (size.get("wald_z") or {}).values() if v is not None]
    if z:
        return f"Wald: z {max(z):.1f} (needs > {size['threshold_z']:g})"
    amplitudes = [v for v in (size.get("complex_wald_z") or {}).values() if v is not None]
    if amplitudes:  # a complex amplitude (the 3X forces): the 2-D Wald radius
        return f"Wald: amplitude z {max(amplitudes):.1f} (needs > {size['complex_threshold_z']:g})"
    return ""


def _markdown(result: DiagnosisResult, plots):
    """diagnosis.md, from the result's JSON form (the same numbers as diagnosis.json)."""
    result = result.to_json()
    v = result["verdict"]
    b = result["baseline"]
    L = [f"# Diagnosis of `{result['folder']}`", "", f"**Status: {v['status']}** -- effects: "
         f"{', '.join(v['effects']) or 'none'}", "", v["summary"], "", "## Baseline calibration", "",
         f"- parallel misalignment a = ({b['misalignment_m'][0] * 1e6:.2f} {_pm(b['misalignment_ci95_m'][0], '.2f', 1e6)}, "
         f"{b['misalignment_m'][1] * 1e6:.2f} {_pm(b['misalignment_ci95_m'][1], '.2f', 1e6)}) um (95 %)"]
    if "unbalance_kg_m" in b:
        L.append(f"- unbalance (nuisance, fitted to the orbit's 1X) {b['unbalance_kg_m']:.4g} "
                 f"{_pm(b['unbalance_ci95_kg_m'], '.2g')} kg m at phase {b['unbalance_phase_rad']:.3f} "
                 f"{_pm(b['unbalance_phase_ci95_rad'], '.2g')} rad (rig.json: {b['unbalance_rig_json_kg_m']:.4g} kg m)")
    L.append(f"- chi^2 = {b['chi2']:.1f} over {b['n_obs']} observations, {b['n_params']} parameters")
    L += ["", "## Gap map (baseline)", "", result["gap_baseline"]["summary"], "",
          "| observable | speeds | n | chi^2 | sigma | rms z | significant |", "|---|---|---|---|---|---|---|"]
    for c in result["gap_baseline"]["cells"]:
        L.append(f"| {c['observable']} | {c['range']} | {c['n']} | {c['chi2']:.1f} | {c['sigma']:.1f} | {c['rms_z']:.2f} | "
                 f"{'yes' if c['significant'] else ''} |")
    L += ["", "## Candidates (each on top of the baseline)", "",
          "| effect | parameters (+- 95 %, Wald) | size test | dBIC | dAIC | held-out reduction | qualifies |",
          "|---|---|---|---|---|---|---|"]
    for c in result["candidates"]:
        if "error" in c:
            L.append(f"| {c['name']} | failed: {c['error']} | | | | | |")
            continue
        ps = ", ".join(f"{k} = {val:.4g} {_pm(c['parameters_ci95'].get(k, float('nan')), '.2g')}"
                       for k, val in c["parameters"].items())
        ic = c["information_criterion"]
        name = c["name"]
        L.append(f"| {name} | {ps} | {_size_words(c.get('size_test'))} | {ic['delta_bic']:+.1f} | {ic['delta_aic']:+.1f} | {c['held_out_reduction']:+.3f} | "
                 f"{'yes' if c['qualifies'] else 'no'} |")
    if len(result["rounds"]) > 1:
        L += ["", "Later selection rounds:", ""]
        for r in result["rounds"][1:]:
            for c in r["tried"]:
                if "error" in c:
                    continue
                L.append(f"- on top of {'+'.join(r['on_top_of'])}: {c['name']}: dBIC {c['information_criterion']['delta_bic']:+.1f}, "
                         f"held-out reduction {c['held_out_reduction']:+.3f}, "
                         f"{'qualifies' if c['qualifies'] else 'no (' + c.get('why_not', '') + ')'}")
    L += ["", "## Selection path (stepwise: forward, then every earlier effect tested again given the others)", ""]
    if not v["selection_path"]:
        L.append("- no effect added")
    for k, step in enumerate(v["selection_path"], 1):
        base_set = "+".join(step["on_top_of"]) or "the baseline"
        L.append(f"{k}. {step['action']} {step['effect']} ({'on top of' if step['action'] == 'added' else 'leaving'} {base_set}): "
                 f"dBIC {step['delta_bic']:+.1f}, held-out gain {step['held_out_gain']:.1f}"
                 + (f" -- {step['reason']}" if step["action"] == "dropped" else ""))
    for r in result["rounds"]:
        for t in r.get("backward", []):
            L.append(f"   - backward test: {t['effect']} given {'+'.join(t['given'])}: dBIC {t['delta_bic']:+.1f}, "
                     f"held-out gain {t['held_out_gain']:.1f}, {'still pays' if t['pays'] else 'no longer pays (' + t['why_not'] + ')'}")
    if v["confounded"]:
        L += ["", "## Confounded candidates", ""]
        for c in v["confounded"]:
            if c.get("note"):
                L.append(f"- {c['effects'][0]} vs {c['effects'][1]}: {c['note']}; separating measurement: "
                         f"{c['separating_measurement']}")
                continue
            L.append(f"- {c['effects'][0]} vs {c['effects'][1]}: dBIC differ by {c['delta_bic_difference']:.1f}, "
                     f"cosine of their prediction changes {c['prediction_change_cosine']:.2f}; separating measurement: "
                     f"{c['separating_measurement']}")
    L += ["", "## After the selected effects", "", result["gap_final"]["summary"], ""]
    if v["selection_path"]:
        L += ["### How far the gap shrinks", "", v["gap_shrinks"]["words"], "",
              "| observable | speeds | sigma before | sigma after |", "|---|---|---|---|"]
        for c in v["gap_shrinks"]["cells"]:
            L.append(f"| {c['observable']} | {c['range']} | {c['sigma_before']:.1f}{'*' if c['significant_before'] else ''} | "
                     f"{c['sigma_after']:.1f}{'*' if c['significant_after'] else ''} |")
        L += ["", "(* significant, Holm at the family-wise alpha)", ""]
    if v.get("possible_stand_ins"):
        L += ["### Accepted by the selection rule, not named", ""]
        L += [f"- {e['name']} (" + ", ".join(f"{k} = {val:.4g}" for k, val in e["parameters"].items())
              + f"): the gap left lies where it acts ({', '.join(e['gap_left_where_it_acts'])}); it may stand in for "
              "physics the candidates lack" for e in v["possible_stand_ins"]]
        L.append("")
    if v["remaining_cells"]:
        L += ["### What remains (no candidate explains it)", "",
              "Each significant cell, in physical units, with a generic characterisation fitted to the residual "
              "(the shape of the missing physics, not a cause; green squares / dotted orbit in the plots):", ""]
        L += [f"- {c['words']} ({c['sigma']:.1f} sigma)" for c in v["remaining_cells"]]
        L.append("")
    m = result["model"]
    L += ["## Model and decision rule", "",
          f"- {m['rotor']}; Reynolds mesh {m['mesh'][0]}x{m['mesh'][1]} per bearing for the fits, with a frozen "
          f"correction to {m['correction_mesh'][0]}x{m['correction_mesh'][1]} refreshed at the calibrated parameters" if m["correction_mesh"]
          else f"- {m['rotor']}; mesh {m['mesh']}",
          f"- orbit: {m['orbit']}",
          f"- model-form uncertainty floor (added in quadrature to the noise): {m['model_form_floor']}",
          f"- decision: {m['decision']}: an effect is added when dBIC < -{m['decision']['bic_threshold']:g}, the "
          "held-out chi^2 improvement (alternate speeds / orbit halves, both ways) is significant, a parameter lies "
          "beyond 2 SE of neutral and none is collinear with an accepted effect's"
          + (f" (where one correlates beyond {m['decision']['collinear']:g}, unless neither can take the other's place: the chi^2 rises beyond "
             "the size threshold with either at neutral, the rest refitted)"
             if m["decision"].get("identifiability") == "profile" else "")
          + "; after every addition each "
          "earlier effect is tested again by the same rule given the others and dropped if it no longer pays; "
          "`explained` only when no significant cell remains",
          "- search: every candidate's parameters from many starts (directions around the full circle, sizes "
          "log-spaced over their bounds), brief fits on the coarse model, end points clustered into basins, the best "
          "basins refined with their own fine-mesh correction"
          + "".join(f"; {x['candidate']} on top of {'+'.join(x['on_top_of']) or 'the baseline'}: {x['basins']} basin(s) "
                    f"from {x['n_fits']}/{x['n_starts']} starts" for x in result.get("search", [])),
          "- angular misalignment is identified up to its sign: the two bearings sit symmetric about the disk, so the "
          "Laval rotor's force sum is the same for tilt and -tilt",
          "", "## Notes", ""]
    L += [f"- {n}" for n in result["notes"]] or ["- none"]
    L += ["", f"Run time {result['runtime_s']:.1f} s, {result['model_evaluations']} model evaluations.", ""]
    L += [f"![{p}]({p})" for p in plots]
    return "\n".join(L) + "\n"


def write_report(out_dir, result: DiagnosisResult, internals, plots=True) -> DiagnosisResult:
    """Write diagnosis.json, diagnosis.md and the plots to ``out_dir``, through a staging folder: an
    interrupted run leaves ``out_dir`` as it was, never a half report (the plots are moved in first).
    Returns ``result`` with the names of the plots written."""
    files = []
    with staged_output(out_dir, last=("diagnosis.md", "diagnosis.json")) as stage:
        if plots:
            files = _plots(stage, result, internals)
            result = dataclasses.replace(result, plots=tuple(files))
        (stage / "diagnosis.json").write_text(json.dumps(result.to_json(), indent=2) + "\n")
        (stage / "diagnosis.md").write_text(_markdown(result, files))
    return result
