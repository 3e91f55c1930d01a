"""Tests of the virtual rig (synthetic measurement folders from the truth model).

Fast settings: a modest mesh, few speeds, one or two short orbits. The checks are against
independent facts: an equilibrium solved here with scipy on JournalBearing directly, exact
scaling laws of the Reynolds equation (viscosity), the sign of the harmonic an excitation
adds, and the mesh study's claim against a much finer mesh.
"""
import json

import numpy as np
import pytest
from scipy.optimize import fsolve

from rotorbearing.bearing import JournalBearing
from rotorbearing.datafolder import read_folder, read_truth
from rotorbearing.rig import TABLE_1
from rotorbearing.virtual_rig import (
    EFFECTS,
    TRUTH_MESH,
    TruthModel,
    VirtualRigError,
    generate,
    main_virtual_rig,
    mesh_study,
    normalize_effects,
)

MESH = (16, 3)  # the paper's mesh: fast; the fine-mesh claim is test_mesh_study_claim
# orbit tests run on the paper's 16 x 3 mesh: thousands of force evaluations, ~0.5 ms each
ORBIT_MESH = (16, 3)
SPEEDS = (5.0, 20.0, 100.0)
A = (-0.15e-3, 0.07e-3)
RIG_U = TABLE_1.replace(unbalance_kg_m=5e-4)  # an orbit of ~20-30 um, well above the noise
FAST = dict(mesh=MESH, orbit_mesh=ORBIT_MESH, speeds=SPEEDS)


def _quiet(tmp_path, name, effect="none", params=None, orbit=False, **kw):
    """Noise-free folder (so that effects are compared exactly)."""
    return generate(tmp_path / name, effect=effect, params=params, rig=RIG_U, noise_position_m=0.0,
                    noise_coefficient_rel=0.0, orbit=orbit, **{**FAST, **kw})


def _orbit_harmonic(folder, k):
    t, z = folder.orbit["t_s"], folder.orbit["x_m"] + 1j * folder.orbit["y_m"]
    w = 2 * np.pi * folder.rig.orbit_speed_rps
    return np.mean(z * np.exp(-1j * k * w * t))


@pytest.fixture(scope="module")
def none_folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("vr") / "none"
    rep = generate(out, rig=RIG_U, seed=3, orbit_revolutions=2, samples_per_revolution=32,
                   transient_revolutions=2, **FAST)
    return rep, read_folder(out)


def test_none_folder_contract(none_folder):
    rep, f = none_folder
    assert f.skipped == []
    assert f.rig.noise_position_m == 1e-6 and f.rig.noise_coefficient_rel == 0.03
    assert "SYNTHETIC" in f.rig.description and "virtual_rig" in f.rig.description
    for name in EFFECTS:  # blind: the description does not give the effect away
        if name != "none":
            assert name not in f.rig.description
    assert read_truth(f.path) == {"effect": "none", "parameters": {}, "misalignment_m": list(A)}
    np.testing.assert_array_equal(f.equilibrium["speed_rps"], SPEEDS)
    # orbit: whole revolutions (the reader checks), t = 0 first sample, 2 x 32 samples
    assert f.orbit.size == 64 and f.orbit["t_s"][0] == 0.0 and f.orbit_revolutions == 2


def test_none_reference_equilibrium_is_zero(none_folder):
    rep, f = none_folder
    ref = f.equilibrium[f.equilibrium["speed_rps"] == TABLE_1.reference_speed_rps]
    assert abs(ref["x_m"][0]) < 5e-6 and abs(ref["y_m"][0]) < 5e-6  # zero + 1 um noise
    np.testing.assert_allclose(rep.equilibrium_abs[-1] - rep.reference_position, 0, atol=1e-15)
    # the rotor moves towards the bearing centre a with increasing speed (Fig. 6)
    ecc = np.linalg.norm(rep.equilibrium_abs - np.array(A), axis=1)
    assert np.all(np.diff(ecc) < 0)


def test_none_coefficients_match_journal_bearing(none_folder):
    """Equilibrium solved here independently (fsolve on c r = 2 F(r)), coefficients of one bearing."""
    rep, f = none_folder
    b = JournalBearing.from_rig(RIG_U, n_circumferential=MESH[0], n_axial=MESH[1])
    c = RIG_U.shaft_stiffness_N_per_m
    for i, s in enumerate(SPEEDS):
        w = 2 * np.pi * s
        r = fsolve(lambda r: (c * r - 2 * b.force(r, [0, 0], w, A)) / c, np.array(A) * 0.8, xtol=1e-13)
        np.testing.assert_allclose(rep.equilibrium_abs[i], r, atol=2e-10)
        res = b.evaluate(r, [0, 0], w, A)
        K, D = res.stiffness, res.damping
        expect = [(K[0, 0] + K[1, 1]) / 2, (K[0, 1] + K[1, 0]) / 2, (D[0, 0] + D[1, 1]) / 2, (D[0, 1] + D[1, 0]) / 2]
        np.testing.assert_allclose(rep.coefficients[i], expect, rtol=1e-5, atol=1e-6 * abs(expect[0]))
        # written values = truth + noise of the stated size (3 % of K resp. D; < 5 sigma)
        row = f.coefficients[i]
        for col, val, scale in zip(("K_N_per_m", "k_N_per_m", "D_Ns_per_m", "d_Ns_per_m"), expect,
                                   (expect[0], expect[0], expect[2], expect[2])):
            assert abs(row[col] - val) < 5 * 0.03 * scale


def test_none_orbit_steady_and_relative(none_folder):
    rep, f = none_folder
    assert rep.orbit_periodicity_m < 1e-7  # transient run out (<< 1 um noise)
    # noise-free orbit = what was written minus noise of 1 um
    resid = np.column_stack([f.orbit["x_m"], f.orbit["y_m"]]) - rep.orbit_rel
    assert 0.5e-6 < resid.std() < 1.5e-6
    # unbalance response: an ellipse, forward 1X dominating (the unbalance whirls forward)
    assert abs(_orbit_harmonic(f, 1)) > 3 * abs(_orbit_harmonic(f, -1)) > 0
    # key-phasor: the unbalance force leads the response by less than 180 deg, in the rotation sense
    lag = -np.angle(_orbit_harmonic(f, 1))
    assert 0 < lag < np.pi


def test_mesh_study_claim():
    """16 x 3 misses the low-speed coefficients by more than the 3 % noise; the truth mesh does not."""
    rows = {r["mesh"]: r for r in mesh_study(3.0, meshes=((16, 3), TRUTH_MESH), reference_mesh=(256, 24),
                                             equilibrium_mesh=(32, 6))}
    assert rows[(16, 3)]["max_err_rel"] > 0.03
    assert rows[TRUTH_MESH]["max_err_rel"] < 0.005


def test_viscosity_scaling_exact(tmp_path):
    """Static Reynolds: F depends on eta * Omega, D on eta; so eq(f eta, W) = eq(eta, f W),
    K(f eta, W) = K(eta, f W), D(f eta, W) = f D(eta, f W)."""
    f = 2.0
    low = _quiet(tmp_path, "visc", "viscosity_change", {"factor": f}, speeds=(5.0, 10.0, 100.0))
    base = _quiet(tmp_path, "base", speeds=(10.0, 20.0, 100.0))
    np.testing.assert_allclose(low.equilibrium_abs[:2], base.equilibrium_abs[:2], atol=1e-11)
    np.testing.assert_allclose(low.coefficients[:2, :2], base.coefficients[:2, :2], rtol=1e-6)
    np.testing.assert_allclose(low.coefficients[:2, 2:], f * base.coefficients[:2, 2:], rtol=1e-6)
    # and at fixed eccentricity every coefficient scales with the factor
    r = np.array([-100e-6, 60e-6])
    F1, K1, D1 = TruthModel(RIG_U, {}, A, MESH).fluid(r, [0, 0], 2 * np.pi * 20)
    F2, K2, D2 = TruthModel(RIG_U, {"viscosity_change": {"factor": 1.3}}, A, MESH).fluid(r, [0, 0], 2 * np.pi * 20)
    np.testing.assert_allclose([F2, K2, D2][0], 1.3 * F1, rtol=1e-9)
    np.testing.assert_allclose(K2, 1.3 * K1, rtol=1e-9, atol=1e-9 * abs(K1).max())
    np.testing.assert_allclose(D2, 1.3 * D1, rtol=1e-9, atol=1e-9 * abs(D1).max())


def test_groove_pressure_raises_load_capacity(tmp_path):
    base = _quiet(tmp_path, "base")
    gp = _quiet(tmp_path, "gp", "groove_pressure", {"pressure_Pa": 2.0e5})
    # at a fixed eccentricity the film carries more
    r = np.array([-60e-6, 90e-6])
    w = 2 * np.pi * 5
    F0 = TruthModel(RIG_U, {}, A, MESH).fluid(r, [0, 0], w)[0]
    F1 = TruthModel(RIG_U, {"groove_pressure": {"pressure_Pa": 2.0e5}}, A, MESH).fluid(r, [0, 0], w)[0]
    assert np.linalg.norm(F1) > 1.05 * np.linalg.norm(F0)
    # at several eccentricities and speeds
    for rr, s in (([-120e-6, 40e-6], 3), ([-140e-6, 80e-6], 20), ([-100e-6, 60e-6], 50)):
        w = 2 * np.pi * s
        F0 = TruthModel(RIG_U, {}, A, MESH).fluid(np.array(rr), [0, 0], w)[0]
        F1 = TruthModel(RIG_U, {"groove_pressure": {"pressure_Pa": 5e4}}, A, MESH).fluid(np.array(rr), [0, 0], w)[0]
        assert np.linalg.norm(F1) > np.linalg.norm(F0)
    # and the data show it: the equilibrium curve moves by much more than the 1 um noise
    rel0 = base.equilibrium_abs - base.reference_position
    rel1 = gp.equilibrium_abs - gp.reference_position
    assert np.abs(rel1 - rel0).max() > 10e-6
    # both bearings see it on their groove side: without tilt they stay mirror images
    m = TruthModel(RIG_U, {"groove_pressure": {"pressure_Pa": 2.0e5}}, A, MESH)
    assert m.bearings[0].p_end == (0.0, 2.0e5) and m.bearings[1].p_end == (2.0e5, 0.0)
    f_each = [b.force(r, [0, 0], w, A) for b in m.bearings]
    np.testing.assert_allclose(f_each[0], f_each[1], rtol=1e-8)


def test_tilt_changes_coupling_damping(tmp_path):
    base = _quiet(tmp_path, "base")
    tilt = _quiet(tmp_path, "tilt", "angular_misalignment", {"tilt_y_rad": 2e-3})
    m = TruthModel(RIG_U, {"angular_misalignment": {"tilt_y_rad": 2e-3}}, A, MESH)
    assert [b.z_offset for b in m.bearings] == list(TABLE_1.bearing_axial_positions_m)
    dd = tilt.coefficients[:, 3] - base.coefficients[:, 3]
    sigma = 0.03 * base.coefficients[:, 2]
    assert np.all(np.abs(dd) > sigma) and np.linalg.norm(dd / sigma) > 4  # visible against the 3 % noise
    # e(z) = e + tilt z: both bearings differ, the sum is what the folder holds
    r = base.equilibrium_abs[1]
    f0, f1 = (b.force(r, [0, 0], 2 * np.pi * 20, A) for b in m.bearings)
    assert np.linalg.norm(f0 - f1) > 0.05 * np.linalg.norm(f0)


def test_backward_third_harmonic_in_orbit(tmp_path, none_folder):
    _, base = none_folder
    kw = dict(orbit=True, orbit_revolutions=1, samples_per_revolution=32, transient_revolutions=2)
    _quiet(tmp_path, "b3", "third_harmonic_excitation", {"backward_amplitude_N": 5.0}, **kw)
    f = read_folder(tmp_path / "b3")
    back, fwd = abs(_orbit_harmonic(f, -3)), abs(_orbit_harmonic(f, 3))
    assert back > 1e-6  # > noise 1 um, which averages down to ~0.2 um in a harmonic
    # the bearing is anisotropic, so the 3X response is elliptical, but backward-dominated;
    # a forward excitation of the same size gives the mirror picture
    assert back > 1.3 * fwd
    _quiet(tmp_path, "f3", "third_harmonic_excitation", {"forward_amplitude_N": 5.0}, **kw)
    g = read_folder(tmp_path / "f3")
    assert abs(_orbit_harmonic(g, 3)) > 1.3 * abs(_orbit_harmonic(g, -3))
    assert back > 5 * abs(_orbit_harmonic(base, -3))


def test_several_effects_and_truth(tmp_path):
    eff = {"angular_misalignment": {"tilt_x_rad": 1e-3}, "third_harmonic_excitation": {"backward_amplitude_N": 2.0}}
    _quiet(tmp_path, "two", eff, speeds=(20.0, 100.0))
    truth = json.loads((tmp_path / "two" / "truth.json").read_text())
    assert truth["effect"] == ["angular_misalignment", "third_harmonic_excitation"]
    assert truth["parameters"]["angular_misalignment"] == {"tilt_x_rad": 1e-3, "tilt_y_rad": 0.0}
    assert truth["parameters"]["third_harmonic_excitation"]["backward_amplitude_N"] == 2.0
    assert truth["misalignment_m"] == list(A)


def test_effect_validation():
    with pytest.raises(VirtualRigError, match="valid: .*angular_misalignment"):
        normalize_effects("wear")
    with pytest.raises(VirtualRigError, match="tilt_x_rad"):
        normalize_effects("angular_misalignment", {"tilt": 1e-3})
    with pytest.raises(VirtualRigError, match="factor must be > 0"):
        normalize_effects("viscosity_change", {"factor": -1})
    assert normalize_effects(["viscosity_change", "groove_pressure"], {"groove_pressure": {"pressure_Pa": 1.0}}) == {
        "viscosity_change": {"factor": 1.0}, "groove_pressure": {"pressure_Pa": 1.0}}
    assert normalize_effects("none") == {}


def test_cli(tmp_path, capsys):
    out = tmp_path / "cli"
    assert main_virtual_rig(["--out", str(out), "--effect", "angular_misalignment", "--param", "tilt_y_rad=1e-3",
                             "--effect", "third_harmonic_excitation", "--param", "backward_amplitude_N=3",
                             "--param", "backward_phase_rad=0.5", "--seed", "7", "--mesh", "16x3",
                             "--speeds", "20,100", "--no-orbit"]) == 0
    truth = read_truth(out)
    assert truth["parameters"]["angular_misalignment"]["tilt_y_rad"] == 1e-3
    assert truth["parameters"]["third_harmonic_excitation"]["backward_phase_rad"] == 0.5
    assert read_folder(out).skipped == ["orbit.csv"]
    for argv, fragment in (
        (["--effect", "wear"], "valid: none"),
        (["--effect", "viscosity_change", "--param", "viscosity=2"], "valid: ['factor']"),
        (["--param", "factor=2"], "before its parameters"),
        (["--effect", "viscosity_change", "--param", "factor=abc"], "not a number"),
    ):
        with pytest.raises(SystemExit):
            main_virtual_rig(["--out", str(tmp_path / "x")] + argv)
        assert fragment in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------
# the elastic rotor as the truth model (models.build_model with rotor="elastic")
# ---------------------------------------------------------------------------------------------
def test_elastic_truth_with_mirror_bearings_is_laval_with_its_disk_stiffness(tmp_path):
    """Limit law: with mirror-image bearings (no tilt; here a viscosity change) the two journal forces are
    equal, so they load the elastic rotor's symmetric modes only and the disk does not tilt: the journals
    sit at the disk centre, and the static equilibrium (eq. 19 at rest) is the Laval one (eq. 15) with
    c = the elastic rotor's static stiffness at the disk. Checked through ``generate`` on both rotors
    (positions, coefficients) and on the journal positions of the elastic equilibria."""
    effect = {"viscosity_change": {"factor": 1.2}}
    elastic = generate(tmp_path / "elastic", effect=effect, rig=RIG_U, noise_position_m=0.0, noise_coefficient_rel=0.0,
                       orbit=False, mesh=MESH, speeds=(10.0, 50.0), rotor="elastic")
    model = TruthModel(RIG_U, effect, A, MESH, rotor="elastic")
    k_disk = model.rotor.static_stiffness_at_disk_N_per_m
    assert 0.5 * RIG_U.shaft_stiffness_N_per_m < k_disk < RIG_U.shaft_stiffness_N_per_m  # not the Laval c itself
    laval = generate(tmp_path / "laval", effect=effect, rig=RIG_U.replace(shaft_stiffness_N_per_m=k_disk),
                     noise_position_m=0.0, noise_coefficient_rel=0.0, orbit=False, mesh=MESH, speeds=(10.0, 50.0))
    c = RIG_U.radial_clearance_m
    np.testing.assert_allclose(elastic.equilibrium_abs, laval.equilibrium_abs, rtol=0, atol=1e-9 * c)
    scale = np.abs(laval.coefficients).max(axis=0)  # per coefficient K, k, D, d
    np.testing.assert_allclose(elastic.coefficients / scale, laval.coefficients / scale, rtol=0, atol=1e-9)
    eq = model.equilibrium(10.0)
    assert eq.q.shape == (12,)
    for r in eq.journal_positions:
        np.testing.assert_allclose(r, eq.disk_position, rtol=0, atol=1e-9 * c)
    assert "elastic rotor" in read_folder(tmp_path / "elastic").rig.description


def test_elastic_truth_orbit_matches_linear_response_at_small_unbalance(tmp_path):
    """Second method: at a small unbalance (orbit ~0.5 um, 0.3 % of the clearance) the nonlinear time-domain
    orbit of the elastic truth model (Radau from rest at the equilibrium) has the 1X forward and backward
    harmonics of the linearised model's algebraic steady response (eq. 20 in the frequency domain)."""
    from rotorbearing.models import harmonic_response

    rig = TABLE_1.replace(unbalance_kg_m=2e-5)
    rep = generate(tmp_path / "orbit", rig=rig, noise_position_m=0.0, noise_coefficient_rel=0.0, mesh=MESH,
                   orbit_mesh=MESH, speeds=(10.0, 50.0), orbit_revolutions=1, samples_per_revolution=32,
                   transient_revolutions=3, rotor="elastic")
    w = 2 * np.pi * rig.orbit_speed_rps
    z = rep.orbit_rel[:, 0] + 1j * rep.orbit_rel[:, 1]
    forward, backward = np.mean(z * np.exp(-1j * w * rep.orbit_t)), np.mean(z * np.exp(1j * w * rep.orbit_t))
    model = TruthModel(rig, {}, A, MESH, rotor="elastic")
    eq = model.equilibrium(rig.orbit_speed_rps)
    disk = model.rotor.disk_port @ harmonic_response(model.system(w), eq, rig.unbalance_kg_m * w**2 * np.array([1, -1j]))
    forward_lin, backward_lin = (disk[0] + 1j * disk[1]) / 2, (np.conj(disk[0]) + 1j * np.conj(disk[1])) / 2
    assert 1e-7 < abs(forward) < 2e-6
    assert abs(forward - forward_lin) <= 1e-3 * abs(forward_lin)
    assert abs(backward - backward_lin) <= 1e-3 * abs(forward_lin)


def test_cli_rotor_option():
    from rotorbearing.virtual_rig import _parser

    assert _parser().parse_args(["--out", "x"]).rotor == "laval"
    assert _parser().parse_args(["--out", "x", "--rotor", "elastic"]).rotor == "elastic"
    with pytest.raises(SystemExit):
        _parser().parse_args(["--out", "x", "--rotor", "flexible"])
    with pytest.raises(VirtualRigError, match="rotor must be 'laval' or 'elastic', got 'flexible'"):
        generate("unused", rotor="flexible")
