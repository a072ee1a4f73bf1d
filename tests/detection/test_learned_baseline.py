"""Learned baselines: the polynomial model, the JSON file and what it keeps for the isolation forest."""
import json

import numpy as np
import pytest
from sklearn.preprocessing import PolynomialFeatures

from monitor import __version__
from monitor.detection.deviations import compute_deviations
from monitor.detection.isolation import IsolationScorer
from monitor.detection.learned_baseline import SCHEMA_VERSION, PolynomialModel, baselines_from_json, baselines_to_json
from monitor.errors import InputDataError


def test_json_round_trip_is_exact_and_versioned(learned, commissioning):
    text = baselines_to_json([learned])
    data = json.loads(text)
    assert data["schema_version"] == SCHEMA_VERSION and data["package_version"] == __version__
    assert set(data["belts"]) == {"belt-c"}
    loaded = baselines_from_json(text)["belt-c"]
    a = compute_deviations(commissioning.windows, learned)
    b = compute_deviations(commissioning.windows, loaded)
    np.testing.assert_array_equal(a.residual, b.residual)
    np.testing.assert_array_equal(a.baseline_covariance, b.baseline_covariance)
    assert loaded.domain == learned.domain and loaded.belt == learned.belt


def test_isolation_forest_refits_identically_from_the_stored_deviations(learned):
    loaded = baselines_from_json(baselines_to_json([learned]))["belt-c"]
    rng = np.random.default_rng(3)
    probe = rng.normal(0, 2, (200, 3))
    r1 = IsolationScorer(random_state=0).fit(learned.isolation_training).risk(probe)
    r2 = IsolationScorer(random_state=0).fit(loaded.isolation_training).risk(probe)
    np.testing.assert_array_equal(r1, r2)


def test_a_baseline_file_with_a_leverage_gain_reads_as_the_same_spread():
    # files written before the share stored g of (1 + g h)/(1 + g h_mean)
    rng = np.random.default_rng(2)
    F = np.column_stack([np.ones(40), rng.normal(size=(40, 3))])
    inverse = np.linalg.inv(F.T @ F)
    old = {"degree": 1, "powers": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "coefficients": [0.1, 0.2, 0.3], "intercept": 1.0,
           "information_inverse": inverse.tolist(), "leverage_gain": 20.0, "leverage_mean": 0.1}
    model = PolynomialModel.from_dict(old)
    z = rng.normal(size=(30, 3))
    h = np.einsum("ij,jk,ik->i", np.column_stack([np.ones(30), z]), inverse, np.column_stack([np.ones(30), z]))
    np.testing.assert_allclose(model.spread_factor(z), (1 + 20 * h) / (1 + 20 * 0.1), rtol=1e-12)
    assert PolynomialModel.from_dict(model.to_dict()) == model


def test_polynomial_model_matches_scikit_learn_features():
    rng = np.random.default_rng(1)
    Z = rng.normal(size=(50, 3))
    poly = PolynomialFeatures(3, include_bias=False).fit(Z)
    coef = rng.normal(size=poly.n_output_features_)
    model = PolynomialModel(3, tuple(map(tuple, poly.powers_)), tuple(coef), 0.7)
    np.testing.assert_allclose(model(Z), poly.transform(Z) @ coef + 0.7, rtol=1e-12)


def test_a_bad_baseline_file_is_a_clear_error():
    with pytest.raises(InputDataError, match="not valid JSON"):
        baselines_from_json("{not json")
    with pytest.raises(InputDataError, match="schema version"):
        baselines_from_json(json.dumps({"kind": "belt-monitor baseline", "schema_version": 99, "belts": {}}))
    with pytest.raises(InputDataError, match="not a belt-monitor baseline"):
        baselines_from_json("[1, 2]")
