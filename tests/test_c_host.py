"""The FMUs in a real non-Python FMI 2.0 host: tests/c_host/fmi2_host.c, compiled with gcc and run in a
clean environment (``env -i PATH=/usr/bin:/bin``, no LD_PRELOAD, no PYTHONPATH) from another directory.
The FMUs load the Python runtime themselves (see rotorbearing/fmus/_shim.py, point 5); their outputs
must equal the core models' bit for bit (printed with %.17g, an exact round trip of a double)."""
import json
import math
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest
from conftest import run_py

from rotorbearing.bearing import JournalBearing

#: in an interpreter the FMU starts itself, the bearing runs the numpy kernel by default (fmus/_build.py,
#: RUNTIME_PREAMBLE)
C_HOST_KERNEL = "numpy"
from rotorbearing.fmus._rotor import RotorDynamics
from rotorbearing.fmus.elastic_rotor import elastic_core, static_shape
from rotorbearing.fmus.laval_rotor import laval_rig
from rotorbearing.rig import TABLE_1
from rotorbearing.rotors import LavalRotor

pytestmark = pytest.mark.skipif(
    not sys.platform.startswith("linux") or shutil.which("gcc") is None or not sysconfig.get_config_var("Py_ENABLE_SHARED"),
    reason="the C host test needs Linux, gcc and a Python built with --enable-shared (a libpython to load)")

HOST_SOURCE = Path(__file__).parent / "c_host" / "fmi2_host.c"
#: a clean environment, except OpenBLAS's own CPU settings (OPENBLAS_CORETYPE, OPENBLAS_L2_SIZE, ...) where the
#: machine sets them: they pick the BLAS kernels, and another kernel rounds differently (on an AMD EPYC with
#: OPENBLAS_CORETYPE=Haswell set machine-wide, F_x differed by 5e-16 relative without them). They are machine
#: configuration, not paths: the FMU must still find Python and its packages by itself.
CLEAN_ENV = ["env", "-i", "PATH=/usr/bin:/bin",
             *(f"{k}={v}" for k, v in sorted(os.environ.items()) if k.startswith("OPENBLAS_"))]
C = TABLE_1.radial_clearance_m
BEARING_OUTS = ["F_x", "F_y", "K_xx", "K_xy", "K_yx", "K_yy", "D_xx", "D_xy", "D_yx", "D_yy",
                "eccentricity_ratio", "h_min", "p_max"]
ROTOR_OUTS = [f"{p}{k}_{c}" for k in (1, 2) for p in "rv" for c in "xy"] + ["disk_x", "disk_y", "disk_v_x", "disk_v_y"]
IJ = ("xx", "xy", "yx", "yy")


@pytest.fixture(scope="module")
def host(tmp_path_factory):
    exe = tmp_path_factory.mktemp("c_host") / "fmi2_host"
    subprocess.run(["gcc", "-O2", "-Wall", "-Werror", "-o", str(exe), str(HOST_SOURCE), "-ldl"], check=True)
    return exe


class Fmu:
    """An extracted FMU and what a host reads from its modelDescription.xml."""

    def __init__(self, fmu_path: Path, dest: Path):
        with zipfile.ZipFile(fmu_path) as z:
            z.extractall(dest)
        self.dir = dest
        root = ET.parse(dest / "modelDescription.xml").getroot()
        self.guid = root.get("guid")
        self.model_identifier = root.find("CoSimulation").get("modelIdentifier")
        self.vr, self.type, self.start, self.description, self.causality = {}, {}, {}, {}, {}
        for sv in root.find("ModelVariables"):
            name, typed = sv.get("name"), sv[0]
            self.vr[name] = int(sv.get("valueReference"))
            self.causality[name] = sv.get("causality", "local")
            self.type[name] = typed.tag
            self.description[name] = sv.get("description", "")
            if typed.get("start") is not None:
                raw = typed.get("start")
                self.start[name] = {"Real": float, "Integer": int, "Boolean": lambda s: s == "true"}.get(typed.tag, str)(raw)

    def load(self):
        return ["load", str(self.dir), self.model_identifier, self.guid]

    def set(self, **values):
        cmds = []
        for name, value in values.items():
            kind = {"Real": "set", "Integer": "seti", "String": "sets"}[self.type[name]]
            cmds += [kind, str(self.vr[name]), repr(float(value)) if kind == "set" else str(value)]
        return cmds

    def get(self, names):
        return ["get"] + [str(self.vr[n]) for n in names]

    def parameters(self, **overrides):
        """The parameter dict the FMU builds its model from: its start values with ``overrides``."""
        return {**{n: v for n, v in self.start.items() if self.causality[n] == "parameter"}, **overrides}


def run_host(host, cmds, cwd, extra_env=()):
    proc = subprocess.run([*CLEAN_ENV, *extra_env, str(host), *cmds], capture_output=True, text=True,
                          cwd=cwd, timeout=120)
    return proc


def parse_gets(stdout, fmu, names):
    """Rows of the 'get' lines as {name: value}, and their times."""
    by_vr = {fmu.vr[n]: n for n in names}
    rows, times = [], []
    for line in stdout.splitlines():
        if line.startswith("get "):
            fields = line.split()[2:]
            times.append(float(fields[0].split("=")[1]))
            rows.append({by_vr[int(k)]: float(v) for k, v in (f.split("=") for f in fields[1:])})
    return times, rows


def assert_clean_run(proc):
    """The host ran every command, freed every instance and exited with 0 (a crash at exit is a failure)."""
    assert proc.returncode == 0 and proc.stdout.rstrip().endswith("done"), (proc.returncode, proc.stdout, proc.stderr)
    assert "status " not in proc.stdout and "log " not in proc.stdout, proc.stdout


@pytest.fixture(scope="module")
def fmus(built_fmus, tmp_path_factory):
    root = tmp_path_factory.mktemp("extracted")
    return {name: Fmu(built_fmus / f"{name}.fmu", root / name) for name in ("JournalBearing", "LavalRotor", "ElasticRotor")}


@pytest.fixture
def elsewhere(tmp_path):
    """A working directory that is neither the repository nor an FMU's folder."""
    d = tmp_path / "cwd"
    d.mkdir()
    return d


def _nonlinear_fluid_model(fmu):
    """What the host sets for the rotor's 'nonlinear' fluid model (a String, or an Integer code)."""
    if fmu.type["fluid_model"] == "String":
        return "nonlinear"
    match = re.search(r"(\d+)\s*(?:=|:|->|means)?\s*['\"]?nonlinear", fmu.description["fluid_model"])
    assert match, f"cannot find the code of 'nonlinear' in fluid_model's description {fmu.description['fluid_model']!r}"
    return int(match.group(1))


# --------------------------------------------------------------------------- JournalBearing
BEARING_PARAMS = dict(tilt_x=2e-4, tilt_y=-1e-4, z_offset=0.01)
BEARING_POINTS = [dict(r_x=0.1 * C, r_y=-0.5 * C, v_x=1e-4, v_y=-2e-4, omega=2 * math.pi * 20, a_x=0.0, a_y=0.0),
                  dict(r_x=0.3 * C, r_y=-0.6 * C, v_x=-1e-4, v_y=1e-4, omega=2 * math.pi * 25, a_x=1e-5, a_y=-1e-5),
                  dict(r_x=-0.2 * C, r_y=-0.7 * C, v_x=0.0, v_y=3e-4, omega=2 * math.pi * 30, a_x=0.0, a_y=2e-5)]


def test_journal_bearing_equals_core_bit_for_bit(host, fmus, elsewhere):
    jb_fmu = fmus["JournalBearing"]
    cmds = jb_fmu.load() + jb_fmu.set(**BEARING_PARAMS) + jb_fmu.set(**BEARING_POINTS[0]) + ["init"]
    for k, point in enumerate(BEARING_POINTS):
        if k:
            cmds += jb_fmu.set(**point)
        cmds += jb_fmu.get(BEARING_OUTS) + ["step", "1e-3"]
    proc = run_host(host, cmds, elsewhere)
    assert_clean_run(proc)
    _, rows = parse_gets(proc.stdout, jb_fmu, BEARING_OUTS)
    got = np.array([[row[n] for n in BEARING_OUTS] for row in rows])

    params = jb_fmu.parameters(**BEARING_PARAMS)
    core = JournalBearing(**params, kernel=C_HOST_KERNEL)
    ref = []
    for p in BEARING_POINTS:  # one object: the same warm-start history as the FMU's
        res = core.evaluate((p["r_x"], p["r_y"]), (p["v_x"], p["v_y"]), p["omega"], (p["a_x"], p["a_y"]))
        ref.append(np.r_[res.force, res.stiffness.ravel(), res.damping.ravel(), res.eccentricity_ratio,
                         res.h_min, res.p_max])
    assert np.all(np.isfinite(got)) and abs(got[0, 1]) > 1.0  # a loaded bearing, not NaN or zeros
    np.testing.assert_array_equal(got, np.array(ref))


def test_shim_buffer_in_a_c_host_gives_pythonfmus_values_bit_for_bit(host, fmus, elsewhere):
    """Two bearing instances, set / get (computed on the read) / step / set / step / get: the shim's
    Real buffer (fmus/_shim.py point 6) is in use in this host (its debug message, logging on) and
    gives the values of pythonfmu's path (ROTORBEARING_SHIM_BUFFER=off) bit for bit."""
    jb_fmu = fmus["JournalBearing"]
    cmds = []
    for k in range(2):
        cmds += jb_fmu.load() + jb_fmu.set(**BEARING_POINTS[k]) + ["init"]
    for k, point in enumerate(BEARING_POINTS):
        cmds += ["use", str(k % 2)] + jb_fmu.set(**point) + jb_fmu.get(BEARING_OUTS) + ["step", "1e-3"]
        cmds += jb_fmu.set(**BEARING_POINTS[-1 - k]) + ["step", "1e-3"] + jb_fmu.get(BEARING_OUTS)
    runs = {}
    for mode in ("on", "off"):
        proc = run_host(host, cmds, elsewhere, ["FMI2_HOST_LOGGING_ON=1", f"ROTORBEARING_SHIM_BUFFER={mode}"])
        assert proc.returncode == 0 and proc.stdout.rstrip().endswith("done"), (proc.stdout, proc.stderr)
        assert "status " not in proc.stdout, proc.stdout
        served = [line for line in proc.stdout.splitlines() if "served by the shim's buffer" in line]
        assert len(served) == (2 if mode == "on" else 0), proc.stdout
        runs[mode] = [line for line in proc.stdout.splitlines() if line.startswith("get ")]
    assert len(runs["on"]) == 2 * len(BEARING_POINTS)
    assert runs["on"] == runs["off"]


# --------------------------------------------------------------------------- rotors
def _bearing_inputs(step):
    """Bearing forces and interface Jacobians the host feeds the rotor at a step (varying)."""
    u = {}
    for k in (1, 2):
        u[f"F{k}_x"] = 3.0 + 0.5 * step + k
        u[f"F{k}_y"] = 24.5 - 0.25 * step
        for ij, kv, dv in zip(IJ, (4.1e5, 6.0e4, -9.0e4, 7.3e5), (1.2e3, 1.0e2, 1.0e2, 1.9e3)):
            u[f"K{k}_{ij}"] = kv * (1 + 0.01 * step)
            u[f"D{k}_{ij}"] = dv
    return u


ROTOR_INPUTS = dict(omega=2 * math.pi * 21, F_ext_x=1.5, F_ext_y=-2.0)
N_STEPS, H = 4, 1e-3


def _rotor_commands(fmu, params):
    cmds = fmu.load() + fmu.set(**params) + fmu.set(**ROTOR_INPUTS) + fmu.set(**_bearing_inputs(0)) + ["init"]
    cmds += fmu.get(ROTOR_OUTS)
    for step in range(N_STEPS):
        cmds += fmu.set(**_bearing_inputs(step)) + ["step", repr(H)] + fmu.get(ROTOR_OUTS)
    return cmds


def _core_run(structure, q0, qd0, params):
    """The same steps with the FMU-free rotor dynamics of the core structure (one BLAS thread, as in the FMU)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        dyn = RotorDynamics(structure, "nonlinear", q0, qd0, params["unbalance_kg_m"], params["unbalance_phase_rad"])
        rows = [dyn.outputs()]
        for step in range(N_STEPS):
            dyn.step({**ROTOR_INPUTS, **_bearing_inputs(step)}, H)
            rows.append(dyn.outputs())
    return np.array([[row[n] for n in ROTOR_OUTS] for row in rows])


def _run_rotor(host, fmu, params, cwd):
    proc = run_host(host, _rotor_commands(fmu, params), cwd)
    assert_clean_run(proc)
    times, rows = parse_gets(proc.stdout, fmu, ROTOR_OUTS)
    assert times == pytest.approx([k * H for k in range(N_STEPS + 1)], abs=1e-15)
    return np.array([[row[n] for n in ROTOR_OUTS] for row in rows])


def test_laval_rotor_equals_core_bit_for_bit(host, fmus, elsewhere):
    fmu = fmus["LavalRotor"]
    set_params = dict(rotor_mass_kg=4.5, shaft_stiffness_N_per_m=3.1e5, r_init_x=1e-5, r_init_y=-4e-5,
                      v_init_x=2e-4, v_init_y=-1e-4, unbalance_kg_m=5e-4, unbalance_phase_rad=0.3,
                      fluid_model=_nonlinear_fluid_model(fmu))
    got = _run_rotor(host, fmu, set_params, elsewhere)
    p = fmu.parameters(**set_params)
    ref = _core_run(LavalRotor(laval_rig(p)), [p["r_init_x"], p["r_init_y"]], [p["v_init_x"], p["v_init_y"]], p)
    assert np.all(np.abs(got[-1] - got[0]) > 0)  # the state moved
    np.testing.assert_array_equal(got, ref)


def test_elastic_rotor_equals_core_bit_for_bit(host, fmus, elsewhere):
    fmu = fmus["ElasticRotor"]
    set_params = dict(n_modes=8, r_init_x=2e-5, r_init_y=-5e-5, v_init_x=1e-4, q0_2=1e-7, qd0_3=-2e-6,
                      unbalance_kg_m=5e-4, unbalance_phase_rad=-0.7, fluid_model=_nonlinear_fluid_model(fmu))
    got = _run_rotor(host, fmu, set_params, elsewhere)
    p = fmu.parameters(**set_params)
    rotor = elastic_core(p)
    n = rotor.n_q
    q0 = static_shape(rotor, (p["r_init_x"], p["r_init_y"])) + np.array([p[f"q0_{i}"] for i in range(1, n + 1)])
    qd0 = static_shape(rotor, (p["v_init_x"], p["v_init_y"])) + np.array([p[f"qd0_{i}"] for i in range(1, n + 1)])
    ref = _core_run(rotor, q0, qd0, p)
    assert n == 8 and np.all(np.abs(got[-1] - got[0]) > 0)
    np.testing.assert_array_equal(got, ref)


# --------------------------------------------------------------------------- one process, several FMUs
def test_bearing_and_rotor_side_by_side_in_one_host_process(host, fmus, elsewhere):
    """The first FMU loads libpython, the second finds it in the process and loads nothing; both run."""
    jb_fmu, rotor = fmus["JournalBearing"], fmus["LavalRotor"]
    point = BEARING_POINTS[0]
    cmds = (jb_fmu.load() + jb_fmu.set(**point) + ["init"]
            + rotor.load() + rotor.set(**ROTOR_INPUTS, **_bearing_inputs(0), fluid_model=_nonlinear_fluid_model(rotor))
            + ["init", "step", "1e-3", "use", "0"] + jb_fmu.get(["F_x", "F_y"]))
    proc = run_host(host, cmds, elsewhere)
    assert_clean_run(proc)
    _, rows = parse_gets(proc.stdout, jb_fmu, ["F_x", "F_y"])
    ref = JournalBearing(**TABLE_1.bearing_kwargs(), kernel=C_HOST_KERNEL).evaluate((point["r_x"], point["r_y"]), (point["v_x"], point["v_y"]),
                                                                point["omega"], (point["a_x"], point["a_y"]))
    assert [rows[0]["F_x"], rows[0]["F_y"]] == list(ref.force)


# --------------------------------------------------------------------------- what is missing is said
def _fatal_message(proc, instance="JournalBearing_0"):
    assert proc.returncode == 3 and "fmi2Instantiate returned NULL" in proc.stdout, (proc.stdout, proc.stderr)
    fatal = [line for line in proc.stdout.splitlines() if line.startswith(f"log {instance} 4 ")]
    assert len(fatal) == 1, proc.stdout
    return fatal[0]


def test_missing_libpython_gives_null_and_says_what_to_set(host, fmus, elsewhere):
    fmu = fmus["JournalBearing"]
    version = f"{sys.version_info.major}.{sys.version_info.minor}"
    common = ("ROTORBEARING_LIBPYTHON", "ROTORBEARING_PYTHONPATH", f"CPython {version}", "numpy", "scipy",
              "cannot open shared object file", str(fmu.dir / "resources" / "python_runtime.txt"))
    message = _fatal_message(run_host(host, fmu.load() + ["init"], elsewhere,
                                      extra_env=["ROTORBEARING_LIBPYTHON=/nonexistent/libpython3.so.1.0"]))
    for needed in ("/nonexistent/libpython3.so.1.0",) + common:
        assert needed in message, (needed, message)

    # the recorded library is gone (a target machine without the build's Python)
    copy = elsewhere / "JournalBearing"
    shutil.copytree(fmu.dir, copy)
    runtime = copy / "resources" / "python_runtime.txt"
    runtime.write_text(re.sub(r"(?m)^libpython=.*$", "libpython=/gone/lib/libpython.so.1.0", runtime.read_text()))
    message = _fatal_message(run_host(host, ["load", str(copy), fmu.model_identifier, fmu.guid, "init"], elsewhere))
    common = common[:-1] + (str(runtime),)
    for needed in ("/gone/lib/libpython.so.1.0", "recorded in") + common:
        assert needed in message, (needed, message)


def test_libpython_of_another_minor_version_is_refused(host, fmus, elsewhere):
    ours = f"{sys.version_info.major}.{sys.version_info.minor}"
    others = sorted(p for p in Path(sys.base_prefix).parent.glob("*/lib/libpython3.*.so.1.0")
                    if not p.name.startswith(f"libpython{ours}."))
    if not others:
        pytest.skip("needs a libpython of another minor version beside ours (e.g. pyenv)")
    other = others[-1]
    fmu = fmus["JournalBearing"]
    message = _fatal_message(run_host(host, fmu.load() + ["init"], elsewhere,
                                      extra_env=[f"ROTORBEARING_LIBPYTHON={other}"]))
    other_version = other.name[len("libpython"):-len(".so.1.0")]
    assert re.search(rf"{re.escape(str(other))} is Python {re.escape(other_version)}\.\d+, but this FMU was built with "
                     rf"CPython {re.escape(ours)} ", message), message


def _python_without_numpy():
    """Debian's libpython (same minor version as ours) if its Python cannot import numpy; else None."""
    version = f"{sys.version_info.major}.{sys.version_info.minor}"
    lib = Path(f"/usr/lib/x86_64-linux-gnu/libpython{version}.so.1.0")
    exe = Path(f"/usr/bin/python{version}")
    if not (lib.exists() and exe.exists()):
        return None
    probe = subprocess.run([*CLEAN_ENV, str(exe), "-c", "import numpy"], capture_output=True)
    return lib if probe.returncode != 0 else None


def test_missing_numpy_gives_null_and_says_what_to_install(host, fmus, elsewhere):
    lib = _python_without_numpy()
    if lib is None:
        pytest.skip("needs a system libpython of our minor version whose Python has no numpy")
    fmu = fmus["JournalBearing"]
    proc = run_host(host, fmu.load() + ["init"], elsewhere,
                    extra_env=[f"ROTORBEARING_LIBPYTHON={lib}", "ROTORBEARING_PYTHONPATH=/nonexistent/site-packages"])
    assert proc.returncode == 3 and "fmi2Instantiate returned NULL" in proc.stdout, (proc.stdout, proc.stderr)
    for needed in ("cannot import numpy", "scipy", "/nonexistent/site-packages", "ROTORBEARING_PYTHONPATH",
                   "at /usr"):  # the home the shim derived for Debian's library: its standard library loaded
        assert needed in proc.stdout, (needed, proc.stdout)


def test_fmu_records_runtime_and_documents_what_a_target_needs(fmus):
    fmu = fmus["JournalBearing"]
    recorded = dict(line.split("=", 1) for line in (fmu.dir / "resources" / "python_runtime.txt").read_text().splitlines()
                    if "=" in line and not line.startswith("#"))
    assert recorded["version"] == sysconfig.get_python_version()
    assert Path(recorded["libpython"]).is_file() and Path(recorded["home"], "lib", f"python{recorded['version']}", "os.py").is_file()
    import numpy

    assert str(Path(numpy.__file__).parents[1]) in recorded["site_packages"].split(":")
    doc = (fmu.dir / "documentation" / "index.html").read_text()
    for needed in ("Linux x86_64", f"CPython {recorded['version']}", "numpy", "scipy", "ROTORBEARING_LIBPYTHON",
                   "ROTORBEARING_PYTHONPATH", "ROTORBEARING_PYTHONHOME", recorded["libpython"], "F_x"):
        assert needed in doc, needed


GAIN_SLAVE = '''
from ._framework import FmuSlave, parameter, input_, output


class Gain(FmuSlave):
    """y = k u"""
    model_name = "Gain"
    model_description = "y = k*u"
    variables = (parameter("k", GAIN, "1", "gain"), input_("u", 1.0, "m", "input"), output("y", "m", "k times u"))

    def build_model(self, p):
        return p["k"]

    def compute_outputs(self, k, u, t):
        return {"y": k * u["u"]}
'''

BUILD_TWO = '''
import shutil, sys, json
from pathlib import Path
from rotorbearing.fmus._build import build_fmu
src, out, slave = Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3]
paths = []
for tag, gain in (("A", 2.0), ("B", 3.0)):
    pkg = out / f"pkg{tag}" / "rotorbearing"
    shutil.copytree(src, pkg, ignore=shutil.ignore_patterns("__pycache__"))
    (pkg / "fmus" / "_gain.py").write_text(slave.replace("GAIN", repr(gain)))
    paths.append(str(build_fmu("Gain", out / tag, module="_gain", cls_name="Gain", package_dir=pkg)[0]))
print(json.dumps(paths))
'''


def test_two_builds_side_by_side_in_one_host_process(host, tmp_path, elsewhere):
    """Two builds of one model name (same binary name, different code: k = 2 and k = 3) in one C host
    process: one libpython, each FMU runs its own bundle."""
    package = Path(__file__).resolve().parents[1] / "fmu_src" / "rotorbearing"
    paths = run_py(BUILD_TWO, package, tmp_path / "builds", GAIN_SLAVE)
    a, b = (Fmu(Path(p), tmp_path / f"x{i}") for i, p in enumerate(paths))
    assert a.guid != b.guid and a.model_identifier == b.model_identifier == "Gain"
    cmds = (a.load() + a.set(u=1.5) + ["init"] + b.load() + b.set(u=1.5) + ["init"]
            + ["use", "0"] + a.get(["y"]) + ["use", "1"] + b.get(["y"]))
    proc = run_host(host, cmds, elsewhere)
    assert_clean_run(proc)
    values = [float(line.split()[-1].split("=")[1]) for line in proc.stdout.splitlines() if line.startswith("get ")]
    assert values == [3.0, 4.5]


def test_python_host_keeps_its_own_packages_first(built_fmus, tmp_path):
    """In a Python process the FMU appends the build's (here: ROTORBEARING_PYTHONPATH's) folders after
    the host's own paths instead of putting them before the host's site-packages."""
    import os

    extra = tmp_path / "extra_site"
    extra.mkdir()
    res = run_py("""
        import sys, json
        before = list(sys.path)
        from rotorbearing.fmus._harness import FmuHarness
        h = FmuHarness(sys.argv[1], "jb")
        assert h.initialize() == 0, h.messages
        h.close()
        print(json.dumps([before, sys.path]))
        """, built_fmus / "JournalBearing.fmu", env=dict(os.environ, ROTORBEARING_PYTHONPATH=str(extra)))
    before, after = res
    assert str(extra) in after and str(extra) not in before
    assert after.index(str(extra)) > max(after.index(p) for p in before if p in after), after


# --------------------------------------------------------------------------- the order at process exit
PROBE_SOURCE = Path(__file__).parent / "c_host" / "exit_probe.c"

PROBE_SLAVE = '''
import ctypes
import os

from ._framework import FmuSlave, input_, output


class ExitProbe(FmuSlave):
    """y = u; building the model loads the library named by RB_EXIT_PROBE (a test's exit probe)."""
    model_name = "ExitProbe"
    model_description = "y = u, loads an exit probe"
    variables = (input_("u", 1.0, "m", "input"), output("y", "m", "u"))

    def build_model(self, p):
        return ctypes.CDLL(os.environ["RB_EXIT_PROBE"])

    def compute_outputs(self, probe, u, t):
        return {"y": u["u"]}
'''

BUILD_PROBE = '''
import shutil, sys, json
from pathlib import Path
from rotorbearing.fmus._build import build_fmu
src, out, slave = Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3]
pkg = out / "pkg" / "rotorbearing"
shutil.copytree(src, pkg, ignore=shutil.ignore_patterns("__pycache__"))
(pkg / "fmus" / "_exit_probe.py").write_text(slave)
print(json.dumps(str(build_fmu("ExitProbe", out / "fmu", module="_exit_probe", cls_name="ExitProbe", package_dir=pkg)[0])))
'''


@pytest.fixture(scope="module")
def exit_probe(tmp_path_factory):
    """(the probe library, the ExitProbe FMU extracted)."""
    root = tmp_path_factory.mktemp("exit_probe")
    lib = root / "exit_probe.so"
    subprocess.run(["gcc", "-shared", "-fPIC", "-O2", "-Wall", "-Werror", "-o", str(lib), str(PROBE_SOURCE), "-ldl"],
                   check=True)
    package = Path(__file__).resolve().parents[1] / "fmu_src" / "rotorbearing"
    fmu_path = run_py(BUILD_PROBE, package, root / "build", PROBE_SLAVE)
    return lib, Fmu(Path(fmu_path), root / "ExitProbe")


def test_python_process_finalises_before_the_exit_handlers_of_its_libraries(exit_probe):
    """The reference order: a library loaded in a Python process finds the interpreter finalised when
    exit() runs its exit handler (Py_FinalizeEx runs before exit())."""
    lib, _ = exit_probe
    proc = subprocess.run([sys.executable, "-c", f"import ctypes; ctypes.CDLL({str(lib)!r})"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and proc.stdout.splitlines() == ["exit_probe: Python finalized"], proc


@pytest.mark.parametrize("ending", ["free", "exit"])
def test_fmu_finalises_python_before_the_exit_handlers_of_libraries_the_model_loaded(host, exit_probe, elsewhere,
                                                                                      ending):
    """The same order in a C host: the FMU started the interpreter, the model loaded the probe during
    an FMI call after instantiation; at exit the interpreter is already finalised when the probe's
    handler runs (scipy's _uarray released a type twice in the other order, see fmus/_shim.py,
    point 4). 'free': the host terminates and frees the instance; 'exit': it quits with it alive."""
    lib, fmu = exit_probe
    cmds = fmu.load() + fmu.set(u=2.5) + ["init"] + fmu.get(["y"])
    proc = run_host(host, cmds + (["exit"] if ending == "exit" else []), elsewhere, extra_env=[f"RB_EXIT_PROBE={lib}"])
    assert proc.returncode == 0, (proc.returncode, proc.stdout, proc.stderr)
    assert parse_gets(proc.stdout, fmu, ["y"])[1] == [{"y": 2.5}], proc.stdout
    after = [line for line in proc.stdout.splitlines() if not line.startswith("get ")]
    assert after == ["done" if ending == "free" else "exit", "exit_probe: Python finalized"], proc.stdout


# --------------------------------------------------------------------------- a Python host's sys.path and the build
PYTHON_HOST_SPAWNS = """
import json, multiprocessing, os, sys
from concurrent.futures import ProcessPoolExecutor
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave


def pythonfmu_in_child():
    import pythonfmu
    from pythonfmu.builder import FmuBuilder
    return pythonfmu.__file__, FmuBuilder.has_binary()


if __name__ == "__main__":
    fmu = sys.argv[1]
    folder, md = extract(fmu), read_model_description(fmu)
    for name in ("a", "b"):  # one insertion per instance
        FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName=name).instantiate()
    resources = os.path.join(folder, "resources")
    assert os.path.isdir(os.path.join(resources, "pythonfmu"))
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        child = pool.submit(pythonfmu_in_child).result(timeout=120)
    print(json.dumps([resources, sys.path, child]))
"""


def test_fmu_leaves_no_folder_on_a_python_hosts_sys_path(built_fmus, tmp_path):
    """pythonfmu's C++ layer puts the FMU's resources/ (which holds a copy of pythonfmu without its
    binaries) at sys.path[0] of the host for every instance; the slave script takes it off again. A
    process spawned from the host (it inherits sys.path) then imports the installed pythonfmu."""
    script = tmp_path / "python_host.py"
    script.write_text(PYTHON_HOST_SPAWNS)
    proc = subprocess.run([sys.executable, str(script), str(built_fmus / "JournalBearing.fmu")],
                          capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    resources, path, (child_pythonfmu, child_has_binary) = json.loads(proc.stdout.splitlines()[-1])
    assert resources not in path, path
    assert not child_pythonfmu.startswith(resources) and child_has_binary, child_pythonfmu


def test_build_with_a_pythonfmu_without_binaries_is_refused(built_fmus, tmp_path):
    """An extracted FMU's resources/ first on sys.path: pythonfmu would build an FMU without a binary
    (silently); build_fmu refuses, naming the pythonfmu it found."""
    extracted = tmp_path / "jb"
    with zipfile.ZipFile(built_fmus / "JournalBearing.fmu") as z:
        z.extractall(extracted)
    res = run_py("""
        import json, sys
        sys.path.insert(0, sys.argv[1])
        from rotorbearing.fmus._build import BuildError, build_fmu
        try:
            build_fmu("JournalBearing", sys.argv[2])
            print(json.dumps(None))
        except BuildError as e:
            print(json.dumps(str(e)))
        """, extracted / "resources", tmp_path / "out")
    assert res is not None and not (tmp_path / "out" / "JournalBearing.fmu").exists()
    for needed in (str(extracted / "resources" / "pythonfmu"), "no FMI binary for linux64", "sys.path"):
        assert needed in res, (needed, res)
