"""Build rotorbearing FMUs with pythonfmu 0.7, then fix what pythonfmu gets wrong.

Steps for one FMU (:func:`build_fmu`):

1. **Bundle** the whole ``rotorbearing`` package under a unique top-level name
   ``rotorbearing_<8 hex>_<model>`` (hash of the package's content, and the FMU's name).  All FMUs built
   with pythonfmu in one host share ONE Python interpreter and therefore one
   ``sys.modules``: same-named modules from two FMUs would silently run the
   first one's code.  Every import inside the package is relative (checked
   here), so the renamed copy imports only itself.
2. **Slave script** ``<ModelName>_<hash>.py`` (unique module name too) with one
   class deriving from the wrapper class in the bundled copy; once imported in
   a host it takes its ``resources/`` folder off the host's ``sys.path``
   (:data:`RESOURCES_POSTAMBLE`).
3. ``pythonfmu.FmuBuilder.build_FMU`` builds the zip: refused if the imported
   pythonfmu has no FMI binary for this platform, and the zip must hold it
   (an FMU without a binary is an error here, not a file).
4. **Post-process** the zip: a complete ``modelDescription.xml`` (UnitDefinitions
   with SI base units, ``unit`` on every Real, deterministic GUID, state
   capability flags, ModelStructure with Outputs and InitialUnknowns and their
   dependencies), and on Linux the status shim of :mod:`._shim` in front of
   pythonfmu's binary.
5. **Self-loading runtime**: ``resources/python_runtime.txt`` records the build
   interpreter (:func:`python_runtime`: libpython, home, version, the
   site-packages holding numpy and scipy).  The shim loads that libpython in a
   host that is not Python, and the slave script's preamble
   (:data:`RUNTIME_PREAMBLE`) makes the recorded site-packages importable before
   anything imports numpy.  ``documentation/index.html`` says what a target
   machine needs.

The result passes ``fmpy.validation.validate_fmu`` with no message.  Builds are
idempotent: an FMU whose build stamp matches is left alone.
"""
from __future__ import annotations

import ast
import hashlib
import html
import os
import platform
import shutil
import site
import subprocess
import sys
import sysconfig
import tempfile
import uuid
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET


PACKAGE_DIR = Path(__file__).resolve().parents[1]  # .../rotorbearing
PACKAGE_NAME = PACKAGE_DIR.name

#: wrapper registry: model name -> (module inside rotorbearing.fmus, class name)
FMUS = {
    "JournalBearing": ("journal_bearing", "JournalBearingSlave"),
    "LavalRotor": ("laval_rotor", "LavalRotorSlave"),
    "ElasticRotor": ("elastic_rotor", "ElasticRotorSlave"),
}

#: SI units used by our variables -> exponents of the SI base units
UNITS = {
    "1": {},
    "m": {"m": 1},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "s": {"s": 1},
    "Hz": {"s": -1},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "kg": {"kg": 1},
    "kg.m": {"kg": 1, "m": 1},
    "kg.m2": {"kg": 1, "m": 2},
    "kg/m3": {"kg": 1, "m": -3},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N/m": {"kg": 1, "s": -2},
    "N.s/m": {"kg": 1, "s": -1},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "Pa": {"kg": 1, "m": -1, "s": -2},
    "Pa.s": {"kg": 1, "m": -1, "s": -1},
}

_IGNORE = shutil.ignore_patterns("__pycache__", "*.pyc", "*.pyo", "*.egg-info")


class BuildError(RuntimeError):
    pass


# --------------------------------------------------------------------------- bundling
def _package_files(root: Path = PACKAGE_DIR):
    for path in sorted(root.rglob("*")):
        if path.is_file() and "__pycache__" not in path.parts and path.suffix not in (".pyc", ".pyo"):
            yield path


def package_hash(root: Path = PACKAGE_DIR) -> str:
    """8 hex digits of the SHA-256 over the package's file names and contents."""
    h = hashlib.sha256()
    for path in _package_files(root):
        h.update(path.relative_to(root).as_posix().encode() + b"\0")
        h.update(path.read_bytes() + b"\0")
    return h.hexdigest()[:8]


def check_relative_imports(root: Path = PACKAGE_DIR, name: str = PACKAGE_NAME) -> None:
    """Raise :class:`BuildError` if a module imports the package absolutely (breaks bundling)."""
    bad = []
    for path in _package_files(root):
        if path.suffix != ".py":
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for node in ast.walk(tree):
            mods = []
            if isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                mods = [node.module]
            for m in mods:
                if m == name or m.startswith(name + "."):
                    bad.append(f"{path.relative_to(root)}:{node.lineno}: import {m}")
    if bad:
        raise BuildError("absolute imports of the package break FMU bundling (use relative imports):\n  "
                         + "\n  ".join(bad))


# --------------------------------------------------------------------------- Python runtime
RUNTIME_FILE = "python_runtime.txt"
#: third-party packages the bundled model imports (pythonfmu itself is bundled in resources/)
REQUIRED_PACKAGES = ("numpy", "scipy")


def _libpython() -> str:
    """Path of the build interpreter's shared libpython ('' for a Python built without --enable-shared)."""
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    for key in ("INSTSONAME", "LDLIBRARY"):
        name = sysconfig.get_config_var(key) or ""
        path = os.path.join(libdir, name)
        if (name.endswith(".so") or ".so." in name) and os.path.isfile(path):  # not a static libpython.a
            return path
    return ""


def _package_site_dir(name: str) -> str | None:
    try:
        module = __import__(name)
    except ImportError:
        return None
    init = getattr(module, "__file__", None)
    return os.path.dirname(os.path.dirname(os.path.abspath(init))) if init else None


def _pythonfmu_version() -> str:
    from pythonfmu import __version__

    return __version__


def python_runtime() -> dict:
    """The build interpreter as an FMU records it in ``resources/python_runtime.txt``.

    ``site_packages``: the environment's site-packages folders (a venv's own, not its base's)
    and the folders the required packages are imported from, in that order.
    """
    dirs = []
    for d in list(site.getsitepackages()) + [_package_site_dir(n) for n in REQUIRED_PACKAGES]:
        if d and os.path.isdir(d) and d not in dirs:
            dirs.append(d)
    versions = {}
    for name in REQUIRED_PACKAGES:
        try:
            versions[name] = __import__(name).__version__
        except ImportError:
            versions[name] = "missing"
    executable = getattr(sys, "_base_executable", "") or ""
    if not os.path.isfile(executable):
        executable = os.path.join(sys.base_prefix, "bin", f"python{sysconfig.get_python_version()}")
    return dict(version=sysconfig.get_python_version(), full_version=platform.python_version(),
                libpython=_libpython(), home=sys.base_prefix, executable=executable,
                site_packages=os.pathsep.join(dirs), pythonfmu=_pythonfmu_version(), **versions)


def documentation_html(cls, model_name: str, runtime: dict) -> str:
    """``documentation/index.html`` of an FMU: what it is, what a target machine needs, its variables."""
    e = html.escape
    v = runtime["version"]
    rows = []
    for var in cls.variables:
        vtype = getattr(var, "type", float)
        type_name = {float: "Real", int: "Integer", bool: "Boolean", str: "String"}.get(vtype, str(vtype))
        start = "" if var.start is None else repr(var.start)
        rows.append(f"<tr><td><code>{e(var.name)}</code></td><td>{e(var.causality)}</td><td>{type_name}</td>"
                    f"<td>{e(var.unit or '')}</td><td>{e(start)}</td><td>{e(var.description)}</td></tr>")
    lib = runtime["libpython"] or "(none: the build Python has no shared library; Python hosts only)"
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{e(model_name)}</title></head>
<body>
<h1>{e(model_name)}</h1>
<p>{e(cls.model_description or model_name)}</p>
<p>FMI 2.0 co-simulation FMU of the rotorbearing toolkit (pythonfmu {e(runtime.get("pythonfmu", ""))}).
Units are SI; the modelDescription lists every variable with its unit.</p>

<h2>What a target machine needs</h2>
<ul>
<li>Linux x86_64 (<code>binaries/linux64</code>; the <code>win64</code> binary is pythonfmu's, untested).</li>
<li>CPython {e(v)} as a shared library (<code>libpython{e(v)}.so.1.0</code>; this FMU was built with
CPython {e(runtime["full_version"])}). A Python built without <code>--enable-shared</code> has none:
the FMU then runs only inside that Python (fmpy, libcosimpy).</li>
<li>numpy and scipy importable by that Python (built with numpy {e(runtime.get("numpy", "?"))},
scipy {e(runtime.get("scipy", "?"))}). The model code and pythonfmu are inside
<code>resources/</code>.</li>
</ul>
<p>The FMU loads Python itself: no <code>LD_PRELOAD</code>, no <code>PYTHONPATH</code>. In a Python process
(fmpy, libcosimpy) it uses that process's Python. Elsewhere its binary loads the library recorded in
<code>resources/{RUNTIME_FILE}</code> at build time:</p>
<table border="1" cellpadding="3">
<tr><th>what</th><th>recorded at build time</th><th>override (environment variable)</th></tr>
<tr><td>libpython</td><td><code>{e(lib)}</code></td><td><code>ROTORBEARING_LIBPYTHON</code> (path of the .so)</td></tr>
<tr><td>Python home (standard library)</td><td><code>{e(runtime["home"])}</code></td>
<td><code>ROTORBEARING_PYTHONHOME</code> (default with ROTORBEARING_LIBPYTHON: the prefix above it that holds
<code>lib/python{e(v)}/os.py</code>)</td></tr>
<tr><td>site-packages with numpy, scipy</td><td><code>{e(runtime["site_packages"])}</code></td>
<td><code>ROTORBEARING_PYTHONPATH</code> (folders separated by <code>{e(os.pathsep)}</code>; in a host that is
not Python added after the standard library, before the interpreter's own site-packages; in a Python
process appended, so the host's own packages win)</td></tr>
</table>
<p>On another machine: install CPython {e(v)} with its shared library (Debian/Ubuntu:
<code>apt-get install libpython{e(v)}</code>) and numpy, scipy for it, then set
<code>ROTORBEARING_LIBPYTHON</code> and <code>ROTORBEARING_PYTHONPATH</code>. If something is missing,
<code>fmi2Instantiate</code> returns NULL and the logger says what it looked for and what to set.
FMUs of one process share one Python interpreter; FMUs of different builds can run side by side
(each bundles its code under its own content-hashed package name).</p>

<h2>Variables</h2>
<table border="1" cellpadding="3">
<tr><th>name</th><th>causality</th><th>type</th><th>unit</th><th>start</th><th>description</th></tr>
{chr(10).join(rows)}
</table>
</body></html>
"""


def runtime_file_text(runtime: dict) -> str:
    lines = ["# The Python runtime this FMU was built with (written by rotorbearing's FMU build).",
             "# binaries/linux64/<model>.so loads 'libpython' (ROTORBEARING_LIBPYTHON overrides it) in a host",
             "# that is not Python; the slave script adds 'site_packages' (ROTORBEARING_PYTHONPATH overrides",
             "# it) to sys.path. See documentation/index.html."]
    for key, value in runtime.items():
        if "\n" in str(value):
            raise BuildError(f"runtime entry {key} has a line break: {value!r}")
        lines.append(f"{key}={value}")
    return "\n".join(lines) + "\n"


#: first lines of every slave script: stdlib only, runs before the bundled package (and numpy) is imported.
#: pythonfmu's C++ layer puts resources/ first on sys.path and imports this script before it imports
#: pythonfmu (which is bundled in resources/); probed in a C host, where sys.orig_argv is [].
RUNTIME_PREAMBLE = '''
def _use_build_environment():
    """Put the build environment's site-packages (or ROTORBEARING_PYTHONPATH) on sys.path and check
    numpy and scipy. In an interpreter this FMU's binary started (a host that is not Python: no
    command line, sys.orig_argv empty) they go after the standard library and before the
    interpreter's own site-packages, as in the build venv; in a Python process they are appended, so
    the host's own packages (numpy already imported, scipy) win."""
    import os
    import site
    import sys

    here = os.path.dirname(os.path.abspath(__file__))
    runtime_file = os.path.join(here, "python_runtime.txt")
    recorded = {}
    try:
        with open(runtime_file, encoding="utf-8") as fh:
            for line in fh:
                key, sep, value = line.rstrip("\\n").partition("=")
                if sep and not key.startswith("#"):
                    recorded[key] = value
    except OSError:
        pass
    override = os.environ.get("ROTORBEARING_PYTHONPATH")
    source = ("ROTORBEARING_PYTHONPATH" if override
              else f"the build environment's site-packages, recorded in {runtime_file}")
    dirs = [d for d in (override or recorded.get("site_packages", "")).split(os.pathsep) if d]
    before = list(sys.path)
    for d in dirs:
        if os.path.isdir(d):
            site.addsitedir(d)
    added = [p for p in sys.path if p not in before]
    if not getattr(sys, "orig_argv", None):
        # An interpreter this FMU started (a host that is not Python): the bearing uses the numpy kernel
        # there unless ROTORBEARING_KERNEL says otherwise. numba's compiled kernel crashed such hosts at
        # exit while Py_FinalizeEx ran after the exit-time destructors of the libraries the model loaded
        # (fixed in the shim, fmus/_shim.py point 4); this default stays until the C host tests cover
        # the compiled kernel.
        os.environ.setdefault("ROTORBEARING_KERNEL", "numpy")
    if added and not getattr(sys, "orig_argv", None):
        rest = [p for p in sys.path if p not in added]
        own = set(site.getsitepackages())
        at = next((i for i, p in enumerate(rest) if p in own), len(rest))
        sys.path[:] = rest[:at] + added + rest[at:]
    missing = []
    for name in REQUIRED_PACKAGES:
        try:
            __import__(name)
        except ImportError as e:
            missing.append(f"{name} ({e}; the build used {recorded.get(name, 'a recent version')})")
    if missing:
        raise ImportError(
            f"cannot import {', '.join(missing)} in Python {sys.version.split()[0]} at {sys.prefix}. Searched "
            f"the interpreter's sys.path and {dirs or 'no folder'} ({source}). Install numpy and scipy for this "
            f"Python, or set ROTORBEARING_PYTHONPATH to the site-packages folder(s) holding them "
            f"({os.pathsep!r}-separated).")


_use_build_environment()
del _use_build_environment
'''


#: after the slave script's imports: pythonfmu's C++ layer inserts resources/ at sys.path[0] of the host
#: for every instance and never removes it; that folder holds the FMU's copy of pythonfmu (Python files
#: only, no binaries), so a Python host that later imports pythonfmu (e.g. to build an FMU, or a process
#: spawned with the host's sys.path) got that copy. Only in an FMU (pythonfmu's slavemodule.txt beside
#: the script): at build time pythonfmu's builder removes the folder itself.
RESOURCES_POSTAMBLE = '''
def _leave_host_path():
    import os
    import sys

    here = os.path.dirname(os.path.abspath(__file__))
    if os.path.isfile(os.path.join(here, "slavemodule.txt")):
        sys.path[:] = [p for p in sys.path if os.path.abspath(p or os.curdir) != here]


_leave_host_path()
del _leave_host_path
'''


def _slave_script(bundle: str, module: str, cls: str, model_name: str, build_id: str) -> str:
    return (f'"""pythonfmu slave of the {model_name} FMU (generated by rotorbearing build_fmu; '
            f'bundled package {bundle})."""\n'
            + RUNTIME_PREAMBLE.replace("REQUIRED_PACKAGES", repr(REQUIRED_PACKAGES)) + "\n\n"
            f"from {bundle}.fmus import {module} as _impl  # noqa: E402\n"
            + RESOURCES_POSTAMBLE + "\n"
            "# pythonfmu 0.7 findClass() releases this module's globals dict once per\n"
            "# instantiation (Py_DECREF of a borrowed reference); one pin here plus one per\n"
            "# instance (FmuSlave.__init__) keep it alive.\n"
            "_PINNED_GLOBALS = [globals()]\n\n\n"
            f"class {model_name}_{build_id}(_impl.{cls}):\n"
            f"    build_id = {build_id!r}\n")


# --------------------------------------------------------------------------- model description
def _fix_model_description(xml: bytes, cls, build_id: str) -> bytes:
    root = ET.fromstring(xml)
    model_name = root.get("modelName")
    root.set("guid", "{%s}" % uuid.uuid5(uuid.NAMESPACE_URL, f"rotorbearing/{model_name}/{build_id}"))
    cs = root.find("CoSimulation")
    cs.set("canGetAndSetFMUstate", "true")
    cs.set("canSerializeFMUstate", "true")
    cs.set("canHandleVariableCommunicationStepSize", "true")
    cs.set("canBeInstantiatedOnlyOncePerProcess", "false")

    declared = {v.name: v for v in cls.variables}
    svs = root.find("ModelVariables").findall("ScalarVariable")
    index = {}
    used_units = []
    for i, sv in enumerate(svs, start=1):
        name = sv.get("name")
        index[name] = i
        v = declared.get(name)
        if v is None:
            raise BuildError(f"{model_name}: variable {name} in the model description is not declared")
        if not sv.get("description"):
            sv.set("description", v.description)
        if v.unit is not None:
            if v.unit not in UNITS:
                raise BuildError(f"{model_name}: unit {v.unit!r} of {name} is not in UNITS")
            real = sv.find("Real")
            if real is None:
                raise BuildError(f"{model_name}: unit on non-Real variable {name}")
            real.set("unit", v.unit)
            if v.unit not in used_units:
                used_units.append(v.unit)
    if set(index) != set(declared):
        raise BuildError(f"{model_name}: declared but not in the model description: {set(declared) - set(index)}")

    # UnitDefinitions right after CoSimulation (schema order)
    for old in root.findall("UnitDefinitions"):
        root.remove(old)
    if used_units:
        units = ET.Element("UnitDefinitions")
        for u in used_units:
            unit = ET.SubElement(units, "Unit", name=u)
            ET.SubElement(unit, "BaseUnit", {k: str(e) for k, e in UNITS[u].items()})
        root.insert(list(root).index(cs) + 1, units)

    # ModelStructure: Outputs (direct feedthrough on inputs) and InitialUnknowns
    for old in root.findall("ModelStructure"):
        root.remove(old)
    structure = ET.SubElement(root, "ModelStructure")
    inputs = [v.name for v in cls.variables if v.causality == "input"]
    params = [v.name for v in cls.variables if v.causality == "parameter"]
    outputs = sorted((v for v in cls.variables if v.causality == "output"), key=lambda v: index[v.name])

    def unknown(parent, v, deps):
        idx = sorted(index[d] for d in deps)
        ET.SubElement(parent, "Unknown", index=str(index[v.name]),
                      dependencies=" ".join(map(str, idx)), dependenciesKind=" ".join(["dependent"] * len(idx)))

    if outputs:
        out_node = ET.SubElement(structure, "Outputs")
        for v in outputs:
            deps = inputs if v.depends_on is None else list(v.depends_on)
            unknown_names = set(deps) - set(inputs)
            if unknown_names:
                raise BuildError(f"{model_name}: output {v.name} depends on non-inputs {unknown_names}")
            unknown(out_node, v, deps)
        init_node = ET.SubElement(structure, "InitialUnknowns")
        for v in outputs:  # at initialisation: its inputs and all parameters (knowns with initial="exact")
            deps = (inputs if v.depends_on is None else list(v.depends_on)) + params
            unknown(init_node, v, deps)
    for el in root.iter():
        if el.text is not None and not el.text.strip():
            el.text = None
        el.tail = None
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


# --------------------------------------------------------------------------- shim
def compile_shim(dest: Path) -> bool:
    """Compile the status shim to ``dest``; False (pythonfmu's binary used as is) without a C compiler."""
    from ._shim import SHIM_C

    cc = os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        return False
    with tempfile.TemporaryDirectory(prefix="rb_shim_") as tmp:
        src = Path(tmp) / "shim.c"
        src.write_text(SHIM_C)
        cmd = [cc, "-shared", "-fPIC", "-O2", "-Wall", "-fvisibility=hidden", "-o", str(dest), str(src), "-ldl"]
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode != 0:
            raise BuildError(f"compiling the FMI status shim failed:\n{' '.join(cmd)}\n{res.stderr}")
    return True


# --------------------------------------------------------------------------- build
def build_stamp(build_id: str) -> str:
    from pythonfmu import __version__ as pythonfmu_version

    return f"{PACKAGE_NAME}_{build_id} pythonfmu {pythonfmu_version} shim {bool(shutil.which('gcc') or shutil.which('cc'))}"


def _read_stamp(fmu: Path) -> str | None:
    try:
        with zipfile.ZipFile(fmu) as z:
            return z.read("resources/build_stamp.txt").decode()
    except Exception:
        return None


def _pythonfmu_builder():
    """pythonfmu's FmuBuilder, refusing a pythonfmu without its FMI binary for this platform.

    pythonfmu copies ``<its package>/resources/binaries`` into the FMU and builds one without a binary,
    silently, if that folder is missing: e.g. when the ``pythonfmu`` imported is an FMU's bundled copy
    (``resources/pythonfmu`` of an extracted FMU on ``sys.path``).
    """
    import pythonfmu
    from pythonfmu.builder import FmuBuilder

    if not FmuBuilder.has_binary():
        from pythonfmu.osutil import get_platform

        raise BuildError(
            f"pythonfmu imported from {Path(pythonfmu.__file__).parent} has no FMI binary for {get_platform()} "
            f"(no resources/binaries/{get_platform()} in it): an FMU built with it would have none. If that "
            f"folder is an FMU's copy of pythonfmu (an extracted FMU's resources/ on sys.path), build in a process "
            f"whose sys.path does not hold it; else reinstall pythonfmu")
    return FmuBuilder


def _check_binary(fmu: Path, model_name: str) -> None:
    """Raise :class:`BuildError` unless the FMU pythonfmu wrote holds the binary of this platform."""
    from pythonfmu.osutil import get_lib_extension, get_platform

    expected = f"binaries/{get_platform()}/{model_name}.{get_lib_extension()}"
    with zipfile.ZipFile(fmu) as z:
        names = z.namelist()
    if expected not in names:
        binaries = [n for n in names if n.startswith("binaries/")] or "none"
        raise BuildError(f"{model_name}: pythonfmu wrote no {expected} (binaries in the FMU: {binaries})")


def build_fmu(model_name: str, out_dir: str | os.PathLike = "models", force: bool = False, *,
              module: str | None = None, cls_name: str | None = None,
              package_dir: str | os.PathLike = PACKAGE_DIR) -> tuple[Path, bool]:
    """Build ``<out_dir>/<model_name>.fmu``; returns (path, built) with built False if up to date.

    ``module``/``cls_name`` (the wrapper, a module of ``<package>.fmus``) default to
    the :data:`FMUS` registry; ``package_dir`` is the package to bundle (tests
    bundle modified copies).
    """
    FmuBuilder = _pythonfmu_builder()

    if module is None:
        if model_name not in FMUS:
            raise BuildError(f"unknown FMU {model_name!r}; known: {sorted(FMUS)}")
        module, cls_name = FMUS[model_name]
    package_dir = Path(package_dir).resolve()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / f"{model_name}.fmu"

    check_relative_imports(package_dir, PACKAGE_NAME)
    build_id = package_hash(package_dir)
    runtime = python_runtime()
    runtime_text = runtime_file_text(runtime)
    runtime_id = hashlib.sha256(runtime_text.encode()).hexdigest()[:8]
    stamp = build_stamp(build_id) + f" {module}.{cls_name} runtime {runtime_id}"
    if not force and target.exists() and _read_stamp(target) == stamp:
        return target, False

    # one bundle per FMU: a host that loads two FMUs of one build must not resolve one FMU's
    # submodules through the other's (possibly already deleted) extraction folder
    bundle = f"{PACKAGE_NAME}_{build_id}_{model_name.lower()}"
    script_stem = f"{model_name}_{build_id}"
    with tempfile.TemporaryDirectory(prefix=f"rb_build_{model_name}_") as tmp:
        tmp = Path(tmp)
        stage = tmp / "stage"
        stage.mkdir()
        shutil.copytree(package_dir, stage / bundle, ignore=_IGNORE)
        script = stage / f"{script_stem}.py"
        script.write_text(_slave_script(bundle, module, cls_name, model_name, build_id))
        raw = tmp / "raw" / f"{model_name}.fmu"
        raw.parent.mkdir()
        saved_path = list(sys.path)
        try:
            FmuBuilder.build_FMU(script, dest=raw, project_files=[stage / bundle],
                                 canGetAndSetFMUstate=True, canSerializeFMUstate=True)
            cls = getattr(sys.modules[f"{bundle}.fmus.{module}"], cls_name)
            if not issubclass(cls, sys.modules[f"{bundle}.fmus._framework"].FmuSlave):
                raise BuildError(f"{cls_name} is not an FmuSlave")
        finally:  # the builder imports the script and the bundle in this process: undo that
            sys.path[:] = saved_path
            for name in list(sys.modules):
                if name in (script_stem, bundle) or name.startswith(bundle + "."):
                    del sys.modules[name]
        _check_binary(raw, model_name)
        shim = tmp / "shim.so"
        have_shim = sys.platform.startswith("linux") and compile_shim(shim)
        partial = out_dir / f".{model_name}.fmu.part"
        with zipfile.ZipFile(raw) as zin, zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as zout:
            for item in zin.infolist():
                data = zin.read(item.filename)
                if item.filename == "modelDescription.xml":
                    data = _fix_model_description(data, cls, build_id)
                elif item.filename == f"binaries/linux64/{model_name}.so" and have_shim:
                    zout.writestr("binaries/linux64/pythonfmu-export.so", data)
                    data = shim.read_bytes()
                zout.writestr(item.filename, data)
            zout.writestr(f"resources/{RUNTIME_FILE}", runtime_text)
            zout.writestr("documentation/index.html", documentation_html(cls, model_name, runtime))
            zout.writestr("resources/build_stamp.txt", stamp)
        os.replace(partial, target)
    return target, True


def build_all(out_dir: str | os.PathLike = "models", force: bool = False, verbose: bool = True) -> list[Path]:
    """Build every registered FMU into ``out_dir`` (idempotent); prints what it did."""
    paths = []
    for name in FMUS:
        path, built = build_fmu(name, out_dir, force=force)
        if verbose:
            print(f"{'built' if built else 'up to date'}: {path}")
        paths.append(path)
    return paths
