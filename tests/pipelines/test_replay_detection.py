"""``belt-monitor replay --baseline``: detection wired into the replay, and ``make demo``.

The degumming recording is replayed once, by the demo (which is exactly ``belt-monitor replay
degumming.mcap --out DIR --baseline b1.json``), and every test of that run reads its outputs.
``degumming.mcap`` logs belt b1 every 6 hours while the debonded fraction grows by 1 %/day from
day 4; its bundled baseline ``b1.json`` was learned from the belt's simulated commissioning
week. Targets as in the evaluation: no warning while healthy, warning before 1 %, alarm before 2 %.
"""
import io
import json
from contextlib import redirect_stderr, redirect_stdout

import pandas as pd
import pytest

from pipelines.cli import main
from tests.helpers import FIXTURES

DEGUMMING = FIXTURES / "recordings" / "degumming.mcap"
BASELINE = FIXTURES / "baselines" / "b1.json"
HEALTHY = FIXTURES / "recordings" / "healthy.mcap"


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


def test_replay_without_baseline_uses_paper_laws_with_a_caution(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["replay", str(HEALTHY), "--out", str(out), "--no-results-mcap"]) == 0
    assert "caution: belt b1: no commissioning baseline" in capsys.readouterr().err
    assert "risk" in pd.read_parquet(out / "windows.parquet").columns
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stage"]["baselines"] == {"b1": "paper"} and "paper" in summary["stage"]["notes"][0]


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
