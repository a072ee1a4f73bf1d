"""The processed-file ledger: a run reads the records of only the days in which something changed."""
from dataclasses import replace

import pytest

from monitor.store import FileRecord, InputFile, ResultsStore
from monitor.store.ledger import read_day, read_summary

DAY_NS = 86_400 * 10**9
BASE = 1_780_000_000 * 10**9 // DAY_NS * DAY_NS  # midnight UTC


def listing(days: int, per_day: int = 24) -> list[InputFile]:
    """Hourly files of one logger over ``days`` days, each modified at the end of its hour."""
    return [InputFile(f"/loggers/a/{d:03d}-{h:02d}.mcap", 1000 + h, BASE + d * DAY_NS + (h * 3600 + 3599) * 10**9)
            for d in range(days) for h in range(per_day)]


def run_once(store: ResultsStore, files, skip=()):
    """One run's bookkeeping: plan, record the new and changed files (as processed) but ``skip``, commit."""
    with store.lock():
        plan = store.ledger_plan(files)
        todo = [f for f in plan.new if f.path not in skip] + [f for f, _ in plan.changed if f.path not in skip]
        if todo or plan.days_read:
            run = store.begin()
            store.record_files(run, plan, [FileRecord(f.path, f.path[-12:], f.size, f.mtime_ns, "sha", parts=("p",))
                                           for f in todo])
            run.commit()
    return plan


def day(d: int) -> str:
    return InputFile("x", 0, BASE + d * DAY_NS).day


@pytest.fixture
def month(tmp_path):
    store = ResultsStore(tmp_path / "store")
    files = listing(30)
    first = run_once(store, files)
    assert len(first.new) == 720 and len(first.days_read) == 30
    return store, files


def test_nothing_new_reads_no_day(month):
    store, files = month
    plan = run_once(store, files)
    assert plan.days_read == () and len(plan.known) == 720 and not plan.new and not plan.changed
    assert len(store.processed_files()) == 720


def test_a_new_file_reads_its_day_only(month):
    store, files = month
    today = InputFile("/loggers/b/new.mcap", 5, BASE + 30 * DAY_NS + 60 * 10**9)
    restored = InputFile("/loggers/b/old.mcap", 5, BASE + 4 * DAY_NS + 60 * 10**9)  # copied with its old time
    plan = run_once(store, files + [today])
    assert plan.days_read == (day(30),) and plan.new == (today,)
    plan = run_once(store, files + [today, restored])
    assert plan.days_read == (day(4),) and plan.new == (restored,)
    assert run_once(store, files + [today, restored]).days_read == ()
    assert len(read_day(store.snapshot(), day(4))) == 25  # the day's file holds the old rows and the new one


def test_a_changed_file_moves_its_record_and_is_found_again(month):
    store, files = month
    old = files[3 * 24 + 5]
    changed = InputFile(old.path, old.size + 10, BASE + 30 * DAY_NS)  # rewritten: new size, new time
    now = [f if f.path != old.path else changed for f in files]
    plan = run_once(store, now)
    assert set(plan.days_read) == {day(3), day(30)} and plan.changed[0][0] == changed
    assert plan.changed[0][1].mtime_ns == old.mtime_ns  # the previous record, for its parts
    statuses = {r.status for r in read_day(store.snapshot(), day(3)) if r.path == old.path}
    assert statuses == {"processed", "moved"}
    assert store.processed_files()[old.path].mtime_ns == changed.mtime_ns
    assert run_once(store, now).days_read == ()
    back = [f if f.path != old.path else replace(changed, size=old.size + 20, mtime_ns=BASE + 31 * DAY_NS) for f in files]
    plan = run_once(store, back)  # changed again: its latest record is the one of day 30
    assert plan.changed[0][1].mtime_ns == changed.mtime_ns and set(plan.days_read) == {day(30), day(31)}


def test_files_that_leave_the_inputs_make_their_day_read_once(month):
    store, files = month
    archived = [f for f in files if f.day != day(2)]
    assert run_once(store, archived).days_read == (day(2),)
    assert day(2) not in read_summary(store.snapshot())
    assert run_once(store, archived).days_read == ()
    plan = run_once(store, files)  # moved back with their times: known again from their day's records
    assert plan.days_read == (day(2),) and not plan.new and len(plan.known) == 720


def test_a_change_not_processed_yet_keeps_its_day_read(month):
    store, files = month
    old = files[7 * 24]
    changed = InputFile(old.path, old.size + 1, BASE + 30 * DAY_NS)
    now = [f if f.path != old.path else changed for f in files]
    for _ in range(2):  # still being written: not processed, its old record still its latest
        plan = run_once(store, now, skip={old.path})
        assert day(7) in plan.days_read and plan.changed[0][0] == changed
        assert read_summary(store.snapshot())[day(7)] == {"dirty": True}
    run_once(store, now)
    assert run_once(store, now).days_read == ()
