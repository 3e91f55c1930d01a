"""LavalRotor.fmu and ElasticRotor.fmu run by fmpy (builds and FMU runs in subprocesses, because
all pythonfmu FMUs of a process share one Python interpreter)."""
import math
import os
import re
import shutil
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from conftest import run_py

from rotorbearing.fmus._rotor import expm
from rotorbearing.rig import TABLE_1
from rotorbearing.rotors import ElasticRotor




@pytest.fixture(scope="module")
def models(tmp_path_factory):
    out = tmp_path_factory.mktemp("models")
    run_py("""
        import sys, json
        from rotorbearing.fmus import build_all
        print(json.dumps([str(p) for p in build_all(sys.argv[1], verbose=False)]))
        """, out)
    return out


PORTS_IN = ([f"F{k}_{c}" for k in (1, 2) for c in "xy"]
            + [f"{m}{k}_{ij}" for k in (1, 2) for m in "KD" for ij in ("xx", "xy", "yx", "yy")]
            + ["omega", "F_ext_x", "F_ext_y", "settle"])
PORTS_OUT = [f"{p}{k}_{c}" for k in (1, 2) for p in "rv" for c in "xy"] + ["disk_x", "disk_y", "disk_v_x", "disk_v_y"]


@pytest.mark.parametrize("name", ["LavalRotor", "ElasticRotor"])
def test_validate_and_same_ports(models, name):
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    path = models / f"{name}.fmu"
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    v = {x.name: x for x in md.modelVariables}
    assert sorted(n for n, x in v.items() if x.causality == "input") == sorted(PORTS_IN)
    assert sorted(n for n, x in v.items() if x.causality == "output") == sorted(PORTS_OUT)
    assert v["fluid_model"].type == "Integer" and v["fluid_model"].start == "1"
    assert "1 = nonlinear" in v["fluid_model"].description and "2 = linearized" in v["fluid_model"].description
    assert not [n for n, x in v.items() if x.type == "String"]
    # defaults are the rig of Table 1: an FMU wired by hand without parameters behaves like the rig
    assert float(v["omega"].start) == pytest.approx(2 * math.pi * TABLE_1.orbit_speed_rps, rel=1e-15)
    assert float(v["unbalance_kg_m"].start) == TABLE_1.unbalance_kg_m > 0
    assert all(x.description for x in v.values())
    assert all(x.unit for x in v.values() if x.type == "Real")
    assert v["F1_x"].unit == "N" and v["K2_xy"].unit == "N/m" and v["D1_yy"].unit == "N.s/m"
    assert v["unbalance_kg_m"].unit == "kg.m"
    for o in md.outputs:  # positions depend on the state only (no direct feedthrough)
        assert o.dependencies == []


@pytest.mark.parametrize("name", ["LavalRotor", "ElasticRotor"])
def test_default_experiment_runs(models, name):
    res = run_py("""
        import sys, json
        from fmpy import simulate_fmu
        r = simulate_fmu(sys.argv[1], start_values={"r_init_x": 1e-5, "unbalance_kg_m": 0.0}, output=["disk_x", "r1_x"])
        print(json.dumps([r["time"].tolist(), r["disk_x"].tolist()]))
        """, models / f"{name}.fmu")
    t, x = np.array(res[0]), np.array(res[1])
    assert t[-1] == pytest.approx(0.1) and x[0] == pytest.approx(1e-5, rel=1e-12)
    assert np.all(np.abs(x) <= 1.0001e-5)  # free undamped vibration, no growth


def test_laval_free_vibration_matches_closed_form(models):
    """No bearing force: m r'' + c r = 0 -> r = r0 cos(w t) + v0/w sin(w t), w = sqrt(c/m)."""
    m, c = 4.0, 3.0e5
    res = run_py("""
        import sys, json
        from rotorbearing.fmus._harness import FmuHarness
        h = FmuHarness(sys.argv[1], "free")
        assert h.initialize(rotor_mass_kg=4.0, shaft_stiffness_N_per_m=3.0e5, r_init_x=1e-5, v_init_y=2e-3,
                            unbalance_kg_m=0.0) == 0, h.messages
        out, t = [], 0.0
        for i in range(300):
            assert h.step(t, 7e-4) == 0, h.messages
            t += 7e-4
            out.append([t] + h.get("disk_x", "disk_y", "v1_x", "r2_y"))
        h.close()
        print(json.dumps(out))
        """, models / "LavalRotor.fmu")
    a = np.array(res)
    t, w = a[:, 0], math.sqrt(c / m)
    np.testing.assert_allclose(a[:, 1], 1e-5 * np.cos(w * t), rtol=0, atol=1e-16)
    np.testing.assert_allclose(a[:, 2], 2e-3 / w * np.sin(w * t), rtol=0, atol=1e-16)
    np.testing.assert_allclose(a[:, 3], -1e-5 * w * np.sin(w * t), rtol=0, atol=1e-13)
    np.testing.assert_array_equal(a[:, 4], a[:, 2])  # both journals = disk for the LAVAL rotor


def test_unbalance_and_linearized_capture_laval(models):
    """A constant stiffness/damping force from the 'bearings' + unbalance: the steady response is the
    closed-form harmonic one; 'linearized' freezes the inputs of the first step."""
    m, c, K, D, U, W = 5.0, 295e3, 2e5, 2e3, 5e-4, 2 * math.pi * 21
    res = run_py("""
        import sys, json, math
        from rotorbearing.fmus._harness import FmuHarness
        K, D, W = 2e5, 2e3, 2 * math.pi * 21
        out = {}
        for model in ("nonlinear", "linearized"):
            h = FmuHarness(sys.argv[1], model)
            h._call(h.fmu.setupExperiment, None, 0.0); h._call(h.fmu.enterInitializationMode)
            h.fmu.setInteger([h.vars["fluid_model"].valueReference], [{"nonlinear": 1, "linearized": 2}[model]])
            h.set(unbalance_kg_m=5e-4, omega=W)
            h._call(h.fmu.exitInitializationMode)
            t, rows = 0.0, []
            for i in range(1500):
                r = h.get("r1_x", "r1_y", "v1_x", "v1_y")
                # 'bearings': F = -K r - D v for both, each with half of K and D; inputs change every step
                kk, dd = (K / 2, D / 2) if (model == "nonlinear" or i == 0) else (1e9, 1e9)
                vals = {}
                for k in (1, 2):
                    vals.update({f"F{k}_x": -kk * r[0] - dd * r[2], f"F{k}_y": -kk * r[1] - dd * r[3],
                                 f"K{k}_xx": kk, f"K{k}_yy": kk, f"D{k}_xx": dd, f"D{k}_yy": dd})
                h.set(**vals)
                assert h.step(t, 1e-3) == 0, h.messages
                t += 1e-3
                rows.append([t] + h.get("disk_x", "disk_y"))
            out[model] = rows
            h.close()
        print(json.dumps(out))
        """, models / "LavalRotor.fmu")
    # steady state of m r'' + D r' + (c + K) r = U W^2 e^{iWt}
    z = U * W**2 / (c + K - m * W**2 + 1j * W * D)
    for model in ("nonlinear", "linearized"):
        a = np.array(res[model])
        t, tail = a[:, 0], slice(-200, None)
        expect = z * np.exp(1j * W * t)
        np.testing.assert_allclose(a[tail, 1], expect.real[tail], rtol=0, atol=1e-8 * abs(z))
        np.testing.assert_allclose(a[tail, 2], expect.imag[tail], rtol=0, atol=1e-8 * abs(z))


def test_elastic_free_vibration_matches_modes(models):
    """No bearing force: each modal coordinate q_i = q0_i cos(omega_i t)."""
    rotor = ElasticRotor(TABLE_1)
    res = run_py("""
        import sys, json
        from rotorbearing.fmus._harness import FmuHarness
        h = FmuHarness(sys.argv[1], "free")
        assert h.initialize(q0_1=1e-5, q0_3=2e-7, q0_8=-1e-6, unbalance_kg_m=0.0) == 0, h.messages
        out, t = [], 0.0
        for i in range(100):
            assert h.step(t, 1e-3) == 0, h.messages
            t += 1e-3
            out.append([t] + h.get("disk_x", "disk_y", "r1_x", "r2_y"))
        h.close()
        print(json.dumps(out))
        """, models / "ElasticRotor.fmu")
    a = np.array(res)
    t = a[:, 0]
    w = np.concatenate([rotor.omega_rad_per_s] * 2)
    q0 = np.zeros(12)
    q0[[0, 2, 7]] = 1e-5, 2e-7, -1e-6
    q = q0[None, :] * np.cos(np.outer(t, w))
    for col, (port, comp) in zip((1, 2, 3, 4), ((rotor.disk_port, 0), (rotor.disk_port, 1),
                                                (rotor.bearing_ports[0], 0), (rotor.bearing_ports[1], 1))):
        np.testing.assert_allclose(a[:, col], q @ port[comp], rtol=0, atol=1e-14)


@pytest.mark.parametrize("name", ["LavalRotor", "ElasticRotor"])
def test_rollback_is_bit_identical(models, name):
    res = run_py("""
        import sys, json, math
        from rotorbearing.fmus._harness import FmuHarness
        h = FmuHarness(sys.argv[1], "roll")
        h._call(h.fmu.setupExperiment, None, 0.0); h._call(h.fmu.enterInitializationMode)
        h.fmu.setInteger([h.vars["fluid_model"].valueReference], [int(sys.argv[2])])
        h.set(unbalance_kg_m=5e-4, r_init_x=1e-5)
        h._call(h.fmu.exitInitializationMode)
        outs = ["r1_x", "r1_y", "v2_x", "v2_y", "disk_x", "disk_y"]
        def run(t0):
            out, t = [], t0
            for i in range(20):
                r = h.get("r1_x", "r1_y")
                h.set(F1_x=-1e5 * r[0], F1_y=-1e5 * r[1] + i, K1_xx=1e5, K1_yy=1e5, D1_xy=50.0 * i, D2_yx=-30.0)
                assert h.step(t, 2e-3) == 0, h.messages
                t += 2e-3
                out.append([repr(x) for x in h.get(*outs)])
            return out
        run(0.0)
        s = h.get_state()
        first = run(0.04)
        h.set_state(s); second = run(0.04)
        s2 = h.deserialize(h.serialize(s)); h.set_state(s2); third = run(0.04)
        h.close()
        print(json.dumps([first, second, third]))
        """, models / f"{name}.fmu", 2 if name == "ElasticRotor" else 1)
    assert res[0] == res[1] == res[2]


def test_invalid_parameters_report_error(models):
    res = run_py("""
        import sys, json
        from rotorbearing.fmus._harness import FmuHarness
        r = {}
        h = FmuHarness(sys.argv[1], "bad")
        h._call(h.fmu.setupExperiment, None, 0.0); h._call(h.fmu.enterInitializationMode)
        h.fmu.setInteger([h.vars["fluid_model"].valueReference], [7])
        r["model"] = [h._call(h.fmu.exitInitializationMode)[0], h.messages[-1][2], h.step(0.0, 1e-3)]
        h.close()
        h = FmuHarness(sys.argv[1], "mass")
        r["mass"] = [h.initialize(rotor_mass_kg=-1.0), h.messages[-1][2]]
        h.close()
        print(json.dumps(r))
        """, models / "LavalRotor.fmu")
    assert res["model"][0] == 3 and res["model"][2] == 3 and "fluid_model" in res["model"][1] and "7" in res["model"][1]
    assert res["mass"][0] == 3 and "rotor_mass_kg" in res["mass"][1]


@pytest.mark.parametrize("name", ["LavalRotor", "ElasticRotor"])
def test_settle_step_is_a_newton_step_of_the_static_balance(models, name):
    """settle = true: doStep solves C q = sum T^T (F - K (T q - r0)) (no inertia, no unbalance), q' = 0;
    checked against the core model's C and T_k with linear 'bearings' F = F0 - K r."""
    res = run_py("""
        import sys, json
        from rotorbearing.fmus._harness import FmuHarness
        h = FmuHarness(sys.argv[1], "settle")
        assert h.initialize(r_init_x=2e-6, v_init_y=1e-3) == 0, h.messages
        rows = []
        for i in range(2):
            r = h.get("r1_x", "r1_y", "r2_x", "r2_y")
            vals = dict(settle=True, F_ext_x=3.0, F_ext_y=-7.0)
            for k, (x, y) in ((1, r[:2]), (2, r[2:])):
                # a linear 'bearing' F = (10 - 4e5 x - 1e5 y, -50 + 2e4 x - 6e5 y), K = -dF/dr
                vals.update({f"F{k}_x": 10 - 4e5 * x - 1e5 * y, f"F{k}_y": -50 + 2e4 * x - 6e5 * y,
                             f"K{k}_xx": 4e5, f"K{k}_xy": 1e5, f"K{k}_yx": -2e4, f"K{k}_yy": 6e5})
            h.set(**vals)
            assert h.step(0.0, 1e-3) == 0, h.messages
            rows.append(h.get("r1_x", "r1_y", "r2_x", "r2_y", "v1_x", "v1_y", "disk_x", "disk_y"))
        h.close()
        print(json.dumps(rows))
        """, models / f"{name}.fmu")
    from rotorbearing.rotors import LavalRotor

    rotor = LavalRotor(TABLE_1) if name == "LavalRotor" else ElasticRotor(TABLE_1)
    C, T, Td = rotor.stiffness_matrix, rotor.bearing_ports, rotor.disk_port
    K = np.array([[4e5, 1e5], [-2e4, 6e5]])
    # linear bearings: one Newton step is exact, so the first settle step already gives the equilibrium
    q = np.linalg.solve(C + sum(Tk.T @ K @ Tk for Tk in T),
                        sum(Tk.T @ np.array([10.0, -50.0]) for Tk in T) + Td.T @ np.array([3.0, -7.0]))
    for row in res:
        r1, r2, v1, disk = np.array(row[:2]), np.array(row[2:4]), np.array(row[4:6]), np.array(row[6:8])
        np.testing.assert_allclose(r1, T[0] @ q, rtol=1e-9, atol=1e-18)
        np.testing.assert_allclose(r2, T[1] @ q, rtol=1e-9, atol=1e-18)
        np.testing.assert_allclose(disk, Td @ q, rtol=1e-9, atol=1e-18)
        assert np.all(v1 == 0)
    np.testing.assert_allclose(res[1], res[0], rtol=1e-12, atol=1e-20)  # a fixed point


def test_own_expm_matches_scipy():
    import scipy.linalg

    rng = np.random.default_rng(3)
    for n, scale in ((7, 1.0), (27, 50.0), (5, 1e-3)):
        A = rng.standard_normal((n, n)) * scale
        ref = scipy.linalg.expm(A)
        np.testing.assert_allclose(expm(A), ref, rtol=0, atol=1e-12 * np.abs(ref).max())
    np.testing.assert_allclose(expm(np.zeros((3, 3))), np.eye(3), rtol=0, atol=1e-15)


# ---------------------------------------------------------------------------------- teardown
LIFECYCLE = """
    import ctypes, json, shutil, sys
    from fmpy import extract
    from rotorbearing.fmus._harness import FmuHarness

    cycles, fresh = int(sys.argv[1]), int(sys.argv[2])
    res, keep = {}, []
    for path in sys.argv[3:]:
        d = extract(path); keep.append(d)  # kept: the bundled package is imported from the first copy
        module = open(f"{d}/resources/slavemodule.txt").read().strip()
        refs = []
        for i in range(cycles + fresh):
            # the last `fresh` cycles extract, and so load, another copy of the FMU's binaries
            h = FmuHarness(path, f"i{i}", unzip_dir=d if i < cycles else None)
            # at rest (no unbalance): every step gives the same outputs, which the state checks compare
            st = [h.initialize(**({"unbalance_kg_m": 0.0} if "unbalance_kg_m" in h.vars else {})), h.step(0.0, 1e-3)]
            s = h.get_state(); st.append(h.step(1e-3, 1e-3)); out = h.outputs()
            st.append(h.fmu.fmi2GetFMUstate(h.fmu.component, ctypes.byref(s)))  # overwrite: shim frees the old
            s2 = h.deserialize(h.serialize(s))
            for state in (s, s2, s):
                st += [h.set_state(state), h.step(1e-3, 1e-3)]
                assert h.outputs() == out, (path, i)
            st += [h.free_state(s), h.free_state(s), h.free_state(s2)]  # the second one: NULL, a no-op
            h.close()
            assert set(st) == {0}, (path, i, st, h.messages)
            refs.append(sys.getrefcount(sys.modules[module].__dict__))
        res[module] = refs
    for d in keep:
        shutil.rmtree(d, ignore_errors=True)
    print(json.dumps(res))
    """


def _malloc_check_env():
    env = dict(os.environ, MALLOC_CHECK_="3", MALLOC_PERTURB_="165")
    # glibc >= 2.34 honours MALLOC_CHECK_ only with its malloc debugging library preloaded
    # (next to the libc this interpreter runs with)
    libc = next((line.split()[-1] for line in open("/proc/self/maps") if "/libc.so" in line), None)
    debug = os.path.join(os.path.dirname(libc), "libc_malloc_debug.so.0") if libc else ""
    if os.path.exists(debug):
        env["LD_PRELOAD"] = " ".join(filter(None, [debug, env.get("LD_PRELOAD")]))
    return env


def test_many_lifecycles_in_one_process_exit_cleanly(models):
    """Instantiate / step / get (new and overwriting) / set / serialize / free states / free instance,
    again and again for each FMU in one process (several copies of the binaries loaded), under
    malloc checking: the process must exit with status 0 (it used to abort intermittently at exit
    with "corrupted double-linked list", see _shim.py point 4).  The pythonfmu findClass refcount
    compensation must be balanced: the slave module's globals keep the same refcount."""
    res = run_py(LIFECYCLE, 6, 2, *(models / f"{n}.fmu" for n in ("JournalBearing", "LavalRotor", "ElasticRotor")),
                 env=_malloc_check_env())
    assert len(res) == 3
    for module, refs in res.items():
        assert len(refs) == 8 and len(set(refs)) == 1, (module, refs)


GDB = """set pagination off
set confirm off
set breakpoint pending on
break finalizePythonInterpreter
commands
silent
printf "HIT caller="
info symbol *(void**)$sp
x/2gx &'(anonymous namespace)::pyState'
continue
end
run
"""


@pytest.mark.skipif(not sys.platform.startswith("linux") or shutil.which("gdb") is None, reason="needs Linux and gdb")
def test_pythonfmu_state_released_before_its_static_destructor(models, tmp_path):
    """Deterministic check of the root cause of the exit-time heap corruption: pythonfmu's
    ``finalizePythonInterpreter`` (its destructor function, run by ``_dl_fini``) must find its static
    ``shared_ptr<PyState>`` already empty -- without the shim's exit handler it releases the
    control block that the C++ static destructor freed just before (use after free)."""
    unzip = tmp_path / "fmu"
    from fmpy import extract

    extract(str(models / "LavalRotor.fmu"), unzipdir=str(unzip))  # kept: gdb reads the library's symbols
    script = tmp_path / "run.py"
    script.write_text(textwrap.dedent("""
        import sys
        from rotorbearing.fmus._harness import FmuHarness
        h = FmuHarness(sys.argv[1], "gdb", unzip_dir=sys.argv[2])
        assert h.initialize() == 0 and h.step(0.0, 1e-3) == 0, h.messages
        s = h.get_state(); assert h.set_state(s) == 0; h.free_state(s)
        h.close()
        """))
    cmds = tmp_path / "gdb.cmds"
    cmds.write_text(GDB)
    proc = subprocess.run(["gdb", "-q", "-batch", "-x", str(cmds), "--args", sys.executable, str(script),
                           str(models / "LavalRotor.fmu"), str(unzip)], capture_output=True, text=True, timeout=180)
    if "[Inferior 1 (process" not in proc.stdout:
        pytest.skip(f"gdb cannot run the process here: {(proc.stdout + proc.stderr)[-400:]}")
    assert "exited normally" in proc.stdout, proc.stdout[-2000:] + proc.stderr[-2000:]
    hits = re.findall(r"HIT caller=(\S+).*\n.*<_ZN12_GLOBAL__N_17pyStateE>:\s+(0x[0-9a-f]+)\s+(0x[0-9a-f]+)",
                      proc.stdout)
    from_fini = [h for h in hits if h[0] == "_dl_call_fini"]
    assert from_fini, proc.stdout[-2000:]
    assert all(int(ptr, 16) == 0 and int(ctrl, 16) == 0 for _, ptr, ctrl in from_fini), hits


def test_different_fmus_one_after_another_in_one_process(models):
    """simulate_fmu of the three FMUs in turn in one interpreter (each bundles its own package copy)."""
    code = f"""
from fmpy import simulate_fmu
for name in ("LavalRotor", "ElasticRotor", "JournalBearing", "LavalRotor"):
    res = simulate_fmu(r"{{}}/{{}}.fmu".format(r"{models}", name))
    assert len(res) > 1, name
print("ok")
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0 and "ok" in proc.stdout, proc.stderr[-2000:]
