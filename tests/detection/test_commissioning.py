"""Learning a baseline from commissioning: degree by cross-validation, a spread that holds on new data,
leverage, the domain, the isolation training data and bad input.

Tolerances are derived in comments from the evaluation data's noise level (15 N) or from the laws.
"""
import math
import re

import numpy as np
import pandas as pd
import pytest

from monitor.datasets import EvaluationScenario, generate
from monitor.detection.commissioning import _leverage_share, fit_baseline
from monitor.detection.deviations import compute_deviations, pool_bins
from monitor.detection.learned_baseline import LearnedBaseline
from monitor.detection.observables import observe
from monitor.errors import InputDataError
from monitor.physics.description import BeltDescription
from monitor.physics.model import ST1600_GEOMETRY
from monitor.times import times_ns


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


def test_isolation_training_is_standardised_as_detection_scores(commissioning, learned, monkeypatch):
    # the forest's training deviations are divided by the window noise plus the baseline's
    # covariance at each window's own operating point (LearnedBaseline.predict, as detection's
    # Deviations.standardized); a baseline 100 times wider there changes each row by exactly
    # sqrt((w + S) / (w + 100 S)), the out-of-fold residuals being the same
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


def test_a_spread_dominated_by_the_fits_own_noise_grows_with_the_leverage_uncapped():
    # squared out-of-fold residuals proportional to the leverage (no constant part): the share
    # is 1, so the spread scales as h / h_mean (a free fit of (1 + g h) put g at infinity)
    h = np.random.default_rng(4).uniform(0.05, 2.0, 400)
    assert _leverage_share(h, 3e-8 * h) == pytest.approx(1.0)
    assert _leverage_share(h, np.full(400, 3e-8)) == pytest.approx(0.0, abs=1e-12)
    assert _leverage_share(h, 3e-8 * (1 + h)) == pytest.approx(h.mean() / (1 + h.mean()), rel=1e-9)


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
