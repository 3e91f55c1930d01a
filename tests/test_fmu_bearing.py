"""JournalBearing.fmu run by fmpy against the in-process core model (FMU runs in subprocesses)."""
import json
import math
from pathlib import Path

import numpy as np
import pytest
from conftest import run_py

from rotorbearing.bearing import JournalBearing
from rotorbearing.rig import TABLE_1

C = TABLE_1.radial_clearance_m
OUTS = ["F_x", "F_y", "K_xx", "K_xy", "K_yx", "K_yy", "D_xx", "D_xy", "D_yx", "D_yy",
        "eccentricity_ratio", "h_min", "p_max"]
# a short trajectory of inputs (warm start carries over from point to point)
POINTS = [dict(r_x=0.1 * C, r_y=-0.5 * C, v_x=1e-4, v_y=-2e-4, omega=2 * math.pi * 20, a_x=0.0, a_y=0.0),
          dict(r_x=0.3 * C, r_y=-0.6 * C, v_x=-1e-4, v_y=1e-4, omega=2 * math.pi * 25, a_x=1e-5, a_y=-1e-5),
          dict(r_x=-0.2 * C, r_y=-0.7 * C, v_x=0.0, v_y=3e-4, omega=2 * math.pi * 30, a_x=0.0, a_y=2e-5)]
PARAMS = dict(tilt_x=2e-4, tilt_y=-1e-4, z_offset=0.01)




@pytest.fixture(scope="module")
def fmu(tmp_path_factory):
    out = tmp_path_factory.mktemp("models")
    paths = run_py("""
        import sys, json
        from rotorbearing.fmus import build_all
        print(json.dumps([str(p) for p in build_all(sys.argv[1], verbose=False)]))
        """, out)
    path = out / "JournalBearing.fmu"
    assert str(path) in paths
    return path


RUN_POINTS = """
    import sys, json
    from rotorbearing.fmus._harness import FmuHarness
    points, params, outs = json.loads(sys.argv[2]), json.loads(sys.argv[3]), json.loads(sys.argv[4])
    n_inst = int(sys.argv[5])
    hs = [FmuHarness(sys.argv[1], f"jb{i}") for i in range(n_inst)]
    res = []
    for h in hs:
        assert h.initialize(**params) == 0, h.messages
    for p in points:
        row = []
        for h in hs:
            h.set(**p)
            row.append([repr(x) for x in h.get(*outs)])   # lazy: read before doStep
            assert h.step(0.0, 1e-3) == 0, h.messages
        res.append(row)
    for h in hs:
        h.close()
    print(json.dumps(res))
"""


def test_validate_fmu_gives_no_message(fmu):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(fmu)) == []


def test_model_description(fmu):
    from fmpy import read_model_description

    md = read_model_description(str(fmu))
    v = {x.name: x for x in md.modelVariables}
    assert [n for n, x in v.items() if x.causality == "input"] == ["r_x", "r_y", "v_x", "v_y", "omega", "a_x", "a_y"]
    assert [n for n, x in v.items() if x.causality == "output"] == OUTS
    assert v["viscosity"].unit == "Pa.s" and v["D_xx"].unit == "N.s/m" and v["K_xy"].unit == "N/m"
    assert v["n_circumferential"].type == "Integer" and v["n_circumferential"].start == "16"
    assert float(v["clearance"].start) == C and float(v["radius"].start) == TABLE_1.bearing_radius_m
    assert all(x.description for x in v.values())
    for o in md.outputs:
        assert sorted(d.name for d in o.dependencies) == sorted(["r_x", "r_y", "v_x", "v_y", "omega", "a_x", "a_y"])


def test_simulate_default_experiment(fmu):
    res = run_py("""
        import sys, json
        from fmpy import simulate_fmu
        r = simulate_fmu(sys.argv[1])
        print(json.dumps([r["time"].tolist(), r["F_y"].tolist(), r["eccentricity_ratio"].tolist()]))
        """, fmu)
    assert res[0][-1] == pytest.approx(0.1)
    jb = JournalBearing(**TABLE_1.bearing_kwargs())
    ref = jb.evaluate((0.0, -0.5 * C), (0.0, 0.0), 2 * math.pi * TABLE_1.orbit_speed_rps, (0.0, 0.0))
    assert res[1][0] == pytest.approx(ref.force[1], rel=1e-12) and res[2][0] == pytest.approx(0.5)


def _core_results(params):
    jb = JournalBearing(**TABLE_1.bearing_kwargs(), **params)
    rows = []
    for p in POINTS:
        res = jb.evaluate((p["r_x"], p["r_y"]), (p["v_x"], p["v_y"]), p["omega"], (p["a_x"], p["a_y"]))
        rows.append(np.r_[res.force, res.stiffness.ravel(), res.damping.ravel(),
                          res.eccentricity_ratio, res.h_min, res.p_max])
    return np.array(rows)


def test_matches_core_and_instances_are_independent(fmu):
    args = (fmu, json.dumps(POINTS), json.dumps(PARAMS), json.dumps(OUTS))
    two = np.array(run_py(RUN_POINTS, *args, 2), dtype=float)     # (points, instances, outputs)
    alone = np.array(run_py(RUN_POINTS, *args, 1), dtype=float)
    np.testing.assert_array_equal(two[:, 0], two[:, 1])          # two instances in one process
    np.testing.assert_array_equal(two[:, :1], alone)             # == a separate process
    ref = _core_results(PARAMS)
    np.testing.assert_allclose(alone[:, 0], ref, rtol=1e-12, atol=0)


def test_bad_inputs_discard_and_invalid_parameters_error(fmu):
    res = run_py("""
        import sys, json
        from rotorbearing.fmus._harness import FmuHarness
        C = 170e-6
        r = {}
        h = FmuHarness(sys.argv[1], "bad", logging_on=False)
        r["init"] = h.initialize()
        h.set(r_y=-1.2 * C); r["film"] = [h.step(0.0, 1e-3), h.messages[-1]]
        h.set(r_y=-0.5 * C, v_x=float("nan")); r["nan"] = [h.step(0.0, 1e-3), h.messages[-1]]
        h.set(v_x=0.0); r["ok"] = [h.step(0.0, 1e-3), h.get("eccentricity_ratio")]
        h.close()
        for name, value in (("clearance", -1e-4), ("viscosity", float("nan")), ("n_axial", 0)):
            h = FmuHarness(sys.argv[1], name)
            r[name] = [h.initialize(**{name: value}), h.messages[-1], h.step(0.0, 1e-3)]
            h.close()
        print(json.dumps(r))
        """, fmu)
    assert res["init"] == 0
    status, _, msg = res["film"][1]
    assert res["film"][0] == 2 and status == 2 and "film thickness" in msg and "r_y=-0.000204" in msg
    assert res["nan"][0] == 2 and "v_x = nan" in res["nan"][1][2]
    assert res["ok"] == [0, pytest.approx(0.5)]
    for name, text in (("clearance", "-0.0001"), ("viscosity", "viscosity = nan"), ("n_axial", "n_axial")):
        init, (status, _, msg), step = res[name]
        assert init == 3 and status == 3 and step == 3, (name, msg)
        assert text in msg, (name, msg)


def test_state_rollback_repeats_bit_identically(fmu):
    res = run_py("""
        import sys, json
        from rotorbearing.fmus._harness import FmuHarness
        points, outs = json.loads(sys.argv[2]), json.loads(sys.argv[3])
        h = FmuHarness(sys.argv[1], "roll")
        h.initialize(tilt_x=1e-4)
        h.set(**points[0]); h.step(0.0, 1e-3)
        s = h.get_state()
        def run():
            out = []
            for p in points[1:] + points[:1]:
                h.set(**p); assert h.step(0.0, 1e-3) == 0; out.append([repr(x) for x in h.get(*outs)])
            return out
        first = run()
        h.set_state(s); second = run()
        s2 = h.deserialize(h.serialize(s)); h.set_state(s2); third = run()
        # a state saved with other tunable parameters restores them, too
        h.set(viscosity=0.03); h.step(0.0, 1e-3); h.set_state(s); fourth = run()
        vis = h.get("viscosity")
        h.close()
        print(json.dumps([first, second, third, fourth, vis]))
        """, fmu, json.dumps(POINTS), json.dumps(OUTS))
    assert res[0] == res[1] == res[2] == res[3]
    assert res[4] == TABLE_1.viscosity_Pa_s
