"""The main job end to end on a small virtual-rig folder: FMU route vs monolithic, identification, report."""
import json
import shutil

import numpy as np
import pytest

from rotorbearing.datafolder import DataFolderError, read_truth
from rotorbearing.virtual_rig import generate

FIGURES = ("fig6_equilibrium.png", "fig7_coefficients.png", "fig8_orbits.png", "fig9_step_study.png")
CSVS = ("exp1_equilibrium.csv", "exp1_coefficients.csv", "exp2_orbits.csv", "exp2_step_study.csv")


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    """A no-effect folder from the virtual rig, on meshes finer than the models it checks (64x12, orbit 32x6)."""
    path = tmp_path_factory.mktemp("rig") / "none"
    generate(path, effect="none", seed=7, mesh=(64, 12), orbit_mesh=(32, 6), orbit_revolutions=2,
             speeds=(3, 4, 5, 6, 8, 10, 12, 15, 20, 30, 50, 100),
             transient_revolutions=3)
    return path


@pytest.fixture(scope="module")
def reproduced(folder, tmp_path_factory):
    from rotorbearing.experiments.reproduce import reproduce

    out = tmp_path_factory.mktemp("results")
    summary = reproduce(data_dir=folder, out_dir=out, diagnose=False)  # the diagnosis has its own tests
    return out, summary


def test_identified_misalignment_within_3_um(folder, reproduced):
    _, summary = reproduced
    truth = np.array(read_truth(folder)["misalignment_m"])
    a = np.array(summary["experiment1"]["misalignment_m"])
    assert np.abs(a - truth).max() < 3e-6
    ci = np.array(summary["experiment1"]["misalignment_ci95_m"])
    assert np.all(np.abs(a - truth) <= ci)  # the stated interval covers the truth


def test_fmu_route_agrees_with_monolithic(reproduced):
    _, summary = reproduced
    assert summary["experiment1"]["fmu_vs_monolithic_equilibrium_max_over_clearance"] < 1e-3
    table2 = {row["model"]: row for row in summary["experiment2"]["table2"]}
    assert set(table2) == {"A1", "A2", "B1", "B2"}
    assert table2["A1"]["orbit_error"] < 0.01  # within 1 % of the semi-major axis at the default step
    for row in table2.values():
        assert {"model", "run_time_s", "relative_time", "orbit_error"} <= set(row)
        assert row["orbit_error"] < 0.01


def test_gauss_seidel_beats_zero_order_hold_at_the_same_step(reproduced):
    _, summary = reproduced
    study = summary["experiment2"]["step_study"]
    by = {(r["method"], r["steps_per_revolution"]): r["orbit_error"] for r in study}
    for n in (10, 20, 40, 80):
        assert by[("gs", n)] < by[("jacobi", n)]


def test_report_and_summary_hold_every_figure_table_and_number(reproduced):
    out, summary = reproduced
    report = (out / "report.md").read_text()
    for name in FIGURES:
        assert (out / name).stat().st_size > 10_000
        assert f"({name})" in report
    for name in CSVS:
        assert (out / name).exists()
    assert "Table 2 through the FMUs" in report and "| B1 |" in report
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk["experiment1"]["misalignment_m"] == summary["experiment1"]["misalignment_m"]
    assert len(on_disk["experiment2"]["table2"]) == 4


def test_corrupt_folder_names_file_and_column(folder, tmp_path):
    from rotorbearing.experiments.reproduce import reproduce

    bad = tmp_path / "bad"
    shutil.copytree(folder, bad)
    text = (bad / "equilibrium.csv").read_text().replace("y_m", "why_m")
    (bad / "equilibrium.csv").write_text(text)
    with pytest.raises(DataFolderError, match=r"equilibrium\.csv.*y_m|y_m.*equilibrium\.csv"):
        reproduce(data_dir=bad, out_dir=tmp_path / "out")


def _refuse_constant(name):
    raise ValueError(f"summary.json holds {name}, which strict JSON parsers reject")


def test_summary_json_is_strict_json(reproduced):
    out, summary = reproduced
    on_disk = json.loads((out / "summary.json").read_text(), parse_constant=_refuse_constant)
    for row, mem in zip(on_disk["experiment2"]["step_study"], summary["experiment2"]["step_study"]):
        if mem["failed"]:  # a failed run has no error: null, with the reason beside it
            assert row["orbit_error"] is None and row["orbit_error_reason"].startswith("run failed: ")
        else:
            assert row["orbit_error"] == mem["orbit_error"]


def test_strict_json_value_gives_null_and_reason():
    from rotorbearing.experiments.reproduce import strict_json_value

    rows = [dict(orbit_error=float("inf"), failure="t = 0.01 s: film thickness <= 0"),
            dict(relative_time=np.float64("nan")), dict(orbit_error=np.float64(0.5), n=np.int64(3))]
    text = json.dumps(strict_json_value({"rows": rows}), allow_nan=False)
    back = json.loads(text, parse_constant=_refuse_constant)["rows"]
    assert back[0] == dict(orbit_error=None, orbit_error_reason="run failed: t = 0.01 s: film thickness <= 0",
                           failure="t = 0.01 s: film thickness <= 0")
    assert back[1]["relative_time"] is None and "nan" in back[1]["relative_time_reason"]
    assert back[2] == dict(orbit_error=0.5, n=3)


def _overlap(a, b):
    return a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1


def test_fig9_marks_failed_runs_and_its_tick_labels_do_not_overlap():
    import matplotlib.pyplot as plt

    from rotorbearing.experiments.reproduce import step_study_figure

    period = 1 / 21
    study = [dict(method=m, steps_per_revolution=n, step_s=period / n, failed=(m == "jacobi" and n <= 20),
                  orbit_error=float("inf") if (m == "jacobi" and n <= 20) else 1.0 / n ** (2 if m == "gs" else 1))
             for n in (10, 20, 40, 80, 160, 320) for m in ("gs", "jacobi")]
    fig = step_study_figure(study)
    ax = fig.axes[0]
    fig.canvas.draw()
    labels = [t for t in ax.get_xticklabels() if t.get_text()]
    assert len(labels) == 6
    boxes = [t.get_window_extent() for t in labels]
    assert not any(_overlap(p, q) for i, p in enumerate(boxes) for q in boxes[i + 1:])
    drawn = {line.get_label(): line for line in ax.get_lines()}
    zoh = drawn["zero-order hold"]
    assert np.all(np.isfinite(zoh.get_ydata())) and len(zoh.get_ydata()) == 4  # failed runs are not data
    failed = drawn["zero-order hold: run failed (no orbit)"]
    np.testing.assert_allclose(sorted(failed.get_xdata()), [period / 20, period / 10])
    assert failed.get_marker() == "x"
    plt.close(fig)


def test_fig8_legends_do_not_cover_the_data():
    from types import SimpleNamespace

    import matplotlib.pyplot as plt

    from rotorbearing.experiments.reproduce import orbit_figure

    t = np.linspace(0, 2 / 21, 128, endpoint=False)
    orbits = {n: SimpleNamespace(disk=np.column_stack([1e-5 * np.cos(2 * np.pi * 21 * t) + k * 1e-7,
                                                       2e-5 * np.sin(2 * np.pi * 21 * t)]))
              for k, n in enumerate(("A1", "A2", "B1", "B2"))}
    measured = {"x_m": 1.1e-5 * np.cos(2 * np.pi * 21 * t), "y_m": 2e-5 * np.sin(2 * np.pi * 21 * t)}
    fig = orbit_figure(orbits, measured, np.array([-1.5e-4, 7e-5]), np.array([1e-4, -5e-5]))
    fig.canvas.draw()
    for ax in fig.axes:
        legend = ax.get_legend()
        assert legend is not None
        assert not _overlap(legend.get_window_extent(), ax.get_window_extent())
    plt.close(fig)


def test_model_curve_without_effects_matches_experiment_1s_model():
    """Second method: the closing-the-loop curves (virtual-rig truth model, both bearings at their axial
    positions) and experiment 1's equilibrium_curve (model A, eq. 15) agree when there is no effect."""
    from rotorbearing.experiments.diagnosed import model_curve
    from rotorbearing.experiments.equilibrium import equilibrium_curve
    from rotorbearing.rig import TABLE_1

    a, speeds = (-1.5e-4, 7e-5), np.array([3.0, 10.0, 30.0, 100.0])
    ref = equilibrium_curve(TABLE_1, a, speeds, n_circumferential=16, n_axial=3)
    curve = model_curve(TABLE_1, a, {}, speeds, speeds, (16, 3))
    np.testing.assert_allclose(curve.relative_positions, ref.relative_positions, atol=1e-10)
    for name in ("K", "k", "D", "d"):
        scale = np.abs(ref.K if name in "Kk" else ref.D)
        np.testing.assert_array_less(np.abs(curve.coefficients[name] - getattr(ref, name)) / scale, 1e-6)


def test_compare_models_finds_no_gap_for_the_true_model(tmp_path):
    """On noise-free tilted data, the model with the true a and tilt closes the gap; A1 without the tilt does not."""
    from rotorbearing.datafolder import read_folder
    from rotorbearing.experiments.diagnosed import compare_models

    a, tilt = [-1.5e-4, 7e-5], {"angular_misalignment": {"tilt_x_rad": 0.0, "tilt_y_rad": 2e-3}}
    generate(tmp_path / "tilt", effect=tilt, misalignment_m=a, seed=0, speeds=(3, 6, 12, 25, 50, 100),
             noise_position_m=0, noise_coefficient_rel=0, mesh=(16, 3), orbit=False)
    folder = read_folder(tmp_path / "tilt")
    diagnosis = {"verdict": {"effect_parameters": tilt}, "baseline": {"misalignment_m": [-1.6e-4, 6.6e-5]},
                 "final_misalignment_m": a}
    exp1, base, final = compare_models(folder, a, diagnosis, (16, 3))
    assert final.position_residual_rms_m < 1e-10
    assert max(final.coefficient_rms_gap_rel.values()) < 1e-6
    assert exp1.position_residual_rms_m > 1e-6  # the tilt moves the equilibria by micrometres
    assert exp1.coefficient_rms_gap_rel["K"] > 0.03  # and stiffens the bearings by more than the rig's noise


def test_experiment_1_again_tells_which_misalignment_holds(folder, reproduced, tmp_path):
    """The closing section of the report from a diagnosis result (here a stand-in: the truth of this no-effect
    folder as the diagnosed model): three misalignments, their gaps, the figures."""
    from rotorbearing.datafolder import read_folder
    from rotorbearing.experiments.reproduce import _experiment_1_again_text, experiment_1_again

    _, summary = reproduced
    truth = read_truth(folder)["misalignment_m"]
    diagnosis = {"verdict": {"status": "none", "effect_parameters": {}},
                 "baseline": {"misalignment_m": truth, "misalignment_ci95_m": [1e-6, 1e-6]},
                 "final_misalignment_m": truth}
    again = experiment_1_again(read_folder(folder), tmp_path, summary["experiment1"], diagnosis)
    exp1, base, final = again["models"]
    assert exp1["misalignment_m"] == summary["experiment1"]["misalignment_m"]
    assert final["misalignment_m"] == truth
    # on experiment 1's mesh the identified a is the least-squares fit of these positions: no other a fits better
    assert exp1["position_residual_rms_m"] <= final["position_residual_rms_m"] * (1 + 1e-6)
    for name in again["files"]:
        assert (tmp_path / name).stat().st_size > 10_000
    text = "\n".join(_experiment_1_again_text(dict(summary, experiment1_again=again)))
    assert "| experiment 1 |" in text and "| diagnosed |" in text and "(fig6_diagnosed.png)" in text
    assert "no unmodelled effect" in text
