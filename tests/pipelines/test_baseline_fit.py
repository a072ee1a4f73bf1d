"""Detection as the replay's stage (API), on the bundled healthy recording, and ``baseline fit``.

The bundled baseline ``fixtures/baselines/b1.json`` was learned from belt b1's simulated
commissioning week; ``healthy.mcap`` is the same belt, healthy (the degumming recording is
checked through the command line in ``test_replay_detection_cli.py``).
"""
import json

import pandas as pd
import pytest

from monitor.detection import Detector
from monitor.iotools.detection_files import read_baselines
from pipelines.cli import main
from pipelines.demo import DEMO
from pipelines.replay import replay
from tests.helpers import RECORDINGS


@pytest.fixture(scope="module")
def healthy_run(tmp_path_factory):
    """The healthy recording replayed with belt b1's baseline (the replay's output directory)."""
    out = tmp_path_factory.mktemp("healthy")
    replay([RECORDINGS / "healthy.mcap"], out, detector=Detector(read_baselines(DEMO["baseline"])), progress=False)
    return out


def test_healthy_recording_raises_no_warning(healthy_run):
    alerts = [json.loads(line) for line in (healthy_run / "alerts.jsonl").read_text().splitlines()]
    assert not [a for a in alerts if a["level"] in ("warning", "alarm")]
    windows = pd.read_parquet(healthy_run / "windows.parquet")
    assert len(windows) and windows.risk.between(0, 1).all() and set(windows.alert_level) <= {"ok", "watch"}


def test_a_described_belt_without_baseline_gets_the_paper_laws_for_its_own_geometry():
    from monitor.physics.description import BeltDescription
    from monitor.physics.model import BeltGeometry

    detector = Detector(read_baselines(DEMO["baseline"]))
    detector.describe("b1", BeltDescription(belt_id="b1"))  # has a learned baseline: kept
    detector.describe("b2", BeltDescription(belt_id="b2", geometry=BeltGeometry(width_mm=1200.0)))
    assert detector.baseline_for("b1").kind == "learned"
    other = detector.baseline_for("b2")
    assert other.kind == "paper" and other.geometry.width_mm == 1200.0


def test_windows_detection_cannot_use_are_handed_out_as_rejects(tmp_path, healthy_run):
    from monitor.identification.frames import empty_rejects_frame, empty_windows_frame

    windows = pd.read_parquet(healthy_run / "windows.parquet")
    windows = windows[[c for c in empty_windows_frame().columns if c in windows.columns]]  # as the replay hands them
    bad = windows.index[::50]
    windows.loc[bad, "a1_N"] = -windows.loc[bad, "a1_N"]  # a negative damping coefficient
    stage = Detector(read_baselines(DEMO["baseline"]))
    kept = stage.update(windows, empty_rejects_frame())
    dropped = stage.take_rejects()
    kept = pd.concat([kept, stage.flush()], ignore_index=True)  # with the windows of the last, open bin
    assert len(kept) == len(windows) - len(bad) and len(dropped) == len(bad)
    assert set(dropped.reason) == {"non_positive_stiffness"}
    pd.testing.assert_series_equal(dropped.t_start, windows.loc[bad, "t_start"].reset_index(drop=True))
    # the columns and types of the replay's rejects, so that it can write them in the same file
    pd.testing.assert_series_equal(dropped.dtypes, empty_rejects_frame().dtypes)
    assert stage.take_rejects().empty  # handed out once
    assert len(stage.finish().rejects) == len(bad)


def test_baseline_fit_command_from_a_recording_and_from_windows(tmp_path, healthy_run, capsys):
    out = tmp_path / "b.json"
    belt_file = tmp_path / "belt.toml"
    belt_file.write_text("[belts.b1]\nwidth_mm = 80.0\n")  # applied by the replay, over the recording's description
    assert main(["baseline", "fit", str(RECORDINGS / "healthy.mcap"), "--belt", str(belt_file), "--out", str(out)]) == 0
    learned = read_baselines(out)["b1"]
    assert learned.commissioning.n_bins == 24
    assert learned.belt.geometry.width_mm == 80.0 and learned.belt.geometry.gauge_length_mm == 1000.0
    assert main(["baseline", "fit", str(healthy_run), "--belt-id", "b1", "--out", str(tmp_path / "w.json")]) == 0
    from_windows = read_baselines(tmp_path / "w.json")["b1"]
    assert from_windows.belt.geometry.width_mm == 75.0  # the description the replay used, from its summary.json
    assert from_windows.commissioning.n_windows == learned.commissioning.n_windows
    assert "b1:" in capsys.readouterr().out


@pytest.mark.parametrize("args,message", [
    (["missing.parquet"], "not found"),
    (["{run}", "--belt-id", "nope"], "not in the input"),
])
def test_baseline_fit_bad_input_is_exit_3_with_one_line(tmp_path, healthy_run, capsys, args, message):
    args = [a.replace("{run}", str(healthy_run)) for a in args]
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
