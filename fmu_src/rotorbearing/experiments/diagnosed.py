"""Experiment 1 again, with the diagnosed model beside the baseline (closing the loop of the report).

Three misalignments come out of one folder, each the best fit of a different model to different data:

* experiment 1 (the paper's procedure): model A1 fitted to the relative equilibrium curve only;
* the diagnosis baseline: model A1 (plus the unbalance as a nuisance) fitted to every observable
  (equilibria, the mean coefficients K, k, D, d, the orbit's harmonics);
* the diagnosed model: the baseline plus the effects the diagnosis accepted, refitted.

:func:`compare_models` evaluates all three on the same footing -- the Laval rotor on the rig's two
bearings at their axial positions with the effects in the Reynolds model
(:class:`~rotorbearing.virtual_rig.TruthModel` with the given parameters, eq. 15 for the equilibria,
eq. 17 and the paper's mean coefficients for K, k, D, d) -- and gives each one's gap to the data
in the units of Figs. 6 and 7.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..virtual_rig import TruthModel
from .equilibrium import mean_coefficients

__all__ = ["ModelCurve", "model_curve", "compare_models", "plot_equilibria", "plot_coefficients"]

UM = 1e6
COEFFICIENTS = (("K", "K_N_per_m"), ("k", "k_N_per_m"), ("D", "D_Ns_per_m"), ("d", "d_Ns_per_m"))


@dataclass
class ModelCurve:
    label: str
    misalignment_m: np.ndarray
    effects: dict
    speeds_rps: np.ndarray
    relative_positions: np.ndarray  # (n, 2) m, relative to the reference speed's equilibrium
    coefficients: dict  # name -> (n,) at the coefficient speeds
    coefficient_speeds_rps: np.ndarray
    position_residual_rms_m: float = float("nan")
    coefficient_rms_gap_rel: dict | None = None


def model_curve(rig, misalignment_m, effects, speeds_rps, coefficient_speeds_rps, mesh, label=""):
    """Equilibria (eq. 15) and mean coefficients of the rotor on both bearings with ``effects``."""
    model = TruthModel(rig, effects or {}, misalignment_m, mesh)
    ref = float(rig.reference_speed_rps)
    wanted = sorted({float(s) for s in speeds_rps} | {float(s) for s in coefficient_speeds_rps} | {ref}, reverse=True)
    solved, q = {}, None
    for s in wanted:  # continuation from the highest speed down (the journal is near the centre there)
        eq = model.equilibrium(s, q0=q)
        q = eq.q
        solved[s] = (eq.disk_position, sum(eq.stiffness), sum(eq.damping))
    rel = np.array([solved[float(s)][0] - solved[ref][0] for s in speeds_rps])
    # the model holds the two bearings' total; the contract's coefficients are those of ONE bearing
    table = np.array([mean_coefficients(0.5 * solved[float(s)][1], 0.5 * solved[float(s)][2])
                      for s in coefficient_speeds_rps])
    coefficients = {name: table[:, j] for j, (name, _) in enumerate(COEFFICIENTS)} if table.size else {}
    return ModelCurve(label=label, misalignment_m=np.asarray(misalignment_m, float), effects=dict(effects or {}),
                      speeds_rps=np.asarray(speeds_rps, float), relative_positions=rel, coefficients=coefficients,
                      coefficient_speeds_rps=np.asarray(coefficient_speeds_rps, float))


def _gaps(curve: ModelCurve, measured_rel, measured_coefficients):
    # rms over both coordinates of every speed, as experiment 1's fit reports it
    curve.position_residual_rms_m = float(np.sqrt(np.mean((curve.relative_positions - measured_rel) ** 2)))
    if measured_coefficients is not None:
        gaps = {}
        for name, col in COEFFICIENTS:
            direct = curve.coefficients["K" if name in "Kk" else "D"]
            gaps[name] = float(np.sqrt(np.mean(((curve.coefficients[name] - measured_coefficients[col])
                                                / np.abs(direct)) ** 2)))
        curve.coefficient_rms_gap_rel = gaps
    return curve


def compare_models(folder, experiment1_a, diagnosis: dict, mesh) -> list[ModelCurve]:
    """Experiment 1's A1, the diagnosis baseline and the diagnosed model, each with its gap to the data."""
    rig = folder.rig
    speeds = np.asarray(folder.equilibrium["speed_rps"], float)
    measured = np.column_stack([folder.equilibrium["x_m"], folder.equilibrium["y_m"]])
    co = folder.coefficients
    co_speeds = np.asarray(co["speed_rps"], float) if co is not None else np.zeros(0)
    effects = dict(diagnosis["verdict"].get("effect_parameters") or {})
    accepted = ", ".join(effects) or "no effect"
    specs = [
        ("experiment 1: A1 fitted to the equilibrium positions", experiment1_a, {}),
        ("diagnosis baseline: A1 fitted to every observable", diagnosis["baseline"]["misalignment_m"], {}),
        (f"diagnosed: A1 + {accepted}, fitted to every observable", diagnosis["final_misalignment_m"], effects),
    ]
    return [_gaps(model_curve(rig, a, eff, speeds, co_speeds, mesh, label), measured, co) for label, a, eff in specs]


STYLES = ("b.-", "g.--", "r.-")


def plot_equilibria(path, curves, measured_rel):
    """Fig. 6 again: the measured relative equilibria against the three models."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 6.5))
    ax.plot(measured_rel[:, 0] * UM, measured_rel[:, 1] * UM, "ko", mfc="none", label="measured (relative)")
    for curve, style in zip(curves, STYLES):
        a = curve.misalignment_m * UM
        ax.plot(curve.relative_positions[:, 0] * UM, curve.relative_positions[:, 1] * UM, style,
                label=f"{curve.label}\na = ({a[0]:.1f}, {a[1]:.1f}) um, "
                      f"residual rms {curve.position_residual_rms_m * UM:.2f} um")
    ax.set(xlabel="x - x(ref) [um]", ylabel="y - y(ref) [um]",
           title="Equilibrium positions (paper Fig. 6): baseline and diagnosed model")
    ax.axis("equal")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7.5, loc="upper center", bbox_to_anchor=(0.5, -0.12), frameon=False)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path.name


def plot_coefficients(path, curves, measured):
    """Fig. 7 again: the measured mean coefficients against the three models."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(10, 8.5), sharex=True)
    for ax, (name, col), unit in zip(axes.ravel(), COEFFICIENTS, ("N/m", "N/m", "N s/m", "N s/m")):
        ax.plot(measured["speed_rps"], measured[col], "ko", mfc="none", label="measured")
        for curve, style in zip(curves, STYLES):
            ax.plot(curve.coefficient_speeds_rps, curve.coefficients[name], style, label=curve.label)
        gaps = " / ".join(f"{100 * c.coefficient_rms_gap_rel[name]:.1f}" for c in curves)
        ax.set(ylabel=f"{name} [{unit}]", title=f"{name}: rms gap {gaps} %", xscale="log")
        ax.title.set_fontsize(9)
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set(xlabel="speed [rev/s]")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=2, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.08, 1, 0.95))
    fig.suptitle("Mean stiffness and damping of one bearing (paper Fig. 7): baseline and diagnosed model\n"
                 "rms gap to the measured values, relative to the direct coefficient: experiment 1 / baseline / "
                 "diagnosed", fontsize=10)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path.name
