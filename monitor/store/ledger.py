"""The processed-file ledger: which input files a store holds, found without reading its history.

Every processed input file has a record (:class:`FileRecord`: path, size, modification time,
content digest, the partitions its rows went to, its key, the commit). Records live in
``_ledger/<YYYY-MM-DD>.parquet``, by the UTC day of the file's **modification time**: a file's
record is found from what ``stat`` says of it, and new files, which loggers have just written,
all fall in the last day or two. A day's file is rewritten whole by a commit that adds to it
(old rows and new; it holds one day of files, so the cost does not grow with history).

``_ledger/_summary.json`` holds, per day, the number and an order-free digest (XOR of a
128-bit hash of ``path, size, mtime_ns``) of the input files of that day known to be
processed with exactly that identity, as the inputs were at the last commit. A run lists its
inputs, computes the same per day, and reads the ledger of **only the days whose digest
differs** (:func:`plan`): a day with a new, changed, touched or vanished file. Every other
day's files are known without reading a row. A file that changes moves its record to the day
of its new modification time; a ``moved`` record left in the old day says so. A day that a
file being rewritten still points to (e.g. not settled yet) is marked dirty, and read again
until that file has been processed.

A file that leaves the inputs is forgotten by the summary (its rows and records stay); should a
file appear at that path again with another modification time, it is processed as a new file
(its parts, named after the path, replace the earlier file's in the partitions both cover).
"""
from __future__ import annotations

import hashlib
from dataclasses import asdict, dataclass, replace

import pyarrow as pa

from monitor.errors import InputDataError
from monitor.store.bookkeeping import LEDGER_SCHEMA, damaged, read_json, read_ledger_table, summary_problem
from monitor.store.layout import LEDGER_DIR, SUMMARY, day_of_ns

__all__ = ["InputFile", "FileRecord", "LedgerPlan", "LEDGER_SCHEMA", "plan", "stage", "read_records", "read_summary",
           "read_day", "stage_lost"]

#: ``processed``: identified; ``unusable``: it could not be used at all (``error`` says why; it is
#: not tried again until it changes); ``touched``: its modification time changed, not its content;
#: ``moved``: its record is now in another day; ``lost``: its rows were lost from the store
#: (``belt-monitor store verify --repair``), so it is processed again.
STATUSES = ("processed", "unusable", "touched", "moved", "lost")
#: Records that do not stand for the file: it is looked up elsewhere, or processed as new.
_VOID = ("moved", "lost")


@dataclass(frozen=True)
class InputFile:
    """An input file as listed: resolved path, size, modification time (ns)."""

    path: str
    size: int
    mtime_ns: int

    @property
    def day(self) -> str:
        return day_of_ns(self.mtime_ns)

    def digest(self) -> int:
        text = f"{self.path}\0{self.size}\0{self.mtime_ns}".encode("utf-8", "surrogateescape")
        return int.from_bytes(hashlib.blake2b(text, digest_size=16).digest(), "big")


@dataclass(frozen=True)
class FileRecord:
    """One row of the ledger (see :data:`STATUSES`)."""

    path: str
    key: str
    size: int
    mtime_ns: int
    sha256: str
    status: str = "processed"
    error: str | None = None
    lost: tuple = ()
    parts: tuple = ()
    windows: int = 0
    rejects: int = 0
    commit: int = 0

    @property
    def day(self) -> str:
        return day_of_ns(self.mtime_ns)

    def matches(self, f: InputFile) -> bool:
        """The record is of this file as it is now."""
        return self.status not in _VOID and self.size == f.size and self.mtime_ns == f.mtime_ns

    def row(self) -> dict:
        out = asdict(self)
        out["lost"], out["parts"] = list(self.lost), list(self.parts)
        return out

    @classmethod
    def from_row(cls, row: dict) -> "FileRecord":
        return cls(**{**row, "lost": tuple(row.get("lost") or ()), "parts": tuple(row.get("parts") or ())})


def _latest(records) -> dict[str, FileRecord]:
    """The latest record of each path (a ``moved`` record loses a tie: it points at its sibling)."""
    latest: dict[str, FileRecord] = {}
    for r in records:
        old = latest.get(r.path)
        if old is None or (r.commit, r.status != "moved") > (old.commit, old.status != "moved"):
            latest[r.path] = r
    return latest


def read_summary(snap) -> dict:
    """``{day: {"files": n, "digest": hex} or {"dirty": true}}`` of the committed ledger."""
    path = snap.path(SUMMARY)
    if path is None:
        return {}
    return dict(read_json(path, "ledger summary", summary_problem).get("days", {}))


def read_day(snap, day: str) -> list[FileRecord]:
    """Every record of one day."""
    path = snap.path(f"{LEDGER_DIR}/{day}.parquet")
    if path is None:
        return []
    try:
        return [FileRecord.from_row({f.name: r.get(f.name) for f in LEDGER_SCHEMA})
                for r in read_ledger_table(path).to_pylist()]
    except (TypeError, ValueError) as exc:
        if isinstance(exc, InputDataError):
            raise
        raise damaged(path, "ledger day", exc) from None


def read_records(snap) -> dict[str, FileRecord]:
    """The latest record of every path the ledger knows (reads the whole ledger: for checks and tests)."""
    rows = []
    for name in snap.files(LEDGER_DIR):
        if name.endswith(".parquet"):
            rows += read_day(snap, name[:-len(".parquet")])
    return {p: r for p, r in _latest(rows).items() if r.status not in _VOID}


def _fold(files) -> tuple[int, int]:
    digest = 0
    for f in files:
        digest ^= f.digest()
    return len(files), digest


@dataclass(frozen=True)
class LedgerPlan:
    """What the ledger says of a listing of the inputs (:func:`plan`).

    Attributes
    ----------
    known : tuple of str
        Paths processed with their current size and modification time.
    new : tuple of InputFile
        Files with no record.
    changed : tuple of (InputFile, FileRecord)
        Files whose latest record is of another size or modification time.
    days_read : tuple of str
        The ledger days read (those whose digest differed).
    """

    listing: tuple
    known: tuple
    new: tuple
    changed: tuple
    days_read: tuple
    day_rows: dict
    summary: dict

    def previous(self, path: str) -> FileRecord | None:
        """The latest record of ``path`` among the days read (None if none)."""
        r = _latest(r for rows in self.day_rows.values() for r in rows if r.path == path).get(path)
        return None if r is None or r.status in _VOID else r


def plan(snap, listing) -> LedgerPlan:
    """Sort a listing of the inputs into known, new and changed files, reading only the days needed."""
    listing = tuple(listing)
    summary = read_summary(snap)
    by_day: dict[str, list] = {}
    for f in listing:
        by_day.setdefault(f.day, []).append(f)
    days_read = []
    for day in sorted(set(by_day) | set(summary)):
        n, digest = _fold(by_day.get(day, []))
        entry = summary.get(day)
        if entry is None:
            stale = n > 0
        else:
            stale = bool(entry.get("dirty")) or entry.get("files") != n or entry.get("digest") != f"{digest:032x}"
        if stale:
            days_read.append(day)
    day_rows = {day: tuple(read_day(snap, day)) for day in days_read}
    latest = _latest(r for rows in day_rows.values() for r in rows)
    read = set(days_read)
    known, new, changed = [], [], []
    for f in listing:
        if f.day not in read:
            known.append(f.path)
            continue
        r = latest.get(f.path)
        if r is None or r.status in _VOID:
            new.append(f)
        elif r.matches(f):
            known.append(f.path)
        else:
            changed.append((f, r))
    return LedgerPlan(listing, tuple(known), tuple(new), tuple(changed), tuple(days_read), day_rows, summary)


def stage(run, snap, the_plan: LedgerPlan, records) -> dict:
    """Stage the records of a commit (new ``processed``/``touched`` ones) and the next summary.

    Parameters
    ----------
    run : StagedRun
    snap : Snapshot
        The committed store (to read a day a record goes to that the plan did not read).
    the_plan : LedgerPlan
    records : iterable of FileRecord
        Given the commit's number here.

    Returns
    -------
    dict
        The summary staged.
    """
    records = [replace(r, commit=run.number) for r in records]
    rows = {day: list(rs) for day, rs in the_plan.day_rows.items()}
    added: dict[str, list] = {}
    for r in records:
        previous = the_plan.previous(r.path)
        added.setdefault(r.day, []).append(r)
        if previous is not None and previous.day != r.day:
            added.setdefault(previous.day, []).append(replace(previous, status="moved", commit=run.number))
    for day, new_rows in sorted(added.items()):
        if day not in rows:
            rows[day] = read_day(snap, day)
        rows[day] = rows[day] + new_rows
        _write_day(run, day, rows[day])
    listing = {f.path: f for f in the_plan.listing}
    settled = set(the_plan.known) | {r.path for r in records}
    summary = dict(the_plan.summary)
    for day in sorted(set(the_plan.days_read) | set(added)):
        files, digest, dirty = 0, 0, False
        for path, r in _latest(rows[day]).items():
            f = listing.get(path)
            if r.status == "moved" or f is None:
                continue  # its record is elsewhere now, or the file left the inputs
            if r.matches(f):
                files, digest = files + 1, digest ^ f.digest()
            elif path not in settled:
                dirty = True  # a changed file not processed yet: read this day until it is
        if dirty:
            summary[day] = {"dirty": True}
        elif files:
            summary[day] = {"files": files, "digest": f"{digest:032x}"}
        else:
            summary.pop(day, None)
    run.put_json(SUMMARY, {"days": dict(sorted(summary.items()))}, compact=True)
    return summary


def _write_day(run, day: str, rows) -> None:
    table = pa.Table.from_pylist([r.row() for r in sorted(rows, key=lambda r: (r.path, r.commit))], schema=LEDGER_SCHEMA)
    run.write_ledger_day(day, table)


def stage_lost(run, snap, records, summary: dict) -> dict:
    """Stage ``lost`` records of these files (their rows are gone: processed again by the next run).

    Each one's day is marked dirty in ``summary`` (so the next run reads it); returns the summary,
    which the caller stages.
    """
    by_day: dict[str, list] = {}
    for r in records:
        by_day.setdefault(r.day, []).append(replace(r, status="lost", commit=run.number))
    summary = dict(summary)
    for day, lost in sorted(by_day.items()):
        _write_day(run, day, read_day(snap, day) + lost)
        summary[day] = {"dirty": True}
    return summary
