"""The results store: exactly-once commits, recovery after a real kill, the lock, layouts refused."""
import json
import os
import re
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pandas as pd
import pytest

from monitor.errors import InputDataError, JobLockedError
from monitor.store import ResultsStore
from pipelines.cli import main
from tests.helpers import REPO


def frame(n, start="2026-11-30T22:00:00Z", belt="B1"):
    t = pd.date_range(start, periods=n, freq="30min", tz="UTC")
    return pd.DataFrame({"belt_id": belt, "t_start": t, "t_end": t + pd.Timedelta("30s"), "value": np.arange(n, dtype=float)})


def test_commit_is_visible_and_split_by_month(tmp_path):
    store = ResultsStore(tmp_path)
    run = store.begin()
    parts = run.write_parts("windows", "B1", frame(10), key="f1")
    assert store.read("windows").empty  # nothing visible before the commit
    run.commit()
    got = store.read("windows")
    assert len(got) == 10 and parts == ["windows/belt_id=B1/month=2026-11", "windows/belt_id=B1/month=2026-12"]
    assert got["value"].tolist() == list(range(10)) and set(got["belt_id"]) == {"B1"}
    assert store.head().commit == 1 and store.head().runs == 1 and not (tmp_path / "_staging").exists()
    assert len(store.read("windows", since=pd.Timestamp("2026-12-01", tz="UTC"))) == 6  # the November part not read


def test_rewriting_the_same_key_replaces_instead_of_duplicating(tmp_path):
    store = ResultsStore(tmp_path)
    for _ in range(3):
        run = store.begin()
        run.write_parts("windows", "B1", frame(10), key="f1")
        run.commit()
    assert len(store.read("windows")) == 10


def test_a_retired_source_is_removed_with_the_commit(tmp_path):
    store = ResultsStore(tmp_path)
    run = store.begin()
    old = run.write_parts("windows", "B1", frame(4, "2026-10-01"), key="f1")
    run.commit()
    run = store.begin()
    run.write_parts("windows", "B1", frame(6), key="f1")  # the same input, reprocessed: other months
    for partition in old:
        run.retire_source(partition, "f1")
    run.commit()
    assert store.read("windows").value.tolist() == list(range(6))
    assert not (tmp_path / old[0]).exists()  # the emptied partition is gone


def test_a_belt_state_and_records_round_trip(tmp_path):
    store = ResultsStore(tmp_path)
    run = store.begin()
    run.put_json("_belts/B1.json", {"level": "watch"})
    record = {"belt_id": "B1", "level": "watch", "cause": "degumming", "t_first": "2026-12-01T00:00:00Z",
              "t_raised": "2026-12-01T01:00:00Z", "t_last": "2026-12-01T02:00:00Z", "open": True}
    run.append_alerts("B1", [record])
    run.commit()
    run = store.begin()
    run.append_alerts("B1", [dict(record, t_last="2026-12-02T00:00:00Z", open=False)])  # the same episode, later
    run.commit(count_as_run=False)
    assert store.belts() == {"B1": {"level": "watch"}} and store.belt("B2") is None
    assert store.alerts() == [dict(record, t_last="2026-12-02T00:00:00Z", open=False)]
    assert store.head().runs == 1 and store.head().commit == 2


#: The writer scripts import ``tests.killpoint`` from the repository root.
_ENV = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")])))

_WRITER = textwrap.dedent(
    """
    import sys
    import numpy as np, pandas as pd
    from monitor.store import FileRecord, InputFile, ResultsStore
    from tests.killpoint import kill_at
    t = pd.date_range("2026-12-01T20:00:00Z", periods=40, freq="15min", tz="UTC")
    frame = pd.DataFrame({"t_start": t, "t_end": t, "value": np.arange(40.0)})
    store = ResultsStore(sys.argv[1], checkpoint=kill_at(sys.argv[2]) if len(sys.argv) > 2 else None)
    store.recover()
    f = InputFile("/data/input.mcap", 100, 1_700_000_000 * 10**9)
    plan = store.ledger_plan([f])
    if plan.new:
        run = store.begin()
        parts = [p for k in range(4) for p in run.write_parts("windows", f"B{k}", frame, key="input")]
        store.record_files(run, plan, [FileRecord(f.path, "input", f.size, f.mtime_ns, "x", parts=tuple(parts))])
        run.commit()
    """
)


@pytest.mark.parametrize("checkpoint", ["staged", "complete", "published-part", "published-manifest"])
def test_killed_commit_recovers_to_exactly_one_copy(tmp_path, checkpoint):
    """SIGKILL at each step of the protocol, then recover: the store holds the run once or not
    at all, and a rerun completes it with nothing lost and nothing doubled."""
    script = tmp_path / "writer.py"
    script.write_text(_WRITER)
    root = tmp_path / "store"
    proc = subprocess.run([sys.executable, str(script), str(root), checkpoint], env=_ENV, capture_output=True)
    assert proc.returncode == -signal.SIGKILL
    store = ResultsStore(root)
    seen = len(store.read("windows"))  # a reader, before any recovery, sees the run whole or not at all
    store.recover()
    rows = len(store.read("windows"))
    committed = "/data/input.mcap" in store.processed_files()
    assert rows == seen == (160 if committed else 0)
    assert committed == (checkpoint != "staged")
    subprocess.run([sys.executable, str(script), str(root)], env=_ENV, check=True)  # rerun: completes, adds nothing
    assert len(store.read("windows")) == 160 and not (root / "_staging").exists()
    assert list(store.processed_files()) == ["/data/input.mcap"]


def test_random_kills_never_leave_a_partial_store(tmp_path):
    """External SIGKILLs at random instants of a writer committing many runs (ledger and parts)."""
    script = tmp_path / "loop.py"
    script.write_text(textwrap.dedent(
        """
        import sys
        import numpy as np, pandas as pd
        from monitor.store import FileRecord, InputFile, ResultsStore
        store = ResultsStore(sys.argv[1])
        store.recover()
        listing = [InputFile(f"/in/f{i:02d}", 10, (1_800_000_000 + 3600 * i) * 10**9) for i in range(30)]
        plan = store.ledger_plan(listing)
        for f in plan.new:
            i = int(f.path[-2:])
            t = pd.date_range("2026-12-01", periods=48, freq="30min", tz="UTC") + pd.Timedelta(days=i)
            run = store.begin()
            parts = run.write_parts("windows", "B1", pd.DataFrame({"t_start": t, "t_end": t, "value": float(i)}), key=f"f{i}")
            store.record_files(run, store.ledger_plan(listing), [FileRecord(f.path, f"f{i}", 10, f.mtime_ns, "", parts=tuple(parts))])
            run.commit()
        """
    ))
    root = tmp_path / "store"
    rng = np.random.default_rng(3)
    for _ in range(6):
        proc = subprocess.Popen([sys.executable, str(script), str(root)])
        try:
            proc.wait(timeout=rng.uniform(0.8, 2.5))
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGKILL)
            proc.wait()
        store = ResultsStore(root)
        store.recover()
        frame_ = store.read("windows")
        done = len(store.processed_files())
        assert len(frame_) == 48 * done  # exactly the committed runs, each once
    subprocess.run([sys.executable, str(script), str(root)], check=True)
    store = ResultsStore(root)
    assert len(store.read("windows")) == 48 * 30 and len(store.processed_files()) == 30


def test_second_holder_is_refused_with_a_clear_message(tmp_path):
    store = ResultsStore(tmp_path)
    holder = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(
            f"""
            import sys, time
            from monitor.store import ResultsStore
            with ResultsStore({str(tmp_path)!r}).lock("nightly"):
                print("locked", flush=True)
                time.sleep(30)
            """
        )],
        stdout=subprocess.PIPE, text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(JobLockedError, match=r"in use by nightly \(pid \d+\)"):
            with store.lock("second"):
                pass
    finally:
        holder.kill()
        holder.wait()
    with store.lock("after"):  # the kernel released the dead holder's lock
        pass


@pytest.mark.parametrize("files,message", [
    ({"_manifest.json": json.dumps({"manifest_version": 1, "files": {}})}, "layout 1 (_manifest.json)"),
    ({"_head.json": json.dumps({"layout_version": 3, "commit": 1, "runs": 1})}, "results store layout 3"),
    ({"_head.json": "{not json"}, "damaged store head"),
])
def test_a_store_of_another_layout_is_refused_in_one_line(tmp_path, capsys, files, message):
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    with pytest.raises(InputDataError, match=re.escape(message)):
        ResultsStore(tmp_path).begin()
    for argv in (["status", str(tmp_path)], ["store", "compact", str(tmp_path)],
                 ["report", str(tmp_path), "--belt", "b1"]):
        assert main(argv) == 3
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1
