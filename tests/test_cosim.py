"""The generic master (rotorbearing.cosim.master) on the rig's systems built by
experiments.rig_system: LavalRotor/ElasticRotor + two JournalBearing FMUs (all FMU work in one
subprocess: the pythonfmu FMUs of a process share one interpreter)."""
import json
import math
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from rotorbearing.experiments.rig_system import RigSystem
from rotorbearing.rig import TABLE_1

A = (-0.15e-3, 0.07e-3)  # the paper's misalignment
W = 2 * math.pi * TABLE_1.orbit_speed_rps
PERIOD = 2 * math.pi / W

SCENARIOS = r'''
import json, math, sys, time
import numpy as np
from rotorbearing.cosim import Master, run_system
from rotorbearing.experiments.rig_system import RigSystem
from rotorbearing.fmus import build_all
from rotorbearing.rig import TABLE_1
models = sys.argv[1]
build_all(models, verbose=False)
A = (-0.15e-3, 0.07e-3)
W = 2 * math.pi * TABLE_1.orbit_speed_rps
P = 2 * math.pi / W
N_REV = 6
out = {}

def pack(r):
    return dict(t=r.time.tolist(), disk=r.xy("rotor", "disk_x", "disk_y").tolist(),
                j1=r.xy("rotor", "r1_x", "r1_y").tolist(), j2=r.xy("rotor", "r2_x", "r2_y").tolist(),
                F1=r.xy("bearing_1", "F_x", "F_y").tolist(), ok=r.success, run=r.run_time_s, n_steps=r.n_steps,
                n_rej=r.n_rejected, n_eval=r.n_bearing_evaluations, message=r.message,
                failure=None if r.failure is None else [r.failure.time, r.failure.component, r.failure.status,
                                                        r.failure.message])

def system(**kw):
    return RigSystem(models_dir=models, misalignment_m=A, **kw)

def fmi_equilibrium(omega=None):
    """Through FMI calls alone, from the centred start (no core model involved)."""
    with Master(system().spec(start="centred")) as m:
        if omega is not None:
            m.set_inputs({b: {"omega": omega} for b in ("bearing_1", "bearing_2")})
        eq = m.find_equilibrium()
    return dict(q=[eq["rotor.r1_x"], eq["rotor.r1_y"]], F=[[eq[f"bearing_{k}.F_x"], eq[f"bearing_{k}.F_y"]]
                for k in (1, 2)], it=eq["iterations"])

out["eq"] = fmi_equilibrium()
out["eq50"] = fmi_equilibrium(2 * math.pi * 50)
# steps: whole fractions of the period (P/40 = 1.19 ms, the reference P/200 = 0.24 ms)
for name, kw, method, n in [("gs_ref", {}, "gs", 200), ("gs", {}, "gs", 40), ("zoh", {}, "jacobi", 40),
                            ("iter", {}, "iterated", 40), ("B1", dict(rotor="elastic"), "gs", 50),
                            ("A2", dict(fluid_model="linearized"), "gs", 50)]:
    out[name] = pack(run_system(system(**kw).spec(step_size=P / n, stop_time=N_REV * P), method=method,
                                progress=False))
# failure: a huge unbalance drives the journal into the shell -> halvings, then a report
big = TABLE_1.replace(unbalance_kg_m=0.5)
with Master(RigSystem(rig=big, models_dir=models, misalignment_m=A).spec()) as sim:
    out["fail"] = pack(sim.run(0.1, 1e-3, max_halvings=3, progress=False))
print(json.dumps(out))
'''


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("models")
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(SCENARIOS), str(out)], capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, f"subprocess failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return json.loads(proc.stdout.strip().splitlines()[-1])


def last_rev(run, n=1):
    t, xy = np.array(run["t"]), np.array(run["disk"])
    keep = t >= t[-1] - n * PERIOD * (1 + 1e-9)
    return t[keep][:-1], xy[keep][:-1]


def semi_major(t, xy):
    from rotorbearing.harmonics import orbit_metrics

    return orbit_metrics(t, xy, W).semi_major


def test_system_description_swaps_rotor_by_one_word():
    from rotorbearing.cosim.master import bearing_links

    a, b = RigSystem(rotor="laval"), RigSystem(rotor="elastic")
    assert a.connections() == b.connections()
    assert a.components()["rotor"].name == "LavalRotor.fmu" and b.components()["rotor"].name == "ElasticRotor.fmu"
    assert a.model_name == "A1" and RigSystem(rotor="elastic", fluid_model="linearized").model_name == "B2"
    assert len(a.connections()) == 2 * (4 + 10)
    assert a.bearing_parameters(1)["z_offset"] == TABLE_1.bearing_axial_positions_m[1]
    # the master finds the roles from the connections alone
    links = bearing_links(a.connections())
    assert [(lk.bearing, lk.rotor, lk.k) for lk in links] == [("bearing_1", "rotor", 1), ("bearing_2", "rotor", 2)]
    with pytest.raises(ValueError, match="rotor"):
        RigSystem(rotor="rigid")


def test_cosim_imports_nothing_from_the_physics_or_the_fmu_modules():
    """cosim/ knows FMUs only through their model descriptions (checked on the sources' imports)."""
    import ast
    from pathlib import Path

    import rotorbearing.cosim as cosim

    banned = {"bearing", "reynolds", "rotors", "models", "rig", "fmus", "kinematics", "experiments", "diagnosis",
              "virtual_rig", "datafolder"}
    for path in Path(cosim.__file__).parent.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                parts = (node.module or "").split(".")
                # relative: level 1 = cosim itself (fine); level 2 = rotorbearing.<module>
                top = parts[0] if node.level == 2 else parts[1] if parts[0] == "rotorbearing" and len(parts) > 1 else None
                names = {a.name for a in node.names} if node.level == 2 and not node.module else set()
                assert node.level <= 2 and top not in banned and not names & banned, \
                    f"{path.name} imports {'.' * node.level}{node.module or names}"
            elif isinstance(node, ast.Import):
                for alias in node.names:
                    parts = alias.name.split(".")
                    assert not (parts[0] == "rotorbearing" and len(parts) > 1 and parts[1] in banned), \
                        f"{path.name} imports {alias.name}"


def test_equilibrium_through_fmus_satisfies_eq15(runs):
    """Found through FMI calls alone (settle steps of the rotor FMU): c r = 2 F_f (eq. 15) to 1e-9
    relative, and the same point as the core models' Newton."""
    from rotorbearing.models import equilibrium, make_system

    eq = runs["eq"]
    r, F = np.array(eq["q"]), np.array(eq["F"])
    c = TABLE_1.shaft_stiffness_N_per_m
    assert np.linalg.norm(c * r - F.sum(axis=0)) <= 1e-9 * np.linalg.norm(c * r)
    np.testing.assert_array_equal(F[0], F[1])  # identical bearings at the same journal position
    assert np.hypot(*(r - A)) > 0.1 * TABLE_1.radial_clearance_m  # not a trivial (centred) solution
    ref = equilibrium(make_system(TABLE_1, "A1", A, TABLE_1.orbit_speed_rps))
    np.testing.assert_allclose(r, ref.q, rtol=0, atol=1e-9 * TABLE_1.radial_clearance_m)
    # at 50 rev/s the journal sits closer to the bearing centre (Guembel curve)
    assert np.hypot(*(np.array(runs["eq50"]["q"]) - A)) < np.hypot(*(r - A))


def test_gauss_seidel_orbit_is_steady_and_matches_monolithic(runs):
    from rotorbearing.models import simulate_orbit

    run = runs["gs"]
    assert run["ok"] and run["n_rej"] == 0
    t1, last = last_rev(run)
    _, prev = t1 - PERIOD, np.array(run["disk"])[-2 * len(last) - 1:-len(last) - 1]
    semi = semi_major(t1, last)
    assert np.max(np.hypot(*(last - prev).T)) < 1e-3 * semi  # steady orbit
    mono = simulate_orbit("A1", TABLE_1, A, TABLE_1.orbit_speed_rps, n_revolutions_record=1)
    ref = semi_major(*mono.last_revolution())
    assert semi == pytest.approx(ref, rel=1e-2)
    t_ref, _ = last_rev(runs["gs_ref"])
    assert semi_major(*last_rev(runs["gs_ref"])) == pytest.approx(ref, rel=1e-3)


def test_zoh_is_less_accurate_than_gauss_seidel_at_a_large_step(runs):
    """Same 1.19 ms step (P/40), against the fine-step (P/200) Gauss-Seidel reference at the same times."""
    ref_t, ref_xy = np.array(runs["gs_ref"]["t"]), np.array(runs["gs_ref"]["disk"])
    errs = {}
    for name in ("gs", "zoh", "iter"):
        run = runs[name]
        assert run["ok"], run["failure"]
        t, xy = np.array(run["t"]), np.array(run["disk"])
        idx = np.searchsorted(ref_t, t - 1e-12)
        assert np.allclose(ref_t[idx], t, atol=1e-12)
        tail = t >= t[-1] - PERIOD
        errs[name] = np.max(np.hypot(*(xy[tail] - ref_xy[idx][tail]).T))
    semi = semi_major(*last_rev(runs["gs_ref"]))
    assert errs["gs"] < 2e-3 * semi
    assert errs["zoh"] > 10 * errs["gs"] and errs["zoh"] > 0.1 * semi
    assert errs["iter"] < 2e-3 * semi


def test_elastic_rotor_swap_runs_and_linearized_model(runs):
    b1, a2, a1 = runs["B1"], runs["A2"], runs["gs"]
    assert b1["ok"] and a2["ok"]
    s_a1 = semi_major(*last_rev(a1))
    # the paper: all four models give nearly the same orbit
    assert semi_major(*last_rev(b1)) == pytest.approx(s_a1, rel=0.15)
    assert semi_major(*last_rev(a2)) == pytest.approx(s_a1, rel=0.05)
    # through FMUs == monolithic reference (B1, A2) within 1 % of the semi-major axis
    from rotorbearing.models import simulate_orbit

    for name, run in (("B1", b1), ("A2", a2)):
        mono = simulate_orbit(name, TABLE_1, A, TABLE_1.orbit_speed_rps, n_revolutions_record=1)
        assert semi_major(*last_rev(run)) == pytest.approx(semi_major(*mono.last_revolution()), rel=1e-2), name
    assert a2["n_eval"] == 2  # linearized: bearings evaluated once (before the first step)
    # elastic: both journals move (here nearly alike: symmetric rig) and differ from the disk
    j1, d = np.array(b1["j1"]), np.array(b1["disk"])
    assert np.max(np.abs(j1 - d)) > 0


def test_failure_is_reported_after_halvings(runs):
    run = runs["fail"]
    assert not run["ok"]
    t, fmu, status, msg = run["failure"]
    assert fmu.startswith("bearing") and status == "Discard" and "film thickness" in msg
    assert 0 < t < 0.1 and run["n_rej"] >= 3
