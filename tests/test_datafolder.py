"""Tests of the measurement-folder reader/writer against docs/rig-data-format.md."""
import builtins
import io
import json
from pathlib import Path

import numpy as np
import pytest

from rotorbearing.datafolder import (
    COLUMNS,
    DataFolderError,
    MeasurementFolder,
    read_folder,
    read_truth,
    truth_effects,
    write_folder,
)
from rotorbearing.rig import TABLE_1, RigDataError

F = TABLE_1.orbit_speed_rps


def _tables(n_rev=2, spr=16):
    speeds = np.array([3.0, 10.0, 50.0, 100.0])
    eq = np.column_stack([speeds, np.linspace(-50e-6, 0, 4), np.linspace(30e-6, 0, 4)])
    coef = np.column_stack([speeds, 2e5 + speeds, -1e5 + speeds, 1.3e4 - speeds, -8e3 + speeds])
    t = np.arange(n_rev * spr) / (spr * F)
    orbit = np.column_stack([t, 1e-5 * np.cos(2 * np.pi * F * t), 2e-5 * np.sin(2 * np.pi * F * t)])
    return eq, coef, orbit


@pytest.fixture
def folder(tmp_path):
    eq, coef, orbit = _tables()
    write_folder(tmp_path / "f", TABLE_1.replace(noise_position_m=1e-6), eq, coef, orbit,
                 truth={"effect": "none", "parameters": {}, "misalignment_m": [-1.5e-4, 7e-5]})
    return tmp_path / "f"


def _rewrite(folder: Path, name: str, edit):
    """Apply edit(lines) to a CSV file's lines (header first) and write it back."""
    file = folder / name
    lines = file.read_text().splitlines()
    file.write_text("\n".join(edit(lines)) + "\n")


def test_round_trip_exact(folder):
    eq, coef, orbit = _tables()
    m = read_folder(folder)
    assert isinstance(m, MeasurementFolder)
    assert m.rig == TABLE_1.replace(noise_position_m=1e-6)
    for arr, ref, name in ((m.equilibrium, eq, "equilibrium.csv"), (m.coefficients, coef, "coefficients.csv"),
                           (m.orbit, orbit, "orbit.csv")):
        assert arr.dtype.names == COLUMNS[name]
        np.testing.assert_array_equal(np.column_stack([arr[c] for c in COLUMNS[name]]), ref)
    assert m.skipped == [] and m.notes == []
    assert m.orbit_revolutions == 2
    assert m.path == folder


def test_writer_accepts_structured_and_dict(tmp_path, folder):
    m = read_folder(folder)
    write_folder(tmp_path / "g", m.rig, m.equilibrium, {c: m.coefficients[c] for c in COLUMNS["coefficients.csv"]},
                 m.orbit)
    m2 = read_folder(tmp_path / "g")
    for name in ("equilibrium", "coefficients", "orbit"):
        np.testing.assert_array_equal(getattr(m2, name), getattr(m, name))
    assert not (tmp_path / "g" / "truth.json").exists()


@pytest.mark.parametrize("name", list(COLUMNS))
def test_missing_csv_is_skipped(folder, name):
    (folder / name).unlink()
    m = read_folder(folder)
    assert getattr(m, name[:-4]) is None
    assert m.skipped == [name]
    assert any(name in note for note in m.notes)


def test_all_csv_missing(folder):
    for name in COLUMNS:
        (folder / name).unlink()
    m = read_folder(folder)
    assert m.equilibrium is None and m.coefficients is None and m.orbit is None
    assert sorted(m.skipped) == sorted(COLUMNS)


def test_extra_columns_ignored(folder):
    _rewrite(folder, "equilibrium.csv", lambda L: [L[0] + ",comment"] + [l + ",hello" for l in L[1:]])
    # reordered columns are fine too
    def reorder(L):
        rows = [l.split(",") for l in L]
        return [",".join([r[2], r[0], r[1]]) for r in rows]
    _rewrite(folder, "orbit.csv", reorder)
    m = read_folder(folder)
    eq, _, orbit = _tables()
    np.testing.assert_array_equal(m.equilibrium["x_m"], eq[:, 1])
    np.testing.assert_array_equal(m.orbit["y_m"], orbit[:, 2])
    assert any("comment" in n for n in m.notes)


def test_rig_json_extra_keys_ignored(folder):
    data = json.loads((folder / "rig.json").read_text())
    data["operator"] = "someone"
    (folder / "rig.json").write_text(json.dumps(data))
    assert read_folder(folder).rig.rotor_mass_kg == TABLE_1.rotor_mass_kg


def _expect(folder, *fragments):
    with pytest.raises(DataFolderError) as info:
        read_folder(folder)
    msg = str(info.value)
    for frag in fragments:
        assert frag in msg, msg
    return msg


@pytest.mark.parametrize("name", list(COLUMNS))
def test_missing_required_column(folder, name):
    col = COLUMNS[name][-1]
    def drop(L):
        rows = [l.split(",") for l in L]
        k = rows[0].index(col)
        return [",".join(r[:k] + r[k + 1:]) for r in rows]
    _rewrite(folder, name, drop)
    _expect(folder, name, col)


@pytest.mark.parametrize("name", list(COLUMNS))
@pytest.mark.parametrize("bad", ["abc", "nan", "NaN", "inf", ""])
def test_bad_value(folder, name, bad):
    col = COLUMNS[name][1]
    def poison(L):
        cells = L[2].split(",")
        cells[1] = bad
        return L[:2] + [",".join(cells)] + L[3:]
    _rewrite(folder, name, poison)
    _expect(folder, name, f"column '{col}'", "row 2")


@pytest.mark.parametrize("name", ["equilibrium.csv", "coefficients.csv"])
def test_speeds_not_increasing(folder, name):
    _rewrite(folder, name, lambda L: [L[0], L[1], L[3], L[2]] + L[4:])
    _expect(folder, name, "column 'speed_rps'", "row 3", "increase")


def test_duplicate_speed(folder):
    def dup(L):
        cells = L[2].split(",")
        cells[0] = L[1].split(",")[0]
        return [L[0], L[1], ",".join(cells)] + L[3:]
    _rewrite(folder, "equilibrium.csv", dup)
    _expect(folder, "equilibrium.csv", "speed_rps", "row 2")


def test_times_not_increasing(folder):
    _rewrite(folder, "orbit.csv", lambda L: [L[0], L[1], L[3], L[2]] + L[4:])
    _expect(folder, "orbit.csv", "column 't_s'", "row 3", "increase")


def test_non_uniform_sampling(folder):
    def jitter(L):
        cells = L[6].split(",")
        cells[0] = repr(float(cells[0]) * 1.05)
        return L[:6] + [",".join(cells)] + L[7:]
    _rewrite(folder, "orbit.csv", jitter)
    _expect(folder, "orbit.csv", "column 't_s'", "uniform")


def test_orbit_not_whole_revolutions(folder):
    _rewrite(folder, "orbit.csv", lambda L: L[:-5])  # 27 of 32 samples
    _expect(folder, "orbit.csv", "column 't_s'", "whole revolutions")


def test_orbit_closed_endpoint_hint(tmp_path):
    eq, coef, orbit = _tables()
    t = np.arange(33) / (16 * F)  # 2 revolutions with the end point repeated
    closed = np.column_stack([t, np.cos(t), np.sin(t)])
    write_folder(tmp_path / "c", TABLE_1, orbit=closed)
    _expect(tmp_path / "c", "orbit.csv", "drop it")


def test_orbit_wrong_speed(folder):
    data = json.loads((folder / "rig.json").read_text())
    data["orbit_speed_rps"] = 20.0
    (folder / "rig.json").write_text(json.dumps(data))
    _expect(folder, "orbit.csv", "orbit_speed_rps")


def test_ragged_row_and_empty_file(folder):
    _rewrite(folder, "coefficients.csv", lambda L: L[:2] + [L[2] + ",1"] + L[3:])
    _expect(folder, "coefficients.csv", "row 2", "fields")
    (folder / "coefficients.csv").write_text("speed_rps,K_N_per_m,k_N_per_m,D_Ns_per_m,d_Ns_per_m\n")
    _expect(folder, "coefficients.csv", "no data rows")


def test_bad_rig_json(folder):
    data = json.loads((folder / "rig.json").read_text())
    del data["rotor_mass_kg"]
    (folder / "rig.json").write_text(json.dumps(data))
    msg = _expect(folder, "rig.json", "rotor_mass_kg")
    (folder / "rig.json").unlink()
    _expect(folder, "rig.json")
    assert issubclass(DataFolderError, RigDataError)


def test_reader_never_opens_truth(folder, monkeypatch):
    # a sentinel truth.json that would break any JSON reader
    (folder / "truth.json").write_bytes(b"\x00 not json \x00")
    opened = []
    real_open, real_path_open = builtins.open, Path.open

    def spy_open(file, *a, **k):
        opened.append(str(file))
        return real_open(file, *a, **k)

    def spy_path_open(self, *a, **k):
        opened.append(str(self))
        return real_path_open(self, *a, **k)

    real_read_text = Path.read_text

    def spy_read_text(self, *a, **k):
        opened.append(str(self))
        return real_read_text(self, *a, **k)

    monkeypatch.setattr(builtins, "open", spy_open)
    monkeypatch.setattr(Path, "open", spy_path_open)
    monkeypatch.setattr(Path, "read_text", spy_read_text)
    m = read_folder(folder)
    assert m.orbit is not None
    assert opened, "spy saw nothing: the test would be vacuous"
    assert not [f for f in opened if f.endswith("truth.json")]


def test_read_truth(folder):
    truth = read_truth(folder)
    assert truth["effect"] == "none" and truth["misalignment_m"] == [-1.5e-4, 7e-5]
    assert truth_effects(truth) == {}
    assert truth_effects({"effect": "viscosity_change", "parameters": {"factor": 1.2}}) == {
        "viscosity_change": {"factor": 1.2}}
    several = {"effect": ["angular_misalignment", "third_harmonic_excitation"],
               "parameters": {"angular_misalignment": {"tilt_x_rad": 1e-3},
                              "third_harmonic_excitation": {"backward_amplitude_N": 2.0}}}
    assert set(truth_effects(several)) == {"angular_misalignment", "third_harmonic_excitation"}
    (folder / "truth.json").unlink()
    with pytest.raises(DataFolderError, match="truth.json"):
        read_truth(folder)


def test_writer_removes_stale_files(folder):
    m = read_folder(folder)
    write_folder(folder, m.rig, equilibrium=m.equilibrium)
    m2 = read_folder(folder)
    assert m2.coefficients is None and m2.orbit is None and not (folder / "truth.json").exists()


def test_not_a_folder(tmp_path):
    with pytest.raises(DataFolderError, match="not a folder"):
        read_folder(tmp_path / "nope")


# --- plausibility against the rig, on corrupted copies of the shipped folder ---------------------------------
SHIPPED = Path(__file__).resolve().parents[1] / "models" / "rig_paper_synthetic"


@pytest.fixture
def shipped_copy(tmp_path):
    import shutil

    return Path(shutil.copytree(SHIPPED, tmp_path / "copy"))


def _edit_cell(folder, name, data_row, column, edit):
    """Replace one cell (data_row counts from 1 below the header) by edit(old text)."""
    def change(L):
        header = L[0].split(",")
        cells = L[data_row].split(",")
        cells[header.index(column)] = edit(cells[header.index(column)])
        L[data_row] = ",".join(cells)
        return L
    _rewrite(folder, name, change)


def test_shipped_folder_is_plausible():
    m = read_folder(SHIPPED)
    assert m.warnings == [] and m.notes == []


def test_last_line_cut_inside_a_number_is_refused(shipped_copy):
    # the case: 6.630633723762616e-07 m cut to 6.63 m in the last line
    n = len((shipped_copy / "equilibrium.csv").read_text().splitlines()) - 1
    _edit_cell(shipped_copy, "equilibrium.csv", n, "y_m", lambda old: old[:4])
    _expect(shipped_copy, "equilibrium.csv", f"row {n} ", "column 'y_m'", "clearance diameter")


def test_position_in_micrometres_is_refused(shipped_copy):
    _edit_cell(shipped_copy, "equilibrium.csv", 2, "x_m", lambda old: repr(float(old) * 1e6))
    _expect(shipped_copy, "equilibrium.csv", "row 2 ", "column 'x_m'", "2 x 0.00017 m")


def test_orbit_sample_far_outside_the_clearance_circle_is_refused(shipped_copy):
    _edit_cell(shipped_copy, "orbit.csv", 100, "y_m", lambda old: repr(float(old) + 4e-4))
    _expect(shipped_copy, "orbit.csv", "row 100 ", "column 'y_m'", "clearance diameter")


def test_a_position_within_the_clearance_diameter_is_accepted(shipped_copy):
    # 1.5 clearances from the reference position: unusual, but possible inside the bearing
    _edit_cell(shipped_copy, "equilibrium.csv", 1, "x_m", lambda old: repr(1.5 * 170e-6))
    m = read_folder(shipped_copy)
    assert m.equilibrium["x_m"][0] == 1.5 * 170e-6


def test_negative_direct_damping_is_refused(shipped_copy):
    _edit_cell(shipped_copy, "coefficients.csv", 5, "D_Ns_per_m", lambda old: "-" + old)
    _expect(shipped_copy, "coefficients.csv", "row 5 ", "column 'D_Ns_per_m'", "> 0")


def test_negative_direct_stiffness_is_a_warning(shipped_copy):
    _edit_cell(shipped_copy, "coefficients.csv", 7, "K_N_per_m", lambda old: "-" + old)
    m = read_folder(shipped_copy)
    assert len(m.warnings) == 1 and "row 7 " in m.warnings[0] and "'K_N_per_m'" in m.warnings[0]
    assert m.notes == ["warning: " + m.warnings[0]]


def test_reference_row_off_zero_is_a_warning(shipped_copy):
    n = len((shipped_copy / "equilibrium.csv").read_text().splitlines()) - 1  # the 100 rev/s row
    _edit_cell(shipped_copy, "equilibrium.csv", n, "x_m", lambda old: "2e-5")
    m = read_folder(shipped_copy)
    assert len(m.warnings) == 1 and f"row {n} " in m.warnings[0] and "reference speed" in m.warnings[0]


def test_duplicated_coefficient_speed_is_refused(shipped_copy):
    _edit_cell(shipped_copy, "coefficients.csv", 4, "speed_rps", lambda old: "5.0")  # row 3 is 5 rev/s
    _expect(shipped_copy, "coefficients.csv", "row 4 ", "column 'speed_rps'", "increase strictly")
