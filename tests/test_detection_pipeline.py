"""Detection in the replay, on the bundled recordings (simulated, with their truth), and the
``baseline fit`` command.

The bundled baseline ``fixtures/baselines/b1.json`` was learned from belt b1's simulated
commissioning week; ``degumming.mcap`` logs that belt every 6 hours while the debonded
fraction grows by 1 %/day from day 4. Targets as in the evaluation: warning before 1 %, alarm
before 2 %; no warning on the healthy recording.
"""
import json
from pathlib import Path

import pandas as pd
import pytest

from monitor.cli import main
from pipelines.detect import DEMO, DetectionStage, read_baselines
from pipelines.replay import replay

RECORDINGS = Path(__file__).resolve().parent.parent / "fixtures" / "recordings"


@pytest.fixture(scope="module")
def degumming_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("degumming")
    replay([DEMO["recording"]], out, window_sink=DetectionStage.from_files(DEMO["baseline"], stream=None), progress=False)
    return out


def loss_when(truth: pd.DataFrame, iso: str) -> float:
    return float(truth.loc[truth.time <= pd.Timestamp(iso), "stiffness_loss"].iloc[-1])


def test_replay_with_a_baseline_detects_the_degumming_in_time(degumming_run):
    truth = pd.read_parquet(RECORDINGS / "degumming.truth.parquet")
    alerts = [json.loads(line) for line in (degumming_run / "alerts.jsonl").read_text().splitlines()]
    warning = min(a["t_raised"] for a in alerts if a["level"] in ("warning", "alarm"))
    alarm = min(a["t_raised"] for a in alerts if a["level"] == "alarm")
    assert loss_when(truth, warning) < 0.01 and loss_when(truth, alarm) < 0.02
    assert {a["cause"] for a in alerts} == {"degumming"}
    assert all({"belt_id", "level", "cause", "t_first", "t_last", "evidence"} <= set(a) for a in alerts)


def test_replay_outputs_carry_the_detection_columns_and_files(degumming_run):
    windows = pd.read_parquet(degumming_run / "windows.parquet")
    assert windows.risk.between(0, 1).all()
    assert set(windows.alert_level) <= {"ok", "watch", "warning", "alarm"}
    assert set(windows.cause.dropna()) <= {"degumming"} and windows.cause.isna().any()
    summary = json.loads((degumming_run / "summary.json").read_text())
    assert summary["stage"]["alerts"]["b1"] == summary["belts"]["b1"]["counts"]["alerts"] > 0
    assert summary["stage"]["baselines"] == {"b1": "learned"} and not summary["stage"]["notes"]
    for name in ("report.html", "detection_state.json", "bins.parquet"):
        assert (degumming_run / name).stat().st_size > 0


def test_healthy_recording_raises_no_warning(tmp_path):
    replay([RECORDINGS / "healthy.mcap"], tmp_path, window_sink=DetectionStage.from_files(DEMO["baseline"], stream=None),
           progress=False)
    alerts = [json.loads(line) for line in (tmp_path / "alerts.jsonl").read_text().splitlines()]
    assert not [a for a in alerts if a["level"] in ("warning", "alarm")]


def test_without_a_baseline_the_paper_laws_are_used_with_a_printed_caution(tmp_path, capsys):
    import sys

    replay([RECORDINGS / "healthy.mcap"], tmp_path, window_sink=DetectionStage(stream=sys.stderr), progress=False)
    assert "caution: belt b1" in capsys.readouterr().err
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["stage"]["baselines"] == {"b1": "paper"} and "paper" in summary["stage"]["notes"][0]


def test_a_described_belt_without_baseline_gets_the_paper_laws_for_its_own_geometry():
    from monitor.config import BeltDescription
    from monitor.model import BeltGeometry

    stage = DetectionStage.from_files(DEMO["baseline"], stream=None)
    stage.describe("b1", BeltDescription(belt_id="b1"))  # has a learned baseline: kept
    stage.describe("b2", BeltDescription(belt_id="b2", geometry=BeltGeometry(width_mm=1200.0)))
    assert stage.detector.baseline_for("b1").kind == "learned"
    other = stage.detector.baseline_for("b2")
    assert other.kind == "paper" and other.geometry.width_mm == 1200.0


def test_baseline_fit_command_from_a_recording_and_from_windows(tmp_path, degumming_run, capsys):
    out = tmp_path / "b.json"
    belt_file = tmp_path / "belt.toml"
    belt_file.write_text("[belts.b1]\nwidth_mm = 80.0\n")  # applied by the replay, over the recording's description
    assert main(["baseline", "fit", str(RECORDINGS / "healthy.mcap"), "--belt", str(belt_file), "--out", str(out)]) == 0
    learned = read_baselines(out)["b1"]
    assert learned.commissioning.n_bins == 24
    assert learned.belt.geometry.width_mm == 80.0 and learned.belt.geometry.gauge_length_mm == 1000.0
    assert main(["baseline", "fit", str(degumming_run), "--belt-id", "b1", "--out", str(tmp_path / "w.json")]) == 0
    assert "b1:" in capsys.readouterr().out


@pytest.mark.parametrize("args,message", [
    (["missing.parquet"], "not found"),
    (["{run}", "--belt-id", "nope"], "not in the input"),
])
def test_baseline_fit_bad_input_is_exit_3_with_one_line(tmp_path, degumming_run, capsys, args, message):
    args = [a.replace("{run}", str(degumming_run)) for a in args]
    assert main(["baseline", "fit", *args, "--out", str(tmp_path / "x.json")]) == 3
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "x.json").exists()


def test_a_corrupt_baseline_file_is_a_clear_error(tmp_path):
    from monitor.errors import InputDataError

    bad = tmp_path / "bad.json"
    bad.write_text('{"kind": "belt-monitor baseline", "schema_version": 1, "belts": {"b1": {"kind": "learned"}}}')
    with pytest.raises(InputDataError, match="bad.json"):
        read_baselines(bad)


def test_windows_detection_cannot_use_are_handed_out_as_rejects(tmp_path, degumming_run):
    from monitor.windows import empty_rejects_frame, empty_windows_frame

    windows = pd.read_parquet(degumming_run / "windows.parquet")
    windows = windows[[c for c in empty_windows_frame().columns if c in windows.columns]]  # as the replay hands them
    bad = windows.index[::50]
    windows.loc[bad, "a1_N"] = -windows.loc[bad, "a1_N"]  # a negative damping coefficient
    stage = DetectionStage.from_files(DEMO["baseline"], stream=None)
    kept = stage.update(windows, empty_rejects_frame())
    dropped = stage.take_rejects()
    assert len(kept) == len(windows) - len(bad) and len(dropped) == len(bad)
    assert set(dropped.reason) == {"non_positive_stiffness"}
    pd.testing.assert_series_equal(dropped.t_start, windows.loc[bad, "t_start"].reset_index(drop=True))
    # the columns and types of the replay's rejects, so that it can write them in the same file
    pd.testing.assert_series_equal(dropped.dtypes, empty_rejects_frame().dtypes)
    assert stage.take_rejects().empty  # handed out once
    assert stage.finish(tmp_path)["detector_rejects"] == len(bad)
