"""Writing a scenario: the recording and its truth appear whole or not at all."""
import pandas as pd
import pytest

import monitor.datasets.simulation as simulation
from monitor.datasets import write_scenario
from monitor.errors import ConfigError
from monitor.iotools.recording import read_recordings
from monitor.iotools.recording.payload import encode_scalar
from monitor.iotools.recording.writer import RecordingWriter
from monitor.physics.description import BeltDescription
from tests.helpers import read_messages, read_metadata, scenario


def test_an_interrupted_simulation_leaves_the_old_files(tmp_path, monkeypatch):
    path, truth = write_scenario(scenario(), tmp_path / "rec.mcap")
    before = path.read_bytes(), truth.read_bytes()
    calls = []
    measure = simulation.measure

    def failing(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:  # the second burst
            raise KeyboardInterrupt
        return measure(*args, **kwargs)

    monkeypatch.setattr(simulation, "measure", failing)
    with pytest.raises(KeyboardInterrupt):
        write_scenario(scenario({"seed": 8}), path)
    assert (path.read_bytes(), truth.read_bytes()) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rec.mcap", "rec.truth.parquet"]


def test_a_scenario_logging_nothing_writes_nothing(tmp_path):
    with pytest.raises(ConfigError, match="logs nothing"):
        write_scenario(scenario({"logging": {"burst": "0.05s"}}), tmp_path / "empty.mcap")
    assert list(tmp_path.iterdir()) == []


def test_the_recording_writer(tmp_path):
    belt = BeltDescription(belt_id="b7")
    path = tmp_path / "w.mcap"
    with RecordingWriter(path, "belt.Scalar", compression="lz4", chunk_bytes=4096) as out:
        channels = out.add_belt(belt)
        diag = out.add_topic("/diag/cpu")
        assert not path.exists()
        for k in range(100):
            t = 1_700_000_000 * 10**9 + k * 50_000_000
            out.add_message(channels["tension"], t, encode_scalar(t, 3000.0 + k))
            out.add_message(channels["displacement"], t, encode_scalar(t, 1.9))
        out.add_messages([(t, channels["temperature"], encode_scalar(t, 21.0)), (t, diag, encode_scalar(t, 1.0))])
    assert read_metadata(path) == [("belt", belt.to_strings())]
    topics = [m[0] for m in read_messages(path)]
    assert topics.count("/belt/b7/tension") == 100 and topics.count("/diag/cpu") == 1
    assert set(out.channels) == {"/belt/b7/tension", "/belt/b7/displacement", "/belt/b7/temperature", "/diag/cpu"}
    reader = read_recordings(path)
    list(reader)
    assert reader.report.belts["b7"].aligned_samples == 100


def test_the_recording_writer_leaves_nothing_on_failure(tmp_path):
    path = tmp_path / "w.mcap"
    path.write_bytes(b"old")
    with pytest.raises(RuntimeError, match="boom"):
        with RecordingWriter(path) as out:
            out.add_belt(BeltDescription(belt_id="b1"))
            raise RuntimeError("boom")
    assert path.read_bytes() == b"old" and [p.name for p in tmp_path.iterdir()] == ["w.mcap"]
    with pytest.raises(RuntimeError, match="not open"):
        out.add_topic("/late")
    with pytest.raises(ValueError, match="compression"):
        RecordingWriter(path, compression="gzip")


def test_truth_is_written_beside_the_recording(tmp_path):
    path, truth = write_scenario(scenario(), tmp_path / "deep" / "rec.mcap")
    assert truth == tmp_path / "deep" / "rec.truth.parquet"
    assert len(pd.read_parquet(truth)) > 0
