"""The discovered model as a value: what it predicts, its plain-data form, what it refuses.

Noise-free checks compare exact computations: a model with no effect is the standard linear
solid of docs/physics.md §1, so its prediction is the core simulator's to rounding; a sweep
model's prediction at its own points is what its fit predicted there.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from monitor.datasets.discovery import simulate_recording, simulate_sweep
from monitor.discovery import DiscoveredModel, Discovery
from monitor.discovery.sweep import SweepFit, SweepProblem
from monitor.discovery.viscoelastic import sls_from_branches
from monitor.errors import InputDataError
from monitor.physics.description import BeltDescription
from monitor.physics.simulate import SimulationState, simulate_force


@pytest.fixture(scope="module")
def friction_model() -> DiscoveredModel:
    result = Discovery().fit(simulate_recording({"coulomb_friction": 12.0}, noise_N=15.0, seed=12).record)
    assert result.effects == ("coulomb_friction",)
    return result.model


def _motion(n=600, fs=10.0, f=0.1, amplitude=1.2, offset=1.9, t0=100.0):
    t = t0 + np.arange(n) / fs
    return t, offset + amplitude * np.sin(2 * np.pi * f * (t - t0))


def test_the_base_of_a_model_is_the_standard_linear_solid_of_the_core_simulator(friction_model):
    """Without its friction the model is its standard linear solid: the force of the core's exact
    simulator (docs/physics.md §1) started relaxed at the first displacement, to rounding."""
    base = friction_model.with_values({"friction_N": 0.0})
    t, x = _motion()
    predicted = base.predict_force(t, x, 20.0).force_N
    c = base.values
    rubber = sls_from_branches(c["relaxed_MPa"], c["branch_MPa"], c["relaxation_time_s"])
    belt = (base.belt or BeltDescription()).belt(rubber)
    exact = simulate_force(belt, t, x, initial_state=SimulationState.relaxed(belt, float(x[0]))).force_N
    np.testing.assert_allclose(predicted, exact, rtol=0, atol=1e-9 * np.abs(exact).max())
    # the friction adds F_c sign(v): a step of 2 F_c at each velocity reversal
    with_friction = friction_model.predict_force(t, x, 20.0).force_N
    v = np.gradient(x, t)
    moving = np.abs(v) > 0.05 * np.abs(v).max()
    friction = friction_model.values["friction_N"]
    np.testing.assert_allclose((with_friction - predicted)[moving], friction * np.sign(v[moving]), rtol=1e-9)


def test_plain_data_round_trip_keeps_every_value_and_prediction(friction_model):
    text = json.dumps(friction_model.to_dict(), allow_nan=False)
    again = DiscoveredModel.from_dict(json.loads(text))
    assert again.to_dict() == friction_model.to_dict()
    assert again.names == friction_model.names and again.effects == ("coulomb_friction",)
    np.testing.assert_array_equal(again.covariance, friction_model.covariance)
    t, x = _motion()
    np.testing.assert_array_equal(again.predict_force(t, x, 20.0).force_N, friction_model.predict_force(t, x, 20.0).force_N)


def test_every_parameter_has_its_standard_error_and_a_symmetric_covariance(friction_model):
    cov = friction_model.covariance
    np.testing.assert_allclose(cov, cov.T, rtol=1e-12)
    assert np.all(np.linalg.eigvalsh(cov) > 0)
    for p, variance in zip(friction_model.parameters, np.diag(cov)):
        assert p.standard_error == pytest.approx(np.sqrt(variance), rel=1e-12)
    owners = {p.name: p.belongs_to for p in friction_model.parameters}
    assert owners == {"relaxed_MPa": "base", "branch_MPa": "base", "relaxation_time_s": "base",
                      "friction_N": "coulomb_friction"}
    assert friction_model.domain["runs"] == 9 and friction_model.domain["frequency_Hz"] == pytest.approx([0.04, 0.16], rel=1e-4)


def test_prediction_standard_errors_follow_the_covariance(friction_model):
    """The prediction's error is sqrt(diag(J C J')): for the relaxed modulus alone it is its
    column times its standard error."""
    t, x = _motion()
    only_q0 = DiscoveredModel.from_dict({**friction_model.to_dict(), "covariance": [
        [friction_model.covariance[0, 0] if i == j == 0 else 0.0 for j in range(4)] for i in range(4)]})
    se = only_q0.predict_force(t, x, 20.0, uncertainty=True).force_se_N
    geometry = (friction_model.belt or BeltDescription()).geometry
    column = geometry.matrix_area_mm2 * x / geometry.gauge_length_mm
    np.testing.assert_allclose(se, column * friction_model.parameters[0].standard_error, rtol=1e-9)
    full = friction_model.predict_force(t, x, 20.0, uncertainty=True).force_se_N
    assert np.all(full >= se * (1 - 1e-9))


def test_a_sweep_model_predicts_at_its_points_what_its_fit_predicted():
    case = simulate_sweep({"temperature_dependence": 2.0, "frequency_dependence": 0.2}, relative_noise=0.005, seed=3)
    result = Discovery().fit(case.record)
    assert set(result.effects) == {"temperature_dependence", "frequency_dependence"}
    model = result.model
    assert model.spectrum_s is not None and model.settings["temperature_dependence"]["degree"] == 2
    rec = case.record
    problem = SweepProblem(rec)
    fit = SweepFit(model.working_model(), model.theta, model.coefficients, np.array(model.spectrum_s))
    r = fit.relative_residual(problem, problem.all_points)
    # the model is the discovery's final fit: the same residual level, sqrt(RSS / (2 n - free parameters))
    free = len(model.theta) + sum(1 for v in model.coefficients.values() if v > 0)
    assert np.sqrt(r @ r / (r.size - free)) == pytest.approx(model.fit["relative_residual"], rel=1e-9)
    predicted = model.predict_moduli(rec.frequency_Hz, rec.temperature_C)
    n = len(rec)
    np.testing.assert_allclose(predicted.storage_MPa, rec.storage_MPa * (1 + r[:n]), rtol=1e-6)
    np.testing.assert_allclose(predicted.loss_MPa, rec.loss_MPa * (1 + r[n:]), rtol=1e-6)
    assert not predicted.extrapolated.any()
    outside = model.predict_moduli([0.001, 0.1], [20.0, 80.0], uncertainty=True)
    assert outside.extrapolated.tolist() == [True, True]
    assert np.all(outside.storage_se_MPa > 0) and np.all(outside.loss_se_MPa > 0)


def test_a_model_refuses_what_it_cannot_describe(friction_model):
    sweep_model = Discovery().fit(simulate_sweep(relative_noise=0.005, seed=1).record).model
    t, x = _motion()
    with pytest.raises(InputDataError, match="describes a sweep of moduli"):
        sweep_model.predict_force(t, x)
    with pytest.raises(InputDataError, match="describes a recording"):
        friction_model.predict_moduli([1.0], [20.0])
    data = friction_model.to_dict()
    with pytest.raises(InputDataError, match="schema version 2"):
        DiscoveredModel.from_dict({**data, "schema_version": 2})
    with pytest.raises(InputDataError, match="unknown effect 'creep'"):
        DiscoveredModel.from_dict({**data, "effects": [{"name": "creep", "settings": {}}]})
    with pytest.raises(InputDataError, match="not a discovered model"):
        DiscoveredModel.from_dict({"kind": "belt-monitor baseline"})
    with pytest.raises(InputDataError, match="incomplete or malformed"):
        DiscoveredModel.from_dict({k: v for k, v in data.items() if k != "parameters"})
    held = np.full(600, 1.9)
    with pytest.raises(InputDataError, match="cannot drive the model"):
        friction_model.predict_force(t, held, 20.0)
    keep = [k for k, p in enumerate(data["parameters"]) if p["name"] != "friction_N"]
    lacking = DiscoveredModel.from_dict({**data, "parameters": [data["parameters"][k] for k in keep],
                                         "covariance": [[data["covariance"][i][j] for j in keep] for i in keep]})
    with pytest.raises(InputDataError, match="lacks the coefficient"):
        lacking.predict_force(t, x, 20.0)


def test_a_temperature_model_needs_the_temperature_and_keeps_its_structure():
    """The quadratic temperature factor fitted on three levels stays in the model on data of two."""
    case = simulate_recording({"temperature_dependence": 0.008}, noise_N=15.0, seed=5, forms="extension")
    model = Discovery().fit(case.record).model
    assert model.effects == ("temperature_dependence",)
    assert "stiffness_per_C2" in model.names
    t, x = _motion()
    with pytest.raises(InputDataError, match="needs the temperature"):
        model.predict_force(t, x)
    cold, hot = (model.predict_force(t, x, temperature).force_N for temperature in (0.0, 40.0))
    # the moduli fall with temperature: the rubber's force at 0 degC exceeds that at 40 degC
    assert np.mean(cold) > np.mean(hot)
    pinned = {e.name: e for e in model.pinned_effects()}["temperature_dependence"]
    names = [p.name for p in pinned.time_parameters(None)]
    assert names == ["log_relaxation_time_per_C", "stiffness_per_C", "stiffness_per_C2"]
    assert model.predict_force(t, x, 60.0).extrapolated == ("temperature",)
