"""The stream core of a replay, and the WindowStage protocol every stage keeps (one shared test)."""
import pandas as pd
import pytest

from monitor.detection import Detector
from monitor.identification.frames import REJECT_COLUMNS, empty_rejects_frame
from monitor.identification.stream import (
    ChunkSource,
    MapStage,
    PassThrough,
    StreamIdentifier,
    WindowStage,
    identify_frames,
)
from monitor.iotools.detection_files import read_baselines
from monitor.iotools.recording import read_recordings
from monitor.physics.description import BeltDescription
from tests.helpers import BASELINE_B1, RECORDINGS

STAGES = {
    "pass-through": PassThrough,
    "map": lambda: MapStage(lambda w, r: w.assign(tag=1)),
    "detector (paper laws)": Detector,
    "detector (learned baseline)": lambda: Detector(read_baselines(BASELINE_B1)),
}


@pytest.fixture(scope="module")
def healthy():
    """The healthy fixture recording identified without a stage."""
    return identify_frames(read_recordings(RECORDINGS / "healthy.mcap"))


def test_a_recording_reader_is_a_chunk_source():
    assert isinstance(read_recordings(RECORDINGS / "healthy.mcap"), ChunkSource)


def test_the_stream_yields_every_window_once_in_time_order_per_belt(healthy):
    batches = list(StreamIdentifier(read_recordings(RECORDINGS / "healthy.mcap", chunk_samples=5000)))
    assert len(batches) > 5 and {b.belt_id for b in batches} == {"b1"}
    windows = pd.concat([b.windows for b in batches if len(b.windows)], ignore_index=True)
    assert windows["t_start"].is_monotonic_increasing
    # chunking does not change what is identified
    pd.testing.assert_frame_equal(windows, healthy.windows)
    assert sum(len(b.rejects) for b in batches) == len(healthy.rejects)
    assert healthy.descriptions["b1"].belt_id == "b1"


@pytest.mark.parametrize("make", STAGES.values(), ids=STAGES.keys())
def test_every_stage_keeps_the_window_stage_protocol(make, healthy):
    stage = make()
    assert isinstance(stage, WindowStage)
    stage.describe("b1", BeltDescription(belt_id="b1"))
    half = len(healthy.windows) // 2
    kept = []
    for part in (healthy.windows.iloc[:half], healthy.windows.iloc[half:]):
        out = stage.update(part.reset_index(drop=True), empty_rejects_frame())
        assert isinstance(out, pd.DataFrame)
        # a stage may add columns and drop windows, never invent or reorder them
        assert set(part.columns) <= set(out.columns)
        assert set(out["t_start"]) <= set(part["t_start"]) and out["t_start"].is_monotonic_increasing
        dropped = stage.take_rejects()
        assert list(dropped.columns) == list(REJECT_COLUMNS)
        pd.testing.assert_series_equal(dropped.dtypes, empty_rejects_frame().dtypes)
        assert len(out) + len(dropped) == len(part)
        assert stage.take_rejects().empty  # handed out once
        kept.append(out)
    stage.finish()
    assert sum(map(len, kept)) > 0.9 * len(healthy.windows)


def test_a_stage_that_drops_windows_hands_them_on_as_rejects(healthy):
    class DropFirst(PassThrough):
        def __init__(self):
            self.dropped = empty_rejects_frame()

        def update(self, windows, rejects):
            if windows.empty:
                return windows
            self.dropped = empty_rejects_frame().reindex(range(1))
            for column in ("belt_id", "segment", "t_start", "t_end", "frequency_Hz"):
                self.dropped[column] = windows.iloc[:1][column].to_numpy()
            self.dropped["reason"], self.dropped["detail"] = "stage_drop", "dropped by the test stage"
            return windows.iloc[1:].reset_index(drop=True)

        def take_rejects(self):
            out, self.dropped = self.dropped, empty_rejects_frame()
            return out

    staged = identify_frames(read_recordings(RECORDINGS / "healthy.mcap"), stage=DropFirst())
    n_drop = int((staged.rejects["reason"] == "stage_drop").sum())
    assert n_drop > 0 and len(staged.windows) == len(healthy.windows) - n_drop
    assert len(staged.rejects) == len(healthy.rejects) + n_drop
