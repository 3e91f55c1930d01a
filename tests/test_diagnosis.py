"""Tests of the diagnosis (issue 5): blind identification of each candidate effect from virtual-rig folders.

The folders come from the virtual rig at settings that differ from the diagnosis model (Reynolds mesh
48 x 8 for equilibria/coefficients, a time-domain orbit on 24 x 4; the diagnosis fits on 16 x 3 with a
64 x 12 correction and a linearised orbit). To keep the suite short the folders are small: five speeds,
and an orbit only where the orbit is the point (the third harmonic, the paper's pair, the no-effect case
whose candidate list must include the third harmonic). They are generated and diagnosed ONCE per test
session in two worker processes. truth.json is read here only to score, after the diagnosis.
"""
from __future__ import annotations

import builtins
import io
import json
import math
import pathlib
import shutil
from concurrent.futures import ProcessPoolExecutor
import multiprocessing as mp

import numpy as np
import pytest

from rotorbearing.datafolder import DataFolderError, read_truth, truth_effects

SPEEDS = (3, 6, 15, 40, 100)
GEN = dict(mesh=(48, 8), orbit_mesh=(24, 4), speeds=SPEEDS, orbit_revolutions=2, samples_per_revolution=48)
A = (-0.15e-3, 0.07e-3)
#: case -> (effects, with orbit)
CASES = {
    # the tilt's effect on equilibria and coefficients grows as tilt^2; 1.49 mrad is well above the
    # detection limit at these speeds and the rig's noise (baseline gap ~8 sigma in x at 3-15 rev/s)
    "angular_misalignment": ({"angular_misalignment": {"tilt_x_rad": 1.4e-3, "tilt_y_rad": 0.5e-3}}, False),
    "third_harmonic_excitation": ({"third_harmonic_excitation": {"backward_amplitude_N": 8.0, "backward_phase_rad": 0.6,
                                                                 "forward_amplitude_N": 1.5, "forward_phase_rad": -1.0}},
                                  True),
    # 1.3: with five speeds the factor's 95 % interval is ~+-0.05, a quarter of a 1.2 effect
    "viscosity_change": ({"viscosity_change": {"factor": 1.3}}, False),
    # above ~0.5 bar the baseline's misalignment collapses towards zero and the groove fit needs the
    # rescue start (decide._rescue_fit): this one case checks the groove pressure and the rescue
    "groove_pressure": ({"groove_pressure": {"pressure_Pa": 6e4}}, False),
    "paper": ({"angular_misalignment": {"tilt_x_rad": 0.9e-3, "tilt_y_rad": 0.2e-3},
               "third_harmonic_excitation": {"backward_amplitude_N": 8.0, "backward_phase_rad": 0.3}}, True),
}
#: the no-effect case: a folder written as another simulator would (see _foreign_folder)
NONE_CASE = "foreign_none"


def _foreign_folder(out, seed):
    """A no-effect folder as another simulator would write it: a 96 x 8 mesh, coefficients identified
    from finite-amplitude (+-2 % of the clearance) force differences (not the frozen-set tangent), the
    orbit integrated by LSODA on 40 x 6, and heavy-tailed noise (Student t, 5 degrees of freedom)
    scaled to the noise stated in rig.json."""
    from rotorbearing.datafolder import read_folder, write_folder
    from rotorbearing.diagnosis.effects import DiagnosisModel
    from rotorbearing.virtual_rig import generate, mean_coefficients_one_bearing

    generate(out, misalignment_m=A, seed=seed, **dict(GEN, mesh=(16, 3), orbit_mesh=(40, 6)), orbit_method="LSODA")
    folder = read_folder(out)
    rig = folder.rig
    model = DiagnosisModel(rig, (96, 8), linearization="secant", secant_step=0.02)
    theta = {"a_x": A[0], "a_y": A[1]}
    ref = float(rig.reference_speed_rps)
    state = model.solve(theta, sorted(set(SPEEDS) | {ref}), SPEEDS)
    rng = np.random.default_rng(seed + 1000)

    def noise(shape, scale):
        return scale * rng.standard_t(5, size=shape) * math.sqrt(3 / 5)

    eq = np.array([[s, *(state.r[s] - state.r[ref])] for s in SPEEDS])
    eq[:, 1:] += noise(eq[:, 1:].shape, rig.noise_position_m)
    co = np.array([[s, *mean_coefficients_one_bearing(state.K[s], state.D[s])] for s in SPEEDS])
    for col, direct in ((1, 1), (2, 1), (3, 3), (4, 3)):
        co[:, col] += noise(co.shape[0], rig.noise_coefficient_rel) * np.abs(co[:, direct])
    orbit = np.column_stack([folder.orbit["t_s"], folder.orbit["x_m"], folder.orbit["y_m"]])
    write_folder(out, rig, equilibrium=eq, coefficients=co, orbit=orbit)


def _make_and_diagnose(root, name, seed):
    from rotorbearing.diagnosis import diagnose, limit_blas_threads
    from rotorbearing.virtual_rig import generate

    limit_blas_threads()
    folder = pathlib.Path(root) / name
    if name == NONE_CASE:
        _foreign_folder(folder / "data", seed)
    else:
        effects, orbit = CASES[name]
        generate(folder / "data", effect=effects, misalignment_m=A, seed=seed, **GEN, orbit=orbit)
    res = diagnose(folder / "data", folder / "out", plots=(name == "paper"), log=False)
    return name, res


@pytest.fixture(scope="session")
def diagnosed(tmp_path_factory):
    root = tmp_path_factory.mktemp("diagnosis")
    with ProcessPoolExecutor(2, mp_context=mp.get_context("spawn")) as pool:
        # the slowest first (the groove pressure's rescue, the paper's pair), so that the two workers finish together
        order = ["groove_pressure", "paper", NONE_CASE, "third_harmonic_excitation", "angular_misalignment",
                 "viscosity_change"]
        seeds = {name: 11 + i for i, name in enumerate(CASES)} | {NONE_CASE: 31}
        futs = [pool.submit(_make_and_diagnose, str(root), name, seeds[name]) for name in order]
        results = dict(f.result() for f in futs)
    return root, results


def _truth(root, name):
    return truth_effects(read_truth(pathlib.Path(root) / name / "data"))


def _rel_error(name, true, est):
    from rotorbearing.diagnosis.blind import _param_error

    return _param_error(name, true, est)


@pytest.mark.parametrize("case", ["angular_misalignment", "third_harmonic_excitation", "viscosity_change",
                                  "groove_pressure"])
def test_single_effect_identified(diagnosed, case):
    root, results = diagnosed
    (name,) = CASES[case][0]
    v = results[case]["verdict"]
    assert v["effects"] == [name], v["summary"]
    assert v["status"] == "explained", v["summary"]
    true = _truth(root, case)[name]
    est = v["effect_parameters"][name]
    assert _rel_error(name, true, est) < 0.25, (true, est)
    if name == "third_harmonic_excitation":
        d = math.remainder(est["backward_phase_rad"] - true["backward_phase_rad"], 2 * math.pi)
        assert abs(d) < 0.3, (true, est)
    # the parallel misalignment stays right (within 3 um) when the effect is modelled
    a = np.array(results[case]["final_misalignment_m"])
    assert np.hypot(*(a - np.array(A))) < 3e-6, a


def test_foreign_simulator_no_effect_gives_none(diagnosed):
    """No effect, written by another simulator: model-form differences (another mesh, LCP solver,
    coefficient identification, integrator, noise distribution) are not an effect, so the significance
    test must not fire on them, and every candidate is tried and none qualifies."""
    from rotorbearing.diagnosis.effects import CANDIDATES

    _, results = diagnosed
    res = results[NONE_CASE]
    assert res["verdict"]["status"] == "none", res["verdict"]["summary"]
    assert res["verdict"]["effects"] == []
    assert np.hypot(*(np.array(res["baseline"]["misalignment_m"]) - np.array(A))) < 3e-6
    assert {c["name"] for c in res["candidates"]} == set(CANDIDATES)
    assert not any(c["qualifies"] for c in res["candidates"])


def test_paper_effects_both_found(diagnosed):
    root, results = diagnosed
    v = results["paper"]["verdict"]
    assert set(v["effects"]) == {"angular_misalignment", "third_harmonic_excitation"}, v["summary"]
    true = _truth(root, "paper")
    for name in v["effects"]:
        assert _rel_error(name, true[name], v["effect_parameters"][name]) < 0.25


def test_report_files(diagnosed):
    root, results = diagnosed
    out = pathlib.Path(root) / "paper" / "out"
    data = json.loads((out / "diagnosis.json").read_text())
    assert data["verdict"]["status"] in ("explained", "none", "unexplained")
    assert isinstance(data["verdict"]["effects"], list)
    assert len(data["baseline"]["misalignment_m"]) == 2
    for c in data["candidates"]:
        for key in ("name", "parameters", "gap_before", "gap_after", "held_out_reduction", "information_criterion"):
            assert key in c
    md = (out / "diagnosis.md").read_text()
    assert "Gap map" in md and "Candidates" in md
    for png in ("gap_map.png", "gap_map_final.png", "curves.png", "orbit.png"):
        assert (out / png).stat().st_size > 1000
    # gap words name where the baseline gap lies (the paper case: the 3X backward orbit harmonic)
    assert "3X bwd" in data["gap_baseline"]["summary"]


# --------------------------------------------------------------------------- fast: inputs and truth
@pytest.fixture(scope="module")
def small_folder(tmp_path_factory):
    """A small noise-level folder without orbit (baseline only: cheap)."""
    from rotorbearing.virtual_rig import generate

    out = tmp_path_factory.mktemp("small") / "f"
    generate(out, seed=5, mesh=(32, 6), speeds=(3, 8, 30, 100), orbit=False)
    return out


def test_truth_json_never_opened(small_folder, tmp_path, monkeypatch):
    from rotorbearing.diagnosis import diagnose

    folder = tmp_path / "f"
    shutil.copytree(small_folder, folder)
    (folder / "truth.json").write_text("SENTINEL: a diagnosis must not open this file")
    seen = []
    real_open, real_io_open, real_path_open = builtins.open, io.open, pathlib.Path.open

    def guard(path):
        if "truth.json" in str(path):
            seen.append(str(path))
            raise AssertionError(f"diagnosis opened {path}")

    def fake_open(file, *a, **k):
        guard(file)
        return real_open(file, *a, **k)

    def fake_io_open(file, *a, **k):
        guard(file)
        return real_io_open(file, *a, **k)

    def fake_path_open(self, *a, **k):
        guard(self)
        return real_path_open(self, *a, **k)

    monkeypatch.setattr(builtins, "open", fake_open)
    monkeypatch.setattr(io, "open", fake_io_open)
    monkeypatch.setattr(pathlib.Path, "open", fake_path_open)
    res = diagnose(folder, tmp_path / "out", plots=False, candidates=())
    assert seen == []
    assert res["verdict"]["status"] in ("none", "unexplained")
    assert "orbit.csv" in " ".join(res["notes"])  # missing orbit is said, not fatal
    assert (tmp_path / "out" / "diagnosis.json").exists()


def test_missing_rig_json(tmp_path, capsys):
    from rotorbearing.diagnosis import diagnose, main_diagnose

    (tmp_path / "d").mkdir()
    with pytest.raises(DataFolderError, match="rig.json"):
        diagnose(tmp_path / "d")
    assert main_diagnose([str(tmp_path / "d"), "--out", str(tmp_path / "o")]) == 2
    assert "rig.json" in capsys.readouterr().err


def test_not_a_folder(tmp_path):
    from rotorbearing.diagnosis import diagnose

    with pytest.raises(DataFolderError, match="not a folder"):
        diagnose(tmp_path / "nope")


def test_corrupt_csv(small_folder, tmp_path):
    from rotorbearing.diagnosis import diagnose

    folder = tmp_path / "f"
    shutil.copytree(small_folder, folder)
    lines = (folder / "coefficients.csv").read_text().splitlines()
    lines[2] = lines[2].replace(lines[2].split(",")[3], "abc")
    (folder / "coefficients.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(DataFolderError, match=r"coefficients.csv.*row 2.*D_Ns_per_m"):
        diagnose(folder)


def test_inconsistent_orbit(small_folder, tmp_path):
    from rotorbearing.diagnosis import diagnose

    folder = tmp_path / "f"
    shutil.copytree(small_folder, folder)
    t = np.arange(50) / 21.0 / 64  # 50 samples of 1/64 revolution: not whole revolutions
    (folder / "orbit.csv").write_text("t_s,x_m,y_m\n" + "".join(f"{float(x)!r},0.0,0.0\n" for x in t))
    with pytest.raises(DataFolderError, match="whole revolutions"):
        diagnose(folder)


def test_no_measurements(small_folder, tmp_path):
    from rotorbearing.diagnosis import diagnose

    folder = tmp_path / "f"
    folder.mkdir()
    shutil.copy(small_folder / "rig.json", folder / "rig.json")
    with pytest.raises(DataFolderError, match="no measurements"):
        diagnose(folder)


def test_blind_case_draw_depends_on_seed_only():
    from rotorbearing.diagnosis.blind import CASE_TYPES, draw_case

    assert draw_case(7, 3) == draw_case(7, 3)
    assert draw_case(7, 3) != draw_case(8, 3)
    eff, a = draw_case(3, 1)
    assert list(eff) == list(CASE_TYPES[1])


def test_benchmark_scores_each_accepted_effect_in_its_own_round():
    """The held-out reduction of a pair's second effect is the one on top of the first (not alone)."""
    from rotorbearing.diagnosis.blind import accepted_held_out, score

    def tried(name, on_top, before, after, n=100):
        return dict(name=name, on_top_of=on_top, held_out_chi2_before=before, held_out_chi2_after=after,
                    held_out_reduction=1 - after / before, information_criterion=dict(n_obs=n))

    result = {"verdict": {"effects": ["third_harmonic_excitation", "angular_misalignment"]}, "rounds": [
        {"on_top_of": [], "tried": [tried("third_harmonic_excitation", [], 1000, 300),
                                    tried("angular_misalignment", [], 1000, 900)]},
        {"on_top_of": ["third_harmonic_excitation"], "tried": [tried("angular_misalignment", ["third_harmonic_excitation"], 300, 105)]},
    ]}
    acc = accepted_held_out(result)
    assert [a["name"] for a in acc] == result["verdict"]["effects"]
    assert acc[0]["held_out_reduction"] == pytest.approx(0.7)
    assert acc[1]["held_out_reduction"] == pytest.approx(0.65)
    assert acc[1]["held_out_gap_reduction"] == pytest.approx((300 - 105) / (300 - 100))
    case = dict(truth={"third_harmonic_excitation": {}, "angular_misalignment": {}}, effects=result["verdict"]["effects"],
                status="explained", parameters={}, candidates=[], accepted_held_out=acc, misalignment_m=None,
                diagnose_s=1.0, generate_s=1.0, error=None)
    case["parameters"] = {"third_harmonic_excitation": {"backward_amplitude_N": 1.0},
                          "angular_misalignment": {"tilt_x_rad": 1e-3, "tilt_y_rad": 0.0}}
    case["truth"] = {"third_harmonic_excitation": {"backward_amplitude_N": 1.0}, "angular_misalignment": {"tilt_x_rad": 1e-3}}
    s = score([case])
    assert s["set_accuracy_pairs"] == 1.0
    assert s["median_held_out_reduction"] == pytest.approx(0.675)

