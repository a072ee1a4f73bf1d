"""The rubber's own parameters against the laws, per period: ratios with intervals that hold.

Campaigns from :mod:`monitor.datasets.evaluation` (hourly 5-minute bursts at 20 Hz, M and f across
the laws' domain, T cycling daily, 15 N force noise), whose rubber is the paper's refit laws at each
burst's operating point: a healthy belt's ratios are 1. docs/physics.md §6 gives the single-point
factors of a load-cell gain error (E_m1 +1.86 g, E_m2 -1.07 g, eta_m -2.66 g at the reference point)
and §7 the degumming's exact ratios (1 - d, 1 - d, 1 + g d).
"""
import math
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from monitor.datasets import Degumming, EvaluationScenario, Fault, generate
from monitor.detection.rubber_drift import DRIFT_COLUMNS, RubberDriftSettings, RubberDriftTracker, fit_ratios
from monitor.physics.laws import CombinedLaw

LAW = CombinedLaw.from_paper()
RATIOS = ("E_m1_ratio", "E_m2_ratio", "eta_m_ratio")


def drift(data, period_s=86_400.0, references=None) -> pd.DataFrame:
    tracker = RubberDriftTracker(LAW, references, RubberDriftSettings(period_s=period_s))
    tracker.add(data.windows)
    return tracker.finish()


def after_first_hour(data):
    """The data without the burst at t = 0, where a degumming ``d(t) = min(rate t, max)`` is still 0."""
    keep = pd.to_datetime(data.windows.t_start) >= pd.Timestamp("2024-03-01T01:00:00Z")
    return replace(data, windows=data.windows[keep].reset_index(drop=True))


@pytest.fixture(scope="module")
def healthy():
    return generate(EvaluationScenario(belt_id="belt-r", days=20, seed=71))


def test_a_healthy_belt_reads_one_with_intervals_that_cover_it(healthy):
    """80 six-hour periods, three ratios each: the 95 % intervals hold 1 in 90-98 % of the 240 cases
    (binomial sd 1.4 %), and the standardised errors scatter with sd near 1."""
    frame = drift(healthy, period_s=6 * 3600)
    assert len(frame) == 80 and list(frame.columns) == list(DRIFT_COLUMNS)
    assert frame[list(RATIOS)].notna().all().all()
    z = np.concatenate([((frame[r] - 1.0) / frame[f"{r}_se"]).to_numpy() for r in RATIOS])
    covered = float(np.mean(np.abs(z) < 1.959964))
    assert 0.90 <= covered <= 0.98, covered
    assert 0.8 < np.std(z) < 1.25


def test_rolling_windows_are_not_counted_as_independent(healthy):
    """Rolling windows share all but one period: the fit uses windows that share no samples, so its
    n_windows is about a third of the accepted windows (three periods each) and its error is honest."""
    frame = drift(healthy)
    day = healthy.windows[pd.to_datetime(healthy.windows.t_start) < pd.Timestamp("2024-03-02T00:00:00Z")]
    assert frame.n_windows.iloc[0] < 0.5 * len(day)


@pytest.mark.parametrize("gain", [0.0, 1.0])
def test_a_degumming_moves_the_ratios_as_the_model_says(gain):
    d = 0.02
    data = generate(EvaluationScenario(belt_id="belt-r", days=3, seed=72,
                                       degumming=Degumming(onset_s=0.0, rate_per_day=1e6, maximum=d,
                                                           dissipation_gain=gain)))
    frame = drift(after_first_hour(data))
    truth = {"E_m1_ratio": 1 - d, "E_m2_ratio": 1 - d, "eta_m_ratio": 1 + gain * d}
    for name, value in truth.items():
        z = (frame[name] - value) / frame[f"{name}_se"]
        assert (np.abs(z) < 3.5).all(), (name, frame[name].tolist(), frame[f"{name}_se"].tolist())
    assert (frame.chi2 / frame.dof).between(0.7, 1.4).all()  # the ratio model holds for a degumming


@pytest.mark.parametrize("gain", [0.03, -0.03])
def test_a_gain_error_at_the_reference_point_moves_the_ratios_by_the_physics_factors(gain):
    ref = LAW.reference_point
    data = generate(EvaluationScenario(
        belt_id="belt-r", days=1, seed=73, amplitude_range_mm=(ref["amplitude_mm"],) * 2,
        frequency_range_Hz=(ref["frequency_Hz"],) * 2, temperature_mean_C=ref["temperature_C"],
        temperature_swing_C=0.0, temperature_noise_C=0.0, faults=(Fault.of("gain", gain=gain),)))
    fit = fit_ratios(data.windows, LAW)
    factors = (1.86, -1.07, -2.66)  # docs/physics.md §6, first order in g
    for k, factor in enumerate(factors):
        # first order in g: the second-order term is of order g^2 factor^2, ~0.006 for eta_m
        tolerance = 3 * fit.standard_errors[k] + (factor * gain) ** 2
        assert fit.values[k] - 1 == pytest.approx(factor * gain, abs=tolerance)


@pytest.mark.parametrize("gain", [0.03, -0.03])
def test_a_gain_error_over_the_domain_does_not_look_like_a_degumming(gain):
    data = generate(EvaluationScenario(belt_id="belt-r", days=2, seed=74, faults=(Fault.of("gain", gain=gain),)))
    frame = drift(data)
    e1, eta = frame.E_m1_ratio, frame.eta_m_ratio
    if gain > 0:
        assert (e1 > 1 + gain).all()  # a degumming lowers E_m1
    else:
        assert (eta < 1 - abs(gain)).all()  # a degumming raises eta_m (or leaves it)
    assert (frame.chi2 / frame.dof > 1.5).all()  # and the rubber does not scale: the ratio model misfits


def test_commissioning_ratios_take_the_belt_as_it_was():
    """A belt 5 % softer than the laws throughout: against the laws its ratios read 0.95; against its
    commissioning ratios they read 1."""
    soft = generate(EvaluationScenario(belt_id="belt-r", days=2, seed=75,
                                       degumming=Degumming(onset_s=0.0, rate_per_day=1e6, maximum=0.05,
                                                           dissipation_gain=0.0)))
    soft = after_first_hour(soft)
    commissioning = fit_ratios(soft.windows, LAW)
    later = drift(soft, references={"belt-r": tuple(commissioning.values)})
    against_laws = drift(soft)
    assert (against_laws.reference == "laws").all() and (later.reference == "commissioning").all()
    assert against_laws.E_m1_ratio.round(3).tolist() == [0.95, 0.95]
    assert np.allclose(later.E_m1_ratio, 1.0, atol=5 * later.E_m1_ratio_se.max())


def test_half_a_day_at_one_low_frequency_says_eta_m_is_undetermined():
    """At 0.02 Hz alone (w tau 0.034) the loss modulus is small: half a day of windows leaves eta_m's ratio
    known to about 7 %, beyond the 5 % that can show a degumming; E_m1 and E_m2 stay determined (through
    q0, which the laws tie to both)."""
    one = generate(EvaluationScenario(belt_id="belt-r", days=0.5, seed=76, frequency_range_Hz=(0.02, 0.02)))
    fit = fit_ratios(one.windows, LAW)
    assert math.isnan(fit.values[2]) and fit.standard_errors[2] > 0.05
    assert "eta_m undetermined" in fit.note and "0.02-0.02 Hz" in fit.note
    for k in (0, 1):
        assert abs(fit.values[k] - 1) < 3 * fit.standard_errors[k]


def test_too_few_windows_give_a_row_with_its_reason():
    short = generate(EvaluationScenario(belt_id="belt-r", days=0.05, seed=77))
    frame = drift(short)
    assert len(frame) == 1 and math.isnan(frame.E_m1_ratio.iloc[0])
    assert "fewer than the 10 a period needs" in frame.note.iloc[0] and not frame.complete.iloc[0]


def test_batches_give_the_rows_of_one_batch(healthy):
    one = drift(healthy)
    tracker = RubberDriftTracker(LAW)
    w = healthy.windows
    for lo in range(0, len(w), 97):
        tracker.add(w.iloc[lo:lo + 97])
    pd.testing.assert_frame_equal(tracker.finish(), one)
