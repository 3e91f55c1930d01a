"""The main job: `rotorbearing reproduce [--data DIR] [--out results/]`.

Builds missing FMUs, runs experiment 1 (equilibrium positions, identification of the
parallel misalignment, mean coefficients; paper Figs. 6, 7) and experiment 2 (unbalance
orbit at 21 rev/s, the four models A1, A2, B1, B2; Fig. 8, Table 2) on a measurement
folder, and writes report.md, PNG figures, CSV files and summary.json.
"""
from __future__ import annotations

import contextlib
import io
import json
import sys
import time
from pathlib import Path

import numpy as np

from ..datafolder import DataFolderError, read_folder
from ..models import build_model, equilibrium
from ..outputs import check_output_folder, staged_output
from .equilibrium import equilibrium_curve, identify_misalignment
from .orbit import orbit_deviation, orbit_metrics, run_orbit_models, runtime_table
from .rig_system import MODELS as FMU_MODELS

SHIPPED_FOLDER = Path(__file__).resolve().parents[3] / "models" / "rig_paper_synthetic"
MODELS_DIR = SHIPPED_FOLDER.parent
UM = 1e6
DEFAULT_STEPS_PER_REVOLUTION = 40  # Gauss-Seidel communication step P/40


def fmu_equilibria(rig, a, speeds, models_dir=MODELS_DIR):
    """Experiment 1 through the FMUs: the generic master's equilibrium (FMI calls alone: Newton with
    the bearings' F and K, each step done by the rotor FMU) at each speed, from the highest down."""
    from ..cosim.master import Master
    from .rig_system import RigSystem

    rs = RigSystem(rig, rotor="laval", misalignment_m=tuple(a), models_dir=models_dir)
    spec = rs.spec(start="centred")
    positions = np.empty((len(speeds), 2))
    with Master(spec) as sim:
        for i in np.argsort(speeds)[::-1]:  # continuation: each start is the previous equilibrium
            omega = 2 * np.pi * speeds[i]
            sim.set_inputs({b: {"omega": omega} for b in rs.bearing_names()})
            sim.find_equilibrium()
            positions[i] = [sim.instances["rotor"].out["disk_x"], sim.instances["rotor"].out["disk_y"]]
    return positions


def fmu_orbit(rig, a, model, step, method="gs", n_transient=6, n_record=2, models_dir=MODELS_DIR,
              output_interval=None):
    """Experiment 2 through the FMUs: steady unbalance orbit of ``model`` (A1..B2) with the generic
    master, started at the core models' equilibrium (the SSP's start)."""
    from ..cosim.master import run_system
    from .rig_system import RigSystem

    rs = RigSystem.for_model(model, rig=rig, misalignment_m=tuple(a), models_dir=models_dir)
    period = 1.0 / rig.orbit_speed_rps
    t_end = (n_transient + n_record) * period
    # outputs over the recorded revolutions only: a linearized system steps straight to them
    res = run_system(rs.spec(step_size=step, stop_time=t_end), method=method, progress=False,
                     output_start=t_end - n_record * period, output_interval=output_interval)
    if not res.ok:
        return res, None
    keep = res.time >= t_end - n_record * period - 1e-12
    times = res.time[keep] - (t_end - n_record * period)
    return res, (times, res.xy("rotor", "disk_x", "disk_y")[keep])


def _progress(message):
    print(f"[reproduce {time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


def _bar(iterable, desc, unit):
    """A progress bar on stderr for a terminal; silent when stderr is not a terminal (pytest, log files)."""
    from tqdm import tqdm

    return tqdm(iterable, desc=desc, unit=unit, file=sys.stderr, disable=None, leave=False)


def _csv(path, header, rows):
    np.savetxt(path, np.asarray(rows, dtype=float), delimiter=",", header=",".join(header), comments="", fmt="%.10g")
    return path.name


def _plot_equilibrium(out, speeds, measured_rel, fit, a, clearance):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curve = fit.curve
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.8))
    ax = axes[0]
    ax.plot(measured_rel[:, 0] * UM, measured_rel[:, 1] * UM, "ko", mfc="none", label="measured (relative)")
    ax.plot(curve.relative_positions[:, 0] * UM, curve.relative_positions[:, 1] * UM, "b.-",
            label=f"model A1, a = [{a[0] * 1e3:.3f}, {a[1] * 1e3:.3f}] mm")
    for s, p in zip(speeds[::4], curve.relative_positions[::4]):
        ax.annotate(f"{s:g}", p * UM, fontsize=7, xytext=(3, 3), textcoords="offset points")
    ax.set(xlabel="x - x(ref) [um]", ylabel="y - y(ref) [um]", title="Equilibrium positions relative to the reference speed")
    ax.axis("equal")
    ax.legend(fontsize=8)
    ax = axes[1]
    e = curve.positions - a
    theta = np.linspace(0, 2 * np.pi, 200)
    ax.plot(clearance * UM * np.cos(theta), clearance * UM * np.sin(theta), "k-", lw=0.8, label="clearance")
    ax.plot(e[:, 0] * UM, e[:, 1] * UM, "b.-", label="simulated e = r - a")
    ax.plot((measured_rel[:, 0] + curve.reference_position[0] - a[0]) * UM,
            (measured_rel[:, 1] + curve.reference_position[1] - a[1]) * UM, "ko", mfc="none",
            label="measured + simulated reference")
    ax.set(xlabel="e_x [um]", ylabel="e_y [um]", title="Journal in the bearing (paper Fig. 6)")
    ax.axis("equal")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "fig6_equilibrium.png", dpi=120)
    plt.close(fig)
    return "fig6_equilibrium.png"


def _plot_coefficients(out, curve, measured):
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(10, 7), sharex=True)
    for ax, name, unit in zip(axes.ravel(), ("K", "k", "D", "d"), ("N/m", "N/m", "N s/m", "N s/m")):
        ax.plot(curve.speeds_rps, getattr(curve, name), "b.-", label="model A1")
        if measured is not None:
            col = {"K": "K_N_per_m", "k": "k_N_per_m", "D": "D_Ns_per_m", "d": "d_Ns_per_m"}[name]
            ax.plot(measured["speed_rps"], measured[col], "ko", mfc="none", label="measured")
        ax.set(ylabel=f"{name} [{unit}]")
        ax.set_xscale("log")
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set(xlabel="speed [rev/s]")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("Mean stiffness and damping of one bearing (paper Fig. 7)")
    fig.tight_layout()
    fig.savefig(out / "fig7_coefficients.png", dpi=120)
    plt.close(fig)
    return "fig7_coefficients.png"


def orbit_figure(orbits, measured_orbit, a, reference_position):
    """Fig. 8: (a) orbit at its equilibrium, (b) orbit shapes; legends below the axes, off the data."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 6))
    ax = axes[0]
    a1 = orbits["A1"]
    ax.plot((a1.disk[:, 0] - a[0]) * UM, (a1.disk[:, 1] - a[1]) * UM, "b-", label="A1 (absolute, e = r - a)")
    if measured_orbit is not None:
        xm = measured_orbit["x_m"] + reference_position[0] - a[0]
        ym = measured_orbit["y_m"] + reference_position[1] - a[1]
        ax.plot(xm * UM, ym * UM, "k.", ms=3, label="measured (+ simulated reference)")
    ax.set(xlabel="e_x [um]", ylabel="e_y [um]", title="(a) orbit at its equilibrium position")
    ax.axis("equal")
    ax = axes[1]
    for name, style in zip(("A1", "A2", "B1", "B2"), ("b-", "c--", "r-", "m--")):
        if name in orbits:
            o = orbits[name]
            ax.plot((o.disk[:, 0] - o.disk[:, 0].mean()) * UM, (o.disk[:, 1] - o.disk[:, 1].mean()) * UM, style,
                    label=name)
    if measured_orbit is not None:
        ax.plot((measured_orbit["x_m"] - measured_orbit["x_m"].mean()) * UM,
                (measured_orbit["y_m"] - measured_orbit["y_m"].mean()) * UM, "k.", ms=3, label="measured")
    ax.set(xlabel="x - mean [um]", ylabel="y - mean [um]", title="(b) orbit shapes")
    ax.axis("equal")
    for ax in axes:
        ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=3, frameon=False)
    fig.suptitle("Unbalance orbit (paper Fig. 8)")
    fig.tight_layout()
    return fig


def _plot_orbits(out, orbits, measured_orbit, a, reference_position):
    import matplotlib.pyplot as plt

    fig = orbit_figure(orbits, measured_orbit, a, reference_position)
    fig.savefig(out / "fig8_orbits.png", dpi=120)
    plt.close(fig)
    return "fig8_orbits.png"


IDENTIFICATION_MESH = (32, 6)  # 16 x 3 biases a by ~2 um against a converged truth; 32 x 6 by ~0.6 um


def experiment_1(folder, out, identification_mesh=IDENTIFICATION_MESH):
    rig = folder.rig
    if folder.equilibrium is None:
        raise DataFolderError(f"{folder.path}: experiment 1 needs equilibrium.csv (not found)")
    speeds = np.asarray(folder.equilibrium["speed_rps"], float)
    measured = np.column_stack([folder.equilibrium["x_m"], folder.equilibrium["y_m"]])
    _progress(f"experiment 1: identifying the misalignment from {speeds.size} equilibrium positions")
    t0 = time.perf_counter()
    fit = identify_misalignment(rig, speeds, measured, rig.noise_position_m,
                                n_circumferential=identification_mesh[0], n_axial=identification_mesh[1])
    a = np.asarray(fit.a, float)
    curve = fit.curve
    _progress(f"experiment 1: a = [{a[0] * 1e3:.4f}, {a[1] * 1e3:.4f}] mm +- [{fit.ci95[0] * UM:.2f}, "
              f"{fit.ci95[1] * UM:.2f}] um ({time.perf_counter() - t0:.1f} s)")
    files = [
        _csv(out / "exp1_equilibrium.csv", ["speed_rps", "x_m", "y_m", "x_rel_m", "y_rel_m", "x_rel_measured_m",
                                            "y_rel_measured_m"],
             np.column_stack([speeds, curve.positions, curve.relative_positions, measured])),
        _csv(out / "exp1_coefficients.csv", ["speed_rps", "K_N_per_m", "k_N_per_m", "D_Ns_per_m", "d_Ns_per_m"],
             curve.coefficients_table()),
        _plot_equilibrium(out, speeds, measured, fit, a, rig.radial_clearance_m),
        _plot_coefficients(out, curve, folder.coefficients),
    ]
    _progress("experiment 1: the same equilibria through the FMUs")
    positions_fmu = fmu_equilibria(rig, a, speeds)
    paper_mesh_curve = equilibrium_curve(rig, a, speeds)  # the FMUs' 16 x 3 mesh, monolithic
    fmu_deviation = float(np.max(np.hypot(*(positions_fmu - paper_mesh_curve.positions).T)) / rig.radial_clearance_m)
    coeff_gap, near_orbit = {}, None
    if folder.coefficients is not None:
        mc = folder.coefficients
        sim = equilibrium_curve(rig, a, np.asarray(mc["speed_rps"], float), n_circumferential=identification_mesh[0],
                                n_axial=identification_mesh[1])
        for name, col in (("K", "K_N_per_m"), ("k", "k_N_per_m"), ("D", "D_Ns_per_m"), ("d", "d_Ns_per_m")):
            scale = np.abs(sim.K if name in "Kk" else sim.D)
            coeff_gap[name] = float(np.sqrt(np.mean(((getattr(sim, name) - mc[col]) / scale) ** 2)))
        # the bearings' stiffness and damping near the orbit speed set the orbit size of experiment 2
        i = int(np.argmin(np.abs(np.asarray(mc["speed_rps"]) - rig.orbit_speed_rps)))
        near_orbit = dict(speed_rps=float(mc["speed_rps"][i]), K_measured_N_per_m=float(mc["K_N_per_m"][i]),
                          K_model_N_per_m=float(sim.K[i]), D_measured_Ns_per_m=float(mc["D_Ns_per_m"][i]),
                          D_model_Ns_per_m=float(sim.D[i]))
    summary = dict(
        misalignment_m=a.tolist(), misalignment_ci95_m=np.asarray(fit.ci95).tolist(),
        identification_mesh=list(identification_mesh),
        position_residual_rms_m=float(fit.residual_rms), speeds_rps=speeds.tolist(),
        fmu_vs_monolithic_equilibrium_max_over_clearance=fmu_deviation,
        coefficient_rms_gap_rel=coeff_gap, coefficients_near_orbit_speed=near_orbit, files=files,
    )
    return summary, fit


def experiment_2(folder, a, out, zoh_extra_steps_per_revolution=()):
    rig = folder.rig
    _progress("experiment 2: orbits of A1, A2, B1, B2 at %.3g rev/s (monolithic reference)" % rig.orbit_speed_rps)
    orbits = run_orbit_models(rig, a)
    omega = 2 * np.pi * rig.orbit_speed_rps
    table = runtime_table(orbits)
    for row in table:
        row["orbit_error"] = float(orbit_deviation(orbits[row["model"]], orbits["A1"], omega)) if row["model"] != "A1" else 0.0
        m = orbit_metrics(orbits[row["model"]].times, orbits[row["model"]].disk, omega)
        row["semi_major_m"], row["semi_minor_m"] = float(m.semi_major), float(m.semi_minor)
    eq = equilibrium(build_model(rig, "laval", a, speed_rps=rig.reference_speed_rps).system())
    files = [_plot_orbits(out, orbits, folder.orbit, a, eq.disk_position)]
    o = orbits["A1"]
    files.append(_csv(out / "exp2_orbits.csv", ["t_s"] + [f"{n}_{c}_m" for n in orbits for c in "xy"],
                      np.column_stack([o.times] + [orbits[n].disk for n in orbits])))
    measured_metrics = None
    if folder.orbit is not None:
        t = np.asarray(folder.orbit["t_s"], float)
        xy = np.column_stack([folder.orbit["x_m"], folder.orbit["y_m"]])
        mm = orbit_metrics(t, xy, omega)
        measured_metrics = dict(semi_major_m=float(mm.semi_major), semi_minor_m=float(mm.semi_minor))
    period = 1.0 / rig.orbit_speed_rps
    step = period / DEFAULT_STEPS_PER_REVOLUTION
    table2, fmu_orbits = [], {}
    for model in FMU_MODELS:
        _progress(f"experiment 2: {model} through the FMUs (Gauss-Seidel, step P/{DEFAULT_STEPS_PER_REVOLUTION})")
        res, orbit = fmu_orbit(rig, a, model, step)
        if orbit is None:
            table2.append(dict(model=model, run_time_s=res.run_time_s, relative_time=float("nan"),
                               orbit_error=float("nan"), failure=str(res.failure)))
            continue
        fmu_orbits[model] = orbit
        table2.append(dict(model=model, run_time_s=res.run_time_s,
                           orbit_error=float(orbit_deviation(orbits[model], orbit, omega, remove_mean=False))))
    ref = next((r["run_time_s"] for r in table2 if r["model"] == "A1"), None)
    for row in table2:
        row.setdefault("relative_time", row["run_time_s"] / ref if ref else float("nan"))
    _progress("experiment 2: accuracy against communication step, Gauss-Seidel vs zero-order hold (A1)")
    step_study = []
    runs = [(n, m) for n in (10, 20, 40, 80, 160, 320) for m in ("gs", "jacobi")]
    runs += [(n, "jacobi") for n in zoh_extra_steps_per_revolution]
    for n_per_rev, method in _bar(runs, "experiment 2: step study", "run"):
        if method == "jacobi":  # expected to fail at large steps: said once below, not per run
            with contextlib.redirect_stderr(io.StringIO()):
                res, orbit = fmu_orbit(rig, a, "A1", period / n_per_rev, method)
        else:
            res, orbit = fmu_orbit(rig, a, "A1", period / n_per_rev, method)
            if orbit is None:
                _progress(f"experiment 2: Gauss-Seidel at P/{n_per_rev} FAILED (unexpected): {res.failure}")
        err = float(orbit_deviation(orbits["A1"], orbit, omega, remove_mean=False)) if orbit is not None else float("inf")
        step_study.append(dict(method=method, steps_per_revolution=n_per_rev, step_s=period / n_per_rev,
                               orbit_error=err, run_time_s=res.run_time_s, failed=orbit is None))
        if orbit is None:
            step_study[-1]["failure"] = str(res.failure)
    zoh_failed = [f"P/{r['steps_per_revolution']}" for r in step_study if r["method"] == "jacobi" and r["failed"]]
    if zoh_failed:
        _progress(f"experiment 2: zero-order hold failed at {', '.join(zoh_failed)} as expected at large steps "
                  "(without interface Jacobians the explicit coupling is unstable there and drives the journal "
                  "into the bearing wall, film thickness <= 0; marked 'failed' in Fig. 9)")
    files.append(_plot_step_study(out, step_study))
    files.append(_csv(out / "exp2_step_study.csv", ["steps_per_revolution", "step_s", "is_zoh", "orbit_error", "run_time_s"],
                      [[r["steps_per_revolution"], r["step_s"], r["method"] == "jacobi", r["orbit_error"], r["run_time_s"]]
                       for r in step_study]))
    return dict(table2=table2, table2_monolithic=table, step_study=step_study,
                measured_orbit=measured_metrics, files=files), orbits


def step_study_figure(study):
    """Fig. 9: orbit error against communication step; failed runs marked 'x' at the top, never drawn as data."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FixedLocator, NullFormatter, NullLocator

    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    for method, style, label in (("gs", "bo-", "Gauss-Seidel with interface Jacobians"), ("jacobi", "rs-", "zero-order hold")):
        rows = [r for r in study if r["method"] == method]
        ok = [r for r in rows if not r["failed"]]
        ax.loglog([r["step_s"] for r in ok], [r["orbit_error"] for r in ok], style, label=label)
        failed = [r for r in rows if r["failed"]]
        if failed:  # at the top of the axes (x in data, y in axes coordinates)
            ax.plot([r["step_s"] for r in failed], [0.95] * len(failed), style[0] + "x", ms=10, mew=2,
                    transform=ax.get_xaxis_transform(), label=f"{label}: run failed (no orbit)")
    ax.axhline(0.01, color="k", lw=0.8, ls=":", label="1 % of the semi-major axis")
    steps = sorted({(r["steps_per_revolution"], r["step_s"]) for r in study}, key=lambda p: p[1])
    ax.xaxis.set_major_locator(FixedLocator([s for _, s in steps]))
    ax.xaxis.set_minor_locator(NullLocator())
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xticklabels([f"P/{n}\n{s * 1e3:.2g}" for n, s in steps], fontsize=8)
    ax.set(xlabel="communication step [ms] (P = one revolution)", ylabel="max orbit deviation / semi-major axis (A1)",
           title="Accuracy against communication step")
    ax.legend(fontsize=8, loc="lower right")
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    return fig


def _plot_step_study(out, study):
    import matplotlib.pyplot as plt

    fig = step_study_figure(study)
    fig.savefig(out / "fig9_step_study.png", dpi=120)
    plt.close(fig)
    return "fig9_step_study.png"


def strict_json_value(obj, reason=None):
    """``obj`` with every non-finite float replaced by None and a ``<key>_reason`` beside it.

    Strict JSON has no Infinity or NaN. A dict row with a ``failure`` entry gives that as the
    reason (e.g. a run that failed has no orbit error), otherwise the reason names the value.
    """
    if isinstance(obj, dict):
        row_reason = f"run failed: {obj['failure']}" if obj.get("failure") else None
        out = {}
        for key, value in obj.items():
            out[key] = strict_json_value(value, row_reason)
            if isinstance(value, (float, np.floating)) and not np.isfinite(value):
                out[f"{key}_reason"] = row_reason or f"not a finite number ({float(value)!r})"
        return out
    if isinstance(obj, (list, tuple)):
        return [strict_json_value(v, reason) for v in obj]
    if isinstance(obj, (float, np.floating)):
        return float(obj) if np.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.ndarray):
        return strict_json_value(obj.tolist(), reason)
    return obj


def _noise_text(summary):
    noise = summary.get("noise") or {}
    rel = noise.get("coefficient_rel")
    return f"{100 * rel:g} % of the direct coefficient" if rel else "not stated in rig.json"


def _orbit_size_text(summary) -> list:
    """Measured against simulated orbit size, and what sets it: the bearings' K and D near the orbit speed."""
    e1, e2 = summary["experiment1"], summary["experiment2"]
    mo = e2["measured_orbit"]
    a1 = next(r for r in e2["table2_monolithic"] if r["model"] == "A1")
    ratio = a1["semi_major_m"] / mo["semi_major_m"]
    text = (f"Measured orbit: semi-major {mo['semi_major_m'] * UM:.2f} um, semi-minor {mo['semi_minor_m'] * UM:.2f} "
            f"um; model A1 (the experiment-1 misalignment, no other effect): {a1['semi_major_m'] * UM:.2f} x "
            f"{a1['semi_minor_m'] * UM:.2f} um: the simulated semi-major axis is {abs(100 * (ratio - 1)):.0f} % "
            f"{'larger' if ratio >= 1 else 'smaller'} than the measured one. The semi-axes are those of the best-fit 1X ellipse (forward + backward 1X harmonics), so "
            "higher harmonics (a 3X excitation squares the orbit, Fig. 8b) hardly change them. The orbit's size is "
            "set by the unbalance force against the bearings' stiffness and damping at the orbit speed.")
    near = e1.get("coefficients_near_orbit_speed")
    if near:
        dk = near["K_measured_N_per_m"] / near["K_model_N_per_m"] - 1
        dd = near["D_measured_Ns_per_m"] / near["D_model_Ns_per_m"] - 1
        def versus(x):
            return f"{abs(100 * x):.0f} % {'above' if x >= 0 else 'below'}"

        text += (f" At {near['speed_rps']:g} rev/s the measured K is {versus(dk)} and D {versus(dd)} the "
                 f"model's (noise {_noise_text(summary)}): "
                 + ("the real bearings are stiffer and better damped than model A1's, which shrinks the orbit. "
                    "A1 cannot stiffen its bearings there without moving the equilibria of experiment 1, so an "
                    "effect it lacks is at work (" + ("the diagnosis below names it)." if summary.get("diagnosis")
                                                else "`rotorbearing diagnose` names it).") if dk > 0 and ratio > 1 else
                    "compare with the orbit's gap."))
    out = [text]
    if summary.get("shipped_folder"):
        out += ["", "On the shipped folder the cause is known from its truth.json (angular misalignment 2 mrad and a "
                    "backward 3X force, which model A1 lacks); `docs/orbit_size_shipped_folder.md` separates the "
                    "parts: the tilt stiffens the bearings and accounts for most of the gap, the misalignment "
                    "that experiment 1 identifies without it (its fit absorbs the tilt) for the rest, and the 3X force "
                    "for almost nothing."]
    return out


def _um_pair(v):
    return f"({v[0] * UM:.1f}, {v[1] * UM:.1f})"


def _experiment_1_again_text(summary) -> list:
    """Which misalignment holds under which model, and the gap before and after, in Figs. 6 and 7."""
    again = summary["experiment1_again"]
    rows = again["models"]
    lines = ["## Experiment 1 again, with the diagnosed model (Figs. 6, 7)", "",
             "Three misalignments come out of this folder. Each is the best fit of a different model to different "
             "data, and each 95 % interval is the spread *under its own model*; none includes the error of a "
             "model that lacks an effect present in the data.", "",
             "| model | fitted to | a [um] | 95 % interval [um] | equilibrium residual rms [um] | "
             "rms gap K / k / D / d |", "|---|---|---|---|---|---|"]
    for row in rows:
        name, fitted = row["model"].split(": ", 1)
        ci = row.get("misalignment_ci95_m")
        gaps = row["coefficient_rms_gap_rel"]
        lines.append(f"| {name} | {fitted} | {_um_pair(row['misalignment_m'])} | "
                     f"{'+- ' + _um_pair(ci) if ci else '-'} | {row['position_residual_rms_m'] * UM:.2f} | "
                     + (" / ".join(f"{100 * gaps[k]:.1f} %" for k in 'KkDd') if gaps else "-") + " |")
    exp1, base, final = rows
    status = again["status"]
    effects = "; ".join(f"{name} (" + ", ".join(f"{k} = {v:.3g}" for k, v in params.items()) + ")"
                        for name, params in final["effects"].items()) or "no effect"
    noise = summary.get("noise") or {}
    text = ("Experiment 1 is the paper's procedure: model A1 fitted to the equilibrium curve alone. When the data "
            "hold an effect A1 lacks, that fit absorbs it into a, and the interval, which only measures the noise, "
            "does not cover the shift. The diagnosis baseline fits the same A1 to every observable (equilibria, "
            "K, k, D, d and the orbit harmonics); the missing effect pulls each observable a different way, so its "
            "a differs again, and both baselines leave a gap far above the noise "
            f"(noise: {(noise.get('position_m') or 0) * UM:g} um on positions, {_noise_text(summary)} on "
            "coefficients). ")
    unbalance = again.get("baseline_unbalance")
    if unbalance and abs(unbalance["unbalance_kg_m"] / unbalance["unbalance_rig_json_kg_m"] - 1) > 0.05:
        text += (f"The diagnosis baseline also calibrates the unbalance, to {unbalance['unbalance_kg_m']:.3g} kg m "
                 f"against rig.json's {unbalance['unbalance_rig_json_kg_m']:.3g} kg m: its orbit comes nearer the data's "
                 "size through a smaller force, where the data's orbit is small because its bearings are stiffer "
                 "(see the orbit size above). ")
    if status == "explained":
        text += (f"With {effects} added, one model fits every observable within noise (verdict: explained), and "
                 f"its misalignment {_um_pair(final['misalignment_m'])} um is the one that holds: the rig's parallel "
                 f"misalignment under a model that has these effects. Experiment 1's value is the misalignment model "
                 f"A1 needs to mimic them in the equilibrium curve alone.")
    elif status == "none":
        text += ("The diagnosis finds no unmodelled effect: the baseline fits within noise and its misalignment "
                 "holds; experiment 1's value differs from it only by what the equilibrium curve alone determines.")
    else:
        text += (f"With {effects} the remaining gap is still significant (verdict: unexplained): no model here "
                 "fits every observable within noise, so every misalignment above is conditional on its model.")
    lines += ["", text]
    if summary.get("shipped_folder"):
        lines += ["", "On the shipped folder, its `truth.json` holds a = (-150, 70) um with a 2 mrad angular "
                      "misalignment (the paper's Fig. 6 value, and the cause the paper suspects for its d gap): the "
                      "diagnosed model's a is the one to compare with it."]
    lines += ["", "The gap before (experiment 1, blue) and after (diagnosed, red):", "",
              "![equilibrium, diagnosed](fig6_diagnosed.png)", ""]
    if "fig7_diagnosed.png" in again["files"]:
        lines += ["![coefficients, diagnosed](fig7_diagnosed.png)", ""]
    lines.append(f"(Curves of all three models on the same {again['mesh'][0]} x {again['mesh'][1]} mesh, the Laval "
                 "rotor on the rig's two bearings at their axial positions. Fig. 7 above draws experiment 1's A1, "
                 "blue here; the diagnosis's `curves.png` draws its own baseline, green here: two baselines, two "
                 "misalignments.)")
    return lines


def _report(out, summary):
    e1, e2 = summary["experiment1"], summary["experiment2"]
    a, ci = e1["misalignment_m"], e1["misalignment_ci95_m"]
    lines = [
        "# Reproduction of the paper's experiments",
        "",
        f"Data folder: `{summary['data_folder']}`  ",
        f"{summary['data_description']}",
        "",
    ]
    if summary.get("data_warnings"):
        lines += ["Warnings on the data (plausible on a real rig, but worth a look):", ""]
        lines += [f"- {w}" for w in summary["data_warnings"]] + [""]
    lines += [
        "## Experiment 1: static equilibrium positions (Figs. 6, 7)",
        "",
        f"Identified parallel misalignment a = [{a[0] * 1e3:.4f}, {a[1] * 1e3:.4f}] mm, 95 % interval "
        f"+- [{ci[0] * UM:.2f}, {ci[1] * UM:.2f}] um (paper: [-0.15, 0.07] mm); "
        f"position residual rms {e1['position_residual_rms_m'] * UM:.2f} um. The interval is the spread of the "
        "noise under model A1 alone; an effect in the data that A1 lacks can shift a by more than that"
        + (" (which misalignment holds, and why: *Experiment 1 again* at the end)." if summary.get("diagnosis")
           else " (`rotorbearing diagnose`, or `reproduce` without `--no-diagnosis`, tests for four such effects)."),
        "",
        "![equilibrium](fig6_equilibrium.png)",
        "",
        f"Identification and the curves of Figs. 6 and 7 use a {e1['identification_mesh'][0]} x "
        f"{e1['identification_mesh'][1]} mesh (the paper's 16 x 3 biases a by about 2 um against a converged "
        "model); the FMU route uses 16 x 3 and agrees with the monolithic 16 x 3 equilibria to "
        f"{e1['fmu_vs_monolithic_equilibrium_max_over_clearance']:.1e} of the clearance.",
        "",
        "Fig. 7 shows the paper's mean coefficients of one bearing at each speed, from the stiffness and damping "
        "matrices of eq. 17 (K_ij = -dF_i/dr_j, D_ij = -dF_i/dv_j of the fluid force F on the journal, linearised "
        "at the equilibrium): **K** = (K_xx + K_yy)/2, the direct stiffness (N/m); **k** = (K_xy + K_yx)/2, the "
        "coupling (cross) stiffness; **D** = (D_xx + D_yy)/2, the direct damping (N s/m); **d** = (D_xy + D_yx)/2, "
        "the coupling damping.",
        "",
        "Simulated against measured, rms gap relative to the direct coefficient (K for K and k, D for D and d; "
        f"the measurement noise is {_noise_text(summary)}): "
        + ", ".join(f"{k} {v:.3f}" for k, v in e1["coefficient_rms_gap_rel"].items()) + ".",
        "",
        "![coefficients](fig7_coefficients.png)",
        "",
        "## Experiment 2: unbalance orbit (Fig. 8, Table 2)",
        "",
        "![orbits](fig8_orbits.png)",
        "",
        "Table 2 analogue, monolithic models (scipy Radau, rtol 1e-6), measured side by side in this run:",
        "",
        "| model | run time [s] | relative time | orbit deviation from A1 | semi-major [um] | semi-minor [um] |",
        "|---|---|---|---|---|---|",
    ]
    for row in e2["table2_monolithic"]:
        lines.append(f"| {row['model']} | {row['run_time_s']:.3f} | {100 * row['relative_time']:.1f} % | "
                     f"{100 * row['orbit_error']:.2f} % | {row['semi_major_m'] * UM:.2f} | {row['semi_minor_m'] * UM:.2f} |")
    if "table2" in e2:
        lines += ["", "Table 2 through the FMUs (fmpy Gauss-Seidel master with interface Jacobians):", "",
                  "| model | run time [s] | relative time | orbit error vs monolithic |", "|---|---|---|---|"]
        for row in e2["table2"]:
            lines.append(f"| {row['model']} | {row['run_time_s']:.3f} | {100 * row['relative_time']:.1f} % | "
                         f"{100 * row['orbit_error']:.2f} % |")
    lines += ["", "Accuracy against communication step (A1 through the FMUs; max orbit deviation from the "
              "monolithic A1 over one revolution, relative to the semi-major axis):", "",
              "| step | Gauss-Seidel with Jacobians | zero-order hold |", "|---|---|---|"]
    by_step = {}
    for r in e2["step_study"]:
        by_step.setdefault(r["steps_per_revolution"], {})[r["method"]] = r
    for n, runs in sorted(by_step.items()):
        cell = lambda m: ("failed" if runs[m]["failed"] else f"{runs[m]['orbit_error']:.2e}") if m in runs else "-"  # noqa: E731
        lines.append(f"| P/{n} ({runs[next(iter(runs))]['step_s'] * 1e3:.3f} ms) | {cell('gs')} | {cell('jacobi')} |")
    lines += ["", "![step study](fig9_step_study.png)"]
    if e2.get("measured_orbit"):
        lines += [""] + _orbit_size_text(summary)
    diag = summary.get("diagnosis")
    if diag:
        lines += ["", "## Diagnosis of the sim-to-real gap", "",
                  f"`rotorbearing diagnose` on the same folder (details: [diagnosis/diagnosis.md](diagnosis/diagnosis.md)). "
                  f"Verdict: **{diag['status']}**, effects: **{', '.join(diag['effects']) or 'none'}**.", "",
                  f"Where the baseline gap lies: {diag['baseline_gap']}", "",
                  "Selection path (each step tested on the fit so far; an effect that stops paying is dropped):", "",
                  "| step | action | effect | on top of | delta BIC | held-out chi2 gain |", "|---|---|---|---|---|---|"]
        for i, s in enumerate(diag["path"], 1):
            lines.append(f"| {i} | {s['action']} | {s['effect']} | {'+'.join(s['on_top_of']) or 'baseline'} "
                         f"| {s['delta_bic']:.1f} | {s['held_out_gain']:.1f} |")
        for c in diag["named"]:
            params = ", ".join(f"{k} = {v:.4g}" for k, v in c["parameters"].items())
            lines.append("")
            lines.append(f"- {c['name']}: {params}")
        if diag["stand_ins"]:
            lines += ["", f"Kept in the fit but not named (the gap left lies where they act): {', '.join(diag['stand_ins'])}."]
        if diag["shrinks"]:
            lines += ["", diag["shrinks"]]
        lines += ["", f"Remaining gap: {diag['remaining_gap'] or 'none (within noise)'}", "",
                  "![gap map](diagnosis/gap_map.png)", ""]
    if summary.get("experiment1_again"):
        lines += [""] + _experiment_1_again_text(summary)
    lines += ["", f"Total run time {summary['run_time_s']:.1f} s.", ""]
    (out / "report.md").write_text("\n".join(lines))


def diagnose_for_report(data_dir, out_dir):
    """The diagnosis (issue 5) of the same folder, summarised for the report."""
    from ..diagnosis import diagnose as diagnose_folder

    _progress("diagnosis of the sim-to-real gap (rotorbearing diagnose; a few minutes, a line per fit)")
    t0 = time.perf_counter()
    result = diagnose_folder(data_dir, out_dir, plots=True, log=lambda message: _progress(f"diagnosis: {message}"))
    _progress(f"diagnosis: done ({time.perf_counter() - t0:.0f} s)")
    verdict = result.verdict
    # from the verdict's own record: the named effects' final parameters, the selection path (added and
    # dropped, in order), effects kept in the fit but not named (stand-ins), how far the gap shrinks
    summary = dict(status=verdict.status, effects=verdict.effects,
                   named=[dict(name=d["name"], parameters=d["parameters"]) for d in verdict.details],
                   path=verdict.selection_path,
                   stand_ins=[d["name"] for d in verdict.possible_stand_ins],
                   shrinks=verdict.gap_shrinks.get("words", ""),
                   baseline_gap=result.gap_baseline.words,
                   remaining_gap=verdict.remaining_gap, summary=verdict.summary,
                   files=["diagnosis/diagnosis.json", "diagnosis/diagnosis.md", "diagnosis/gap_map.png"])
    return summary, result


def experiment_1_again(folder, out, e1, diagnosis_result, mesh=IDENTIFICATION_MESH):
    """Figs. 6 and 7 again with the diagnosis baseline and the diagnosed model beside experiment 1's A1
    (``diagnosis_result``: diagnosis.json's content, ``DiagnosisResult.to_json()``)."""
    from .diagnosed import compare_models, plot_coefficients, plot_equilibria

    _progress("experiment 1 again with the diagnosed model (Figs. 6, 7)")
    curves = compare_models(folder, e1["misalignment_m"], diagnosis_result, mesh)
    measured = np.column_stack([folder.equilibrium["x_m"], folder.equilibrium["y_m"]])
    files = [plot_equilibria(out / "fig6_diagnosed.png", curves, measured)]
    if folder.coefficients is not None:
        files.append(plot_coefficients(out / "fig7_diagnosed.png", curves, folder.coefficients))
    rows = [dict(model=c.label, misalignment_m=c.misalignment_m.tolist(), effects=c.effects,
                 position_residual_rms_m=c.position_residual_rms_m, coefficient_rms_gap_rel=c.coefficient_rms_gap_rel)
            for c in curves]
    rows[0]["misalignment_ci95_m"] = e1["misalignment_ci95_m"]
    rows[1]["misalignment_ci95_m"] = diagnosis_result["baseline"].get("misalignment_ci95_m")
    baseline = diagnosis_result["baseline"]
    unbalance = ({k: baseline[k] for k in ("unbalance_kg_m", "unbalance_rig_json_kg_m")}
                 if {"unbalance_kg_m", "unbalance_rig_json_kg_m"} <= set(baseline) else None)
    return dict(models=rows, status=diagnosis_result["verdict"]["status"], mesh=list(mesh), files=files,
                baseline_unbalance=unbalance)


def reproduce(data_dir=None, out_dir="results", identification_mesh=IDENTIFICATION_MESH, diagnose=True):
    """The main job. The folder is read and checked, and ``out_dir`` checked, before any work;
    every output is written to a temporary folder beside ``out_dir`` and moved in at the end
    (report.md and summary.json last), so a failed or interrupted run leaves ``out_dir`` as it was."""
    start = time.perf_counter()
    check_output_folder(out_dir)
    folder = read_folder(data_dir or SHIPPED_FOLDER)
    if folder.equilibrium is None:
        raise DataFolderError(f"{folder.path}: experiment 1 needs equilibrium.csv (not found)")
    for note in folder.notes:
        _progress(note)
    try:
        from ..fmus._build import build_all

        _progress("building missing FMUs")
        t0 = time.perf_counter()
        build_all(out_dir=SHIPPED_FOLDER.parent, verbose=False)
        _progress(f"FMUs ready ({time.perf_counter() - t0:.1f} s)")
    except Exception as exc:  # the monolithic route still runs; the report says what failed
        _progress(f"FMU build failed: {exc}")
    with staged_output(out_dir) as out:
        e1, fit = experiment_1(folder, out, identification_mesh)
        e2, _ = experiment_2(folder, np.asarray(e1["misalignment_m"]), out)
        summary = dict(data_folder=str(folder.path), data_description=folder.rig.description,
                       shipped_folder=folder.path.resolve() == SHIPPED_FOLDER,
                       noise=dict(position_m=folder.rig.noise_position_m,
                                  coefficient_rel=folder.rig.noise_coefficient_rel),
                       data_warnings=list(folder.warnings), experiment1=e1, experiment2=e2)
        if diagnose:
            summary["diagnosis"], diagnosis_result = diagnose_for_report(folder.path, out / "diagnosis")
            summary["experiment1_again"] = experiment_1_again(folder, out, e1, diagnosis_result.to_json(),
                                                              identification_mesh)
        summary["run_time_s"] = time.perf_counter() - start
        _report(out, summary)
        (out / "summary.json").write_text(json.dumps(strict_json_value(summary), indent=2, allow_nan=False))
    _progress(f"wrote {Path(out_dir) / 'report.md'} and summary.json in {summary['run_time_s']:.1f} s")
    return summary
