"""Detection: hysteresis, causes from the physics, isolation forest, risk, and smaller versions of
the evaluation (a) healthy, (b) degumming, (e) gain error and bad data, with the same thresholds
as the benchmark; exact resumption from a saved state.

Evaluation data: :mod:`monitor.datasets.evaluation` (hourly 5-minute bursts across the laws' domain,
temperature cycling 0-40 degC, 15 N force noise), the belt commissioned on its own healthy week.
"""
import json
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from monitor.datasets import DAY_S, DataFault, Degumming, EvaluationScenario, GainError, generate
from monitor.detection.alerts import alerts_from_jsonl, alerts_to_jsonl, merge_alert_records
from monitor.detection.baseline import PaperBaseline, fit_baseline
from monitor.detection.detector import (
    CauseRule,
    Detector,
    DetectorState,
    Hysteresis,
    IsolationScorer,
    LevelState,
    ThresholdDetector,
    classify_cause,
    fuse_risk,
    step_level,
)
from monitor.detection.deviations import degumming_loss_factor_ratio, whole_belt_log
from monitor.errors import ConfigError, InputDataError
from monitor.physics.description import BeltDescription
from monitor.physics.laws import CombinedLaw
from monitor.times import times_ns

START = "2024-03-01T00:00:00+00:00"
ONSET_DAY = 3.0
DAYS = 8.0


@pytest.fixture(scope="module")
def baseline():
    com = generate(EvaluationScenario(belt_id="belt-t", start="2024-02-23T00:00:00+00:00", days=7, seed=7))
    return fit_baseline(com.windows, rejects=com.rejects)


def scenario(seed, **conditions):
    return generate(EvaluationScenario(belt_id="belt-t", start=START, days=DAYS, seed=seed, **conditions))


def loss_at(ramp: Degumming, iso: str) -> float:
    return float(ramp.fraction((pd.Timestamp(iso) - pd.Timestamp(START)).total_seconds()))


# --- hysteresis -------------------------------------------------------------------------------

def levels_of(scores, hysteresis=Hysteresis()):
    state, out = LevelState(), []
    for s in scores:
        state = step_level(state, s, hysteresis)
        out.append(state.level)
    return out


def test_a_noisy_risk_near_a_threshold_does_not_flap():
    # risk 0.5 +- 0.06: a bare threshold at 0.5 changes state on about half the bins; the
    # hysteresis (exit at 0.4, i.e. 1.7 sd below) must change level at most twice (up to
    # watch, then to warning) and never come down
    risk = 0.5 + np.random.default_rng(2).normal(0, 0.06, 300)
    bare = np.sum(np.diff((risk >= 0.5).astype(int)) != 0)
    assert bare > 50
    lv = levels_of(risk)
    changes = np.sum(np.diff(lv) != 0)
    assert changes <= 2 and lv[-1] == 2 and min(lv[10:]) == 2


def test_one_bad_bin_raises_nothing_and_two_raise_the_level_reached():
    assert levels_of([0.9, 0.0, 0.0]) == [0, 0, 0]
    assert levels_of([0.3, 0.9]) == [0, 3]


def test_a_level_is_left_only_after_persistent_low_risk():
    lv = levels_of([0.8, 0.8, 0.1, 0.1, 0.8, 0.1, 0.1, 0.1, 0.5])
    assert lv == [0, 3, 3, 3, 3, 3, 3, 0, 0]


def test_hysteresis_validates_its_thresholds():
    with pytest.raises(ValueError):
        Hysteresis(enter=(0.3, 0.2, 0.9), leave=(0.1, 0.1, 0.5))
    with pytest.raises(ValueError):
        Hysteresis(enter=(0.3,), leave=(0.4,))


# --- risk -------------------------------------------------------------------------------------

def test_threshold_detector_maps_the_cusum_to_the_level_thresholds():
    t = ThresholdDetector()
    assert [t.risk(v) for v in (0.0, 4.0, 5.0, 7.0, 14.0, 100.0)] == [0.0, 0.25, 0.5, 0.75, 1.0, 1.0]


def test_isolation_forest_alone_can_reach_watch_but_not_warning():
    assert fuse_risk(0.0, 1.0, 0.3) == pytest.approx(0.3)
    assert 0.25 <= fuse_risk(0.0, 1.0, 0.3) < 0.5
    assert fuse_risk(0.6, 1.0, 0.3) == pytest.approx(1 - 0.4 * 0.7)


def test_isolation_scorer_counts_only_beyond_the_commissioning_tail():
    # on its own training data the risk is positive only in the top 1 % (by construction of
    # the empirical mapping), and a joint shift of both stiffnesses by 6 sd is beyond them all
    rng = np.random.default_rng(4)
    train = rng.normal(size=(500, 3))
    scorer = IsolationScorer(random_state=0).fit(train)
    assert np.mean(scorer.risk(train) > 0) <= 0.01 + 1 / 500
    assert scorer.risk(np.array([[-6.0, -6.0, 0.0], [-6.0, -6.0, -6.0]])).tolist() == [1.0, 1.0]
    fresh = rng.normal(size=(2000, 3))
    assert np.mean(scorer.risk(fresh) > 0) < 0.05


# --- causes from the physics -------------------------------------------------------------------

def healthy_logs(M, f, T=20.0):
    return whole_belt_log(BeltDescription(), CombinedLaw.from_paper().predict(M, f, T).rubber(), M, f)


def signature(d=0.0, g=1.0, gain=0.0, M=1.1, f=0.07, T=20.0):
    """True (stiffness change, loss-factor change) of the whole belt, from the model."""
    belt = BeltDescription()
    healthy = CombinedLaw.from_paper().predict(M, f, T).rubber()
    r = whole_belt_log(belt, healthy.scaled(1 - d, 1 + g * d), M, f) - whole_belt_log(belt, healthy, M, f) + np.log1p(gain)
    return np.array([(r[0] + r[1]) / 2, r[2] - r[1]])


def ratio_at(M, f, T=20.0):
    """The g = 0 loss-factor ratio a healthy belt's observables imply at (M, f, T)."""
    return float(degumming_loss_factor_ratio(healthy_logs(M, f, T), f, BeltDescription()))


SMALL = np.diag([1e-8, 1e-6])  # se 0.01 % on the stiffness, 0.1 % on the loss factor
#: corners and middle of the laws' domain (M 0.75-1.5 mm, f 0.02-0.12 Hz)
POINTS = [(1.1, 0.07), (0.75, 0.12), (0.9, 0.11), (1.5, 0.12), (0.75, 0.02), (1.5, 0.02)]


@pytest.mark.parametrize("M,f", POINTS)
@pytest.mark.parametrize("g", [0.0, 1.0])
def test_the_degumming_ratio_is_the_first_order_change_of_the_belt_model(M, f, g):
    # the exact change of the model at a finite d differs from the first-order ratio by O(d)
    # relative: at d = 5 % by up to 2.5 % for g = 0 and 6 % for g = 1 (slope <= 1.2 per unit d),
    # so ~1.2e-5 at d = 1e-5; the logs' rounding (1e-15 on changes of 1e-5) is negligible
    d = 1e-5
    exact = signature(d=d, g=g, M=M, f=f)
    ratio = degumming_loss_factor_ratio(healthy_logs(M, f), f, BeltDescription(), damping_gain=g)
    assert float(ratio) == pytest.approx(exact[1] / -exact[0], rel=3e-5)


def test_the_degumming_ratio_spans_the_stated_range_over_the_domain():
    M, f, T = (a.ravel() for a in np.meshgrid(np.linspace(0.75, 1.5, 6), np.linspace(0.02, 0.12, 11), [0.0, 20.0, 40.0]))
    logs = PaperBaseline.from_paper().predict(M, f, T).log_values
    g0 = degumming_loss_factor_ratio(logs, f, BeltDescription())
    g1 = degumming_loss_factor_ratio(logs, f, BeltDescription(), damping_gain=1.0)
    assert g0.min() == pytest.approx(0.70, abs=0.005) and g0.max() == pytest.approx(1.00, abs=0.005)
    assert g0[(M == 0.75) & (f == 0.12)].min() == g0.min()  # lowest where w tau is largest
    assert g1.min() > 1.1 and g1.max() < 1.65


@pytest.mark.parametrize("M,f", POINTS)
@pytest.mark.parametrize("d,g", [(0.005, 0.0), (0.02, 0.0), (0.05, 0.0), (0.02, 1.0), (0.05, 2.0)])
def test_degumming_signature_is_named_degumming_across_the_domain(M, f, d, g):
    change = signature(d=d, g=g, M=M, f=f)
    assert change[0] < 0 and change[1] > 0
    assert classify_cause(change, SMALL, "softening", 0.0, CauseRule(), degumming_ratio=ratio_at(M, f)).cause == "degumming"


def test_at_the_corner_a_domain_wide_constant_ratio_would_miss_the_degumming():
    # f 0.12 Hz, M 0.75 mm, g = 0: the loss factor rises by only 0.69 x the stiffness loss; with
    # the ratio of the middle of the domain (~0.99) the rule called this 'unexplained'
    change = signature(d=0.02, g=0.0, M=0.75, f=0.12)
    assert ratio_at(0.75, 0.12) < 0.72
    assert classify_cause(change, SMALL, "softening", 0.0, CauseRule(), degumming_ratio=ratio_at(1.1, 0.07)).cause == "unexplained"
    assert classify_cause(change, SMALL, "softening", 0.0, CauseRule(), degumming_ratio=ratio_at(0.75, 0.12)).cause == "degumming"


@pytest.mark.parametrize("M,f", POINTS)
@pytest.mark.parametrize("gain,direction", [(0.03, "stiffening"), (-0.03, "softening")])
def test_gain_error_signature_is_named_calibration(M, f, gain, direction):
    change = signature(gain=gain, M=M, f=f)
    assert abs(change[1]) < 1e-12  # a gain scales a1 and b1 alike
    assert classify_cause(change, SMALL, direction, 0.0, CauseRule(), degumming_ratio=ratio_at(M, f)).cause == "calibration"


def test_a_falling_loss_factor_fits_no_signature_and_bad_data_takes_precedence():
    rule, ratio = CauseRule(), ratio_at(1.1, 0.07)
    assert classify_cause(np.array([-0.01, -0.02]), SMALL, "softening", 0.0, rule, degumming_ratio=ratio).cause == "unexplained"
    assert classify_cause(signature(d=0.02), SMALL, "softening", 0.6, rule, degumming_ratio=ratio).cause == "data_quality"


def test_a_softening_too_small_to_tell_the_signatures_apart_is_degumming_flagged():
    # the benchmark's first alarm: stiffness -0.027 % (se 0.0045), loss factor -0.68 % (se
    # 0.27): 2.5 se below zero and 2.6 se below the degumming minimum (0.024 %), which itself
    # lies only 0.09 se above the gain error's zero: no evidence for either signature
    cov = np.diag([0.000045**2, 0.0027**2])
    diag = classify_cause(np.array([-0.00027, -0.0068]), cov, "softening", 0.0, CauseRule(), degumming_ratio=0.94)
    assert diag.cause == "degumming" and diag.ambiguous
    # once the stiffness loss makes the degumming minimum stand 2 se clear of zero, the same
    # loss factor (consistent with zero, far below degumming) is a gain error
    later = classify_cause(np.array([-0.0075, -0.0068]), cov, "softening", 0.0, CauseRule(), degumming_ratio=0.94)
    assert later.cause == "calibration"


def test_an_undecided_softening_is_called_degumming_and_flagged():
    # loss factor se 1 %: both 0 and the degumming minimum (0.9 x 0.99 x 1 %) are within reach
    diag = classify_cause(np.array([-0.01, 0.0]), np.diag([1e-8, 1e-4]), "softening", 0.0, CauseRule(),
                          degumming_ratio=ratio_at(1.1, 0.07))
    assert diag.cause == "degumming" and diag.ambiguous


# --- smaller versions of the evaluation ----------------------------------------------------------

def test_a_healthy_belt_raises_no_warning_and_no_alarm(baseline):
    data = scenario(101)
    res = Detector({"belt-t": baseline}).process(data.windows, data.rejects)
    assert not [a for a in res.alerts if a.level in ("warning", "alarm")]
    assert set(res.windows.alert_level) <= {"ok", "watch"}
    assert res.windows.risk.between(0, 1).all()


@pytest.fixture(scope="module")
def degumming(baseline):
    ramp = Degumming(onset_s=ONSET_DAY * DAY_S, rate_per_day=0.005, maximum=0.05)  # to 5 % over 10 days
    data = scenario(102, degumming=ramp)
    return ramp, data, Detector({"belt-t": baseline}).process(data.windows, data.rejects)


def test_degumming_warns_before_1_percent_and_alarms_before_2_percent(degumming):
    ramp, data, res = degumming
    warnings = [a for a in res.alerts if a.level in ("warning", "alarm")]
    alarms = [a for a in res.alerts if a.level == "alarm"]
    assert warnings and alarms
    first_warning = min(a.t_raised for a in warnings)
    first_alarm = min(a.t_raised for a in alarms)
    assert pd.Timestamp(first_warning) > pd.Timestamp(START) + pd.Timedelta(days=ONSET_DAY)
    assert loss_at(ramp, first_warning) < 0.01
    assert loss_at(ramp, first_alarm) < 0.02
    assert {a.cause for a in res.alerts} == {"degumming"}


def test_degumming_evidence_estimates_the_loss(degumming):
    ramp, data, res = degumming
    latest = res.alerts[-1].evidence["latest"]
    # the last hour's estimate: its se is ~0.02 % (the baseline spread over the rubber share
    # 0.62); it is first order in d (log(1 - 0.62 d) and a share measured on the degraded belt
    # bias it by ~0.62 d / 2, 1 % relative at d = 2.5 %): allow 4 se plus 3 % of the truth
    truth = loss_at(ramp, res.alerts[-1].t_last)
    se = latest["current_rubber_stiffness_loss_se_percent"]
    assert se < 0.05
    assert latest["current_rubber_stiffness_loss_percent"] == pytest.approx(100 * truth, abs=4 * se + 0.03 * 100 * truth)
    assert latest["loss_factor_change_percent"] > 0 and latest["stiffness_change_percent"] < 0
    # the g = 0 ratio of the change's operating points lies in the laws' range (0.70 to 1.00)
    assert 0.70 <= latest["degumming_loss_factor_ratio"] <= 1.0
    assert res.alerts[-1].open


@pytest.mark.parametrize("gain", [0.03, -0.03])
def test_a_gain_error_is_called_calibration_not_degumming(baseline, gain):
    data = scenario(103, gain_error=GainError(ONSET_DAY, gain))
    res = Detector({"belt-t": baseline}).process(data.windows, data.rejects)
    assert any(a.level == "alarm" for a in res.alerts)
    assert {a.cause for a in res.alerts} == {"calibration"}


def test_a_noisy_gappy_period_is_called_data_quality(baseline):
    fault_start, fault_end = pd.Timestamp(START) + pd.Timedelta(days=2), pd.Timestamp(START) + pd.Timedelta(days=6)
    data = scenario(104, data_fault=DataFault(start_day=2.0, days=4.0))
    res = Detector({"belt-t": baseline}).process(data.windows, data.rejects)
    during = [a for a in res.alerts if fault_start <= pd.Timestamp(a.t_raised) < fault_end]
    assert during and {a.cause for a in during} == {"data_quality"}
    # outside the fault the belt is healthy: watch at most, and never a degumming warning
    assert not [a for a in res.alerts if a.level in ("warning", "alarm") and a.cause != "data_quality"]
    fault = res.bins[(res.bins.bin_start >= fault_start + pd.Timedelta(hours=12)) & (res.bins.bin_start < fault_end)]
    assert (fault.alert_level != "ok").mean() > 0.9 and set(fault.cause) == {"data_quality"}


def test_out_of_domain_windows_are_not_degumming_and_feed_no_drift(baseline):
    data = scenario(105)
    w = data.windows.copy()
    late = times_ns(w.t_start) > pd.Timestamp(START).value + 4 * DAY_S * 1e9
    # operation at 2.5 times the commissioned amplitude: the raw stiffness changes (the belt is
    # nonlinear in M), but the baseline cannot say what it should be
    w.loc[late, "amplitude_mm"] = w.loc[late, "amplitude_mm"] * 2.5
    res = Detector({"belt-t": baseline}).process(w, data.rejects)
    ood = res.windows[~res.windows.in_baseline_domain]
    assert len(ood) and set(ood.cause.dropna()) == {"out_of_domain"}
    assert not [a for a in res.alerts if a.cause != "out_of_domain" and pd.Timestamp(a.t_raised) > pd.Timestamp(START) + pd.Timedelta(days=4)]
    after = res.bins[res.bins.bin_start >= pd.Timestamp(START) + pd.Timedelta(days=4, hours=1)]
    assert after.z.isna().all()  # no bin statistic from windows outside the domain
    assert after.cusum_softening.nunique() == 1 and after.cusum_stiffening.nunique() == 1


# --- resumption -----------------------------------------------------------------------------------

def test_daily_runs_resumed_from_json_give_the_same_results_as_one_run(baseline, degumming):
    _, data, whole = degumming
    t = times_ns(data.windows.t_start)
    tr = times_ns(data.rejects.t_start)
    start = pd.Timestamp(START).value
    state, windows, alerts = None, [], []
    for day in range(int(DAYS)):
        lo, hi = start + day * DAY_S * 1e9, start + (day + 1) * DAY_S * 1e9
        det = Detector({"belt-t": baseline}, state=state)
        res = det.process(data.windows[(t >= lo) & (t < hi)], data.rejects[(tr >= lo) & (tr < hi)])
        state = DetectorState.from_dict(json.loads(json.dumps(res.state.to_dict())))
        windows.append(res.windows)
        alerts.extend(alerts_from_jsonl(alerts_to_jsonl(res.alerts)))
    split = pd.concat(windows, ignore_index=True)
    for col in ("risk", "alert_level", "cause", "stiffness_change"):
        pd.testing.assert_series_equal(split[col], whole.windows[col], check_names=False)
    assert [a.to_record() for a in merge_alert_records(alerts)] == [a.to_record() for a in merge_alert_records(whole.alerts)]
    assert state.to_dict() == whole.state.to_dict()


def assert_nested_close(a, b, rtol=1e-9):
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for k in a:
            assert_nested_close(a[k], b[k], rtol)
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            assert_nested_close(x, y, rtol)
    elif isinstance(a, float):
        assert a == pytest.approx(b, rel=rtol, abs=1e-300)
    else:
        assert a == b


def test_streamed_batches_split_mid_bin_give_the_same_state_and_alerts(baseline, degumming):
    # the replay streams batches that may end inside a bin: the open bin is carried as sums,
    # so neither the state nor the alerts depend on where the batches were cut
    _, data, whole = degumming
    det = Detector({"belt-t": baseline})
    tr = times_ns(data.rejects.t_start)
    cuts = list(range(0, len(data.windows), 777)) + [len(data.windows)]
    t = times_ns(data.windows.t_start)
    for lo, hi in zip(cuts[:-1], cuts[1:]):
        r_lo = t[lo] if lo else -np.inf
        r_hi = t[hi] if hi < len(t) else np.inf
        det.update(data.windows.iloc[lo:hi], data.rejects[(tr >= r_lo) & (tr < r_hi)])
    streamed = det.finish()
    assert streamed.windows is None
    # sums grouped differently agree to rounding (1e-15 relative); everything discrete is equal
    assert_nested_close(streamed.state.to_dict(), whole.state.to_dict())
    assert [a.to_record() for a in streamed.alerts] == [a.to_record() for a in whole.alerts]
    pd.testing.assert_frame_equal(streamed.bins, whole.bins)


def test_a_batch_in_any_order_gives_the_results_of_one_in_time_order(baseline, degumming):
    # each bin is a contiguous slice of the time-sorted windows and rejects: shuffled input
    # must give the same windows (in time order), bins, alerts and state
    _, data, whole = degumming
    rng = np.random.default_rng(9)
    shuffled = Detector({"belt-t": baseline}).process(data.windows.sample(frac=1.0, random_state=rng),
                                                      data.rejects.sample(frac=1.0, random_state=rng))
    pd.testing.assert_frame_equal(shuffled.windows, whole.windows)
    pd.testing.assert_frame_equal(shuffled.bins, whole.bins)
    assert [a.to_record() for a in shuffled.alerts] == [a.to_record() for a in whole.alerts]
    assert shuffled.state.to_dict() == whole.state.to_dict()


def test_resuming_needs_the_same_parameters_and_newer_data(baseline, degumming):
    from monitor.detection.detector import DetectionParameters

    _, data, whole = degumming
    with pytest.raises(ConfigError):
        Detector({"belt-t": baseline}, DetectionParameters(isolation_weight=0.2), state=whole.state)
    with pytest.raises(InputDataError, match="older"):
        Detector({"belt-t": baseline}, state=whole.state).process(data.windows.head(50), data.rejects.head(0))


def test_a_baseline_learned_with_other_bins_is_refused(baseline):
    # a baseline's spread is that of its own bins (600 s bins: ~2x smaller per bin than hourly
    # ones), so using it with hourly evidence bins would understate the uncertainty
    from monitor.detection.detector import DetectionParameters
    from monitor.detection.drift import DriftParameters

    ten_minutes = replace(baseline, commissioning=replace(baseline.commissioning, bin_s=600.0))
    with pytest.raises(ConfigError, match="600 s bins"):
        Detector({"belt-t": ten_minutes})
    Detector({"belt-t": ten_minutes}, DetectionParameters(drift=DriftParameters(bin_s=600.0)))


def test_detection_adds_exactly_its_columns(degumming):
    from monitor.detection.detector import DETECTION_COLUMNS

    _, data, whole = degumming
    assert list(whole.windows.columns) == list(data.windows.columns) + list(DETECTION_COLUMNS)


def test_a_belt_without_baseline_falls_back_to_the_paper_with_a_caution(degumming):
    _, data, _ = degumming
    res = Detector().process(data.windows.head(300), None)
    assert len(res.notes) == 1 and "paper" in res.notes[0]
    assert res.windows.risk.between(0, 1).all()


def test_missing_columns_are_a_clear_error(baseline, degumming):
    _, data, _ = degumming
    with pytest.raises(InputDataError, match="corr_storage_loss"):
        Detector({"belt-t": baseline}).process(data.windows.drop(columns=["corr_storage_loss"]))
    with pytest.raises(InputDataError, match="t_end"):
        Detector({"belt-t": baseline}).process(data.windows.drop(columns=["t_end"]))
