"""The shim's Real buffer (fmus/_shim.py point 6, fmus/_shared.py) against pythonfmu's path.

The same scripted sequence of raw FMI calls (statuses, values, log messages) runs on the same
JournalBearing.fmu with the buffer on and with it off (``ROTORBEARING_SHIM_BUFFER=off``: every call
through pythonfmu, as before the buffer): both must agree bit for bit. Each run is a fresh
interpreter (FMUs of a process share one Python)."""
import json
import math
import os

import pytest
from conftest import run_py

from rotorbearing.bearing import JournalBearing
from rotorbearing.rig import TABLE_1

C = TABLE_1.radial_clearance_m
INPUTS = ["r_x", "r_y", "v_x", "v_y", "omega", "a_x", "a_y"]
STATES = [[0.1 * C, -0.5 * C, 1e-4, -2e-4, 2 * math.pi * 20, 0.0, 0.0],
          [0.3 * C, -0.6 * C, -1e-4, 1e-4, 2 * math.pi * 25, 1e-5, -1e-5],
          [-0.2 * C, -0.7 * C, 0.0, 3e-4, 2 * math.pi * 30, 0.0, 2e-5]]

# Every call is recorded as [what, status, values (repr), messages logged during it].
SCRIPT = r"""
import ctypes, json, math, sys
from fmpy import read_model_description, extract
from fmpy.fmi2 import FMU2Slave
from rotorbearing.fmus._harness import collecting_callbacks

path, states = sys.argv[1], json.loads(sys.argv[2])
C = -states[0][1] / 0.5  # the clearance
md = read_model_description(path)
vr = {v.name: v.valueReference for v in md.modelVariables}
outputs = [v.name for v in md.modelVariables if v.causality == "output"]
inputs = ["r_x", "r_y", "v_x", "v_y", "omega", "a_x", "a_y"]
unzipped = extract(path)
log = []
record = []


def instance(name, logging_on):
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName=name)
    fmu.instantiate(callbacks=collecting_callbacks(lambda s, c, m: log.append([name, s, m])), loggingOn=logging_on)
    return fmu


a, b = instance("a", True), instance("b", False)  # a forwards its debug messages too
n_log = len(log)
unzipped = extract(path)  # c: another extraction of the FMU, a library of its own in this process
c = instance("c", True)
record.append(["instantiated c", 0, None, [m[:2] + [m[2]] for m in log[n_log:]]])
dll = a.dll
dll.fmi2SetReal.argtypes = dll.fmi2GetReal.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t,
                                                       ctypes.c_void_p]
dll.fmi2DoStep.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
for f in (dll.fmi2SetReal, dll.fmi2GetReal, dll.fmi2DoStep, dll.fmi2GetFMUstate, dll.fmi2SetFMUstate,
          dll.fmi2Reset, dll.fmi2GetInteger, dll.fmi2SetInteger, dll.fmi2SetupExperiment,
          dll.fmi2EnterInitializationMode, dll.fmi2ExitInitializationMode):
    f.restype = ctypes.c_int


def call(what, f, *args, values=None):
    n = len(log)
    st = f(*args)
    record.append([what, st, [repr(x) for x in values] if values is not None else None,
                   [m[:2] + [m[2].split(chr(10))[0]] for m in log[n:]]])
    return st


def set_real(fmu, names, values, what="set"):
    arr = (ctypes.c_uint * len(names))(*[vr[n] for n in names])
    vals = (ctypes.c_double * len(names))(*values)
    return call(f"{what} {names}", dll.fmi2SetReal, fmu.component, arr, len(names), vals)


def get_real(fmu, names, what="get"):
    arr = (ctypes.c_uint * len(names))(*[vr[n] for n in names])
    vals = (ctypes.c_double * len(names))()
    n = len(record)
    call(f"{what} {names}", dll.fmi2GetReal, fmu.component, arr, len(names), vals)
    record[n][2] = [repr(x) for x in vals]
    return list(vals)


def step(fmu, t=0.0, h=1e-3):
    return call(f"doStep {t} {h}", dll.fmi2DoStep, fmu.component, t, h, 1)


def get_state(fmu):
    state = ctypes.c_void_p()
    call("getFMUstate", dll.fmi2GetFMUstate, fmu.component, ctypes.byref(state))
    return state


def set_state(fmu, state):
    call("setFMUstate", dll.fmi2SetFMUstate, fmu.component, state)


def initialize(fmu, **parameters):
    call("setup", dll.fmi2SetupExperiment, fmu.component, 0, ctypes.c_double(0.0), ctypes.c_double(0.0), 0,
         ctypes.c_double(0.0))
    call("enter", dll.fmi2EnterInitializationMode, fmu.component)
    if parameters:
        set_real(fmu, list(parameters), list(parameters.values()), "set parameters")
    call("exit", dll.fmi2ExitInitializationMode, fmu.component)


initialize(a, tilt_x=2e-4, z_offset=0.01)
initialize(b)
get_real(a, outputs, "start outputs")                      # computed on the first read
get_real(a, inputs + ["viscosity"], "start inputs")
for s in states:                                           # set, read before the doStep, step, read again
    set_real(a, inputs, s)
    get_real(a, outputs)
    step(a)
    get_real(a, outputs, "after doStep")
for s in states:                                           # set, step, read (the benchmark's cycle)
    set_real(a, inputs, s)
    step(a)
    get_real(a, outputs)
set_real(a, ["r_x"], [0.25 * states[0][0]])                # an input set after a read: never stale
get_real(a, ["F_x", "r_x"])
set_real(b, inputs, states[2])                             # two instances, interleaved
get_real(b, outputs, "b")
get_real(a, outputs, "a")
saved = get_state(a)                                       # FMU state: the held inputs are part of it
set_real(a, inputs, states[1])
step(a)
get_real(a, outputs + inputs, "after a state was saved")
set_state(a, saved)
get_real(a, inputs + outputs, "restored")
step(a)
get_real(a, outputs, "a step after the restore")
set_real(a, inputs, states[2])
saved2 = get_state(a)                                      # saved with an input set but not computed yet
get_real(a, outputs)
set_state(a, saved2)
get_real(a, inputs + outputs, "restored before computing")
set_real(a, ["viscosity"], [0.03], "tunable parameter")     # a parameter goes to the slave
get_real(a, outputs)
set_real(a, ["r_y", "density"], [-0.55 * C, 870.0], "input and parameter in one call")
get_real(a, outputs + ["r_y", "density"])
set_real(a, ["r_x"], [math.nan], "NaN input")              # bad inputs: warning on read, discard on step
get_real(a, outputs)
step(a)
get_real(a, outputs)
set_real(a, ["r_x", "r_y"], [0.0, -1.5 * C], "beyond the clearance")
step(a)
get_real(a, ["F_x", "eccentricity_ratio"])
set_real(a, inputs, states[0])
step(a)
get_real(a, outputs, "recovered")
set_real(a, ["viscosity"], [-1.0], "invalid parameter")   # invalid parameter: fmi2Error, named
step(a)
get_real(a, outputs)
set_real(a, ["viscosity"], [0.021])
step(a)
get_real(a, outputs, "valid again")
set_real(a, ["F_x"], [1.0], "set an output")               # errors of pythonfmu's path
get_real(a, ["F_x", "n_circumferential"], "get an Integer as Real")
ival = (ctypes.c_int * 1)()
call("get Integer", dll.fmi2GetInteger, a.component, (ctypes.c_uint * 1)(vr["n_circumferential"]), 1, ival,
     values=None)
call("set Integer", dll.fmi2SetInteger, a.component, (ctypes.c_uint * 1)(vr["n_circumferential"]), 1,
     (ctypes.c_int * 1)(12))
get_real(a, outputs, "after a mesh change")
call("reset", dll.fmi2Reset, a.component)                  # a new slave: start values again
get_real(a, inputs, "inputs after reset")
initialize(a)
set_real(a, inputs, states[1])
step(a)
get_real(a, outputs, "after reset")
get_real(b, outputs, "b untouched")
initialize(c)
set_real(c, inputs, states[1])
step(c)
get_real(c, outputs, "c, the same calls as a after its reset")
a.terminate(); a.freeInstance()
b.terminate(); b.freeInstance()
c.terminate(); c.freeInstance()
print(json.dumps(record))
"""


@pytest.fixture(scope="module")
def runs(built_fmus):
    fmu = built_fmus / "JournalBearing.fmu"
    on = run_py(SCRIPT, fmu, json.dumps(STATES), env=dict(os.environ, ROTORBEARING_SHIM_BUFFER="on"))
    off = run_py(SCRIPT, fmu, json.dumps(STATES), env=dict(os.environ, ROTORBEARING_SHIM_BUFFER="off"))
    return on, off


SERVED = "served by the shim's buffer"  # the shim's debug message when a slave attaches


def test_buffer_gives_pythonfmus_statuses_values_and_messages_bit_for_bit(runs):
    on, off = runs
    assert len(on) == len(off)
    # c (logging on, its own extraction) attaches at its instantiation, a's new slave at the reset
    assert [r[0] for r in on if any(SERVED in m[2] for m in r[3])] == ["instantiated c", "reset"]
    for got, want in zip(on, off):
        got = got[:3] + [[m for m in got[3] if SERVED not in m[2]]]
        assert got == want


def _entry(record, what):
    return next(r for r in record if r[0].startswith(what))


def test_outputs_are_the_cores_and_never_stale(runs):
    """Independent of the comparison: each read equals a direct evaluate of the inputs set last, by
    a bearing that evaluated the same sequence (the same warm starts)."""
    from rotorbearing.fmus.journal_bearing import JournalBearingSlave

    on, _ = runs
    declared = JournalBearingSlave.variables
    start = {v.name: v.start for v in declared if v.causality == "parameter"}
    jb = JournalBearing(**{**start, "tilt_x": 2e-4, "z_offset": 0.01})
    defaults = [next(v.start for v in declared if v.name == n) for n in INPUTS]
    assert _entry(on, "start outputs")[2] == [repr(x) for x in jb.evaluate_outputs(*defaults)]
    reads = [r for r in on if r[0].startswith("get ['F_x', 'F_y'")]
    for s, r in zip(STATES + STATES, reads):  # read before the doStep, then set-step-read
        assert r[1] == 0
        assert r[2] == [repr(x) for x in jb.evaluate_outputs(*s)]
    stale = _entry(on, "get ['F_x', 'r_x']")
    x = [0.25 * STATES[0][0]] + STATES[2][1:]
    assert stale[2] == [repr(jb.evaluate_outputs(*x)[0]), repr(x[0])]


def test_state_round_trips_the_held_inputs(runs):
    on, _ = runs
    restored = _entry(on, "restored ")
    n = len(STATES[0])
    assert restored[1] == 0
    assert restored[2][:n] == [repr(x) for x in [0.25 * STATES[0][0]] + STATES[2][1:]]
    before = _entry(on, "restored before computing")
    assert before[2][:n] == [repr(x) for x in STATES[2]]


def test_errors_name_the_value_and_the_limit(runs):
    on, _ = runs
    nan_step = _entry(on, "doStep")  # the first steps are fine
    assert nan_step[1] == 0
    steps = [r for r in on if r[0].startswith("doStep")]
    bad = [r for r in steps if r[1] != 0]
    assert [r[1] for r in bad] == [2, 2, 3]  # NaN input, beyond the clearance: discard; invalid parameter: error
    assert "r_x = nan is not finite" in bad[0][3][0][2]
    assert "reaches the clearance 0.00017 m" in bad[1][3][0][2]
    assert "viscosity" in bad[2][3][0][2] and "-1.0" in bad[2][3][0][2]


def test_instances_of_two_extractions_and_a_reset_instance_agree(runs):
    on, _ = runs
    assert _entry(on, "c, the same calls")[1:3] == _entry(on, "after reset")[1:3]
    assert _entry(on, "b untouched")[2] == _entry(on, "b ")[2]
