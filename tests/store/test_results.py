"""The results store: exactly-once commits, recovery after a real kill, the lock."""
import os
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pandas as pd
import pytest

from monitor.errors import JobLockedError
from monitor.store import ResultsStore
from tests.helpers import REPO


def frame(n, start="2026-12-01T22:00:00Z", belt="B1"):
    t = pd.date_range(start, periods=n, freq="30min", tz="UTC")
    return pd.DataFrame({"belt_id": belt, "t_start": t, "t_end": t + pd.Timedelta("30s"), "value": np.arange(n, dtype=float)})


def test_commit_is_visible_and_split_by_day(tmp_path):
    store = ResultsStore(tmp_path)
    run = store.begin()
    parts = run.write_parts("windows", "B1", frame(10), key="f1")
    assert store.read("windows").empty  # nothing visible before the commit
    run.manifest["files"]["a.mcap"] = {"parts": parts}
    run.commit()
    got = store.read("windows")
    assert len(got) == 10 and sorted({p.split("/")[2] for p in parts}) == ["date=2026-12-01", "date=2026-12-02"]
    assert store.manifest()["runs"] == 1 and not (tmp_path / "_staging").exists()


def test_rewriting_the_same_key_replaces_instead_of_duplicating(tmp_path):
    store = ResultsStore(tmp_path)
    for _ in range(3):
        run = store.begin()
        run.write_parts("windows", "B1", frame(10), key="f1")
        run.commit()
    assert len(store.read("windows")) == 10


def test_retired_parts_are_removed_with_the_commit(tmp_path):
    store = ResultsStore(tmp_path)
    run = store.begin()
    old = run.write_parts("windows", "B1", frame(4), key="old")
    run.commit()
    run = store.begin()
    run.write_parts("windows", "B1", frame(6), key="new")
    run.retire(old)
    run.commit()
    assert store.read("windows").value.tolist() == list(range(6))


#: The writer scripts import ``tests.killpoint`` from the repository root.
_ENV = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")])))

_WRITER = textwrap.dedent(
    """
    import sys
    import numpy as np, pandas as pd
    from monitor.store import ResultsStore
    from tests.killpoint import kill_at
    t = pd.date_range("2026-12-01T20:00:00Z", periods=40, freq="15min", tz="UTC")
    frame = pd.DataFrame({"t_start": t, "t_end": t, "value": np.arange(40.0)})
    store = ResultsStore(sys.argv[1], checkpoint=kill_at(sys.argv[2]) if len(sys.argv) > 2 else None)
    store.recover()
    run = store.begin()
    for k in range(4):
        run.write_parts("windows", f"B{k}", frame, key="input")
    run.manifest["files"]["input.mcap"] = {"done": True}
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
    store.recover()
    rows = len(store.read("windows"))
    committed = "input.mcap" in store.manifest()["files"]
    assert rows == (160 if committed else 0)
    assert committed == (checkpoint != "staged")
    subprocess.run([sys.executable, str(script), str(root)], env=_ENV, check=True)  # rerun: idempotent
    assert len(store.read("windows")) == 160 and not (root / "_staging").exists()


def test_random_kills_never_leave_a_partial_store(tmp_path):
    """External SIGKILLs at random instants of a writer committing many runs."""
    script = tmp_path / "loop.py"
    script.write_text(textwrap.dedent(
        """
        import sys
        import numpy as np, pandas as pd
        from monitor.store import ResultsStore
        store = ResultsStore(sys.argv[1])
        store.recover()
        for i in range(len(store.manifest()["files"]), 30):
            t = pd.date_range("2026-12-01", periods=48, freq="30min", tz="UTC") + pd.Timedelta(days=i)
            run = store.begin()
            run.write_parts("windows", "B1", pd.DataFrame({"t_start": t, "t_end": t, "value": float(i)}), key=f"f{i}")
            run.manifest["files"][f"f{i}"] = {}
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
        done = len(store.manifest()["files"])
        assert len(frame_) == 48 * done  # exactly the committed runs, each once
    subprocess.run([sys.executable, str(script), str(root)], check=True)
    assert len(ResultsStore(root).read("windows")) == 48 * 30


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
