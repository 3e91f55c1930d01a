"""JournalBearing.evaluate_outputs (the bearing FMU's lean path) against JournalBearing.evaluate."""
import math

import numpy as np
import pytest

from rotorbearing import JournalBearing
from rotorbearing.bearing import BearingInputError
from rotorbearing.fmus.journal_bearing import JournalBearingSlave
from rotorbearing.reynolds import compiled

OMEGA = 2 * np.pi * 21
KERNELS = ["numpy"] + (["compiled"] if compiled.available() else [])


def flat(res):
    return (*res.force.tolist(), *res.stiffness.ravel().tolist(), *res.damping.ravel().tolist(),
            res.eccentricity_ratio, res.h_min, res.p_max)


def path(clearance, n=15, seed=5):
    """States from centred to eps = 0.75, squeeze and whirl velocities, misalignment, omega = 0 once."""
    rng = np.random.default_rng(seed)
    eps = np.linspace(0.0, 0.75, n)
    angle = rng.uniform(0, 2 * np.pi, n)
    r = (eps * clearance)[:, None] * np.c_[np.cos(angle), np.sin(angle)]
    v = rng.uniform(-0.02, 0.02, (n, 2))
    a = rng.uniform(-0.03, 0.03, (n, 2)) * clearance
    omega = np.where(np.arange(n) == 7, 0.0, OMEGA)
    return [(float(r[i, 0]), float(r[i, 1]), float(v[i, 0]), float(v[i, 1]), float(omega[i]), float(a[i, 0]),
             float(a[i, 1])) for i in range(n)]


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("options", [dict(), dict(tilt_x=5e-4, tilt_y=-2.5e-4, z_offset=0.015, p_end_2=5e4)],
                         ids=["aligned", "tilted, end pressure"])
def test_evaluate_outputs_equal_evaluate_bit_for_bit_along_a_warm_started_path(kernel, options):
    """Two bearings, one called through each method, agree in every output and in the warm start."""
    by_result, by_tuple = JournalBearing(kernel=kernel, **options), JournalBearing(kernel=kernel, **options)
    for r_x, r_y, v_x, v_y, omega, a_x, a_y in path(by_result.clearance):
        expected = flat(by_result.evaluate((r_x, r_y), (v_x, v_y), omega, (a_x, a_y)))
        got = by_tuple.evaluate_outputs(r_x, r_y, v_x, v_y, omega, a_x, a_y)
        assert len(got) == len(JournalBearing.OUTPUT_NAMES) and all(type(x) is float for x in got)
        assert got == expected  # == on floats: bit for bit (no NaN here)
        assert np.array_equal(by_tuple.warm_start, by_result.warm_start)


@pytest.mark.parametrize("kernel", KERNELS)
def test_evaluate_outputs_rejects_bad_input_and_keeps_the_warm_start(kernel):
    jb = JournalBearing(kernel=kernel)
    jb.evaluate_outputs(0.0, -0.5 * jb.clearance, 0.0, 0.0, OMEGA)
    before = jb.warm_start.copy()
    with pytest.raises(BearingInputError, match="film thickness <= 0"):
        jb.evaluate_outputs(0.0, -1.01 * jb.clearance, 0.0, 0.0, OMEGA)
    with pytest.raises(BearingInputError, match="omega must be finite"):
        jb.evaluate_outputs(0.0, 0.0, 0.0, 0.0, math.nan)
    assert np.array_equal(jb.warm_start, before)


def test_fmu_outputs_are_declared_in_evaluate_outputs_order():
    """The FMU zips the tuple onto its outputs by position: the declarations must be in the same order."""
    declared = tuple(v.name for v in JournalBearingSlave.variables if v.causality == "output")
    assert declared == JournalBearing.OUTPUT_NAMES
