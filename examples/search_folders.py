"""Virtual-rig folders for the global-search measurement (docs/diagnosis_search.md).

Seed 4242 (no development step was tuned on it): four tilts whose directions are spread over the circle
and two large groove pressures (0.5-0.6 bar), generated as the blind benchmark does (its meshes and speeds).

    python examples/search_folders.py OUT_DIR [SEED]
"""
import json
import math
import sys
from pathlib import Path

import numpy as np

from rotorbearing.diagnosis.blind import GEN_MESH, GEN_ORBIT_MESH, GEN_SPEEDS, PAPER_A
from rotorbearing.virtual_rig import generate

SEED = 4242


def cases(seed=SEED):
    rng = np.random.default_rng(seed)
    out = []
    for k in range(4):  # directions spread over the full circle, jittered
        m = rng.uniform(1.2e-3, 1.8e-3)
        phi = 2 * math.pi * (k + rng.uniform(0.1, 0.9)) / 4
        out.append({"angular_misalignment": {"tilt_x_rad": m * math.cos(phi), "tilt_y_rad": m * math.sin(phi)}})
    for _ in range(2):
        out.append({"groove_pressure": {"pressure_Pa": rng.uniform(0.5e5, 0.6e5)}})
    return out


def main(root, seed=SEED):
    root = Path(root)
    for i, eff in enumerate(cases(seed)):
        folder = root / f"case_{i}"
        if (folder / "rig.json").exists():
            continue
        a = (PAPER_A[0] + 8e-6 * math.sin(3.1 * i), PAPER_A[1] + 8e-6 * math.cos(2.3 * i))
        generate(folder, effect=eff, misalignment_m=a, seed=seed + i, mesh=GEN_MESH, orbit_mesh=GEN_ORBIT_MESH,
                 speeds=GEN_SPEEDS)
        print(i, json.dumps(eff), flush=True)


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else SEED)
