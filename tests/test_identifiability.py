"""The identifiability rule's likelihood-ratio form (selection.identified_apart; docs/diagnosis.md, "2026-12-25
(branch pairpath)") on toy least-squares models whose profiles are linear least squares (closed form, numpy's
lstsq): a pair whose second member acts only through the first (y = a + t x + s t x^2: s does nothing at t = 0, as a
groove pressure does nothing in a full film without a tilt), and a look-alike pair (one column nearly parallel to
the other's). The correlation of the estimates is (J^T J)^-1's at the fit. No bearing solve."""
import math

import numpy as np
import pytest

from rotorbearing.diagnosis.selection import COLLINEAR, identified_apart, neutral_threshold, profile_beyond_neutral

X = np.linspace(0.0, 1.0, 31)
SIGMA = 0.02
RNG = np.random.default_rng(7)


def _lstsq_chi2(columns, y):
    """min over the coefficients of the columns of sum ((y - A c) / SIGMA)^2 (a linear profile: exact)."""
    A = np.column_stack(columns)
    coef = np.linalg.lstsq(A, y, rcond=None)[0]
    return float(np.sum((y - A @ coef) ** 2)) / SIGMA**2, coef


def _correlation(J, i, j):
    C = np.linalg.inv(J.T @ J)
    return float(C[i, j] / math.sqrt(C[i, i] * C[j, j]))


def _product_model_fit(y):
    """Least squares of y = a + t x + s t x^2 by Gauss-Newton from (0, 1, 1); returns (a, t, s, chi2)."""
    p = np.array([0.0, 1.0, 1.0])
    for _ in range(50):
        a, t, s = p
        r = y - (a + t * X + s * t * X**2)
        J = np.column_stack([np.ones_like(X), X + s * X**2, t * X**2])
        step = np.linalg.lstsq(J, r, rcond=None)[0]
        p = p + step
        if np.max(np.abs(step)) < 1e-13:
            break
    a, t, s = p
    return a, t, s, float(np.sum((y - (a + t * X + s * t * X**2)) ** 2)) / SIGMA**2


def test_a_member_that_acts_only_through_the_other_is_correlated_yet_identified():
    """y = a + t x + s t x^2 with t = 1, s = 1.5 (the candidate t, the accepted s): near the fit s and t trade off
    (their estimates correlate beyond COLLINEAR, so the correlation rule refuses t), but with t at neutral nothing
    of the signal is left (s acts only through t), and with s at neutral t x cannot make the x^2 part: both rises
    are thousands, far beyond their thresholds, and the likelihood-ratio form accepts the pair."""
    y = 0.2 + 1.0 * X + 1.5 * 1.0 * X**2 + SIGMA * RNG.standard_normal(X.size)
    a, t, s, chi2 = _product_model_fit(y)
    J = np.column_stack([np.ones_like(X), X + s * X**2, t * X**2]) / SIGMA
    assert abs(_correlation(J, 1, 2)) > COLLINEAR
    own_rise = float(np.sum((y - y.mean()) ** 2)) / SIGMA**2 - chi2  # t = 0: y = a, s has no effect
    other_rise = _lstsq_chi2([np.ones_like(X), X], y)[0] - chi2  # s = 0: y = a + t x
    assert own_rise > 1e3 and other_rise > 1e2
    assert identified_apart(own_rise, 1, other_rise, 1)


def test_a_look_alike_is_refused_both_ways():
    """y = a + s x + t (x + 0.02 x^2), the data made by s alone (s = 1, t = 0): the columns are nearly parallel, so
    with either at neutral the other takes its place and the rise stays within noise (< 4): not identified apart,
    whatever the correlation. And made by both (s = 1, t = 1): each rise is (estimate / marginal SE)^2, the
    marginal SE widened by the correlation (the quadratic limit), still below 4 here: refused as the correlation
    rule refuses it."""
    one, lin, near = np.ones_like(X), X, X + 0.02 * X**2
    for t_true in (0.0, 1.0):
        y = 0.2 + 1.0 * X + t_true * near + SIGMA * RNG.standard_normal(X.size)
        chi2, coef = _lstsq_chi2([one, lin, near], y)
        J = np.column_stack([one, lin, near]) / SIGMA
        C = np.linalg.inv(J.T @ J)
        assert abs(_correlation(J, 1, 2)) > COLLINEAR
        own_rise = _lstsq_chi2([one, lin], y)[0] - chi2
        other_rise = _lstsq_chi2([one, near], y)[0] - chi2
        # the quadratic limit: the profile's rise is the Wald statistic with the marginal (correlated) SE
        assert own_rise == pytest.approx(coef[2] ** 2 / C[2, 2], rel=1e-6)
        assert other_rise == pytest.approx(coef[1] ** 2 / C[1, 1], rel=1e-6)
        assert not identified_apart(own_rise, 1, other_rise, 1)


def test_identified_apart_needs_both_rises_beyond_their_thresholds():
    """Both rises against neutral_threshold (4 for one parameter, 9 for two): one short is enough to refuse; nan is
    not beyond (profile_beyond_neutral), inf is."""
    for n_own, n_other in ((1, 1), (2, 1), (1, 2), (2, 2)):
        t_own, t_other = neutral_threshold(n_own), neutral_threshold(n_other)
        assert identified_apart(t_own * 1.01, n_own, t_other * 1.01, n_other)
        assert not identified_apart(t_own * 0.99, n_own, t_other * 100, n_other)
        assert not identified_apart(t_own * 100, n_own, t_other * 0.99, n_other)
    assert identified_apart(math.inf, 2, 10.0, 1)
    assert not identified_apart(math.nan, 1, 100.0, 1) and not profile_beyond_neutral(math.nan, 1)


def test_real_pair_that_pays_only_together_is_reached(tmp_path):
    """A groove pressure of 1.5 bar with a tilt of (1.0, -0.9) mrad at the paper's misalignment (tuning folder 7111's
    truth; 9 speeds, equilibria and coefficients only, data on 24 x 4, fits on 16 x 3 with a 24 x 4 correction, the
    two effects as the only candidates). Alone the groove pressure fits a 75 kPa basin (the film is full at this
    misalignment from ~1 bar without a tilt, where the pressure no longer acts), alone the tilt does not pay; round
    2's search of the tilt on top of the groove pressure reaches the pair's basin, where the tilt's parameters
    correlate beyond 0.9 with the pressure, so the correlation rule refused it (main: `unexplained`, nothing named).
    The likelihood-ratio form accepts it: with either at neutral the chi^2 rises by thousands. Checked against the
    truth: both effects named, the named pressure nearer the truth than the one reached alone, the tilt's direction
    within 10 degrees (mod 180), the misalignment within 5 um. On this folder the pair's pressure and tilt size
    trade off (212.6 kPa and 1.12 mrad where the truth is 150 kPa and 1.35 mrad; its 95 % profile interval,
    159-292 kPa, misses the truth), so no closer check of the sizes. ~85 s CPU (2-4 min wall at load 3, nice 10)."""
    from rotorbearing.datafolder import read_folder
    from rotorbearing.diagnosis import decide, limit_blas_threads
    from rotorbearing.virtual_rig import generate

    limit_blas_threads()
    truth = {"pressure_Pa": 1.5e5, "tilt_x_rad": 1.0e-3, "tilt_y_rad": -0.9e-3}
    generate(tmp_path, effect={"groove_pressure": {"pressure_Pa": truth["pressure_Pa"]},
                               "angular_misalignment": {"tilt_x_rad": truth["tilt_x_rad"], "tilt_y_rad": truth["tilt_y_rad"]}},
             misalignment_m=(-0.15e-3, 0.07e-3), seed=13, speeds=(3, 4, 6, 10, 15, 25, 40, 60, 100), orbit=False,
             mesh=(24, 4))
    res, _ = decide.run_diagnosis(read_folder(tmp_path), mesh=(16, 3), fine_mesh=(24, 4),
                                  candidates=("groove_pressure", "angular_misalignment"))
    tried_tilt = [t for r in res.rounds for t in r.tried
                  if t["name"] == "angular_misalignment" and t.get("on_top_of") == ["groove_pressure"]]
    assert tried_tilt and "identifiability" in tried_tilt[0], [t.get("why_not") for t in tried_tilt]
    record = tried_tilt[0]["identifiability"]
    assert abs(record["correlation"]) > COLLINEAR  # the case the correlation rule refuses
    assert record["separated"] and record["own_rise"] > 100 * record["own_threshold"]
    v = res.verdict
    assert v.status == "explained" and sorted(v.effects) == ["angular_misalignment", "groove_pressure"], v.summary
    # the pressure of the pair's basin, not of the basin the groove pressure reached alone in round 1: nearer the
    # truth on a log scale (the two trade off along the correlation, so the pair's pressure itself is loose here)
    alone = res.rounds[0].tried[[t["name"] for t in res.rounds[0].tried].index("groove_pressure")]
    p_alone, p_pair = alone["parameters"]["pressure_Pa"], v.effect_parameters["groove_pressure"]["pressure_Pa"]
    assert abs(math.log(p_pair / truth["pressure_Pa"])) < abs(math.log(p_alone / truth["pressure_Pa"])), (p_alone, p_pair)
    tx, ty = (v.effect_parameters["angular_misalignment"][k] for k in ("tilt_x_rad", "tilt_y_rad"))
    d_phi = (math.atan2(ty, tx) - math.atan2(truth["tilt_y_rad"], truth["tilt_x_rad"])) % math.pi
    assert min(d_phi, math.pi - d_phi) < math.radians(10.0), (tx, ty)
    assert math.hypot(res.final_misalignment_m[0] + 0.15e-3, res.final_misalignment_m[1] - 0.07e-3) < 5e-6
