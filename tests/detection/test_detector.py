"""The detector end to end: smaller versions of the evaluation (a) healthy, (b) degumming, (e) gain error
and bad data, with the same thresholds as the benchmark; out-of-domain operation; exact resumption
from a saved state; the columns it adds and the fallback to the paper's laws.

Evaluation data: :mod:`monitor.datasets.evaluation` (hourly 5-minute bursts across the laws' domain,
temperature cycling 0-40 degC, 15 N force noise), the belt commissioned on its own healthy week.
"""
import json
from dataclasses import replace

import numpy as np
import pandas as pd
import pyarrow as pa
import pytest

from monitor.datasets import DAY_S, Degumming, EvaluationScenario, Fault, generate
from monitor.detection.alerts import alerts_from_jsonl, alerts_to_jsonl, merge_alert_records
from monitor.detection.columns import DETECTION_COLUMNS
from monitor.detection.commissioning import fit_baseline
from monitor.detection.detector import DetectionParameters, Detector
from monitor.detection.drift import DriftParameters
from monitor.detection.observables import OBSERVABLES
from monitor.detection.state import DetectorState
from monitor.errors import ConfigError, InputDataError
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
    data = scenario(103, faults=(Fault.of("gain", start_s=ONSET_DAY * DAY_S, gain=gain),))
    res = Detector({"belt-t": baseline}).process(data.windows, data.rejects)
    assert any(a.level == "alarm" for a in res.alerts)
    assert {a.cause for a in res.alerts} == {"calibration"}


def test_a_noisy_gappy_period_is_called_data_quality(baseline):
    fault_start, fault_end = pd.Timestamp(START) + pd.Timedelta(days=2), pd.Timestamp(START) + pd.Timedelta(days=6)
    bad_data = (Fault.of("noise", 2 * DAY_S, 4 * DAY_S, "tension", std=150.0),  # ten times the belt's own noise
                Fault.of("dropout", 2 * DAY_S, 4 * DAY_S, "both", loss_probability=0.3, gap_probability=0.5))
    data = scenario(104, faults=bad_data)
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


def test_a_hot_spell_beyond_the_commissioning_temperatures_is_one_domain_episode():
    """Commissioned at 10-30 degC, then ten days whose afternoons reach 39 degC: the domain channel stays
    raised through the cool nights (one episode), where leaving after three quiet bins gives one a day."""
    com = generate(EvaluationScenario(belt_id="belt-h", start="2024-06-01T00:00:00Z", days=7, seed=61,
                                      temperature_mean_C=20.0, temperature_swing_C=10.0))
    baseline = fit_baseline(com.windows, rejects=com.rejects)
    hot = generate(EvaluationScenario(belt_id="belt-h", start="2024-06-08T00:00:00Z", days=10, seed=62,
                                      temperature_mean_C=25.0, temperature_swing_C=14.0))

    def domain_episodes(parameters):
        res = Detector({"belt-h": baseline}, parameters).process(hot.windows, hot.rejects)
        assert {a.cause for a in res.alerts} <= {"out_of_domain"}
        return [a for a in res.alerts if a.cause == "out_of_domain"]

    flapping = domain_episodes(replace(DetectionParameters(), domain=replace(DetectionParameters().domain,
                                                                             persist_leave=3)))
    assert len(flapping) >= 7  # one per hot afternoon, as before
    episodes = domain_episodes(DetectionParameters())
    assert len(episodes) == 1 and episodes[0].level == "watch"
    assert pd.Timestamp(episodes[0].t_first) < pd.Timestamp("2024-06-09T00:00:00Z")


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


def test_streamed_batches_split_mid_bin_give_the_same_windows_state_and_alerts(baseline, degumming):
    # the replay streams batches that may end inside a bin: the open bin is carried as sums and
    # its windows wait until it completes, so neither the windows' columns, nor the state, nor the
    # alerts depend on where the batches were cut
    _, data, whole = degumming
    det = Detector({"belt-t": baseline})
    tr = times_ns(data.rejects.t_start)
    cuts = list(range(0, len(data.windows), 777)) + [len(data.windows)]
    t = times_ns(data.windows.t_start)
    handed_out = []
    for lo, hi in zip(cuts[:-1], cuts[1:]):
        r_lo = t[lo] if lo else -np.inf
        r_hi = t[hi] if hi < len(t) else np.inf
        handed_out.append(det.update(data.windows.iloc[lo:hi], data.rejects[(tr >= r_lo) & (tr < r_hi)]))
    handed_out.append(det.flush())
    streamed = det.finish()
    assert streamed.windows is None
    windows = pd.concat([w for w in handed_out if len(w)], ignore_index=True)
    pd.testing.assert_frame_equal(windows, whole.windows, check_exact=False, rtol=1e-12)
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


def test_input_of_many_chunks_gives_the_results_of_one_chunk(baseline, degumming):
    # a frame concatenated from many pieces holds its strings in many arrow chunks (as a replay's
    # merged batches do): detection combines them, and its results do not depend on them
    _, data, whole = degumming
    pieces = pd.concat([data.windows.iloc[i:i + 13] for i in range(0, len(data.windows), 13)], ignore_index=True)
    assert pa.Table.from_pandas(pieces).column("belt_id").num_chunks > 100
    chunked = Detector({"belt-t": baseline}).process(pieces, data.rejects)
    pd.testing.assert_frame_equal(chunked.windows, whole.windows)
    pd.testing.assert_frame_equal(chunked.bins, whole.bins)
    assert [a.to_record() for a in chunked.alerts] == [a.to_record() for a in whole.alerts]
    assert chunked.state.to_dict() == whole.state.to_dict()


def test_resuming_needs_the_same_parameters_and_newer_data(baseline, degumming):
    _, data, whole = degumming
    with pytest.raises(ConfigError):
        Detector({"belt-t": baseline}, DetectionParameters(isolation_weight=0.2), state=whole.state)
    with pytest.raises(InputDataError, match="older"):
        Detector({"belt-t": baseline}, state=whole.state).process(data.windows.head(50), data.rejects.head(0))


def test_a_baseline_learned_with_other_bins_is_refused(baseline):
    # a baseline's spread is that of its own bins (600 s bins: ~2x smaller per bin than hourly
    # ones), so using it with hourly evidence bins would understate the uncertainty
    ten_minutes = replace(baseline, commissioning=replace(baseline.commissioning, bin_s=600.0))
    with pytest.raises(ConfigError, match="600 s bins"):
        Detector({"belt-t": ten_minutes})
    Detector({"belt-t": ten_minutes}, DetectionParameters(drift=DriftParameters(bin_s=600.0)))


def test_detection_adds_exactly_its_columns(degumming):
    _, data, whole = degumming
    assert list(whole.windows.columns) == list(data.windows.columns) + list(DETECTION_COLUMNS)


def test_the_bins_frame_has_its_columns_in_order_and_times_in_utc(degumming):
    _, _, whole = degumming
    per_observable = [key.format(name) for name in OBSERVABLES for key in
                      ("dev_{}", "dev_{}_se", "baseline_{}_sd", "baseline_{}", "measured_{}", "ewma_{}", "ewma_{}_se")]
    columns = list(whole.bins.columns)
    assert columns[:7] == ["belt_id", "bin_start", "t_first", "t_last", "n_windows", "n_rejects", "n_out_of_domain"]
    assert columns[7:7 + len(per_observable)] == per_observable and columns[-1] == "complete"
    assert all(str(whole.bins[c].dtype) == "datetime64[ns, UTC]" for c in ("bin_start", "t_first", "t_last"))
    assert (whole.bins["t_first"] >= whole.bins["bin_start"]).all() and not whole.bins["complete"].iloc[-1]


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
