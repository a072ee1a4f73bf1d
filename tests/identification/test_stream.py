"""The stream core of a replay, and the WindowStage protocol every stage keeps (one shared test)."""
import numpy as np
import pandas as pd
import pyarrow as pa
import pytest

from monitor.detection import Detector, SelfCommissioning, SelfCommissioningStage
from monitor.identification.frames import (
    as_table,
    column,
    empty_rejects_frame,
    empty_table,
    rejects_schema,
    to_pandas,
    windows_schema,
)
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
    "self-commissioning": lambda: SelfCommissioningStage(Detector(), SelfCommissioning(days=0.5)),
}


@pytest.fixture(scope="module")
def healthy():
    """The healthy fixture recording identified without a stage."""
    return identify_frames(read_recordings(RECORDINGS / "healthy.mcap"))


def test_a_recording_reader_is_a_chunk_source():
    assert isinstance(read_recordings(RECORDINGS / "healthy.mcap"), ChunkSource)


def test_the_stream_yields_every_window_once_in_time_order_per_belt(healthy):
    batches = list(StreamIdentifier(read_recordings(RECORDINGS / "healthy.mcap", chunk_samples=5000), batch_windows=1))
    assert len(batches) > 5 and {b.belt_id for b in batches} == {"b1"}
    windows = to_pandas(pa.concat_tables([b.windows for b in batches if b.windows.num_rows]))
    assert windows["t_start"].is_monotonic_increasing
    # chunking does not change what is identified
    pd.testing.assert_frame_equal(windows, healthy.windows)
    assert sum(b.rejects.num_rows for b in batches) == len(healthy.rejects)
    assert healthy.descriptions["b1"].belt_id == "b1"


@pytest.mark.parametrize("batch_windows", [1, 50, 10_000])
def test_detection_through_the_stream_does_not_depend_on_the_batches(batch_windows):
    """The stage's batches span chunks and segments; a window's risk, level and cause are its bin's all the same."""
    def run(size):
        frames = identify_frames(read_recordings(RECORDINGS / "healthy.mcap", chunk_samples=5000),
                                 stage=Detector(read_baselines(BASELINE_B1)), batch_windows=size)
        return frames.windows, frames.stage_result

    (windows, result), (reference, reference_result) = run(batch_windows), run(1_000_000)
    pd.testing.assert_frame_equal(windows, reference, check_exact=False, rtol=1e-12)
    pd.testing.assert_frame_equal(result.bins, reference_result.bins, check_exact=False, rtol=1e-12)
    assert [a.to_record() for a in result.alerts] == [a.to_record() for a in reference_result.alerts]


@pytest.mark.parametrize("make", STAGES.values(), ids=STAGES.keys())
def test_every_stage_keeps_the_window_stage_protocol(make, healthy):
    """Tables in, tables out: a stage may add columns, drop windows (handed out as rejects) and hold
    windows back (handed out by flush), never invent, lose or reorder them."""
    stage = make()
    assert isinstance(stage, WindowStage)
    stage.describe("b1", BeltDescription(belt_id="b1"))
    table = as_table(healthy.windows, windows_schema())
    half = table.num_rows // 2
    handed_out, dropped_total = [], 0
    for part in (table.slice(0, half), table.slice(half)):
        out = stage.update(part, empty_table(rejects_schema()))
        assert isinstance(out, pa.Table)
        assert set(part.column_names) <= set(out.column_names)
        dropped = stage.take_rejects()
        assert isinstance(dropped, pa.Table) and dropped.schema.equals(rejects_schema())
        assert stage.take_rejects().num_rows == 0  # handed out once
        handed_out.append(out)
        dropped_total += dropped.num_rows
    held = stage.flush()
    assert isinstance(held, pa.Table) and stage.flush().num_rows == 0
    handed_out.append(held)
    stage.finish()
    starts = np.concatenate([column(out, "t_start") for out in handed_out if out.num_rows])
    assert np.all(np.diff(starts) > 0)  # in time order, each window once
    assert set(starts) <= set(column(table, "t_start"))
    assert starts.size + dropped_total == table.num_rows
    assert starts.size > 0.9 * table.num_rows


def test_a_stage_that_drops_windows_hands_them_on_as_rejects(healthy):
    class DropFirst(PassThrough):
        def __init__(self):
            self.dropped = empty_table(rejects_schema())

        def update(self, windows, rejects):
            if windows.num_rows == 0:
                return windows
            first = to_pandas(windows.slice(0, 1))
            dropped = empty_rejects_frame().reindex(range(1))
            for name in ("belt_id", "segment", "t_start", "t_end", "frequency_Hz"):
                dropped[name] = first[name].to_numpy()
            dropped["reason"], dropped["detail"] = "stage_drop", "dropped by the test stage"
            self.dropped = as_table(dropped.astype(empty_rejects_frame().dtypes), rejects_schema())
            return windows.slice(1)

        def take_rejects(self):
            out, self.dropped = self.dropped, empty_table(rejects_schema())
            return out

    staged = identify_frames(read_recordings(RECORDINGS / "healthy.mcap"), stage=DropFirst())
    n_drop = int((staged.rejects["reason"] == "stage_drop").sum())
    assert n_drop > 0 and len(staged.windows) == len(healthy.windows) - n_drop
    assert len(staged.rejects) == len(healthy.rejects) + n_drop
