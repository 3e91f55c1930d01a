"""Per-folder false-alarm rate of the gap map under pure noise and a perfect model (issue 13).

Monte Carlo of a whole gap map with the cell structure of a benchmark folder (15 speeds: x, y, K, k, D, d in
three speed ranges; 12 orbit cells of 4 values), Holm at family-wise alpha 0.01 (``gap.holm_step_down``). The
coefficients are a noise-free twin's (``coefficients.csv`` of a folder made with the noise off) plus noise as
the virtual rig draws it (``noise_rel`` times the true direct coefficient); the model is the truth, so every
significant cell is a false alarm. The coefficients' sigma is taken once from the measured direct coefficient
(as before the fix) and once from the prediction (``gap.with_coefficient_noise_at``). The equilibrium and
orbit cells are drawn as exact standard normals (their noise is absolute, so their sigmas hold no draw).

    python examples/noise_false_alarm_mc.py TWIN_DIR [DRAWS]
"""
import sys
from pathlib import Path

import numpy as np
import scipy.stats

from rotorbearing.diagnosis.gap import MODEL_FLOOR, SPEED_RANGES, holm_step_down
from rotorbearing.virtual_rig import NOISE_COEFFICIENT_REL


def main(twin, draws=20000, seed=1):
    co = np.genfromtxt(Path(twin) / "coefficients.csv", delimiter=",", names=True)
    speeds = co["speed_rps"]
    truth = np.column_stack([co["K_N_per_m"], co["k_N_per_m"], co["D_Ns_per_m"], co["d_Ns_per_m"]])
    direct_col = np.array([0, 0, 2, 2])
    cross_col = np.array([1, 1, 3, 3])
    ranges = [np.flatnonzero((speeds >= lo) & (speeds < hi)) for lo, hi in SPEED_RANGES]
    rng = np.random.default_rng(seed)
    for scale in (1, 2, 3):
        rel = NOISE_COEFFICIENT_REL * scale
        alarms = {"measured": 0, "predicted": 0}
        worst_direct = {"measured": 0, "predicted": 0}
        for _ in range(draws):
            meas = truth + rel * truth[:, direct_col] * rng.standard_normal(truth.shape)
            floor = MODEL_FLOOR["coefficient_rel"] * np.hypot(meas[:, direct_col], meas[:, cross_col])
            other_p = [scipy.stats.chi2.sf(np.sum(rng.standard_normal(len(r)) ** 2), len(r)) for r in ranges for _ in "xy"]
            other_p += [scipy.stats.chi2.sf(np.sum(rng.standard_normal(4) ** 2), 4) for _ in range(12)]
            for label, ref in (("measured", np.abs(meas[:, direct_col])), ("predicted", np.abs(truth[:, direct_col]))):
                z = (meas - truth) / np.sqrt((rel * ref) ** 2 + floor ** 2)
                p = [scipy.stats.chi2.sf(np.sum(z[r, j] ** 2), len(r)) for r in ranges for j in range(4)]
                sig, _ = holm_step_down(p + other_p, 0.01)
                alarms[label] += any(sig)
                worst_direct[label] += any(sig[k] for k in range(len(p)) if k % 4 in (0, 2))
        print(f"noise x {scale} ({100 * rel:g} %): folders with a significant cell, sigma from the measured coefficient "
              f"{alarms['measured']} / {draws} ({100 * alarms['measured'] / draws:.2f} %; a K or D cell: "
              f"{worst_direct['measured']}), from the prediction {alarms['predicted']} / {draws} "
              f"({100 * alarms['predicted'] / draws:.2f} %; a K or D cell: {worst_direct['predicted']}); "
              f"Holm's bound 1 %", flush=True)


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 20000)
