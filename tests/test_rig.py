"""rig.json reader/writer: the data contract's rules."""
import json

import numpy as np
import pytest

from rotorbearing import TABLE_1, load_rig, save_rig
from rotorbearing.rig import REQUIRED_KEYS, RigDataError


def test_table_1_round_trip(tmp_path):
    save_rig(TABLE_1, tmp_path)
    assert load_rig(tmp_path) == TABLE_1


def test_table_1_laval_stiffness_is_the_dry_frequency():
    """295 kN/m = 5 kg * (2 pi 38.6 Hz)^2 within the paper's rounding (0.2 %)."""
    m, c = TABLE_1.rotor_mass_kg, TABLE_1.shaft_stiffness_N_per_m
    assert np.sqrt(c / m) / (2 * np.pi) == pytest.approx(TABLE_1.first_bending_frequency_dry_Hz, rel=2e-3)


@pytest.mark.parametrize("key", REQUIRED_KEYS)
def test_missing_key_is_named(tmp_path, key):
    data = TABLE_1.to_dict()
    del data[key]
    (tmp_path / "rig.json").write_text(json.dumps(data))
    with pytest.raises(RigDataError, match=key):
        load_rig(tmp_path)


@pytest.mark.parametrize("key", ["viscosity_Pa_s", "radial_clearance_m", "rotor_mass_kg"])
@pytest.mark.parametrize("value", [0, -1.0, "NaN", "Infinity", "abc"])
def test_bad_values_are_named(tmp_path, key, value):
    text = json.dumps(TABLE_1.to_dict() | {key: 12345.678}).replace("12345.678", str(value) if value != "abc" else '"abc"')
    (tmp_path / "rig.json").write_text(text)
    with pytest.raises(RigDataError, match=key):
        load_rig(tmp_path)


def test_extra_keys_are_ignored(tmp_path):
    (tmp_path / "rig.json").write_text(json.dumps(TABLE_1.to_dict() | {"operator": "me"}))
    assert load_rig(tmp_path) == TABLE_1


def test_missing_file_and_bad_json(tmp_path):
    with pytest.raises(RigDataError, match="not found"):
        load_rig(tmp_path)
    (tmp_path / "rig.json").write_text("{oops")
    with pytest.raises(RigDataError, match="not valid JSON"):
        load_rig(tmp_path)
