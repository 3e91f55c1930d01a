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


def _slave(cls):
    """A slave instance in this process, without an FMU build (its log messages stay in log_queue)."""
    slave = cls(instance_name="test", resources=".")
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    return slave


def _real_refs(slave, names):
    by_name = {var.name: vr for vr, var in slave.vars.items()}
    return [by_name[name] for name in names]


def test_slave_maps_the_tuple_onto_its_outputs():
    """set_real / do_step / get_real of the bearing slave give evaluate's numbers for the same state."""
    slave = _slave(JournalBearingSlave)
    inputs = _real_refs(slave, ("r_x", "r_y", "v_x", "v_y", "omega", "a_x", "a_y"))
    outputs = _real_refs(slave, JournalBearing.OUTPUT_NAMES)
    reference = JournalBearing()
    for state in path(reference.clearance, n=5):
        slave.set_real(inputs, list(state))
        assert slave.do_step(0.0, 1e-3) is True
        r_x, r_y, v_x, v_y, omega, a_x, a_y = state
        assert slave.get_real(outputs) == list(flat(reference.evaluate((r_x, r_y), (v_x, v_y), omega, (a_x, a_y))))


def test_a_tuple_of_the_wrong_length_is_an_error_not_a_crash():
    class Short(JournalBearingSlave):
        def compute_outputs(self, jb, u, t):
            return super().compute_outputs(jb, u, t)[:-1]

    slave = _slave(Short)
    slave.set_real(_real_refs(slave, ("r_y",)), [-0.3 * JournalBearing().clearance])
    assert slave.do_step(0.0, 1e-3) is False
    messages = [m.msg for m in slave.log_queue]
    assert any("returned 12 values for 13 outputs" in m for m in messages), messages


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("options", [dict(), dict(tilt_x=5e-4, tilt_y=-2.5e-4, z_offset=0.015, p_end_2=5e4)],
                         ids=["aligned", "tilted, end pressure"])
def test_forces_batch_equals_consecutive_force_calls_bit_for_bit(kernel, options):
    """JournalBearing.forces (one call for many states, the diagnosis's secant K, D) against one force call
    per state on a twin bearing: the same forces and the same warm start after the batch; a closed film
    in the batch is a BearingInputError."""
    one, batch = JournalBearing(kernel=kernel, **options), JournalBearing(kernel=kernel, **options)
    states = [s for s in path(one.clearance) if s[4] != 0.0]
    a = (states[0][5], states[0][6])
    r = np.array([s[:2] for s in states])
    v = np.array([s[2:4] for s in states])
    expected = np.array([one.force(ri, vi, OMEGA, a) for ri, vi in zip(r, v)])
    got = batch.forces(r, v, OMEGA, a)
    assert got.shape == (len(states), 2) and np.array_equal(got, expected)
    assert np.array_equal(batch.warm_start, one.warm_start)
    with pytest.raises(BearingInputError, match="film thickness"):
        batch.forces([[0.0, 0.0], [2 * one.clearance, 0.0]], [[0.0, 0.0], [0.0, 0.0]], OMEGA)
    for bad_r, bad_v, bad_omega, bad_a, name in (([[0.0, 0.0], [np.nan, 0.0]], [[0.0, 0.0]] * 2, OMEGA, a, "r"),
                                                 ([[0.0, 0.0]] * 2, [[0.0, 0.0], [0.0, np.inf]], OMEGA, a, "v"),
                                                 ([[0.0, 0.0]], [[0.0, 0.0]], np.nan, a, "omega"),
                                                 ([[0.0, 0.0]], [[0.0, 0.0]], OMEGA, (0.0, np.nan), "a")):
        with pytest.raises(BearingInputError, match=f"{name} must be finite"):
            batch.forces(bad_r, bad_v, bad_omega, bad_a)
