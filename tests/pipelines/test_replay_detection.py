"""``belt-monitor replay --baseline``: detection wired into the replay, and ``make demo``.

The degumming recording is replayed once, by the demo (which is exactly ``belt-monitor replay
degumming.mcap --out DIR --baseline b1.json``), and every test of that run reads its outputs.
``degumming.mcap`` logs belt b1 every 6 hours while the debonded fraction grows by 1 %/day from
day 4; its bundled baseline ``b1.json`` was learned from the belt's simulated commissioning
week. Targets as in the evaluation: no warning while healthy, warning before 1 %, alarm before 2 %.
"""
import io
import json
import re
from contextlib import redirect_stderr, redirect_stdout

import numpy as np
import pandas as pd
import pytest

from monitor.detection import baselines_from_json
from pipelines.cli import main
from tests.helpers import FIXTURES

DEGUMMING = FIXTURES / "recordings" / "degumming.mcap"
BASELINE = FIXTURES / "baselines" / "b1.json"
HEALTHY = FIXTURES / "recordings" / "healthy.mcap"
SENSOR_FAULT = FIXTURES / "recordings" / "sensor_fault.mcap"


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    """``make demo`` into a temporary directory: (exit status, output directory, stdout, stderr)."""
    from pipelines.demo import main as demo_main

    out = tmp_path_factory.mktemp("demo") / "demo"
    stdout, stderr = io.StringIO(), io.StringIO()
    with redirect_stdout(stdout), redirect_stderr(stderr):
        status = demo_main([str(out)])
    return status, out, stdout.getvalue(), stderr.getvalue()


@pytest.fixture(scope="module")
def alerts(demo_run):
    return [json.loads(line) for line in (demo_run[1] / "alerts.jsonl").read_text().splitlines()]


@pytest.fixture(scope="module")
def truth():
    return pd.read_parquet(DEGUMMING.with_name("degumming.truth.parquet"))


def loss_when(truth: pd.DataFrame, iso: str) -> float:
    return float(truth.loc[truth.time <= pd.Timestamp(iso), "stiffness_loss"].iloc[-1])


def test_demo_prints_where_the_report_is(demo_run):
    status, out, stdout, stderr = demo_run
    assert status == 0
    report = out / "report.html"
    assert f"The maintenance report is at: {report.resolve()}" in stdout and report.exists()
    assert "belt b1 now: alarm (degumming)" in stdout
    assert "caution" not in stderr and "belt b1:" in stderr  # the replay's summary, no paper-law caution


def test_the_degumming_is_detected_in_time_and_named(alerts, truth):
    first_warning = min(a["t_raised"] for a in alerts if a["level"] in ("warning", "alarm"))
    first_alarm = min(a["t_raised"] for a in alerts if a["level"] == "alarm")
    onset = truth.loc[truth["stiffness_loss"] > 0, "time"].min()
    assert pd.Timestamp(first_warning) > onset  # no warning while the belt is healthy
    assert loss_when(truth, first_warning) < 0.01 and loss_when(truth, first_alarm) < 0.02
    assert {a["cause"] for a in alerts} == {"degumming"}
    assert all({"belt_id", "level", "cause", "t_first", "t_last", "evidence"} <= set(a) for a in alerts)


def test_the_estimated_loss_matches_the_simulated_one(alerts, truth):
    # the debonded fraction estimated from the last hour against the simulated one
    latest = alerts[-1]["evidence"]["latest"]
    at_end = loss_when(truth, alerts[-1]["t_last"])
    estimate, se = latest["current_rubber_stiffness_loss_percent"], latest["current_rubber_stiffness_loss_se_percent"]
    assert abs(estimate - 100 * at_end) < 4 * se + 0.005  # 4 se, plus the 0.001 % rounding of the evidence


def test_replay_outputs_carry_the_detection_columns_and_files(demo_run, alerts):
    out = demo_run[1]
    windows = pd.read_parquet(out / "windows.parquet")
    assert windows.risk.between(0, 1).all()
    assert set(windows.alert_level) <= {"ok", "watch", "warning", "alarm"}
    assert set(windows.cause.dropna()) <= {"degumming"} and windows.cause.isna().any()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stage"]["alerts"]["b1"] == summary["belts"]["b1"]["counts"]["alerts"] == len(alerts) > 0
    assert summary["stage"]["baselines"] == {"b1": "learned"} and not summary["stage"]["notes"]
    assert (out / "report.html").read_text().startswith("<!DOCTYPE html>")
    for name in ("detection_state.json", "bins.parquet", "results.mcap"):
        assert (out / name).stat().st_size > 0


def test_a_recording_of_an_hour_says_how_long_it_is_in_hours(tmp_path, capsys):
    """Under a day, the caution gives the recording's length in hours, not as 0.0 days."""
    assert main(["replay", str(SENSOR_FAULT), "--out", str(tmp_path / "out"), "--no-results-mcap", "--quiet"]) == 0
    err = capsys.readouterr().err
    held = re.search(r"the recording holds ([0-9.]+) (hours|days) of it", err)
    assert held is not None and held.group(2) == "hours" and 0.5 < float(held.group(1)) < 24


def test_a_short_healthy_log_without_baseline_is_judged_against_the_paper_and_raises_no_warning(tmp_path, capsys):
    """Two days: too short to commission on its own first three; against the paper's specimen at most watch."""
    out = tmp_path / "out"
    assert main(["replay", str(HEALTHY), "--out", str(out), "--no-results-mcap"]) == 0
    err = capsys.readouterr().err
    assert "caution: belt b1: not commissioned on its own first days (the recording holds 1.9 days" in err
    assert "b1: OK (no baseline of its own)" in err and "No damage can be stated or excluded" in err
    windows = pd.read_parquet(out / "windows.parquet")
    assert set(windows.alert_level) <= {"ok", "watch"}
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stage"]["baselines"] == {"b1": "paper"}
    assert not summary["stage"]["self_commissioning"]["b1"]["commissioned"]
    verdict = summary["belts"]["b1"]["verdict"]
    assert verdict["baseline"] == "paper" and verdict["level"] in ("ok", "watch")
    assert "No action" not in verdict["action"] and not (out / "baseline.json").exists()


def test_a_degumming_log_without_baseline_is_seen_against_its_own_first_days(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["replay", str(DEGUMMING), "--out", str(out), "--no-results-mcap"]) == 0
    err = capsys.readouterr().err
    assert "judged against its own first 3 days (2024-03-01 00:00 to 2024-03-03 18:03 UTC" in err
    summary = json.loads((out / "summary.json").read_text())
    verdict = summary["belts"]["b1"]["verdict"]
    assert verdict["baseline"] == "self-commissioned" and verdict["evidence"] == "sufficient"
    assert verdict["level"] in ("warning", "alarm") and verdict["cause"] == "degumming"
    assert verdict["commissioning"]["from"].startswith("2024-03-01") and verdict["commissioning"]["bins"] == 12
    assert f"b1: {verdict['headline']}" in err and verdict["action"] in err
    alerts = [json.loads(line) for line in (out / "alerts.jsonl").read_text().splitlines()]
    raised = [a for a in alerts if a["level"] in ("warning", "alarm")]
    assert raised and {a["cause"] for a in raised} == {"degumming"}
    assert min(a["t_raised"] for a in raised) > "2024-03-05"  # after the onset on day 4
    # the baseline it learned is written, and resuming needs it
    learned = baselines_from_json((out / "baseline.json").read_text())
    assert learned["b1"].origin == "self-commissioning"
    assert summary["outputs"]["baseline"] == "baseline.json"


def test_the_rubbers_daily_ratios_follow_the_degumming(tmp_path):
    """degumming.mcap: d rises 1 %/day from day 4 to 6 % (its truth file); days 11-12 hold d = 6 % with
    dissipation gain 1, so their ratios are 0.94, 0.94, 1.06; the first days read 1 (they are the
    self-commissioned reference)."""
    out = tmp_path / "out"
    assert main(["replay", str(DEGUMMING), "--out", str(out), "--quiet"]) == 0
    drift = pd.read_parquet(out / "drift.parquet")
    assert len(drift) == 12 and (drift.reference == "commissioning").all()
    first, last = drift.iloc[:4], drift.iloc[-2:]
    for name, truth in (("E_m1_ratio", 0.94), ("E_m2_ratio", 0.94), ("eta_m_ratio", 1.06)):
        assert (np.abs(last[name] - truth) < 3.5 * last[f"{name}_se"]).all(), (name, last[name].tolist())
        assert (np.abs(first[name] - 1.0) < 3.5 * first[f"{name}_se"]).all(), (name, first[name].tolist())
    ramp = drift.iloc[4:10]
    assert ramp.note.str.contains("do not fit one set of ratios").all()  # d moves 1 % within each of those days
    from mcap.reader import make_reader

    with open(out / "results.mcap", "rb") as fh:
        topics = {c.topic for c in make_reader(fh).get_summary().channels.values()}
    assert {"/belt/b1/rubber/E_m1_ratio", "/belt/b1/rubber/E_m2_ratio", "/belt/b1/rubber/eta_m_ratio"} <= topics


def test_a_short_recording_says_there_is_not_enough_data(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["replay", str(SENSOR_FAULT), "--out", str(out), "--baseline", str(BASELINE),
                 "--no-results-mcap"]) == 0
    verdict = json.loads((out / "summary.json").read_text())["belts"]["b1"]["verdict"]
    assert verdict["evidence"] == "insufficient" and verdict["evidence_hours"] == 1.0
    assert "No action" not in verdict["action"] and "1.0 h of accepted data" in verdict["action"]
    assert verdict["data"]["rejects"] == 113 and verdict["data"]["reject_fraction"] == pytest.approx(113 / 347, abs=1e-4)
    assert "NOT ENOUGH DATA" in capsys.readouterr().err


def test_no_detection_is_identification_only(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["replay", str(HEALTHY), "--out", str(out), "--no-detection", "--quiet"]) == 0
    assert "risk" not in pd.read_parquet(out / "windows.parquet").columns
    assert not (out / "alerts.jsonl").exists()
    assert main(["replay", str(DEGUMMING), "--out", str(out), "--no-detection", "--baseline", str(BASELINE)]) == 2


@pytest.mark.parametrize("option,content", [
    ("--state", b"[]"),
    ("--state", b'{"schema_version": 1, "parameters": {}, "belts": []}'),
    ("--state", b'{"schema_version": 1, "parameters": {}, "belts": {"b1": []}}'),
    ("--state", b"\xff\xfe not text"),
    ("--state", None),  # a directory where the file should be
    ("--baseline", b'{"kind": "belt-monitor baseline", "schema_version": 1, "belts": []}'),
    ("--baseline", b'{"kind": "belt-monitor baseline", "schema_version": 1, "belts": {"b1": []}}'),
])
def test_a_malformed_state_or_baseline_is_exit_3_with_one_line(tmp_path, capsys, option, content):
    bad = tmp_path / "bad.json"
    if content is None:
        bad.mkdir()
    else:
        bad.write_bytes(content)
    out = tmp_path / "out"
    assert main(["replay", str(HEALTHY), "--out", str(out), option, str(bad)]) == 3
    err = capsys.readouterr().err.strip()
    assert "bad.json" in err and len(err.splitlines()) == 1 and "Traceback" not in err
    assert not out.exists() or not any(out.iterdir())


def test_a_baseline_with_other_bins_than_the_detector_is_exit_2(tmp_path, capsys):
    data = json.loads(BASELINE.read_text())
    for entry in data["belts"].values():
        entry["commissioning"]["bin_s"] = 600.0
    other = tmp_path / "b600.json"
    other.write_text(json.dumps(data))
    assert main(["replay", str(DEGUMMING), "--out", str(tmp_path / "out"), "--baseline", str(other)]) == 2
    err = capsys.readouterr().err.strip()
    assert "600 s bins" in err and len(err.splitlines()) == 1
