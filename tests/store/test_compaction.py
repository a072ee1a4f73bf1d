"""Compaction: few large files per partition, the same rows before, during and after, kill-safe."""
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pandas as pd
import pytest

from monitor.store import ResultsStore
from monitor.store.compaction import partition_files
from pipelines.cli import main
from tests.helpers import REPO

HOURS = 24 * 40  # inputs from 2026-11-20: 40 days over two months, one a day
STEP = 24
MAX_BYTES = 2500  # a belt's November holds 3 kB of windows, its December 8 kB


def window_rows(i: int, belt: str, n: int = 6) -> pd.DataFrame:
    """The windows of hourly input ``i`` of a belt (``n`` windows in its hour)."""
    t = pd.Timestamp("2026-11-20", tz="UTC") + pd.Timedelta(hours=i) + pd.to_timedelta(np.arange(n) * 600, "s")
    return pd.DataFrame({"belt_id": belt, "t_start": t, "t_end": t + pd.Timedelta("30s"),
                         "value": np.full(n, float(i)), "risk": np.linspace(0, 1, n) if i % 2 else np.nan})


def bins_rows(i: int) -> pd.DataFrame:
    start = pd.Timestamp("2026-11-20", tz="UTC") + pd.Timedelta(hours=i)
    return pd.DataFrame({"bin_start": [start - pd.Timedelta(hours=STEP), start], "risk": [float(i), -1.0],
                         "complete": [True, False]})  # the open bin is written again, complete, by the next input


def fill(root, inputs: range, belts=("B1", "B2")) -> ResultsStore:
    store = ResultsStore(root)
    for i in inputs:
        run = store.begin()
        for belt in belts:
            run.write_parts("windows", belt, window_rows(i, belt), key=f"in{i:04d}")
            run.write_parts("rejects", belt, window_rows(i, belt, 1).assign(reason="low_snr"), key=f"in{i:04d}")
            run.append_log("bins", belt, bins_rows(i))
            if i % (3 * STEP) == 0:
                run.append_alerts(belt, [{"belt_id": belt, "level": "watch", "cause": "unexplained", "open": i % (6 * STEP) == 0,
                                          "t_first": "2026-11-20T00:00:00Z", "t_raised": "r", "t_last": f"{i:04d}"}])
        run.commit()
    return store


def view(store: ResultsStore) -> dict:
    return {"windows": store.read("windows"), "rejects": store.read("rejects"), "bins": store.bins(),
            "alerts": store.alerts()}


def assert_same(a: dict, b: dict) -> None:
    for kind in ("windows", "rejects", "bins"):
        pd.testing.assert_frame_equal(a[kind], b[kind])
    assert a["alerts"] == b["alerts"]


def files_per_partition(root) -> dict:
    out = {}
    for kind in ("windows", "rejects", "bins"):
        for belt in sorted(os.listdir(root / kind)):
            for month in sorted(os.listdir(root / kind / belt)):
                out[f"{kind}/{belt}/{month}"] = len(partition_files(root, f"{kind}/{belt}/{month}"))
    for belt in sorted(os.listdir(root / "alerts")):
        out[f"alerts/{belt}"] = len(partition_files(root, f"alerts/{belt}"))
    return out


@pytest.fixture(scope="module")
def filled(tmp_path_factory):
    root = tmp_path_factory.mktemp("filled") / "store"
    store = fill(root, range(0, HOURS, STEP))  # 40 commits
    return root, view(store)


def copy_store(src, dst):
    subprocess.run(["cp", "-a", str(src), str(dst)], check=True)
    return ResultsStore(dst)


def test_compaction_leaves_few_files_and_the_same_rows(filled, tmp_path):
    root, before = filled
    store = copy_store(root, tmp_path / "store")
    assert max(files_per_partition(store.root).values()) >= 19
    with store.lock():
        report = store.compact()
    assert report.partitions == 3 * 2 * 2 + 2 and report.files_after == report.partitions
    assert set(files_per_partition(store.root).values()) == {1}
    assert_same(before, view(store))
    assert len(before["bins"]) == 2 * (HOURS // STEP + 1) and before["bins"]["complete"].sum() == 2 * HOURS // STEP
    with store.lock():
        assert store.compact().partitions == 0  # one compacted file per partition: nothing to do


def test_large_partitions_are_split_at_the_size_limit(filled, tmp_path):
    root, before = filled
    store = copy_store(root, tmp_path / "store")
    with store.lock():
        store.compact(kinds=("windows",), max_file_bytes=MAX_BYTES)
    counts = files_per_partition(store.root)
    assert all(2 <= counts[p] <= 4 for p in counts if p.startswith("windows/"))
    assert_same(before, view(store))


def test_a_source_processed_again_after_compaction_replaces_its_rows(filled, tmp_path):
    root, before = filled
    store = copy_store(root, tmp_path / "store")
    with store.lock():
        store.compact()
    partitions = ("windows/belt_id=B1/month=2026-11", "windows/belt_id=B1/month=2026-12")
    run = store.begin()  # input 24 rewritten: its rows now in December only, and three of them
    run.write_parts("windows", "B1", window_rows(24, "B1", 3).assign(t_start=lambda f: f.t_start + pd.Timedelta(days=20),
                                                                      value=-8.0), key="in0024")
    run.retire_source(partitions[0], "in0024")
    run.commit()
    expected = before["windows"][~((before["windows"].belt_id == "B1") & (before["windows"].value == 24.0))]
    got = store.read("windows")
    assert (got.value == -8.0).sum() == 3 and len(got) == len(expected) + 3
    pd.testing.assert_frame_equal(got[got.value != -8.0].reset_index(drop=True), expected.reset_index(drop=True))
    assert len(partition_files(store.root, partitions[0])) == 2  # the compacted file and a part hiding input 8
    with store.lock():
        store.compact()
    pd.testing.assert_frame_equal(store.read("windows"), got)
    assert len(partition_files(store.root, partitions[0])) == 1


def test_readers_see_whole_commits_while_compaction_and_commits_run(tmp_path):
    """A reader thread reads throughout while commits (each adding an input to four belts) and
    compactions are published slowly: every read is the rows of one commit, never a mixture."""
    belts = ("B1", "B2", "B3", "B4")
    fill(tmp_path / "store", range(0, 24 * 8, 24), belts=belts)
    store = ResultsStore(tmp_path / "store", checkpoint=lambda step: time.sleep(0.01 if step == "published-part" else 0))
    states = {len(store.read("windows")): store.read("windows")}
    seen, failures, stop = [], [], threading.Event()

    def reader():
        while not stop.is_set():
            try:
                seen.append(ResultsStore(store.root).read("windows"))
            except Exception as exc:  # noqa: BLE001 - a reader must never fail: recorded, asserted below
                failures.append(exc)
                return

    thread = threading.Thread(target=reader)
    thread.start()
    try:
        for i in range(24 * 8, 24 * 12, 24):
            with store.lock():
                store.compact(kinds=("windows",))
            run = store.begin()
            for belt in belts:
                run.write_parts("windows", belt, window_rows(i, belt), key=f"in{i:04d}")
            run.commit()
            frame = store.read("windows")
            states[len(frame)] = frame
    finally:
        stop.set()
        thread.join()
    assert failures == []
    assert len(seen) >= 8 and len({len(f) for f in seen}) >= 3  # reads spread over several commits
    for frame in seen:
        assert len(frame) in states
        pd.testing.assert_frame_equal(frame, states[len(frame)])


@pytest.mark.parametrize("checkpoint", ["staged", "complete", "published-part", "published-manifest"])
def test_a_killed_compaction_leaves_the_rows_as_they_were(filled, tmp_path, checkpoint):
    root, before = filled
    store = copy_store(root, tmp_path / "store")
    cmd = [sys.executable, "-m", "tests.killpoint", checkpoint, "store", "compact", str(store.root)]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    assert proc.returncode == -signal.SIGKILL
    assert (store.root / "_staging").exists()
    assert_same(before, view(store))  # before any recovery: the store as it was, or as it will be
    assert main(["store", "compact", str(store.root), "--quiet"]) == 0  # recovers, then compacts the rest
    assert not (store.root / "_staging").exists()
    assert set(files_per_partition(store.root).values()) == {1}
    assert_same(before, view(store))


def test_compaction_waits_for_a_running_job_and_refuses_a_bad_option(filled, tmp_path, capsys):
    root, _ = filled
    store = copy_store(root, tmp_path / "store")
    with store.lock("job nightly"):
        assert main(["store", "compact", str(store.root)]) == 75
    err = capsys.readouterr().err
    assert "in use by job nightly" in err and err.count("\n") == 1
    assert main(["store", "compact", str(store.root), "--min-files", "1"]) == 2
    assert main(["store", "compact", str(tmp_path / "nothing")]) == 3
    assert "not a results store" in capsys.readouterr().err
