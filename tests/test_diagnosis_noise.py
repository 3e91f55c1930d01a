"""The coefficients' noise sigmas (issue 13: false alarms of `none` at doubled noise).

The rig's coefficient noise is relative to the *true* direct coefficient (rig-data-format.md; the virtual rig
draws noise_rel * K_true * N(0, 1)). A sigma taken from the measured direct coefficient holds that same draw,
which makes z = e / (1 + noise_rel e): a cell's chi^2 tail is then heavier than chi^2(n) (the gap map's test).
Taken from the model's prediction (gap.with_coefficient_noise_at) it has its nominal tail under pure noise.
"""
import math

import numpy as np
import pytest
import scipy.stats

from rotorbearing.diagnosis.gap import (MODEL_FLOOR, Observations, direct_coefficient_index, gap_map,
                                        with_coefficient_noise_at)

#: noise-free K, k, D, d of one bearing (N/m, Ns/m) at 50, 70, 100 rev/s: the paper's rig at its misalignment,
#: 80x12 (the benchmark's data mesh)
TRUTH = {50.0: (255879.0, 64702.7, 3204.95, -199.956), 70.0: (261230.0, 85168.7, 3015.07, 18.1445),
         100.0: (265224.0, 93628.6, 2830.98, 84.065)}
NAMES = ("K", "k", "D", "d")


def coefficient_observations(values, noise_rel):
    """Observations of the coefficients only, with the sigmas as build_observations makes them (noise times
    the measured direct coefficient, the floor of the pair's size)."""
    vals, sn, sm, obsname, speed, cell, comp = [], [], [], [], [], [], []
    for s, row in values.items():
        for j, name in enumerate(NAMES):
            direct, cross = (row[0], row[1]) if name in "Kk" else (row[2], row[3])
            vals.append(row[j]); sn.append(noise_rel * abs(direct))
            sm.append(MODEL_FLOOR["coefficient_rel"] * math.hypot(direct, cross))
            obsname.append(name); speed.append(s); cell.append((name, "50-100 rev/s")); comp.append((s, name))
    n = len(vals)
    return Observations(values=np.array(vals), sigma_noise=np.array(sn), sigma_model=np.array(sm), observable=obsname,
                        speed=np.array(speed), cell=cell, fold=np.arange(n) % 2, kind=["coef"] * n, component=comp,
                        eq_speeds=None, coef_speeds=np.array(sorted(values)), orbit_speed=None, orbit_blocks=[],
                        reference_speed=3.0)


def test_noise_sigma_refers_to_the_predicted_direct_coefficient():
    measured = {s: (r[0] * 1.1, r[1], r[2] * 0.9, r[3]) for s, r in TRUTH.items()}
    obs = coefficient_observations(measured, 0.06)
    pred = coefficient_observations(TRUTH, 0.06).values
    idx = direct_coefficient_index(obs)
    assert [obs.observable[i] for i in idx] == ["K", "K", "D", "D"] * len(TRUTH)
    assert [obs.speed[i] for i in idx] == list(obs.speed)
    new = with_coefficient_noise_at(obs, pred, 0.06)
    for i in range(obs.n):
        direct = TRUTH[obs.speed[i]][0 if obs.observable[i] in "Kk" else 2]
        assert new.sigma_noise[i] == pytest.approx(0.06 * direct, rel=1e-12)
        assert obs.sigma_noise[i] != pytest.approx(new.sigma_noise[i], rel=1e-3)  # the measured one was used before
    assert np.array_equal(new.sigma_model, obs.sigma_model) and np.array_equal(new.values, obs.values)
    with pytest.raises(ValueError, match="noise_coefficient_rel -0.01"):
        with_coefficient_noise_at(obs, pred, -0.01)
    assert np.all(with_coefficient_noise_at(obs, pred, 0.0).sigma_noise == 0)  # noise-free data (rig.json 0)
    bad = pred.copy()
    bad[2] = np.nan
    with pytest.raises(ValueError, match="not finite"):
        with_coefficient_noise_at(obs, bad, 0.06)


@pytest.mark.parametrize("noise_rel", [0.06, 0.09])  # the rig's 3 % doubled and tripled
def test_a_direct_cell_has_its_nominal_tail_under_pure_noise(noise_rel):
    """Pure noise drawn as the virtual rig draws it, a perfect model: the share of draws whose D cell (3 speeds)
    has p < q stays at or below q with the predicted-coefficient sigmas (the floor makes it conservative); with
    sigmas from the measured coefficient it is several times q (the defect). q = 3e-4 is about the first Holm
    threshold of a folder's gap map (alpha 0.01 over ~30 cells)."""
    rng = np.random.default_rng(20261218)
    draws, q = 200_000, 3e-4
    truth_obs = coefficient_observations(TRUTH, noise_rel)
    cell = [i for i in range(truth_obs.n) if truth_obs.observable[i] == "D"]
    true_direct = np.abs(truth_obs.values[direct_coefficient_index(truth_obs)])  # the rig's noise: of the truth
    measured = truth_obs.values + noise_rel * true_direct * rng.standard_normal((draws, truth_obs.n))
    direct = direct_coefficient_index(truth_obs)
    cross = direct + 1  # k after K, d after D at each speed
    assert [truth_obs.observable[i] for i in cross] == ["k", "k", "d", "d"] * len(TRUTH)
    floor = MODEL_FLOOR["coefficient_rel"] * np.hypot(measured[:, direct], measured[:, cross])  # as build_observations
    noise_new = with_coefficient_noise_at(truth_obs, truth_obs.values, noise_rel).sigma_noise  # the prediction's
    z_new = (measured - truth_obs.values) / np.sqrt(noise_new ** 2 + floor ** 2)
    z_old = (measured - truth_obs.values) / np.sqrt((noise_rel * np.abs(measured[:, direct])) ** 2 + floor ** 2)
    p_new = scipy.stats.chi2.sf(np.sum(z_new[:, cell] ** 2, axis=1), len(cell))
    p_old = scipy.stats.chi2.sf(np.sum(z_old[:, cell] ** 2, axis=1), len(cell))
    nominal = q * draws
    print(f"noise {noise_rel}: p < {q} in {np.sum(p_new < q)} (predicted) and {np.sum(p_old < q)} (measured) of {draws} draws, nominal {nominal:.0f}")
    assert np.sum(p_new < q) <= nominal + 3 * math.sqrt(nominal)
    assert np.sum(p_old < q) > 2 * nominal
    # the vectorised cell statistic is the gap map's own (first draws)
    for k in range(3):
        obs = with_coefficient_noise_at(coefficient_observations(
            {s: tuple(measured[k, 4 * j:4 * j + 4]) for j, s in enumerate(TRUTH)}, noise_rel), truth_obs.values, noise_rel)
        gm = gap_map(obs, (obs.values - truth_obs.values) / obs.sigma)
        d = next(c for c in gm.cells if c["observable"] == "D")
        assert d["p"] == pytest.approx(p_new[k], rel=1e-9)


@pytest.mark.parametrize("rig_noise", ["missing", 0.0])
def test_diagnosis_runs_without_a_relative_noise(tmp_path, rig_noise):
    """The noise sigma from the prediction also where rig.json has no noise_coefficient_rel (estimated from the
    baseline's residuals relative to the predicted direct coefficient) and where it is 0 (noise-free data). A
    `none` folder made with the noise off stays `none`: the model's form error lies inside its floor."""
    import json

    from rotorbearing.diagnosis import diagnose
    from rotorbearing.virtual_rig import generate

    folder = tmp_path / "f"
    noise = 0.03 if rig_noise == "missing" else rig_noise
    generate(folder, seed=5, mesh=(32, 6), speeds=(3, 8, 30, 100), orbit=False, noise_coefficient_rel=noise,
             noise_position_m=1e-6 if rig_noise == "missing" else 0.0)
    if rig_noise == "missing":
        rig = json.loads((folder / "rig.json").read_text())
        del rig["noise_coefficient_rel"]
        (folder / "rig.json").write_text(json.dumps(rig))
    res = diagnose(folder, None, plots=False, log=False)
    if rig_noise == "missing":  # drawn at 3 %: 16 coefficients give the estimate to ~20 %
        note = next(n for n in res.notes if n.startswith("noise_coefficient_rel estimated as "))
        assert 0.015 < float(note.split()[3]) < 0.05, note
    else:
        assert res.verdict.status == "none"
