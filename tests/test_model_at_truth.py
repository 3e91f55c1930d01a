"""The diagnosis's model at the truth reproduces the data generator on the data's own mesh (branch modelform).

The virtual rig (``virtual_rig.TruthModel``: its own effect vocabulary, continuation from high to low speed) and the
diagnosis's model (``diagnosis.effects.DiagnosisModel`` with the effects' model parameters from
``Effect.to_model``, its own Newton) are two codes for the same equations. On the same mesh, at the truth, every
equilibrium and coefficient of a noise-free folder must agree to the solvers' tolerances; a tilt about the wrong
axis or a groove pressure or viscosity factor off by 5 % would not (both checked by mutation; the tilt's sign is not
seen: the bearings sit symmetric about the disk). ``examples/model_form_at_truth.py``
rests on this to split data - prediction into noise and mesh (docs/diagnosis.md, "2026-12-25 (branch modelform)").
"""
import numpy as np
import pytest

from rotorbearing import effects as registry
from rotorbearing.datafolder import read_folder, read_truth, truth_effects
from rotorbearing.diagnosis.fit import Problem
from rotorbearing.diagnosis.gap import build_observations
from rotorbearing.rig import TABLE_1
from rotorbearing.virtual_rig import generate

MESH = (16, 3)
SPEEDS = (5.0, 20.0, 100.0)


@pytest.mark.parametrize("effects", [
    {"groove_pressure": {"pressure_Pa": 5e4}, "angular_misalignment": {"tilt_x_rad": 1.2e-3, "tilt_y_rad": -0.9e-3}},
    {"viscosity_change": {"factor": 0.8}, "angular_misalignment": {"tilt_x_rad": -0.6e-3, "tilt_y_rad": 1.5e-3}},
])
def test_diagnosis_model_reproduces_a_noise_free_folder_at_the_truth(tmp_path, effects):
    generate(tmp_path / "twin", effect=effects, misalignment_m=(-0.15e-3, 0.07e-3), rig=TABLE_1, mesh=MESH,
             speeds=SPEEDS, noise_position_m=0.0, noise_coefficient_rel=0.0, orbit=False)
    folder = read_folder(tmp_path / "twin")
    truth = read_truth(tmp_path / "twin")
    theta = {"a_x": truth["misalignment_m"][0], "a_y": truth["misalignment_m"][1]}
    for name, params in truth_effects(truth).items():
        theta.update(registry.get(name).to_model(params))
    obs = build_observations(folder)
    problem = Problem(obs, folder.rig, mesh=MESH, fine_mesh=None, linearization="tangent", check_mesh=None)
    pred = problem.evaluate(theta, tuple(effects)).pred
    eq = np.array([k == "eq" for k in obs.kind])
    co = ~eq
    # positions to 1 nm (Newton's tolerance is 0.1 nm, the CSV keeps 7 digits of a metre)
    assert np.max(np.abs(pred[eq] - obs.values[eq])) < 1e-9
    # coefficients to 1e-5 of the largest coefficient at each speed's scale (the CSV's rounding)
    scale = np.array([max(abs(v) for j, v in enumerate(obs.values) if obs.speed[j] == obs.speed[i] and
                          obs.observable[j] in (("K", "k") if obs.observable[i] in "Kk" else ("D", "d")))
                      for i in range(obs.n)])
    assert np.max(np.abs(pred[co] - obs.values[co]) / scale[co]) < 1e-5
    # and the effects matter at this size: the baseline's prediction is far from the data
    base = problem.evaluate({"a_x": theta["a_x"], "a_y": theta["a_y"]}, ()).pred
    assert np.max(np.abs(base[co] - obs.values[co]) / scale[co]) > 1e-2
