"""Scheduled jobs under hostile input: a poisoned file among good ones, bad specs, damaged bookkeeping
files, a store that cannot be written, verification and repair, belts without data."""
import errno
import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import monitor.store.commit as commit_module
import pipelines.job_detection as detection_module
from monitor.datasets import Scenario, write_scenario
from monitor.detection import DETECTION_COLUMNS
from monitor.store import ResultsStore
from pipelines.cli import main
from pipelines.engines import LocalEngine
from pipelines.job import run_job
from pipelines.jobspec import load_job_spec
from tests.helpers import BASE_SCENARIO, BASELINE_B1, REPO, scenario
from tests.pipelines.jobdata import rename_belt

LONG_ID = "x" * 300


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """Twenty minutes of belt b1 (30 windows)."""
    return write_scenario(scenario(), tmp_path_factory.mktemp("rec") / "b1.mcap")[0]


def job(root: Path, files: dict, extra: str = "") -> Path:
    """A job over ``{name: recording}`` copied into ``root/in``; its spec's path."""
    inputs = root / "in"
    inputs.mkdir(exist_ok=True)
    for name, path in files.items():
        shutil.copy2(path, inputs / name)
    spec = root / "job.toml"
    spec.write_text(f'[job]\nname = "hostile"\ninputs = ["{inputs}"]\nstore = "store"\n{extra}')
    return spec


def one_line(err: str) -> str:
    assert err.count("\n") == 1 and len(err) <= 420, err
    return err


@pytest.fixture(scope="module")
def belts(recording, tmp_path_factory):
    """b1, b2 and two poisoned copies: a belt id of 300 bytes, and one holding NUL."""
    d = tmp_path_factory.mktemp("belts")
    return {"a.mcap": recording, "b.mcap": rename_belt(recording, d / "b.mcap", "b1", "b2"),
            "long.mcap": rename_belt(recording, d / "long.mcap", "b1", LONG_ID),
            "nul.mcap": rename_belt(recording, d / "nul.mcap", "b1", "bad\x00id")}


def test_a_poisoned_file_does_not_block_the_job(belts, tmp_path, capsys):
    spec = job(tmp_path, belts)
    assert main(["job", "run", str(spec)]) == 0
    err = capsys.readouterr().err
    assert "unusable: long.mcap: belt id 'xxx" in err and "longer than 200 bytes" in err
    assert "unusable: nul.mcap: belt id 'bad\\x00id' holds a path separator or a control character" in err
    store = ResultsStore(tmp_path / "store")
    assert sorted(store.read("windows")["belt_id"].unique()) == ["b1", "b2"] and sorted(store.belts()) == ["b1", "b2"]
    records = {Path(p).name: r for p, r in store.processed_files().items()}
    assert {n: r.status for n, r in records.items()} == {"a.mcap": "processed", "b.mcap": "processed",
                                                         "long.mcap": "unusable", "nul.mcap": "unusable"}
    assert "cannot name a store partition" in records["long.mcap"].error
    assert run_job(load_job_spec(spec), progress=False).processed == ()  # not retried while unchanged
    shutil.copy2(belts["a.mcap"], tmp_path / "in" / "long.mcap")  # changed: tried again, now usable
    again = run_job(load_job_spec(spec), progress=False)
    assert [Path(p).name for p in again.processed] == ["long.mcap"] and not again.unusable
    assert store.processed_files()[str((tmp_path / "in" / "long.mcap").resolve())].status == "processed"


def test_a_poisoned_belt_beside_a_good_one_in_the_same_file(tmp_path, capsys):
    """The good belt's rows are stored; the other's are dropped, said in the summary and the ledger."""
    other = {"belt_id": "b2", "schedule": {"amplitude_mm": 1.0, "frequency_Hz": 0.08, "offset_mm": 1.9,
                                           "temperature_C": 20.0}}
    two = write_scenario(Scenario.from_mapping(dict(BASE_SCENARIO, belts=[*BASE_SCENARIO["belts"], other])),
                         tmp_path / "two.mcap")[0]
    spec = job(tmp_path, {"mixed.mcap": rename_belt(two, tmp_path / "mixed.mcap", "b2", LONG_ID)})
    assert main(["job", "run", str(spec)]) == 0
    err = capsys.readouterr().err
    assert "lost: mixed.mcap: belt id 'xxx" in err and "were not stored" in err and "unusable" not in err
    store = ResultsStore(tmp_path / "store")
    assert sorted(store.belts()) == ["b1"] and set(store.read("windows")["belt_id"]) == {"b1"}
    (record,) = store.processed_files().values()
    assert record.status == "processed" and record.windows == 30 and any("longer than 200 bytes" in x for x in record.lost)


def test_a_belt_id_that_cannot_name_a_partition_in_the_spec_is_a_usage_error(tmp_path, capsys):
    spec = tmp_path / "job.toml"
    spec.write_text('[job]\nname = "x"\ninputs = "in"\nstore = "s"\n[belts."_hidden"]\ncord_count = 6\n')
    assert main(["job", "run", str(spec)]) == 2
    assert "starts with '.' or '_'" in one_line(capsys.readouterr().err)


@pytest.mark.parametrize("alerts,message", [
    ("command = 5", "command must be a non-empty string (a shell command), got 5"),
    ('command = ["notify", "x"]', "command must be a non-empty string"),
    ("file = 3", "file must be a path (a string), got 3"),
])
def test_bad_alert_settings_are_refused_at_load(tmp_path, capsys, alerts, message):
    spec = tmp_path / "job.toml"
    spec.write_text(f'[job]\nname = "x"\ninputs = "in"\nstore = "s"\n[alerts]\n{alerts}\n')
    assert main(["job", "run", str(spec)]) == 2
    assert message in one_line(capsys.readouterr().err)
    assert not (tmp_path / "s").exists()


def test_a_store_that_is_a_file(tmp_path, capsys):
    (tmp_path / "s").write_text("not a store")
    spec = tmp_path / "job.toml"
    spec.write_text('[job]\nname = "x"\ninputs = "in"\nstore = "s"\n')
    assert main(["job", "run", str(spec)]) == 2
    assert "exists and is not a directory" in one_line(capsys.readouterr().err)
    for argv in (["status", str(tmp_path / "s")], ["store", "verify", str(tmp_path / "s")],
                 ["store", "compact", str(tmp_path / "s")]):
        assert main(argv) == 3
        one_line(capsys.readouterr().err)


@pytest.fixture()
def committed(belts, tmp_path):
    """A store after one run over b1 and b2."""
    spec = job(tmp_path, {n: belts[n] for n in ("a.mcap", "b.mcap")})
    run_job(load_job_spec(spec), progress=False)
    return spec, tmp_path / "store"


def _ledger_day(store: Path) -> Path:
    return next(p for p in (store / "_ledger").glob("*.parquet"))


@pytest.mark.parametrize("target", ["_belts/b1.json", "_outbox.json", "_head.json", "ledger-day", "_ledger/_summary.json"])
@pytest.mark.parametrize("content", [b"[1,2,3]", b"\x00garbage{"])
def test_damaged_bookkeeping_is_one_line_and_repaired(committed, belts, capsys, target, content):
    """A run reads the ledger of the days in which something changed: a new file of the damaged day here."""
    spec, store = committed
    path = _ledger_day(store) if target == "ledger-day" else store / target
    windows = len(ResultsStore(store).read("windows"))
    if target == "ledger-day":
        shutil.copy2(belts["a.mcap"], spec.parent / "in" / "c.mcap")  # b1 again: stored as late data
        windows += 30
    path.write_bytes(content)
    assert main(["job", "run", str(spec)]) == 3
    err = one_line(capsys.readouterr().err)
    assert path.name in err and f"store verify --repair {store}" in err
    assert main(["store", "verify", str(store)]) == 3
    out = capsys.readouterr().out
    assert path.name in out and "problem(s)" in out.splitlines()[-1]
    assert main(["store", "verify", str(store), "--repair"]) == 0
    assert "after repair: " in capsys.readouterr().out
    assert main(["store", "verify", str(store)]) == 0
    capsys.readouterr()
    assert main(["job", "run", str(spec)]) == 0
    again = ResultsStore(store)
    assert len(again.read("windows")) == windows  # nothing lost for good, nothing doubled
    if target == "ledger-day":  # its files were processed again, their rows replaced (late for detection)
        assert "processed 3 new file(s)" in capsys.readouterr().err
    if target == "_belts/b1.json":
        b1 = again.belt("b1")
        assert b1["counts"]["windows"] == int((~again.read("windows", "b1")["late_data"]).sum()) > 0
        assert b1["last_data"] and b1["state"] is None and "rebuilt" in b1["notes"][0]


def test_status_refuses_a_damaged_belt_state(committed, capsys):
    _, store = committed
    (store / "_belts" / "b2.json").write_text('{"counts": {"windows": -1}}')
    assert main(["status", str(store)]) == 3
    err = one_line(capsys.readouterr().err)
    assert "b2.json: damaged belt state ('counts' are not counts)" in err and "--repair" in err


def test_verify_finds_missing_and_truncated_parts_and_repair_reprocesses_their_files(committed, capsys):
    spec, store = committed
    before = ResultsStore(store).read("windows")
    b1, b2 = (next((store / "windows" / f"belt_id={b}").rglob("part-*.parquet")) for b in ("b1", "b2"))
    b1.write_bytes(b1.read_bytes()[:-100])  # truncated
    b2.unlink()  # gone
    bins = next((store / "bins" / "belt_id=b1").rglob("part-*.parquet"))
    bins.write_bytes(b"PAR1" + bytes(bins.stat().st_size - 4))  # the same size, no footer
    assert main(["store", "verify", str(store)]) == 3
    out = capsys.readouterr().out.splitlines()
    assert any(b1.name in line and "bytes" in line and "listed" in line for line in out)
    assert any(b2.name in line and "listed but missing" in line for line in out)
    assert any(bins.name in line and "not readable as Parquet" in line for line in out)
    assert main(["store", "verify", str(store), "--repair"]) == 0
    said = capsys.readouterr().out
    assert "2 input file(s) lost rows" in said and "a.mcap" in said and "b.mcap" in said
    assert "its bins records are lost" in said
    assert main(["job", "run", str(spec)]) == 0
    err = capsys.readouterr().err
    assert "processed 2 new file(s)" in err
    after = ResultsStore(store).read("windows")
    pd.testing.assert_frame_equal(after[before.columns.drop([*DETECTION_COLUMNS, 'late_data'])], before[before.columns.drop([*DETECTION_COLUMNS, 'late_data'])])
    counts = ResultsStore(store).belt("b1")["counts"]  # recounted from the parts left, then the run's own
    assert counts["windows"] + counts["late"] == 30 and counts["rejects"] == 0


@pytest.mark.parametrize("name,exc,says", [
    ("disk full", OSError(errno.ENOSPC, "No space left on device"), "no space left on the device"),
    ("read-only", OSError(errno.EROFS, "Read-only file system"), "the file system is read-only"),
    ("permission", PermissionError(errno.EACCES, "Permission denied"), "permission denied"),
])
def test_a_store_that_cannot_be_written_is_status_4(committed, belts, monkeypatch, capsys, name, exc, says):
    spec, store = committed
    shutil.copy2(belts["a.mcap"], spec.parent / "in" / "c.mcap")
    head = ResultsStore(store).head()

    def refuse(*args, **kwargs):
        raise type(exc)(exc.errno, exc.strerror, str(store / "_staging" / "x"))

    monkeypatch.setattr(commit_module.pq, "write_table", refuse)  # every Parquet file a commit writes
    assert main(["job", "run", str(spec)]) == 4
    err = one_line(capsys.readouterr().err)
    assert f"cannot write the results store {store}" in err and says in err
    assert ResultsStore(store).head() == head  # nothing committed
    monkeypatch.undo()
    assert main(["job", "run", str(spec)]) == 0
    assert "processed 1 new file(s)" in capsys.readouterr().err


def test_a_read_only_directory_is_status_4(committed, belts, monkeypatch, capsys):
    """A chmod'ed directory; as root (which may write anyway) the lock's open is refused as it would be."""
    spec, store = committed
    shutil.copy2(belts["a.mcap"], spec.parent / "in" / "c.mcap")
    os.chmod(store, 0o555)
    (store / "_lock").unlink()
    try:
        if os.access(store, os.W_OK):
            real = os.open

            def refused(path, *args, **kwargs):
                if str(path).startswith(str(store)) and args and args[0] & os.O_CREAT:
                    raise PermissionError(errno.EACCES, "Permission denied", str(path))
                return real(path, *args, **kwargs)

            monkeypatch.setattr(commit_module.os, "open", refused)
        assert main(["job", "run", str(spec)]) == 4
        assert "permission denied: the store must be writable by this user" in one_line(capsys.readouterr().err)
    finally:
        os.chmod(store, 0o755)


def test_belts_without_data_build_no_baseline_and_no_detection(recording, tmp_path, monkeypatch):
    doc = json.loads(BASELINE_B1.read_text())
    ids = ["b1"] + [f"e{i:03d}" for i in range(50)]
    doc["belts"] = {b: doc["belts"]["b1"] for b in ids}
    (tmp_path / "fleet.json").write_text(json.dumps(doc))
    spec = job(tmp_path, {"a.mcap": recording}, "".join(f'[belts.{b}]\nbaseline = "fleet.json"\n' for b in ids))
    built, tasks = [], []
    real = detection_module.baselines_from_json
    monkeypatch.setattr(detection_module, "baselines_from_json", lambda text: built.append(1) or real(text))

    class Counting(LocalEngine):
        def map(self, func, *iterables, progress=None):
            tasks.append((func.__name__, len(iterables[0])))
            return super().map(func, *iterables, progress=progress)

    report = run_job(load_job_spec(spec), engine=Counting(), progress=False)
    assert report.windows == 30 and tasks == [("process_file", 1), ("detect_belt", 1)] and len(built) == 1
    stored = json.loads((tmp_path / "store" / "baselines" / "b1.json").read_text())
    assert list(stored["belts"]) == ["b1"]  # the belt's own baseline, not the fleet's file


def test_a_ledger_day_of_another_shape_is_damage(committed, belts, capsys):
    spec, store = committed
    pq.write_table(pa.table({"x": [1, 2, 3]}), _ledger_day(store))
    assert main(["store", "verify", str(store)]) == 3
    assert "damaged ledger day (no column(s) path" in capsys.readouterr().out
    assert main(["job", "run", str(spec)]) == 0  # a run reads only the days in which something changed
    capsys.readouterr()
    shutil.copy2(belts["a.mcap"], spec.parent / "in" / "c.mcap")
    assert main(["job", "run", str(spec)]) == 3
    assert "damaged ledger day (no column(s) path" in one_line(capsys.readouterr().err)


#: ``python -c KILL_AT_NTH STEP N ARGS...``: the command line, killed (SIGKILL) the N-th time the store reaches STEP.
KILL_AT_NTH = """
import os, signal, sys
from monitor.store import ResultsStore
seen = []
def hook(name):
    if name == sys.argv[1]:
        seen.append(name)
        if len(seen) == int(sys.argv[2]):
            os.kill(os.getpid(), signal.SIGKILL)
ResultsStore.checkpoint = staticmethod(hook)
from pipelines.cli import main
sys.exit(main(sys.argv[3:]))
"""


@pytest.mark.parametrize("nth", [1, 2, 3])
def test_a_kill_while_notifying_resends_at_most_the_alert_in_flight(committed, nth):
    """Three committed alerts; the job killed right after the nth was delivered, before it was marked
    sent. The next run sends that one again and each other once; the alerts file holds each once."""
    spec, store = committed
    spec.write_text(spec.read_text() + '[alerts]\nfile = "sent.jsonl"\ncommand = "cat >> commands.log && echo >> commands.log"\n')
    alerts = [{"belt_id": "b1", "level": level, "cause": "degumming", "t_first": f"2024-03-0{d}T00:00:00Z",
               "t_raised": f"2024-03-0{d}T01:00:00Z", "t_last": f"2024-03-0{d}T02:00:00Z", "open": True}
              for d, level in ((1, "watch"), (2, "warning"), (3, "alarm"))]
    with ResultsStore(store).lock():
        run = ResultsStore(store).begin()
        run.put_json("_outbox.json", {"pending": alerts})
        run.commit(count_as_run=False)
    argv = ["job", "run", str(spec), "--quiet"]
    killed = subprocess.run([sys.executable, "-c", KILL_AT_NTH, "notified", str(nth), *argv], capture_output=True,
                            text=True, cwd=REPO)
    assert killed.returncode == -signal.SIGKILL, killed.stderr
    commands = spec.parent / "commands.log"
    assert len(commands.read_text().splitlines()) == nth
    assert [a["level"] for a in ResultsStore(store).outbox()] == [a["level"] for a in alerts[nth - 1:]]
    assert main(argv) == 0
    by_command = [json.loads(line)["level"] for line in commands.read_text().splitlines()]
    levels = [a["level"] for a in alerts]
    assert by_command == levels[:nth] + levels[nth - 1:]  # the one in flight twice, the others once
    written = [json.loads(line)["level"] for line in (spec.parent / "sent.jsonl").read_text().splitlines()]
    assert written == levels and ResultsStore(store).outbox() == []
