"""Bias of the diagnosis model's forward secant K, D (``secant_scheme="forward"``) against the central one and
the frozen-set tangent at a folder's coefficient speeds, in units of the coefficients' model floor
(:data:`rotorbearing.diagnosis.gap.MODEL_FLOOR` ``coefficient_rel`` of hypot(direct, cross)), and what of it the
frozen correction leaves: the change of (forward - central) between a correction point and a moved parameter set.

    python examples/secant_bias.py FOLDER

The parameter sets are the folder's misalignment (``truth.json`` if present, else zero) and moves of the size a
fit makes after a correction refresh (misalignment 2 um, tilt 0.2 mrad, viscosity 5 %, groove 10 kPa).
"""
from __future__ import annotations

import json
import math
import pathlib
import sys

import numpy as np

from rotorbearing.datafolder import mean_coefficients, read_folder
from rotorbearing.diagnosis.effects import DiagnosisModel
from rotorbearing.diagnosis.gap import MODEL_FLOOR

MOVES = {"a_x + 2 um": {"a_x": 2e-6}, "tilt_x 0.2 mrad": {"tilt_x": 2e-4}, "viscosity x 1.05": {"factor": 0.05},
         "groove 10 kPa": {"pressure": 1e4}}


def _relative(a, b):
    """Per (K, k) and (D, d): max |a - b| / hypot(direct, cross) of b (the floor's scale), over the two pairs."""
    ma, mb = np.array(mean_coefficients(0.5 * a[0], 0.5 * a[1])), np.array(mean_coefficients(0.5 * b[0], 0.5 * b[1]))
    return max(np.abs(ma[:2] - mb[:2]).max() / math.hypot(*mb[:2]), np.abs(ma[2:] - mb[2:]).max() / math.hypot(*mb[2:]))


def coefficients(models, theta, speeds):
    """{name: {speed: (K, D)}} of each model at theta's equilibria (the tangent model's Newton for all)."""
    state = models["tangent"].solve(theta, speeds)
    out = {"tangent": {s: (state.K[s], state.D[s]) for s in speeds}}
    for name in ("forward", "mixed", "central"):
        out[name] = {s: models[name].secant_coefficients(theta, state.r[s], 2 * math.pi * s) for s in speeds}
    return out


def main(folder_path):
    folder = read_folder(folder_path)
    truth = pathlib.Path(folder_path) / "truth.json"
    a = json.loads(truth.read_text())["misalignment_m"] if truth.exists() else (0.0, 0.0)
    theta0 = {"a_x": float(a[0]), "a_y": float(a[1])}
    speeds = sorted(float(s) for s in folder.coefficients["speed_rps"])
    models = {"tangent": DiagnosisModel(folder.rig), "forward": DiagnosisModel(folder.rig, linearization="secant",
                                                                                secant_scheme="forward"),
              "mixed": DiagnosisModel(folder.rig, linearization="secant", secant_scheme="mixed"),
              "central": DiagnosisModel(folder.rig, linearization="secant", secant_scheme="central")}
    floor = MODEL_FLOOR["coefficient_rel"]
    base = coefficients(models, theta0, speeds)
    print(f"{folder_path}: bias in units of the floor ({floor:.3f} of hypot(direct, cross)), per speed")
    print("speed | forward - tangent | mixed - tangent | central - tangent | forward - central | mixed - central")
    for s in speeds:
        b = base
        print(f"{s:5.1f} | " + " | ".join(f"{_relative(b[x][s], b[y][s]) / floor:6.2f}" for x, y in (
            ("forward", "tangent"), ("mixed", "tangent"), ("central", "tangent"), ("forward", "central"),
            ("mixed", "central"))))
    print("what the frozen correction leaves: max over speeds of the change of (scheme - central) from the base "
          "point, and the tangent's own change, in floors")
    for label, move in MOVES.items():
        theta = {**theta0, **{k: theta0.get(k, 1.0 if k == "factor" else 0.0) + v for k, v in move.items()}}
        moved = coefficients(models, theta, speeds)
        left = {"forward": 0.0, "mixed": 0.0}
        tangent_change = 0.0
        for s in speeds:
            ref = moved["central"][s]
            for name in left:
                bias0 = [f - c for f, c in zip(base[name][s], base["central"][s])]
                bias1 = [f - c for f, c in zip(moved[name][s], ref)]
                left[name] = max(left[name], _relative([ref[0] + bias1[0] - bias0[0], ref[1] + bias1[1] - bias0[1]],
                                                       ref))
            tangent_change = max(tangent_change, _relative(moved["tangent"][s], base["tangent"][s]))
        print(f"{label:18s} | forward {left['forward'] / floor:6.3f} | mixed {left['mixed'] / floor:6.3f} | "
              f"tangent's change {tangent_change / floor:6.2f}")


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    main(sys.argv[1])
