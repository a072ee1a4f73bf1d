"""The verdict on a belt: evidence, baseline source, action, projection and the data block."""
import math

import numpy as np
import pandas as pd
import pytest

from monitor.datasets import DAY_S, Degumming, EvaluationScenario, generate
from monitor.detection.cause import debonded_fraction
from monitor.detection.commissioning import fit_baseline
from monitor.detection.detector import Detector
from monitor.detection.verdict import VerdictPolicy, belt_verdict, project_loss

START = pd.Timestamp("2024-03-01T00:00:00Z")
OWN = {"kind": "learned", "origin": "commissioning", "commissioning_period": ["2024-02-01T00:00:00Z",
                                                                              "2024-02-08T00:00:00Z"],
       "commissioning_windows": 1200, "commissioning_bins": 168}
SELF = dict(OWN, origin="self-commissioning")
PAPER = {"kind": "paper"}
COUNTS = {"windows": 900, "rejects": 100, "reject_reasons": {"storage_not_above_relaxed": 60, "low_snr": 40}}


def bins_frame(hours: int, level="ok", cause=None, change=0.0, se=0.002) -> pd.DataFrame:
    t = START + pd.to_timedelta(np.arange(hours), unit="h")
    return pd.DataFrame({"bin_start": t, "t_last": t + pd.Timedelta("5min"), "n_windows": 10,
                         "stiffness_change": change, "stiffness_change_se": se, "rubber_share": 0.6,
                         "alert_level": level, "cause": cause})


@pytest.mark.parametrize("source", [OWN, SELF, PAPER])
def test_too_little_data_is_insufficient_and_never_no_action(source):
    v = belt_verdict("b", bins_frame(5), [], source, COUNTS, bin_s=3600)
    assert v.evidence == "insufficient" and v.evidence_hours == 5.0 and v.required_hours == 12.0
    assert "No action" not in v.action and "5.0 h of accepted data" in v.action
    assert v.headline.startswith("NOT ENOUGH DATA")


def test_enough_quiet_data_against_commissioning_is_no_action():
    v = belt_verdict("b", bins_frame(24), [], OWN, COUNTS, bin_s=3600)
    assert (v.level, v.evidence, v.baseline, v.headline) == ("ok", "sufficient", "own", "OK")
    assert v.action == "No action: the belt behaves as it did at commissioning."
    assert v.commissioning == {"from": "2024-02-01T00:00:00Z", "to": "2024-02-08T00:00:00Z", "windows": 1200,
                               "bins": 168}


def test_a_self_commissioned_belt_says_what_it_cannot_see():
    v = belt_verdict("b", bins_frame(48), [], SELF, COUNTS, bin_s=3600)
    assert v.baseline == "self-commissioned"
    assert "own first days" in v.action and "cannot be seen" in v.action
    assert any("damage already present then" in s for s in v.statements)


def test_against_the_paper_nothing_is_stated_or_excluded():
    quiet = belt_verdict("b", bins_frame(48), [], PAPER, COUNTS, bin_s=3600)
    watched = belt_verdict("b", bins_frame(48, "watch", "degumming"), [], PAPER, COUNTS, bin_s=3600)
    for v in (quiet, watched):
        assert v.baseline == "paper" and "No action" not in v.action
        assert "No damage can be stated or excluded" in v.action
        assert v.headline.endswith("(no baseline of its own)")


def test_the_data_block_counts_and_explains_the_rejects():
    v = belt_verdict("b", bins_frame(24), [], OWN, COUNTS, bin_s=3600, data_lost=True, lost_lines=["cut at byte 9"])
    d = v.data
    assert (d["windows"], d["rejects"], d["reject_fraction"], d["lost"], d["lost_lines"]) == (
        900, 100, 0.1, True, ["cut at byte 9"])
    assert [r["reason"] for r in d["reject_reasons"]] == ["storage_not_above_relaxed", "low_snr"]
    assert d["reject_reasons"][0]["fraction"] == 0.06 and "relaxed modulus" in d["reject_reasons"][0]["meaning"]
    assert v.to_dict()["data"] == d and "belt_id" not in v.to_dict()


def _degumming_bins(rate_per_day: float, days: float, noise: float, seed: int) -> pd.DataFrame:
    """Hourly bins of a belt losing ``rate_per_day`` of its rubber's stiffness, measured with ``noise`` (log se)."""
    rng = np.random.default_rng(seed)
    hours = int(days * 24)
    frame = bins_frame(hours, "warning", "degumming", se=noise)
    d = rate_per_day * np.arange(hours) / 24.0
    s0 = 0.6  # the rubber's share of the healthy stiffness
    ratio = 1.0 - s0 * d  # k / k0
    frame["stiffness_change"] = np.log(ratio) + rng.normal(0.0, noise, hours)
    frame["rubber_share"] = 1.0 - (1.0 - s0) / ratio
    return frame


def test_the_projection_brackets_the_day_the_loss_reaches_the_target():
    """0.5 %/day from day 0: 5 % on day 10. The 95 % interval of 100 seeded campaigns should hold it about 95
    times (binomial sd 2.2): at least 88."""
    held = 0
    for seed in range(100):
        frame = _degumming_bins(0.005, days=4.0, noise=0.004, seed=seed)
        p = project_loss(frame, [], VerdictPolicy())
        assert p is not None and p.rate_percent_per_day == pytest.approx(0.5, abs=5 * p.rate_se_percent_per_day)
        truth = START + pd.Timedelta(days=10) + pd.Timedelta("5min")
        held += pd.Timestamp(p.earliest) <= truth <= pd.Timestamp(p.latest)
    assert 88 <= held <= 100


def test_no_projection_without_a_significant_rate():
    frame = _degumming_bins(0.0, days=2.0, noise=0.004, seed=1)
    assert project_loss(frame, [], VerdictPolicy()) is None
    v = belt_verdict("b", frame, [], OWN, COUNTS, bin_s=3600)
    assert v.projection is None and "No trend can be measured yet" in v.action


def test_a_projection_is_in_the_action_and_the_statements():
    frame = _degumming_bins(0.005, days=4.0, noise=0.002, seed=3)
    v = belt_verdict("b", frame, [], OWN, COUNTS, bin_s=3600)
    assert v.projection is not None
    assert f"Plan it before {v.projection.earliest[:10]}" in v.action
    assert any(s.startswith("At the current rate") and v.projection.latest[:10] in s for s in v.statements)


def test_the_debonded_fraction_of_the_synthetic_bins_is_the_truth():
    frame = _degumming_bins(0.005, days=1.0, noise=0.0, seed=0)
    d = [debonded_fraction(c, s)[0] for c, s in zip(frame.stiffness_change, frame.rubber_share)]
    assert np.allclose(d, 0.005 * np.arange(24) / 24.0, atol=1e-12)


@pytest.fixture(scope="module")
def detected():
    """A commissioned belt degumming from day 2 at 1 %/day, detected: the verdict of a real run."""
    com = generate(EvaluationScenario(belt_id="belt-v", start="2024-02-22T00:00:00Z", days=7, seed=41))
    baseline = fit_baseline(com.windows, rejects=com.rejects)
    ramp = Degumming(onset_s=2 * DAY_S, rate_per_day=0.01, maximum=0.05)
    data = generate(EvaluationScenario(belt_id="belt-v", start="2024-03-01T00:00:00Z", days=6, seed=42, degumming=ramp))
    return baseline, Detector({"belt-v": baseline}).process(data.windows, data.rejects)


def test_the_verdict_of_a_degumming_run_projects_from_its_alerts(detected):
    baseline, result = detected
    v = belt_verdict("belt-v", result.bins, list(result.alerts), baseline.describe(), COUNTS, bin_s=3600)
    assert v.level in ("warning", "alarm") and v.cause == "degumming" and v.baseline == "own"
    assert v.projection is not None
    # truth: d = 1 %/day from day 2, so 5 % on day 7 (2024-03-08)
    assert v.projection.rate_percent_per_day == pytest.approx(1.0, abs=max(0.25, 3 * v.projection.rate_se_percent_per_day))
    assert not math.isnan(v.projection.loss_now_percent)
