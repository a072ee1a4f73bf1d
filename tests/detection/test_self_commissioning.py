"""Belts without a baseline judged against their own first days, or against the paper with alerts capped.

Evaluation data: :mod:`monitor.datasets.evaluation` (hourly 5-minute bursts across the laws' domain,
temperature cycling 0-40 degC, 15 N force noise); the truth of a belt is the paper's refit laws, so
a healthy belt judged against the paper's specimen is judged against itself here: the paper's
own cap is tested on a belt whose rubber is 8 % stiffer than the specimen's.
"""
import pandas as pd
import pyarrow as pa
import pytest

from monitor.datasets import DAY_S, Degumming, EvaluationScenario, generate
from monitor.detection.detector import DetectionParameters, Detector
from monitor.detection.self_commissioning import SelfCommissioning, SelfCommissioningStage
from monitor.identification.frames import as_table, to_pandas
from monitor.times import times_ns

START = "2024-03-01T00:00:00+00:00"


def run(stage, data, days_per_batch=None):
    """The stage over the data in batches of ``days_per_batch`` days (one batch when None), as the replay runs it."""
    windows, rejects = as_table(data.windows), as_table(data.rejects)
    tw, tr = times_ns(data.windows.t_start), times_ns(data.rejects.t_start)
    start = pd.Timestamp(START).value
    edges = [tw.min(), tw.max() + 1] if days_per_batch is None else \
        [start + k * days_per_batch * DAY_S * 1e9 for k in range(int(30 / days_per_batch) + 2)]
    out = []
    for lo, hi in zip(edges, edges[1:]):
        w = windows.filter(pa.array((tw >= lo) & (tw < hi)))
        r = rejects.filter(pa.array((tr >= lo) & (tr < hi)))
        if w.num_rows or r.num_rows:
            out.append(stage.update(w, r))
            stage.take_rejects()
    out.append(stage.flush())
    result = stage.finish()
    return to_pandas(pa.concat_tables([t for t in out if t.num_rows])), result


@pytest.fixture(scope="module")
def healthy():
    return generate(EvaluationScenario(belt_id="belt-s", start=START, days=8, seed=31))


@pytest.fixture(scope="module")
def degumming():
    ramp = Degumming(onset_s=4 * DAY_S, rate_per_day=0.01, maximum=0.05)
    return ramp, generate(EvaluationScenario(belt_id="belt-s", start=START, days=9, seed=32, degumming=ramp))


def test_a_healthy_belt_is_commissioned_on_its_first_days_and_raises_no_warning(healthy):
    stage = SelfCommissioningStage(Detector())
    windows, result = run(stage, healthy)
    outcome = stage.outcomes["belt-s"]
    assert outcome.commissioned, outcome.reason
    span = pd.Timestamp(outcome.t_last) - pd.Timestamp(outcome.t_first)
    assert outcome.t_first.startswith("2024-03-01") and pd.Timedelta("70h") < span < pd.Timedelta("72h 5min")
    assert stage.baselines["belt-s"].origin == "self-commissioning"
    assert len(windows) == len(healthy.windows) - len(result.rejects)
    assert not [a for a in result.alerts if a.level in ("warning", "alarm")]
    assert any("judged against its own first 3 days" in n for n in result.notes)


def test_a_degumming_after_the_first_days_is_seen_against_them(degumming):
    ramp, data = degumming
    stage = SelfCommissioningStage(Detector())
    _, result = run(stage, data)
    assert stage.outcomes["belt-s"].commissioned
    raised = [a for a in result.alerts if a.level in ("warning", "alarm")]
    assert raised and {a.cause for a in raised} == {"degumming"}
    first = min(raised, key=lambda a: a.t_raised)
    assert first.t_raised > "2024-03-05"  # after the onset (day 4), not in the commissioning days


def test_batches_of_a_day_give_the_windows_and_alerts_of_one_batch(degumming):
    _, data = degumming
    one_w, one = run(SelfCommissioningStage(Detector()), data)
    daily_w, daily = run(SelfCommissioningStage(Detector()), data, days_per_batch=1)
    pd.testing.assert_frame_equal(one_w.reset_index(drop=True), daily_w.reset_index(drop=True))
    assert [a.to_record() for a in one.alerts] == [a.to_record() for a in daily.alerts]


def test_a_recording_shorter_than_the_period_keeps_the_paper_with_its_cap(healthy):
    short = generate(EvaluationScenario(belt_id="belt-s", start=START, days=2, seed=33))
    stage = SelfCommissioningStage(Detector(), SelfCommissioning(days=3))
    _, result = run(stage, short)
    outcome = stage.outcomes["belt-s"]
    assert not outcome.commissioned and "fewer than the 3 days" in outcome.reason
    assert stage.baselines == {}
    assert stage.baseline_for("belt-s").is_fallback
    assert [n for n in result.notes if "not commissioned on its own first days" in n]
    assert not [n for n in result.notes if "no commissioning baseline for this belt" in n]  # one note, not two


def test_too_few_bins_with_data_keep_the_paper():
    sparse = generate(EvaluationScenario(belt_id="belt-s", start=START, days=5, seed=34, burst_interval_s=8 * 3600))
    stage = SelfCommissioningStage(Detector())
    run(stage, sparse)
    outcome = stage.outcomes["belt-s"]
    assert not outcome.commissioned
    assert 9 <= outcome.n_bins < 12  # a burst every 8 h over 3 days
    assert f"in {outcome.n_bins} bins, fewer than the 12" in outcome.reason


def test_a_belt_with_its_own_baseline_is_not_recommissioned(healthy):
    from monitor.detection.commissioning import fit_baseline

    own = fit_baseline(healthy.windows, rejects=healthy.rejects)
    stage = SelfCommissioningStage(Detector({"belt-s": own}))
    run(stage, healthy)
    assert stage.outcomes == {} and stage.baseline_for("belt-s") is own


def test_against_the_paper_alerts_go_no_higher_than_the_cap():
    """A belt whose rubber follows the paper's printed laws (docs/physics.md §3), not the refit laws of the
    paper's baseline: it differs from the specimen at once; the cap holds its alerts at watch."""
    data = generate(EvaluationScenario(belt_id="belt-p", start=START, days=3, seed=35, law_source="printed"))
    capped = Detector().process(data.windows, data.rejects)
    uncapped = Detector(parameters=DetectionParameters(fallback_max_level="alarm")).process(data.windows, data.rejects)
    assert {a.level for a in uncapped.alerts} & {"warning", "alarm"}  # what the cap prevents
    assert {a.level for a in capped.alerts} == {"watch"}
    assert set(capped.windows.alert_level) <= {"ok", "watch"}
