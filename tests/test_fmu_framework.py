"""FMU framework: built test slaves run by fmpy (builds and FMU runs in subprocesses,
because all pythonfmu FMUs of a process share one Python interpreter)."""
from pathlib import Path

import pytest
from conftest import run_py

from rotorbearing.fmus._build import BuildError, check_relative_imports

PKG = Path(__file__).resolve().parents[1] / "fmu_src" / "rotorbearing"

SLAVES = '''
import numpy as np
from ._framework import FmuSlave, parameter, input_, output


class Gain(FmuSlave):
    """y = k u: algebraic output; k <= 0 is an invalid parameter, u < -1e6 a bad input."""
    model_name = "Gain"
    model_description = "y = k*u"
    experiment = (0.0, 1.0, 0.1)
    variables = (
        parameter("k", GAIN, "1", "gain"),
        input_("u", 1.0, "m", "input"),
        output("y", "m", "k times u"),
    )

    def build_model(self, p):
        if p["k"] <= 0:
            raise ValueError(f"k must be > 0, got {p['k']!r}")
        return {"k": p["k"]}

    def compute_outputs(self, model, u, t):
        if u["u"] < -1e6:
            raise ValueError(f"u = {u['u']!r} is below -1e6")
        return {"y": model["k"] * u["u"]}


class Store:
    pass


class Accum(FmuSlave):
    """Dynamic slave with numpy internal state (array, rng, history list)."""
    model_name = "Accum"
    model_description = "x' = u with numpy state"
    experiment = (0.0, 1.0, 0.1)
    variables = (
        parameter("n", 3, None, "size", type=int),
        input_("u", 1.0, "m/s", "rate"),
        output("x", "m", "weighted state sum", depends_on=()),
        output("w", "1", "random draw of the last step", depends_on=()),
    )

    def build_model(self, p):
        m = Store()
        m.x, m.rng, m.hist, m.last = np.zeros(p["n"]), np.random.default_rng(1), [], 0.0
        return m

    def advance(self, m, u, t, dt):
        m.x = m.x + u["u"] * dt * np.arange(1, len(m.x) + 1) * (1 + 0.1 * m.rng.standard_normal(len(m.x)))
        m.hist.append(t)
        m.last = float(m.rng.standard_normal())

    def compute_outputs(self, m, u, t):
        return {"x": float(m.x.sum()), "w": m.last}
'''

BUILD = '''
import shutil, sys, json
from pathlib import Path
from rotorbearing.fmus._build import build_fmu
src, out, slaves = Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3]
res = {}
for tag, gain in (("A", 2.0), ("B", 3.0)):
    pkg = out / f"pkg{tag}" / "rotorbearing"
    shutil.copytree(src, pkg, ignore=shutil.ignore_patterns("__pycache__"))
    (pkg / "fmus" / "_testslaves.py").write_text(slaves.replace("GAIN", repr(gain)))
    for name in ("Gain", "Accum") if tag == "A" else ("Gain",):
        path, built = build_fmu(name, out / tag, module="_testslaves", cls_name=name, package_dir=pkg)
        again = build_fmu(name, out / tag, module="_testslaves", cls_name=name, package_dir=pkg)[1]
        res[f"{name}{tag}"] = [str(path), built, again]
print(json.dumps(res))
'''




@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    out = tmp_path_factory.mktemp("fmus")
    res = run_py(BUILD, PKG, out, SLAVES)
    return {k: Path(v[0]) for k, v in res.items()} | {"_flags": {k: v[1:] for k, v in res.items()}}


def test_build_is_idempotent(fmus):
    for name, (built, again) in fmus["_flags"].items():
        assert built and not again, name


def test_validate_fmu_gives_no_message(fmus):
    from fmpy.validation import validate_fmu

    for name in ("GainA", "GainB", "AccumA"):
        assert validate_fmu(str(fmus[name])) == [], name


def test_model_description(fmus):
    from fmpy import read_model_description

    md = read_model_description(str(fmus["GainA"]))
    v = {x.name: x for x in md.modelVariables}
    assert (v["k"].causality, v["k"].variability, v["k"].unit) == ("parameter", "fixed", "1")
    assert (v["u"].causality, v["u"].variability, v["u"].unit) == ("input", "continuous", "m")
    assert [(o.variable.name, [d.name for d in o.dependencies], o.dependenciesKind) for o in md.outputs] == \
        [("y", ["u"], ["dependent"])]
    assert [(o.variable.name, sorted(d.name for d in o.dependencies)) for o in md.initialUnknowns] == [("y", ["k", "u"])]
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    md = read_model_description(str(fmus["AccumA"]))
    assert all(o.dependencies == [] for o in md.outputs)  # state outputs: no direct feedthrough


def test_simulate_default_experiment(fmus):
    res = run_py('''
        import sys, json
        from fmpy import simulate_fmu
        g = simulate_fmu(sys.argv[1]); a = simulate_fmu(sys.argv[2])
        print(json.dumps([g["time"].tolist(), g["y"].tolist(), a["time"].tolist(), a["x"].tolist()]))
        ''', fmus["GainA"], fmus["AccumA"])
    assert res[0][-1] == pytest.approx(1.0) and set(res[1]) == {2.0}
    assert res[2][-1] == pytest.approx(1.0) and res[3][-1] > res[3][1] > 0


def test_two_builds_and_many_instances_in_one_process(fmus):
    # same model name, same binary name, different code: each must run its own bundle;
    # and a second/third instantiation of the same FMU (pythonfmu findClass refcount bug)
    res = run_py('''
        import sys, json
        from rotorbearing.fmus._harness import FmuHarness
        a1, b1 = FmuHarness(sys.argv[1], "a1"), FmuHarness(sys.argv[2], "b1")
        a2, b2 = FmuHarness(sys.argv[1], "a2"), FmuHarness(sys.argv[2], "b2")
        out = []
        for h in (a1, b1, a2, b2):
            h.initialize(); h.set(u=1.5); out.append(h.get("y"))
        for h in (a1, b1, a2, b2):
            h.close()
        for i in range(3):  # instantiate/free again and again
            h = FmuHarness(sys.argv[1], f"again{i}"); h.initialize(); out.append(h.get("y")); h.close()
        print(json.dumps(out))
        ''', fmus["GainA"], fmus["GainB"])
    assert res == [3.0, 4.5, 3.0, 4.5, 2.0, 2.0, 2.0]


def test_lazy_outputs_errors_and_statuses(fmus):
    res = run_py('''
        import sys, json
        from rotorbearing.fmus._harness import FmuHarness
        r = {}
        h = FmuHarness(sys.argv[1], "g", logging_on=False)   # errors are logged even without debug logging
        r["init"] = h.initialize()
        h.set(u=4.0); r["lazy"] = h.get("y")              # read after set, no doStep
        r["step"] = h.step(0.0, 0.1); h.set(u=5.0); r["after"] = h.get("y")
        h.set(u=float("nan")); r["nan_get"] = str(h.get("y")); r["nan_step"] = h.step(0.1, 0.1)
        r["nan_msg"] = h.messages[-1]
        h.set(u=-2e6); r["bad_step"] = h.step(0.1, 0.1); r["bad_msg"] = h.messages[-1]
        h.set(u=1.0); r["recovered"] = [h.step(0.1, 0.1), h.get("y")]
        h.close()
        h = FmuHarness(sys.argv[1], "p")
        r["param_init"] = h.initialize(k=-1.0); r["param_msg"] = h.messages[-1]
        r["param_step"] = h.step(0.0, 0.1)
        h.close()
        print(json.dumps(r))
        ''', fmus["GainA"])
    assert res["init"] == 0 and res["lazy"] == 8.0 and res["step"] == 0 and res["after"] == 10.0
    assert res["nan_get"] == "nan" and res["nan_step"] == 2  # fmi2Discard
    assert res["nan_msg"][0] == 2 and "u = nan" in res["nan_msg"][2]
    assert res["bad_step"] == 2 and "-2000000.0" in res["bad_msg"][2]
    assert res["recovered"] == [0, 2.0]
    assert res["param_init"] == 3 and res["param_step"] == 3  # fmi2Error
    assert res["param_msg"][0] == 3 and "k must be > 0, got -1.0" in res["param_msg"][2]


def test_state_rollback_is_bit_identical(fmus):
    res = run_py('''
        import sys, json
        from rotorbearing.fmus._harness import FmuHarness
        h = FmuHarness(sys.argv[1], "acc")
        h.initialize()
        t = 0.0
        for _ in range(3):
            h.step(t, 0.1); t += 0.1
        def run(t):
            out = []
            for i in range(4):
                h.set(u=1.0 + i); assert h.step(t, 0.1) == 0; t += 0.1; out.append(h.get("x", "w"))
            return out
        s = h.get_state()
        first = run(t)
        assert h.set_state(s) == 0; second = run(t)
        assert h.set_state(s) == 0; third = run(t)        # the same state restored twice
        blob = h.serialize(s); s2 = h.deserialize(blob)
        assert h.set_state(s2) == 0; fourth = run(t)      # via serialisation
        h.free_state(s); h.free_state(s2)
        h.close()
        print(json.dumps([[repr(v) for p in r for v in p] for r in (first, second, third, fourth)]))
        ''', fmus["AccumA"])
    assert res[0] == res[1] == res[2] == res[3]


def test_absolute_import_is_rejected(tmp_path):
    pkg = tmp_path / "rotorbearing"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("from . import a\n")
    (pkg / "a.py").write_text("from rotorbearing.rig import TABLE_1\n")
    with pytest.raises(BuildError, match="a.py:1"):
        check_relative_imports(pkg, "rotorbearing")
    check_relative_imports(PKG, "rotorbearing")  # the real package is bundle-safe
