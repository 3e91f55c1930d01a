"""The effect registry (rotorbearing.effects): the vocabulary's entries, and adding an effect by one entry.

The toy effect ``clearance_change`` (docs/adding_an_effect.md) is registered by the tests that need it
and removed afterwards; it is checked against a second way of getting the same physics: the rig with
its clearance changed directly.
"""
import cmath
import math

import numpy as np
import pytest

from rotorbearing import effects as registry
from rotorbearing.diagnosis.effects import NONLINEAR, DiagnosisModel, contract_parameters
from rotorbearing.diagnosis.fit import lin_names, nl_spec
from rotorbearing.rig import TABLE_1
from rotorbearing.virtual_rig import EFFECTS, TruthModel, VirtualRigError, _parser, generate, normalize_effects

SPEEDS = (5.0, 20.0)
MESH = (16, 3)


def _change_clearance(params, z_m, options):
    options["clearance"] = options["clearance"] + params["delta_clearance_m"]


CLEARANCE_CHANGE = registry.Effect(
    name="clearance_change",
    parameters=(registry.Parameter("delta_clearance_m", "m", 0.0, model_name="delta_clearance", fd_step=1e-7,
                                   search_bounds=(-50e-6, 50e-6), description="true minus nominal radial clearance"),),
    observables=("equilibrium", "coefficients", "orbit_1x"),
    description="both bearings' radial clearance is the nominal one plus delta_clearance_m",
    bearing_options=_change_clearance,
    starts=({"delta_clearance": -10e-6}, {"delta_clearance": 10e-6}),
)


# ---------------------------------------------------------------------------------------------
# the vocabulary
# ---------------------------------------------------------------------------------------------
def test_vocabulary_is_the_data_contract():
    # docs/rig-data-format.md: the four effects and their parameters, in the contract's names
    assert registry.names()[:4] == ("angular_misalignment", "third_harmonic_excitation", "viscosity_change",
                                    "groove_pressure")
    assert EFFECTS["viscosity_change"] == {"factor": 1.0}
    assert set(EFFECTS["third_harmonic_excitation"]) == {"forward_amplitude_N", "forward_phase_rad",
                                                         "backward_amplitude_N", "backward_phase_rad"}
    for effect in registry.REGISTRY.values():
        assert effect.observables and set(effect.observables) <= set(registry.OBSERVABLES)
        for p in effect.parameters:  # the neutral value is a valid value
            assert p.check(effect.name, p.neutral) == p.neutral


def test_bounds_name_the_value_and_the_limit():
    with pytest.raises(registry.EffectError, match=r"factor must be > 0, got 0"):
        registry.check_parameters("viscosity_change", {"factor": 0.0})
    with pytest.raises(registry.EffectError, match=r"pressure_Pa must be >= 0, got -1"):
        registry.check_parameters("groove_pressure", {"pressure_Pa": -1.0})
    with pytest.raises(registry.EffectError, match="must be finite"):
        registry.check_parameters("angular_misalignment", {"tilt_x_rad": math.nan})
    with pytest.raises(registry.EffectError, match="valid: none"):
        registry.get("wear")
    with pytest.raises(registry.EffectError, match="cannot be removed"):
        registry.unregister("groove_pressure")


def test_groove_pressure_on_the_edge_facing_the_disk():
    base = TABLE_1.bearing_kwargs()
    p = {"groove_pressure": {"pressure_Pa": 4e4}}
    left, right = (registry.bearing_options(p, base, z) for z in (-0.1, 0.1))
    assert (left["p_end_2"], left.get("p_end_1", 0.0)) == (4e4, 0.0)
    assert (right["p_end_1"], right.get("p_end_2", 0.0)) == (4e4, 0.0)
    assert left["z_offset"] == -0.1 and base.get("z_offset") is None  # the rig's options are not changed


def test_third_harmonic_force_closed_form():
    params = registry.check_parameters("third_harmonic_excitation",
                                       {"forward_amplitude_N": 2.0, "forward_phase_rad": 0.3,
                                        "backward_amplitude_N": 5.0, "backward_phase_rad": -1.1})
    omega = 2 * math.pi * 21
    for t in (0.0, 0.0123, 0.4):
        expected = 2.0 * cmath.exp(1j * (3 * omega * t + 0.3)) + 5.0 * cmath.exp(-1j * (3 * omega * t - 1.1))
        assert abs(registry.external_force({"third_harmonic_excitation": params}, t, omega) - expected) < 1e-12
    # the diagnosis's linear amplitudes ff = Ff e^{i phi_f}, fb = Fb e^{-i phi_b} convert back
    ff, fb = 2.0 * cmath.exp(0.3j), 5.0 * cmath.exp(1.1j)
    lin = {"ff_re": ff.real, "ff_im": ff.imag, "fb_re": fb.real, "fb_im": fb.imag}
    back = contract_parameters("third_harmonic_excitation", {}, lin)
    assert back == pytest.approx(params, abs=1e-12)
    # and the registry's inverse gives those amplitudes
    assert registry.get("third_harmonic_excitation").to_linear(params) == pytest.approx(lin, abs=1e-12)


def test_model_and_contract_parameters_round_trip():
    for effect in registry.REGISTRY.values():
        if effect.nonlinear:
            theta = {p.model_name: p.neutral + (p.fd_step or 0.0) for p in effect.nonlinear}
            assert effect.to_model(effect.from_model(theta)) == theta


def test_mirror_shortcut_equals_both_bearings():
    # no tilt, bearings at +-z: the pair's force is twice one bearing's (mirror symmetry in z), with
    # a groove pressure on opposite edges and a viscosity change included
    model = TruthModel(TABLE_1, {"groove_pressure": {"pressure_Pa": 3e4}, "viscosity_change": {"factor": 1.2}},
                       mesh=MESH)
    omega = 2 * math.pi * 10
    assert model.system(omega).force_sources == (0, 0)
    r = np.array([-0.1e-3, -0.02e-3])
    F, K, D = model.fluid(r, np.zeros(2), omega)
    both = [b.evaluate(r, np.zeros(2), omega, model.a) for b in model.bearings]
    np.testing.assert_allclose(F, sum(x.force for x in both), rtol=1e-9)
    K2, D2 = sum(x.stiffness for x in both), sum(x.damping for x in both)
    np.testing.assert_allclose(K, K2, rtol=1e-9, atol=1e-9 * np.abs(K2).max())
    np.testing.assert_allclose(D, D2, rtol=1e-9, atol=1e-9 * np.abs(D2).max())
    assert model.bearings[0].p_end[1] == 3e4 and model.bearings[1].p_end[0] == 3e4
    tilted = TruthModel(TABLE_1, {"angular_misalignment": {"tilt_x_rad": 1e-3}}, mesh=MESH)
    assert tilted.system(omega).force_sources == (0, 1)


# ---------------------------------------------------------------------------------------------
# adding an effect: one entry (docs/adding_an_effect.md)
# ---------------------------------------------------------------------------------------------
@pytest.fixture
def clearance_change():
    with registry.registered(CLEARANCE_CHANGE) as effect:
        yield effect
    assert "clearance_change" not in registry.REGISTRY


def test_toy_effect_in_the_virtual_rig(clearance_change, tmp_path):
    delta = 15e-6
    rep = generate(tmp_path / "toy", effect="clearance_change", params={"delta_clearance_m": delta}, speeds=SPEEDS,
                   mesh=MESH, orbit=False)
    wider = TABLE_1.replace(radial_clearance_m=TABLE_1.radial_clearance_m + delta)
    ref = generate(tmp_path / "wider", rig=wider, speeds=SPEEDS, mesh=MESH, orbit=False)
    base = generate(tmp_path / "base", speeds=SPEEDS, mesh=MESH, orbit=False)
    np.testing.assert_allclose(rep.equilibrium_abs, ref.equilibrium_abs, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(rep.coefficients, ref.coefficients, rtol=1e-12)
    # it does act: a wider gap is a softer bearing
    assert np.all(rep.coefficients[:, 0] < base.coefficients[:, 0])
    assert rep.truth == {"effect": "clearance_change", "parameters": {"delta_clearance_m": delta},
                         "misalignment_m": list(rep.truth["misalignment_m"])}
    # the command line knows it
    ns = _parser().parse_args(["--out", "x", "--effect", "clearance_change", "--param", "delta_clearance_m=1e-6"])
    assert ns.effects == [("clearance_change", {"delta_clearance_m": 1e-6})]


def test_toy_effect_in_the_diagnosis_model(clearance_change):
    delta = -10e-6
    a = {"a_x": -0.15e-3, "a_y": 0.07e-3}
    state = DiagnosisModel(TABLE_1, MESH).solve({**a, "delta_clearance": delta}, SPEEDS)
    narrower = TABLE_1.replace(radial_clearance_m=TABLE_1.radial_clearance_m + delta)
    ref = DiagnosisModel(narrower, MESH).solve(a, SPEEDS)
    for s in SPEEDS:
        np.testing.assert_allclose(state.r[s], ref.r[s], rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(state.K[s], ref.K[s], rtol=1e-12)
    assert ("delta_clearance", 0.0, 1e-7, -50e-6, 50e-6) in nl_spec(["clearance_change"])
    assert "clearance_change" in NONLINEAR
    assert lin_names(["clearance_change"], has_orbit=True) == ["u_re", "u_im"]
    assert contract_parameters("clearance_change", {"delta_clearance": delta}, {}) == {"delta_clearance_m": delta}


def test_toy_effect_removed():
    assert "clearance_change" not in EFFECTS
    with pytest.raises(VirtualRigError, match="unknown effect 'clearance_change'"):
        normalize_effects("clearance_change")
    with registry.registered(CLEARANCE_CHANGE):
        assert normalize_effects("clearance_change") == {"clearance_change": {"delta_clearance_m": 0.0}}
        with pytest.raises(registry.EffectError, match="already registered"):
            registry.register(CLEARANCE_CHANGE)
    assert "clearance_change" not in EFFECTS
