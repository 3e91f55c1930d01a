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
