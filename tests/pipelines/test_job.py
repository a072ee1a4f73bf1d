"""Scheduled jobs: only new files, exactly once under real kills, continuity across runs, the lock,
the dask engine, alerts, status and report."""
import json
import os
import shutil
import signal
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from monitor.errors import JobLockedError
from monitor.store import ResultsStore
from monitor.times import iso_utc
from pipelines.cli import main
from pipelines.engines import DaskEngine
from pipelines.fleet import latest_states
from pipelines.job import run_job
from pipelines.jobspec import load_job_spec
from tests.helpers import FIXTURES, REPO
from tests.pipelines.jobdata import assert_same, job_with_files, make_job, snapshot, week_of_daily_files

FOREIGN = FIXTURES / "data" / "mcap-foreign" / "talker.mcap"


@pytest.fixture(scope="module")
def days(tmp_path_factory):
    return week_of_daily_files(tmp_path_factory.mktemp("week"))


@pytest.fixture(scope="module")
def one_run(days, tmp_path_factory):
    root = tmp_path_factory.mktemp("one")
    report = run_job(load_job_spec(job_with_files(root, days)), progress=False)
    return root, report


def test_one_run_processes_the_week_and_raises_degumming(one_run):
    root, report = one_run
    assert len(report.processed) == 7 and report.windows > 1000
    levels = {(a["belt_id"], a["level"], a["cause"]) for a in report.new_alerts}
    assert ("b1", "alarm", "degumming") in levels and not any(b == "b2" for b, _, _ in levels)
    assert any("b2" in n and "paper" in n for n in report.notes)  # b2 has no baseline: cautioned
    sent = [json.loads(l) for l in (root / "sent.jsonl").read_text().splitlines()]
    commands = [json.loads(l) for l in (root / "commands.log").read_text().splitlines()]  # the JSON on stdin
    assert len(sent) == len(report.new_alerts) == len(commands) and commands[0]["belt_id"] == "b1"
    drift = ResultsStore(root / "store").drift()  # the rubber's daily ratios, as a replay's drift.parquet
    b1, b2 = (drift[drift["belt_id"] == b].set_index("period_start")["E_m1_ratio"] for b in ("b1", "b2"))
    assert len(b1) == len(b2) == 7 and b1.iloc[-1] < 0.95 < 0.998 < b2.min()  # b1 degums from day 3, b2 does not
    assert (b2 - 1).abs().max() < 0.002 and (b1.iloc[:3] - 1).abs().max() < 0.002  # standard errors ~0.0002


def test_rerun_adds_nothing(one_run):
    root, _ = one_run
    before = snapshot(root / "store")
    again = run_job(load_job_spec(root / "job.toml"), progress=False)
    assert again.processed == () and again.new_alerts == ()
    assert_same(before, snapshot(root / "store"))
    assert len((root / "sent.jsonl").read_text().splitlines()) == len(one_run[1].new_alerts)


def test_seven_daily_runs_equal_one_run(days, one_run, tmp_path):
    """Also with the store compacted by the runs themselves (each partition once it has 3 files)."""
    inputs = tmp_path / "in"
    inputs.mkdir()
    spec = make_job(tmp_path, inputs, "[compaction]\nparts = 3\n")
    alerts, compacted = 0, 0
    for p in days:
        shutil.copy2(p, inputs / p.name)
        report = run_job(load_job_spec(spec), progress=False)
        assert len(report.processed) == 1 and report.late_windows == 0
        alerts += len(report.new_alerts)
        compacted += report.compaction is not None
    daily = snapshot(tmp_path / "store")
    assert_same(snapshot(one_run[0] / "store"), daily)
    drift = daily["drift"]  # the rubber's ratios: each belt's seven days, six complete, the same as in one run
    assert drift.groupby("belt_id")["complete"].agg(["size", "sum"]).values.tolist() == [[7, 6], [7, 6]]
    assert drift["E_m1_ratio"].notna().sum() >= 12
    assert alerts == len(one_run[1].new_alerts)
    assert compacted >= 3  # windows after the 3rd, 5th and 7th day (a compacted file and 2 new parts make 3)
    months = list((tmp_path / "store" / "windows").glob("belt_id=*/month=*"))
    assert months and all(len(list(m.iterdir())) <= 2 for m in months)


def test_dask_engine_gives_the_local_results(days, one_run, tmp_path):
    engine = DaskEngine(workers=2)
    try:
        run_job(load_job_spec(job_with_files(tmp_path, days)), engine=engine, progress=False)
    finally:
        engine.close()
    assert_same(snapshot(one_run[0] / "store"), snapshot(tmp_path / "store"))


def _cli_run(root: Path, kill_at: str | None = None, wait=True):
    """``belt-monitor job run`` in a process of its own; killed at a commit step when ``kill_at`` names one."""
    args = ["job", "run", str(root / "job.toml"), "--quiet"]
    cmd = [sys.executable, "-m", "tests.killpoint", kill_at, *args] if kill_at else [sys.executable, "-m", "monitor", *args]
    repo = REPO
    if wait:
        return subprocess.run(cmd, capture_output=True, text=True, cwd=repo)
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=repo)


@pytest.mark.parametrize("checkpoint", ["staged", "complete", "published-part", "published-manifest"])
def test_killed_run_is_completed_by_the_next_with_nothing_lost_or_doubled(days, one_run, tmp_path, checkpoint):
    inputs = tmp_path / "in"
    inputs.mkdir()
    for p in days:
        shutil.copy2(p, inputs / p.name)
    make_job(tmp_path, inputs)
    killed = _cli_run(tmp_path, kill_at=checkpoint)
    assert killed.returncode == -signal.SIGKILL
    rerun = _cli_run(tmp_path)
    assert rerun.returncode == 0, rerun.stderr
    assert_same(snapshot(one_run[0] / "store"), snapshot(tmp_path / "store"))
    # each alert went out once (a kill before the commit sent nothing; after it, the rerun sent the pending)
    sent = (tmp_path / "sent.jsonl").read_text().splitlines()
    assert len(sent) == len(set(sent)) == len(one_run[1].new_alerts)


def test_a_kill_while_notifying_resends_only_the_alert_in_flight(days, one_run, tmp_path):
    """Killed right after an alert was delivered, before it was marked sent: the next run sends that
    one again, and the alerts file holds it once (several alerts: tests/pipelines/test_job_hostile.py)."""
    inputs = tmp_path / "in"
    inputs.mkdir()
    for p in days:
        shutil.copy2(p, inputs / p.name)
    make_job(tmp_path, inputs)
    n = len(one_run[1].new_alerts)
    killed = _cli_run(tmp_path, kill_at="notified")
    assert killed.returncode == -signal.SIGKILL
    commands = tmp_path / "commands.log"
    assert len(commands.read_text().splitlines()) == 1 and len(ResultsStore(tmp_path / "store").outbox()) == n
    rerun = _cli_run(tmp_path)
    assert rerun.returncode == 0, rerun.stderr
    assert len(commands.read_text().splitlines()) == n + 1
    sent = (tmp_path / "sent.jsonl").read_text().splitlines()
    assert len(sent) == len(set(sent)) == n and ResultsStore(tmp_path / "store").outbox() == []
    assert_same(snapshot(one_run[0] / "store"), snapshot(tmp_path / "store"))


def test_kill_at_random_instants(days, one_run, tmp_path):
    """External SIGKILLs while the job reads, identifies and commits; then a clean run."""
    inputs = tmp_path / "in"
    inputs.mkdir()
    for p in days:
        shutil.copy2(p, inputs / p.name)
    make_job(tmp_path, inputs)
    rng = np.random.default_rng(12)
    for _ in range(4):
        proc = _cli_run(tmp_path, wait=False)
        try:
            proc.wait(timeout=rng.uniform(1.5, 4.0))
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGKILL)
            proc.wait()
        store = ResultsStore(tmp_path / "store")
        if store.exists():  # what is visible is always a whole committed run
            snap = snapshot(tmp_path / "store")
            assert len(snap["files"]) in (0, 7)
    assert _cli_run(tmp_path).returncode == 0
    assert_same(snapshot(one_run[0] / "store"), snapshot(tmp_path / "store"))


def test_a_second_run_exits_with_a_clear_message(days, tmp_path, capsys):
    inputs = tmp_path / "in"
    inputs.mkdir()
    spec = make_job(tmp_path, inputs)
    with ResultsStore(tmp_path / "store").lock("job nightly"):
        proc = _cli_run(tmp_path)
    assert proc.returncode == 75  # EX_TEMPFAIL: try again later
    assert "is in use by job nightly" in proc.stderr and proc.stderr.count("\n") == 1
    with ResultsStore(tmp_path / "store").lock("job nightly"):
        with pytest.raises(JobLockedError):
            run_job(load_job_spec(spec), progress=False)


def test_a_store_of_the_single_manifest_layout_is_refused(days, tmp_path):
    inputs = tmp_path / "in"
    inputs.mkdir()
    make_job(tmp_path, inputs)
    (tmp_path / "store").mkdir()
    (tmp_path / "store" / "_manifest.json").write_text('{"manifest_version": 1, "files": {}}')
    proc = _cli_run(tmp_path)
    assert proc.returncode == 3 and proc.stderr.count("\n") == 1 and "layout 1 (_manifest.json)" in proc.stderr


def test_changed_and_unusable_files(days, tmp_path):
    inputs = tmp_path / "in"
    inputs.mkdir()
    shutil.copy2(days[0], inputs / "a.mcap")
    shutil.copy2(FOREIGN, inputs / "foreign.mcap")
    spec = load_job_spec(make_job(tmp_path, inputs))
    first = run_job(spec, progress=False)
    assert set(first.unusable) == {str(inputs / "foreign.mcap")} and "no belt" in first.unusable[str(inputs / "foreign.mcap")]
    n = len(ResultsStore(tmp_path / "store").read("windows"))
    assert run_job(spec, progress=False).processed == ()  # neither file is retried
    shutil.copy2(days[0], inputs / "a.mcap")  # rewritten with the same content: a touch
    os.utime(inputs / "a.mcap", ns=(1, 2))
    assert run_job(spec, progress=False).processed == ()
    shutil.copy2(days[1], inputs / "a.mcap")  # the same path, new content: replaced, and late for detection
    again = run_job(spec, progress=False)
    assert again.processed == (str(inputs / "a.mcap"),)
    stored = ResultsStore(tmp_path / "store").read("windows")
    assert len(stored) == again.windows + again.late_windows and stored["t_start"].min() >= pd.Timestamp("2024-03-02", tz="UTC")
    assert n > 0


def test_unsettled_files_wait(days, tmp_path):
    inputs = tmp_path / "in"
    inputs.mkdir()
    shutil.copy2(days[0], inputs / "a.mcap")
    spec = load_job_spec(make_job(tmp_path, inputs))
    spec = replace(spec, settle_s=3600.0)  # the file was copied just now
    report = run_job(spec, progress=False)
    assert report.processed == () and len(report.skipped_unsettled) == 1


def test_status_and_report_commands(one_run, capsys, tmp_path):
    root, _ = one_run
    assert main(["status", str(root / "store")]) == 0
    table = capsys.readouterr().out.splitlines()
    assert table[0].split()[:3] == ["belt", "last", "data"]
    b1 = next(line for line in table if line.startswith("b1"))
    assert "alarm" in b1 and "degumming" in b1
    assert main(["status", str(root / "store"), "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert {r["belt_id"]: r["level"] for r in rows} == {"b1": "alarm", "b2": "ok"}
    last = ResultsStore(root / "store").read("windows", "b1")["t_end"].max()
    b1 = next(r for r in rows if r["belt_id"] == "b1")
    assert b1["stale"] and b1["windows_24h"] == b1["rejects_24h"] == 0  # counted back from now: the data is of 2024
    latest = {b.belt_id: b for b in latest_states(root / "store")}  # the belts' state files alone
    assert latest["b1"].level == "alarm" and latest["b1"].last_data == iso_utc(last) and latest["b1"].open_alerts
    assert latest["b1"].risk == b1["risk"] and latest["b2"].baseline == "paper"
    out = tmp_path / "b1.html"
    assert main(["report", str(root / "store"), "--belt", "b1", "--since", "2024-03-03", "--out", str(out)]) == 0
    text = out.read_text()
    assert text.startswith("<!DOCTYPE html>") and "degumming" in text
    assert main(["report", str(root / "store"), "--belt", "nope"]) == 3
    assert "no belt 'nope'" in capsys.readouterr().err
    assert main(["status", str(tmp_path)]) == 3


def test_example_job_spec_parses():
    examples = REPO / "pipelines" / "examples"
    spec = load_job_spec(examples / "nightly.toml")
    assert spec.name == "mine-a-nightly" and spec.settle_s == 600 and spec.belt("trunk-2").overrides == {"cord_count": 6}
    assert spec.compact_parts == 24 and spec.compact_max_file_mb == 512
    assert "job run /etc/belt-monitor/nightly.toml" in (examples / "belt-monitor.cron").read_text()
    assert "OnCalendar=" in (examples / "belt-monitor.timer").read_text()


@pytest.mark.parametrize(
    "body,message",
    [
        ('[job]\nname = "x"\ninputs = "in"\n', "'store' is required"),
        ('[job]\nname = "x"\ninputs = "in"\nstore = "s"\nengine = "spark"\n', "engine must be one of local, dask"),
        ('[job]\nname = "x"\ninputs = "in"\nstore = "s"\nworker = 2\n', "unknown key(s) worker"),
        ('[job]\nname = "x"\ninputs = "in"\nstore = "s"\n[belts.b1]\nbaselin = "b.json"\n', "unknown key(s) baselin"),
        ('[job]\nname = "x"\ninputs = "in"\nstore = "s"\n[compaction]\nparts = 1\n', "parts must be 0 (never)"),
        ("[job\n", "not valid TOML"),
    ],
)
def test_bad_job_specs_are_usage_errors(tmp_path, capsys, body, message):
    spec = tmp_path / "job.toml"
    spec.write_text(body)
    assert main(["job", "run", str(spec)]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
