"""Baselines: paper laws as whole-belt observables, learned baselines, JSON round trip, bad input.

Synthetic commissioning data come from :mod:`monitor.datasets.evaluation` (bursts simulated through the
physics core, 15 N force noise). Tolerances are derived in comments from that noise level or
from the laws themselves.
"""
import json
import math
import re

import numpy as np
import pandas as pd
import pytest

from monitor import __version__
from monitor.datasets import EvaluationScenario, generate
from monitor.detection.baseline import (
    SCHEMA_VERSION,
    PaperBaseline,
    PolynomialModel,
    baselines_from_json,
    baselines_to_json,
    fit_baseline,
)
from monitor.detection.detector import IsolationScorer
from monitor.detection.deviations import compute_deviations, observe, pool_bins, whole_belt_log
from monitor.errors import InputDataError
from monitor.physics.description import BeltDescription
from monitor.physics.laws import CombinedLaw
from monitor.physics.model import ST1600_CORDS, ST1600_GEOMETRY
from monitor.times import times_ns


@pytest.fixture(scope="module")
def commissioning():
    return generate(EvaluationScenario(belt_id="belt-c", start="2024-02-23T00:00:00+00:00", days=7, seed=5))


@pytest.fixture(scope="module")
def learned(commissioning):
    return fit_baseline(commissioning.windows, rejects=commissioning.rejects, created_utc="2024-03-01T00:00:00+00:00")


def test_paper_baseline_is_the_combined_law_through_the_belt_model():
    # at the reference point the combined law returns the median table values; the whole-belt
    # static stiffness is then (n S_f E_f + S_m q0) / L (PHYSICS.md section 1), by hand
    base = PaperBaseline.from_paper("refit")
    law = CombinedLaw.from_paper("refit")
    M, f, T = 1.25, 0.1, 20.0
    rubber = law.predict(M, f, T).rubber()
    g = ST1600_GEOMETRY
    k_static = (g.total_cord_area_mm2 * ST1600_CORDS.modulus_MPa + g.matrix_area_mm2 * rubber.q0) / g.gauge_length_mm
    w = 2 * math.pi * f
    k_dynamic = (g.total_cord_area_mm2 * ST1600_CORDS.modulus_MPa + g.matrix_area_mm2 * rubber.storage_modulus(w)) / g.gauge_length_mm
    damping = (g.total_cord_area_mm2 * ST1600_CORDS.damping_MPa_s + g.matrix_area_mm2 * rubber.loss_modulus(w) / w) / g.gauge_length_mm
    pred = base.predict(np.array([M]), np.array([f]), np.array([T]))
    np.testing.assert_allclose(pred.log_values[0], np.log([k_static, k_dynamic, damping]), rtol=0, atol=1e-12)
    assert not pred.extrapolated[0]


def test_paper_prediction_of_many_windows_is_the_belt_model_at_each_point():
    # the prediction is vectorised over windows: it must equal the scalar model point by point
    base = PaperBaseline.from_paper("refit")
    rng = np.random.default_rng(11)
    M, f, T = rng.uniform(0.75, 1.5, 40), rng.uniform(0.02, 0.12, 40), rng.uniform(0, 40, 40)
    law = CombinedLaw.from_paper("refit")
    by_point = [whole_belt_log(base.belt, law.predict(m, ff, t).rubber(), m, ff) for m, ff, t in zip(M, f, T)]
    np.testing.assert_allclose(base.predict(M, f, T).log_values, by_point, rtol=0, atol=1e-12)


def test_paper_baseline_marks_extrapolations_at_the_laws_domain():
    base = PaperBaseline.from_paper("printed")
    M = np.array([1.0, 1.6, 1.0, 1.0])
    f = np.array([0.05, 0.05, 0.15, 0.05])
    T = np.array([20.0, 20.0, 20.0, 45.0])
    assert base.predict(M, f, T).extrapolated.tolist() == [False, True, True, True]


def test_paper_spread_is_the_laws_misfit_on_the_tables():
    # the spread is the mean outer product, over the 15 rows of Tables 1, 3 and 4, of the log
    # whole-belt observables with the table's rubber minus those with the law's prediction at
    # that row; recomputed here by hand ((n S_f E_f + S_m E)/L for the stiffnesses,
    # (n S_f eta_f + S_m E''/w)/L for the damping), it must agree to rounding
    from monitor.physics import paper
    from monitor.physics.model import StandardLinearSolid

    for source in ("refit", "printed"):
        law = CombinedLaw.from_paper(source)
        g, c = ST1600_GEOMETRY, ST1600_CORDS

        def logs(rubber, w):
            cords = g.total_cord_area_mm2 * c.modulus_MPa
            return np.log([(cords + g.matrix_area_mm2 * rubber.q0) / g.gauge_length_mm,
                           (cords + g.matrix_area_mm2 * rubber.storage_modulus(w)) / g.gauge_length_mm,
                           (g.total_cord_area_mm2 * c.damping_MPa_s + g.matrix_area_mm2 * rubber.loss_modulus(w) / w)
                           / g.gauge_length_mm])

        misfit = []
        for table in paper.LAW_TABLES.values():
            for row in table.itertuples(index=False):
                T = getattr(row, "temperature_C", 20.0)
                w = 2 * math.pi * row.frequency_Hz
                table_rubber = StandardLinearSolid(row.E_m1_MPa, row.E_m2_MPa, row.eta_m_MPa_s)
                misfit.append(logs(table_rubber, w) - logs(law.predict(row.amplitude_mm, row.frequency_Hz, T).rubber(), w))
        misfit = np.array(misfit)
        assert misfit.shape == (15, 3)
        expected = misfit.T @ misfit / 15 + 1e-10 * np.eye(3)  # plus the stated floor of (0.001 %)^2
        np.testing.assert_allclose(PaperBaseline.from_paper(source).spread, expected, rtol=1e-9, atol=1e-18)
    assert np.all(np.linalg.eigvalsh(PaperBaseline.from_paper("refit").spread) > 0)


def test_missing_temperature_averages_over_the_domain_and_widens_the_spread():
    base = PaperBaseline.from_paper("refit")
    M, f = np.array([1.25, 1.25]), np.array([0.1, 0.1])
    pred = base.predict(M, f, np.array([np.nan, 20.0]))
    # Table 4: E_m1 and E_m2 move by 0.2 % and 0.07 % over 0-40 degC, so the averaged static
    # stiffness (rubber share 0.62) is within 0.62 * 0.2 % of its value at 20 degC
    assert abs(pred.log_values[0, 0] - pred.log_values[1, 0]) < 0.0062 * 0.2
    extra = np.diag(pred.covariance[0] - pred.covariance[1])
    assert np.all(extra >= 0) and extra[0] > 0


def test_window_covariance_matches_the_exact_delta_method_for_the_static_stiffness(commissioning):
    # k_s = a0/x0 with a0 (force fit) and x0 (displacement fit) independent, so
    # var(log k_s) = (se_a0/a0)^2 + (se_x0/x0)^2 exactly; observe() gets it through q0's se
    w = commissioning.windows
    obs = observe(w, ST1600_GEOMETRY)
    exact = np.sqrt((w.a0_N_se / w.a0_N) ** 2 + (w.offset_mm_se / w.offset_mm) ** 2).to_numpy()
    np.testing.assert_allclose(np.sqrt(obs.covariance[:, 0, 0]), exact, rtol=1e-6)
    np.testing.assert_allclose(obs.log_values[:, 0], np.log(w.a0_N / w.offset_mm), rtol=1e-12)


def test_learned_baseline_predicts_a_new_healthy_period_within_its_spread(learned):
    # an independent healthy period of the same belt: bin deviations standardised by the
    # stated spread plus noise must have unit scatter; with ~70 bins the sd of an sd estimate
    # is ~9 %, so 0.7..1.3 is a >3-sigma band; and no bias beyond 4 standard errors of a mean
    test = generate(EvaluationScenario(belt_id="belt-c", start="2024-03-01T00:00:00+00:00", days=3, seed=6))
    dev = compute_deviations(test.windows, learned)
    assert dev.in_domain.mean() > 0.9
    t0, t1 = times_ns(test.windows.t_start) / 1e9, times_ns(test.windows.t_end) / 1e9
    pooled = pool_bins(np.floor(t0 / 3600).astype(int), dev.residual, dev.window_covariance, dev.baseline_covariance, t0, t1)
    z = pooled.residual / np.sqrt(np.diagonal(pooled.covariance, axis1=1, axis2=2))
    n = len(z)
    for j in range(3):
        assert 0.7 < z[:, j].std() < 1.3, j
        assert abs(z[:, j].mean()) < 4 / math.sqrt(n), j


def test_cross_validation_picks_a_degree_that_can_represent_the_law(learned):
    # noise-free, a quadratic in (M, f, T) leaves 0.13 % RMS on log k_s and a cubic 0.03 %:
    # with 0.005 % bin noise the cross-validation must choose at least a cubic and beat 0.05 %
    cv = learned.commissioning.cross_validation["static_stiffness"]
    assert cv["degree"] >= 3
    assert cv["oof_bin_rms_percent"][str(cv["degree"])] < 0.05
    assert math.sqrt(learned.spread[0, 0]) < 0.0005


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


def test_isolation_training_is_standardised_as_detection_scores(commissioning, learned, monkeypatch):
    # the forest's training deviations are divided by the window noise plus the baseline's
    # covariance at each window's own operating point (LearnedBaseline.predict, as detection's
    # Deviations.standardized); a baseline 100 times wider there changes each row by exactly
    # sqrt((w + S) / (w + 100 S)), the out-of-fold residuals being the same
    from monitor.detection.baseline import LearnedBaseline

    spread_at = LearnedBaseline.spread_at
    monkeypatch.setattr(LearnedBaseline, "spread_at", lambda self, *args: 100 * spread_at(self, *args))
    wide = fit_baseline(commissioning.windows, rejects=commissioning.rejects, created_utc="2024-03-01T00:00:00+00:00")
    monkeypatch.undo()
    w = commissioning.windows
    obs = observe(w, ST1600_GEOMETRY)
    keep = obs.valid & np.isfinite(obs.temperature_C)
    pick = np.linspace(0, keep.sum() - 1, len(learned.isolation_training)).round().astype(int)
    window_var = np.diagonal(obs.covariance[keep][pick], axis1=1, axis2=2)
    points = (obs.amplitude_mm[keep][pick], obs.frequency_Hz[keep][pick], obs.temperature_C[keep][pick])
    at = np.diagonal(learned.spread_at(*points), axis1=1, axis2=2)
    expected = learned.isolation_training * np.sqrt((window_var + at) / (window_var + 100 * at))
    np.testing.assert_allclose(wide.isolation_training, expected, rtol=1e-9)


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


def test_a_spread_dominated_by_the_fits_own_noise_grows_with_the_leverage_uncapped():
    # squared out-of-fold residuals proportional to the leverage (no constant part): the share
    # is 1, so the spread scales as h / h_mean (a free fit of (1 + g h) put g at infinity)
    from monitor.detection.baseline import _leverage_share

    h = np.random.default_rng(4).uniform(0.05, 2.0, 400)
    assert _leverage_share(h, 3e-8 * h) == pytest.approx(1.0)
    assert _leverage_share(h, np.full(400, 3e-8)) == pytest.approx(0.0, abs=1e-12)
    assert _leverage_share(h, 3e-8 * (1 + h)) == pytest.approx(h.mean() / (1 + h.mean()), rel=1e-9)


def test_polynomial_model_matches_scikit_learn_features():
    from sklearn.preprocessing import PolynomialFeatures

    rng = np.random.default_rng(1)
    Z = rng.normal(size=(50, 3))
    poly = PolynomialFeatures(3, include_bias=False).fit(Z)
    coef = rng.normal(size=poly.n_output_features_)
    model = PolynomialModel(3, tuple(map(tuple, poly.powers_)), tuple(coef), 0.7)
    np.testing.assert_allclose(model(Z), poly.transform(Z) @ coef + 0.7, rtol=1e-12)


def test_learned_domain_is_the_commissioning_range(learned, commissioning):
    w = commissioning.windows
    assert learned.domain.amplitude_mm == (w.amplitude_mm.min(), w.amplitude_mm.max())
    inside = learned.predict(np.array([1.0]), np.array([0.07]), np.array([20.0])).extrapolated
    outside = learned.predict(np.array([2.0]), np.array([0.07]), np.array([20.0])).extrapolated
    assert inside.tolist() == [False] and outside.tolist() == [True]


def test_the_stated_least_number_of_bins_is_the_one_that_fits(commissioning):
    # the error names the fewest bins; with that many a baseline is fitted, with one fewer not
    w = commissioning.windows
    hour = times_ns(w.t_start) // 3_600_000_000_000
    first = hour.min()
    with pytest.raises(InputDataError, match="time bins") as info:
        fit_baseline(w[hour < first + 5])
    needed = int(re.search(r"needs at least (\d+)", str(info.value)).group(1))
    with pytest.raises(InputDataError, match=f"only {needed - 1} time bins"):
        fit_baseline(w[hour < first + needed - 1])
    assert fit_baseline(w[hour < first + needed]).commissioning.n_bins == needed


def test_bad_inputs_are_clear_errors(commissioning):
    w = commissioning.windows
    two = pd.concat([w, w.assign(belt_id="other")], ignore_index=True)
    with pytest.raises(InputDataError, match="one belt"):
        fit_baseline(two)
    short = w[times_ns(w.t_start) < times_ns(w.t_start).min() + 5 * 3600e9]
    with pytest.raises(InputDataError, match="time bins"):
        fit_baseline(short)
    with pytest.raises(InputDataError, match="a0_N"):
        fit_baseline(w.drop(columns=["a0_N"]))
    with pytest.raises(InputDataError, match="belt description"):
        fit_baseline(w, belt=BeltDescription(belt_id="someone-else"))
    with pytest.raises(InputDataError, match="not valid JSON"):
        baselines_from_json("{not json")
    with pytest.raises(InputDataError, match="schema version"):
        baselines_from_json(json.dumps({"kind": "belt-monitor baseline", "schema_version": 99, "belts": {}}))
    with pytest.raises(InputDataError, match="not a belt-monitor baseline"):
        baselines_from_json("[1, 2]")
