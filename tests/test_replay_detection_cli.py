"""``belt-monitor replay --baseline``: detection wired into the replay, and ``make demo``."""
import json
from pathlib import Path

import pandas as pd
import pytest

from monitor.cli import main

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"
DEGUMMING = FIXTURES / "recordings" / "degumming.mcap"
BASELINE = FIXTURES / "baselines" / "b1.json"


def test_replay_with_baseline_detects_degumming(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["replay", str(DEGUMMING), "--out", str(out), "--baseline", str(BASELINE), "--no-results-mcap"]) == 0
    err = capsys.readouterr().err
    assert "caution" not in err
    windows = pd.read_parquet(out / "windows.parquet")
    assert {"risk", "alert_level", "cause"} <= set(windows.columns)
    assert windows["risk"].between(0, 1).all()
    alerts = [json.loads(line) for line in (out / "alerts.jsonl").read_text().splitlines()]
    assert {"warning", "alarm"} <= {a["level"] for a in alerts if a["cause"] == "degumming"}
    truth = pd.read_parquet(DEGUMMING.with_name("degumming.truth.parquet"))
    onset = truth.loc[truth["stiffness_loss"] > 0, "time"].min()
    first_warning = min(pd.Timestamp(a["t_raised"]) for a in alerts if a["level"] in ("warning", "alarm"))
    assert first_warning > onset  # no warning while the belt is healthy
    # the debonded fraction estimated from the last hour matches the simulated one
    latest = alerts[-1]["evidence"]["latest"]
    at_end = truth.loc[truth["time"] <= pd.Timestamp(alerts[-1]["t_last"]), "stiffness_loss"].iloc[-1]
    estimate, se = latest["current_rubber_stiffness_loss_percent"], latest["current_rubber_stiffness_loss_se_percent"]
    assert abs(estimate - 100 * at_end) < 4 * se + 0.005  # 4 se, plus the 0.001 % rounding of the evidence
    summary = json.loads((out / "summary.json").read_text())
    assert summary["belts"]["b1"]["counts"]["alerts"] == len(alerts)
    assert (out / "report.html").read_text().startswith("<!DOCTYPE html>")


def test_replay_without_baseline_uses_paper_laws_with_a_caution(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["replay", str(FIXTURES / "recordings" / "healthy.mcap"), "--out", str(out), "--no-results-mcap"]) == 0
    assert "caution: belt b1: no commissioning baseline" in capsys.readouterr().err
    assert "risk" in pd.read_parquet(out / "windows.parquet").columns


def test_no_detection_is_identification_only(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["replay", str(FIXTURES / "recordings" / "healthy.mcap"), "--out", str(out), "--no-detection", "--quiet"]) == 0
    assert "risk" not in pd.read_parquet(out / "windows.parquet").columns
    assert not (out / "alerts.jsonl").exists()
    assert main(["replay", str(DEGUMMING), "--out", str(out), "--no-detection", "--baseline", str(BASELINE)]) == 2


def test_demo_prints_where_the_report_is(tmp_path, capsys):
    from pipelines.demo import main as demo_main

    assert demo_main([str(tmp_path / "demo")]) == 0
    out = capsys.readouterr().out
    report = tmp_path / "demo" / "report.html"
    assert f"The maintenance report is at: {report.resolve()}" in out and report.exists()
    assert "belt b1 now: alarm (degumming)" in out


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
    assert main(["replay", str(FIXTURES / "recordings" / "healthy.mcap"), "--out", str(out), option, str(bad)]) == 3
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
