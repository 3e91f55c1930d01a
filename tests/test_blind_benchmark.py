"""The blind benchmark's machinery without a diagnosis: case draws, harder-case options, detection limits, seeds.

Every test here runs in well under a second except the one cheap folder generation (a few seconds).
"""
from __future__ import annotations

import itertools
import json
import math
import pathlib
import re

import numpy as np
import pytest

from rotorbearing import effects as registry
from rotorbearing.diagnosis import blind
from rotorbearing.diagnosis.gap import SPEED_RANGES

REFERENCE = pathlib.Path(__file__).parent / "reference" / "blind_cases_0d0ea56.json"
ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_case_draws_unchanged_since_the_registry_move():
    """The cases of seed 0 (50, the standard mix) and of the withheld-only runs of seed 9200, drawn by the code of
    main at 0d0ea56 (effect names in blind.py) and stored as JSON, equal today's draws bit for bit."""
    ref = json.loads(REFERENCE.read_text())
    for i, case in enumerate(ref["standard_seed0"]):
        effects, a = blind.draw_case(i, i)
        assert effects == case["effects"] and list(a) == case["misalignment_m"], i
    for withheld, cases in ref["withheld_only"].items():
        types = blind.case_types(withheld, withheld_only=True)
        for i, case in enumerate(cases):
            effects, a = blind.draw_case(9200 + i, i, types)
            assert effects == case["effects"] and list(a) == case["misalignment_m"], (withheld, i)


def test_blind_module_names_no_effect():
    """Every effect's benchmark knowledge is in the registry: blind.py's source holds no effect name."""
    source = pathlib.Path(blind.__file__).read_text()
    assert [n for n in registry.names() if n in source] == []


@pytest.mark.parametrize("name", registry.benchmark_effects())
def test_drawn_size_is_the_size_measure(name):
    """An instance drawn at size s has size s by the effect's own measure, is a valid instance of the effect, and
    its error against itself is 0; sizes drawn from a range stay in it (also scaled)."""
    b = registry.get(name).benchmark
    lo, hi = b.size_range
    for seed in range(20):
        s = lo + (hi - lo) * seed / 19
        params = b.draw(np.random.default_rng(seed), s, s)
        registry.check_parameters(name, params)
        assert b.size(params) == pytest.approx(s, rel=1e-12)
        assert b.error(params, params) == 0.0
    sizes = [b.size(blind.draw_case(seed, 0, ((name,),), size_scale=0.5)[0][name]) for seed in range(200)]
    assert 0.5 * lo <= min(sizes) and max(sizes) <= 0.5 * hi
    assert max(sizes) - min(sizes) > 0.8 * 0.5 * (hi - lo)  # the range is covered, not one value


def test_parameter_error_is_relative_to_the_true_size():
    """Twice the true size is a relative error of 1 for every effect (a 10 % larger one: 0.1)."""
    for name in registry.benchmark_effects():
        b = registry.get(name).benchmark
        rng = np.random.default_rng(3)
        true = b.draw(rng, b.size_range[0], b.size_range[0])
        twice = b.draw(np.random.default_rng(3), 2 * b.size_range[0], 2 * b.size_range[0])
        assert blind.parameter_error(name, true, twice) == pytest.approx(1.0, rel=1e-9), name
        more = b.draw(np.random.default_rng(3), 1.1 * b.size_range[0], 1.1 * b.size_range[0])
        assert blind.parameter_error(name, true, more) == pytest.approx(0.1, rel=1e-9), name


def test_combinations_are_every_pair_and_triple():
    effects = registry.benchmark_effects()
    for k, name in ((1, "singles"), (2, "pairs"), (3, "triples")):
        types = blind.case_types(combinations=name)
        assert len(types) == math.comb(len(effects), k)
        assert {frozenset(t) for t in types} == {frozenset(c) for c in itertools.combinations(effects, k)}
        assert all(len(set(t)) == k for t in types)
    held = blind.case_types(effects[0], withheld_only=True, combinations="triples")
    assert held and all(effects[0] in t for t in held)
    for i in range(8):  # a triple case holds three drawn effects, each within its range
        eff, _ = blind.draw_case(100 + i, i, blind.case_types(combinations="triples"))
        assert len(eff) == 3
        for n, p in eff.items():
            lo, hi = registry.get(n).benchmark.size_range
            assert lo <= registry.get(n).benchmark.size(p) <= hi
    with pytest.raises(ValueError, match="quadruples"):
        blind.case_types(combinations="quadruples")


def test_combinations_none_holds_no_effect():
    """``--combinations none``: every case is the empty combination, so no effect is drawn and the truth is empty
    (the benchmark scores such cases as false alarms unless the verdict is ``none``)."""
    types = blind.case_types(combinations="none")
    assert types == (("none",),) and len(list(itertools.combinations(registry.benchmark_effects(), 0))) == 1
    for i in range(5):
        eff, a = blind.draw_case(300 + i, i, types)
        assert eff == {}
        assert np.hypot(a[0] - blind.PAPER_A[0], a[1] - blind.PAPER_A[1]) < 50e-6  # the misalignment is still drawn
    # a none case of the standard mix with the same seed is the same case (same misalignment, so the same noise draw)
    i_none = blind.CASE_TYPES.index(("none",))
    assert blind.draw_case(300, i_none, blind.CASE_TYPES) == blind.draw_case(300, 0, types)


def test_a_registered_effect_enters_the_benchmark():
    """A new effect with a BenchmarkSize is drawn by the benchmark with no edit of blind.py."""
    def draw(rng, low, high):
        return {"delta_clearance_m": rng.uniform(low, high)}

    toy = registry.Effect(
        name="clearance_change",
        parameters=(registry.Parameter("delta_clearance_m", "m", 0.0, model_name="delta_clearance", fd_step=1e-7,
                                       search_bounds=(-50e-6, 50e-6)),),
        observables=("equilibrium", "coefficients", "orbit_1x"), description="toy",
        bearing_options=lambda params, z_m, options: options.update(clearance=options["clearance"] + params["delta_clearance_m"]),
        benchmark=registry.BenchmarkSize(measure="clearance change", unit="m", size=lambda p: abs(p["delta_clearance_m"]),
                                         draw=draw, size_range=(5e-6, 15e-6), display=(1e-6, "um")))
    with registry.registered(toy):
        assert ("clearance_change",) in blind.case_types(combinations="singles")
        eff, _ = blind.draw_case(5, 0, (("clearance_change",),), size=7e-6)
        assert eff == {"clearance_change": {"delta_clearance_m": 7e-6}}
        assert "clearance change uniform in [5 um, 15 um]" in blind.ranges_text()
    assert ("clearance_change",) not in blind.case_types(combinations="singles")
    with pytest.raises(registry.EffectError, match="0 < low <= high"):
        registry.BenchmarkSize(measure="x", unit="m", size=abs, draw=draw, size_range=(0.0, 1.0))


@pytest.mark.parametrize("n", range(blind.MIN_SPEEDS, len(blind.GEN_SPEEDS) + 1))
def test_fewer_speeds_cover_every_speed_range(n):
    speeds = blind.benchmark_speeds(n)
    assert len(speeds) == n and list(speeds) == sorted(set(speeds)) and set(speeds) <= set(blind.GEN_SPEEDS)
    assert speeds[0] == blind.GEN_SPEEDS[0] and speeds[-1] == blind.GEN_SPEEDS[-1]
    for lo, hi in SPEED_RANGES:
        assert any(lo <= s < hi for s in speeds), (n, lo, hi)


def test_fewer_speeds_than_the_gap_map_needs_are_refused():
    for n in (blind.MIN_SPEEDS - 1, len(blind.GEN_SPEEDS) + 1, 0):
        with pytest.raises(ValueError, match=f"--speeds {n}: must be an integer {blind.MIN_SPEEDS} .. "):
            blind.benchmark_speeds(n)


def test_noise_scale_is_written_into_rig_json(tmp_path):
    """The scaled noise reaches the folder's rig.json (which the diagnosis reads) and the data's scatter:
    the noise of a folder at noise scale 3 minus the noise-free folder has 3 times the rig's standard deviation."""
    from rotorbearing.rig import load_rig
    from rotorbearing.virtual_rig import NOISE_COEFFICIENT_REL, NOISE_POSITION_M, generate

    opts = blind.generation_options(3.0, 15)
    assert opts["noise_position_m"] == 3 * NOISE_POSITION_M and opts["noise_coefficient_rel"] == 3 * NOISE_COEFFICIENT_REL
    assert blind.generation_options() == {}
    cheap = dict(mesh=(16, 3), orbit=False, speeds=opts["speeds"])
    generate(tmp_path / "noisy", seed=1, noise_position_m=opts["noise_position_m"],
             noise_coefficient_rel=opts["noise_coefficient_rel"], **cheap)
    generate(tmp_path / "clean", seed=1, noise_position_m=0.0, noise_coefficient_rel=0.0, **cheap)
    rig = load_rig(tmp_path / "noisy" / "rig.json")
    assert rig.noise_position_m == pytest.approx(3e-6) and rig.noise_coefficient_rel == pytest.approx(0.09)
    noisy = np.genfromtxt(tmp_path / "noisy" / "equilibrium.csv", delimiter=",", names=True)
    clean = np.genfromtxt(tmp_path / "clean" / "equilibrium.csv", delimiter=",", names=True)
    cols = [c for c in noisy.dtype.names if c != "speed_rps"]
    resid = np.concatenate([noisy[c] - clean[c] for c in cols])
    # 30 draws: the sample standard deviation is within ~+-40 % of sigma with probability > 0.99
    assert 0.6 * 3e-6 < resid.std() < 1.4 * 3e-6
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="--noise-scale"):
            blind.generation_options(bad)


def _rows(*counts):
    return [dict(size=s, n=n, found=f, wrong_effect=w) for s, n, f, w in counts]


def test_detection_limit_on_fabricated_counts():
    # 9 of 10 is 90 %: found; 8 of 10 is not
    assert blind.detection_limit(_rows((1.0, 10, 8, 0), (2.0, 10, 9, 0), (4.0, 10, 10, 1))) == dict(
        limit=2.0, below=1.0, share=0.9, wrong_effect_cases=1)
    # a pass below a failure does not count: the limit is where every larger size passes
    assert blind.detection_limit(_rows((4.0, 4, 4, 0), (1.0, 4, 4, 0), (2.0, 4, 3, 2)))["limit"] == 4.0
    # every size passes: the smallest is an upper bound only
    assert blind.detection_limit(_rows((1.0, 4, 4, 0), (2.0, 4, 4, 0)))["below"] is None
    # none passes: the limit lies above the largest size tested
    none = blind.detection_limit(_rows((1.0, 4, 0, 0), (2.0, 4, 3, 0)))
    assert none["limit"] is None and none["below"] == 2.0


def test_score_detection_counts_wrong_effects_apart():
    name = registry.benchmark_effects()[1]
    other = registry.benchmark_effects()[0]
    b = registry.get(name).benchmark

    def case(size, effects, status, error=None):
        true = b.draw(np.random.default_rng(0), size, size)
        return dict(size=size, truth={name: true}, effects=effects, status=status, error=error,
                    parameters={n: true for n in effects})

    cases = [case(0.5, [], "none"), case(0.5, [other], "unexplained"), case(0.5, [], "unexplained"),
             case(0.5, [], None, error="RuntimeError: x"),
             case(2.0, [name], "explained"), case(2.0, [name, other], "explained"), case(2.0, [name], "unexplained"),
             case(2.0, [name], "explained")]
    det = blind.score_detection(cases, name)
    small, large = det["rows"]
    assert (small["n"], small["found"], small["wrong_effect"], small["none"], small["unexplained_nothing_named"],
            small["failed"]) == (4, 0, 1, 1, 1, 1)
    assert (large["n"], large["found"], large["wrong_effect"], large["found_share"]) == (4, 4, 1, 1.0)
    assert large["median_parameter_error_rel"] == 0.0
    assert det["limit"] == 2.0 and det["below"] == 0.5 and det["wrong_effect_cases"] == 2
    text = blind.detection_table(det)
    assert f"between {b.shown(0.5)} and {b.shown(2.0)}" in text and "wrong effect: 2" in text


def test_score_counts_triples():
    names = registry.benchmark_effects()
    sizes = {n: registry.get(n).benchmark.draw(np.random.default_rng(1), *registry.get(n).benchmark.size_range)
             for n in names}

    def case(truth, effects):
        return dict(index=0, truth={k: sizes[k] for k in truth}, effects=effects, status="explained",
                    final_gap_significant=False, parameters={k: sizes[k] for k in effects}, candidates=[],
                    accepted_held_out=[], misalignment_m=None, diagnose_s=1.0, generate_s=1.0, error=None)

    s = blind.score([case(names[:3], list(names[:3])), case(names[1:], list(names[1:3])), case(names[:2], list(names[:2]))])
    assert (s["n_triples"], s["set_accuracy_triples"], s["set_accuracy_pairs"], s["set_accuracy_pairs_and_triples"]) == (
        2, 0.5, 1.0, pytest.approx(2 / 3))
    assert "| set accuracy, triples | 0.50 |" in blind.table(s, [])


@pytest.mark.parametrize("argv, message", [
    (["--speeds", "3"], "--speeds 3: must be an integer 4 .. 15"),
    (["--noise-scale", "0"], "--noise-scale 0.0: must be a finite number > 0"),
    (["--size-scale", "1.5"], "--size-scale 1.5: must be > 0 and <= 1"),
    (["--combinations", "quads"], "invalid choice: 'quads'"),
    (["--sizes", "1,2"], "--sizes needs --detection-limits EFFECT"),
    (["--detection-limits", "third_harmonic_excitation"], "--detection-limits needs --sizes"),
    (["--detection-limits", "third_harmonic_excitation", "--sizes", "1,-2"], "every size must be a finite number > 0"),
    (["--detection-limits", "viscosity_change", "--sizes", "0.5,1.2"], "--sizes 1.2 .*factor must be > 0"),
    (["--detection-limits", "groove_pressure", "--sizes", "1e4", "--withhold", "groove_pressure"], "--withhold do not apply"),
    (["--cases", "0"], "--cases 0: must be >= 1"),
])
def test_bad_options_fail_before_any_work(tmp_path, capsys, argv, message):
    out = tmp_path / "b"
    with pytest.raises(SystemExit) as exc:
        blind.main(["--out", str(out), "--workers", "1", *argv])
    assert exc.value.code == 2 and re.search(message, capsys.readouterr().err)
    assert not out.exists()


def test_seed_roles_are_recorded_and_disjoint():
    """The test seed's cases (up to 100) share no seed with a tuning or a used held-out run, and every seed of
    SEED_ROLES is in docs/blind_benchmark_seeds.md."""
    used = {0: 50, 9100: 4, 9200: 4, 4242: 6, 5353: 6, 579842: 20}  # first seed -> cases run with it (at most)
    taken = {s for first, n in used.items() for s in range(first, first + n)}
    assert taken.isdisjoint(range(blind.TEST_SEED, blind.TEST_SEED + 100))
    assert taken.isdisjoint(range(blind.DETECTION_SEED, blind.DETECTION_SEED + 100))
    assert abs(blind.TEST_SEED - blind.DETECTION_SEED) >= 100
    doc = (ROOT / "docs" / "blind_benchmark_seeds.md").read_text()
    assert all(f"| {seed} |" in doc for seed in blind.SEED_ROLES)


def test_detection_run_writes_the_table(tmp_path, monkeypatch):
    """run_detection_limits through the real sweep layer (plain loop) with the diagnosis replaced by a fabricated
    verdict (the effect named from size 1.0 on): every size gets seeds S..S+N-1 in the order case 0 of every size
    first, and detection.json / detection_limits.md carry the counts and the limit."""
    name = registry.benchmark_effects()[1]
    seen = []

    def fake_case(task, rng):
        effects, a = blind.draw_case(task["seed"], task["index"], task["types"], size=task["size"])
        seen.append((task["size"], task["seed"]))
        named = [name] if task["size"] >= 1.0 else []
        return dict(index=task["index"], seed=task["seed"], truth=effects, truth_misalignment_m=list(a), error=None,
                    size=task["size"], status="explained" if named else "none", effects=named,
                    parameters={name: effects[name]} if named else {}, diagnose_s=0.0, generate_s=0.0)

    monkeypatch.setattr(blind, "_case_task", fake_case)
    det, cases = blind.run_detection_limits(name, [2.0, 0.5, 1.0], 3, 1000, tmp_path / "d", log=lambda *_: None, workers=1)
    assert seen == [(s, 1000 + k) for k in range(3) for s in (0.5, 1.0, 2.0)]
    assert [(r["size"], r["n"], r["found"]) for r in det["rows"]] == [(0.5, 3, 0), (1.0, 3, 3), (2.0, 3, 3)]
    assert det["limit"] == 1.0 and det["below"] == 0.5
    stored = json.loads((tmp_path / "d" / "detection.json").read_text())
    assert stored["detection"]["limit"] == 1.0 and len(stored["cases"]) == 9
    md = (tmp_path / "d" / "detection_limits.md").read_text()
    assert f"--detection-limits {name} --sizes 0.5,1.0,2.0 --cases 3 --seed 1000" in md and "between" in md
    assert "Noise 1 um on positions, 3 % on coefficients; speeds 3, 4, 5," in md


def test_detection_run_records_its_noise_and_speeds(tmp_path, monkeypatch):
    """A detection-limit run at noise x 2 on 5 speeds says so in detection_limits.md (its command and its noise in
    words), so its limits are not read as limits at the rig's noise."""
    name = registry.benchmark_effects()[0]

    def fake_case(task, rng):
        effects, a = blind.draw_case(task["seed"], task["index"], task["types"], size=task["size"])
        return dict(index=task["index"], seed=task["seed"], truth=effects, truth_misalignment_m=list(a), error=None,
                    size=task["size"], status="none", effects=[], parameters={}, diagnose_s=0.0, generate_s=0.0)

    monkeypatch.setattr(blind, "_case_task", fake_case)
    blind.run_detection_limits(name, [1e-3], 1, 1000, tmp_path / "d", log=lambda *_: None, workers=1,
                               generate_kwargs=blind.generation_options(2.0, 5))
    md = (tmp_path / "d" / "detection_limits.md").read_text()
    assert "--cases 1 --seed 1000 --noise-scale 2 --speeds 5`" in md
    assert "Noise 2 um on positions, 6 % on coefficients; speeds 3, 8, 15, 30, 100 rev/s." in md


def test_harder_benchmark_run_records_its_settings(tmp_path, monkeypatch):
    """run_benchmark with triples, noise x 2, 5 speeds and sizes x 0.5 (diagnosis replaced by a fabricated right
    verdict): the tasks carry the options, the cases are triples at half size, and benchmark.json/.md say so."""
    tasks = []

    def fake_case(task, rng):
        tasks.append(task)
        effects, a = blind.draw_case(task["seed"], task["index"], task["types"], size_scale=task["size_scale"])
        return dict(index=task["index"], seed=task["seed"], truth=effects, truth_misalignment_m=list(a), error=None,
                    status="explained", effects=list(effects), parameters=effects, final_gap_significant=False,
                    misalignment_m=None, diagnose_s=0.0, generate_s=0.0)

    monkeypatch.setattr(blind, "_case_task", fake_case)
    gen = blind.generation_options(2.0, 5)
    summary, cases = blind.run_benchmark(4, 77, tmp_path / "b", log=lambda *_: None, workers=1, combinations="triples",
                                         size_scale=0.5, generate_kwargs=gen)
    assert all(t["generate_kwargs"] == json.loads(json.dumps(gen)) and t["size_scale"] == 0.5 for t in tasks)
    assert summary["n_triples"] == 4 and summary["set_accuracy_triples"] == 1.0
    for c in cases:
        for n, p in c["truth"].items():
            b = registry.get(n).benchmark
            assert 0.5 * b.size_range[0] <= b.size(p) <= 0.5 * b.size_range[1]
    settings = json.loads((tmp_path / "b" / "benchmark.json").read_text())["settings"]
    assert settings["noise_position_m"] == pytest.approx(2e-6) and settings["gen_speeds"] == [3, 8, 15, 30, 100]
    assert settings["combinations"] == "triples" and settings["size_scale"] == 0.5
    md = (tmp_path / "b" / "benchmark.md").read_text()
    assert "noise 2 um on positions, 6 % on coefficients; speeds 3, 8, 15, 30, 100 rev/s" in md
    assert "seed 77 (not recorded in SEED_ROLES)" in md
    rescored, _ = blind.rescore(tmp_path / "b")  # the settings survive a rescore
    assert json.loads((tmp_path / "b" / "benchmark.json").read_text())["settings"]["size_scale"] == 0.5


@pytest.mark.parametrize("name", registry.benchmark_effects())
def test_detection_table_rows_have_as_many_cells_as_its_header(name):
    """A size measure holding '|' (|tilt|, |factor - 1|) is escaped, so the markdown table keeps its columns."""
    det = dict(effect=name, share=0.9, limit=None, below=1.0, wrong_effect_cases=0,
               rows=[dict(size=1.0, n=2, found=1, found_share=0.5, wrong_effect=0, none=1, unexplained_nothing_named=0,
                          failed=0, median_parameter_error_rel=0.1)])
    lines = [line for line in blind.detection_table(det).splitlines() if line.startswith("|")]
    cells = [len(re.split(r"(?<!\\)\|", line)) for line in lines]
    assert len(lines) == 3 and len(set(cells)) == 1, lines


def test_detection_table_without_a_finished_case_says_so():
    """An interrupted run whose tasks all failed still gets its table (no size, the limit in words), not a crash."""
    det = blind.score_detection([], registry.benchmark_effects()[0])
    assert det["limit"] is None and det["below"] is None
    assert "no finished case" in blind.detection_table(det)
