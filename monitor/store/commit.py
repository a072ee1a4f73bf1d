"""The staged commit: everything a run (or a compaction) changes becomes visible at one instant.

1. The commit writes every new file under ``_staging/<run>/`` at its relative path in the
   store (data parts, ledger days, belt states, the outbox...), plus ``_commit.json`` (its
   number and the files it retires) and the next ``_head.json``; everything is flushed to disk.
2. It writes ``_staging/<run>/_COMPLETE`` (atomically): from here on the commit is decided.
3. It moves each staged file into place (``os.replace``, atomic per file), deletes the files
   it retires, replaces ``_head.json`` and removes the staging directory.

:func:`recover` rolls a ``_COMPLETE`` staging directory forward (step 3 again; each step is
idempotent) and deletes an incomplete one, so a kill at any instant leaves the store as it was
or as it will be. Readers (:mod:`monitor.store.snapshot`) see the store as it will be as soon
as ``_COMPLETE`` exists, so what they read never mixes two commits.

The steps call a checkpoint hook (:data:`CHECKPOINTS`); the kill tests stop the process there.
"""
from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import shutil
from dataclasses import replace
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from monitor.errors import InputDataError, JobLockedError, MonitorError
from monitor.iotools.files import PARTIAL_MARK, atomic_output, atomic_write_text, fsync_path
from monitor.store.layout import (
    BELTS_DIR,
    COMPACT,
    DATA_KINDS,
    FILE_LIST,
    HEAD,
    LEDGER_DIR,
    LOG_KINDS,
    MONTHLY_LOGS,
    PART,
    STAGING,
    Head,
    check_belt_id,
    data_partition,
    head_text,
    is_compacted,
    is_data_file,
    log_partition,
    month_of,
)

__all__ = ["CHECKPOINTS", "StagedRun", "hold_lock", "recover", "publish", "TOMBSTONE_SCHEMA", "ROW_GROUP_ROWS",
           "StoreWriteError", "writing"]

#: The steps of the commit protocol at which the store's checkpoint hook is called: ``staged``
#: (files written, not complete), ``complete`` (marker written), ``published-part`` (after each
#: file moved into place), ``published-manifest`` (head replaced, staging not yet removed); and
#: ``notified`` (an alert delivered, the commit that marks it sent not yet begun).
CHECKPOINTS = ("staged", "complete", "published-part", "published-manifest", "notified")

#: A run's own files in its staging directory (not published as they are).
_BOOKKEEPING = ("_commit.json", "_COMPLETE", HEAD)
#: Rows per Parquet row group: readers skip whole groups outside the times they want.
ROW_GROUP_ROWS = 16_384
#: Schema of a tombstone: a part with no rows, that hides the compacted rows of its source.
TOMBSTONE_SCHEMA = pa.schema([("t_start", pa.timestamp("ns", tz="UTC")), ("t_end", pa.timestamp("ns", tz="UTC")),
                              ("source_key", pa.string())])


class StoreWriteError(MonitorError, OSError):
    """The store cannot be written: its disk is full, or it is read-only or not the user's to write.

    What was not committed is done again by the next run once the cause is removed (a decided
    commit is completed by it). ``reason`` is ``full`` or ``read-only``.
    """

    def __init__(self, message: str, reason: str):
        super().__init__(message)
        self.reason = reason


#: errno values that mean the store cannot be written, and what to tell.
_UNWRITABLE = {
    errno.ENOSPC: ("full", "no space left on the device: free space and run again"),
    errno.EDQUOT: ("full", "the disk quota is exhausted: free space and run again"),
    errno.EROFS: ("read-only", "the file system is read-only: mount it read-write, or give the job another store"),
    errno.EACCES: ("read-only", "permission denied: the store must be writable by this user"),
    errno.EPERM: ("read-only", "operation not permitted: the store must be writable by this user"),
}


@contextlib.contextmanager
def writing(root: Path):
    """Turn the errors of a full or read-only store into one :class:`StoreWriteError` naming the store."""
    try:
        yield
    except StoreWriteError:
        raise
    except OSError as exc:
        code = exc.errno if exc.errno is not None else next(  # Arrow's errors may carry the text only
            (c for c in _UNWRITABLE if os.strerror(c) in str(exc)), None)
        inside = not exc.filename or os.path.commonpath(
            [os.path.abspath(exc.filename), os.path.abspath(root)]) == os.path.abspath(root)
        if code not in _UNWRITABLE or not inside:
            raise  # another error, or another file's
        reason, hint = _UNWRITABLE[code]
        where = f" ({exc.filename})" if exc.filename else ""
        raise StoreWriteError(f"cannot write the results store {root}{where}: {hint}; nothing more was committed, "
                              "the next run completes or redoes this one", reason) from None


@contextlib.contextmanager
def hold_lock(root: Path, holder: str):
    """Hold the store's lock (an ``flock`` on ``_lock``, released by the kernel if the holder dies).

    Raises
    ------
    JobLockedError
        Another process holds it.
    """
    if root.exists() and not root.is_dir():
        raise InputDataError(f"{root}: the results store is a file, not a directory")
    with writing(root):
        root.mkdir(parents=True, exist_ok=True)
        fd = os.open(root / "_lock", os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            who = os.pread(fd, 4096, 0).decode("utf-8", "replace").strip() or "another process"
            raise JobLockedError(f"{root} is in use by {who}; try again when it has finished") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{holder} (pid {os.getpid()})".encode(), 0)
        yield
    finally:
        os.close(fd)


class StagedRun:
    """A commit being written; nothing it does is visible until :meth:`commit`.

    Made by :meth:`monitor.store.ResultsStore.begin`. ``number`` is the commit's number (the
    head's plus one); ``partitions`` the data and record partitions it writes to.
    """

    def __init__(self, root: Path, directory: Path, head: Head, checkpoint):
        self.root, self.directory, self.head, self._checkpoint = root, directory, head, checkpoint
        self.number = head.commit + 1
        self.retired: set[str] = set()
        self.partitions: set[str] = set()
        self._staged: set[str] = set()

    # -- data ------------------------------------------------------------------------------
    def write_parts(self, kind: str, belt_id: str, frame: pd.DataFrame, key: str) -> list[str]:
        """Stage the rows of one input file and belt, one part per month of ``t_start``.

        Each row gets ``source_key = key``; the part is ``part-<key>.parquet``, so writing the
        same input again replaces its part.

        Returns
        -------
        list of str
            The partitions written (relative directories), for the file's ledger record.
        """
        if kind not in DATA_KINDS:
            raise ValueError(f"kind must be one of {DATA_KINDS}")
        if frame.empty:
            return []
        frame = frame.drop(columns=["belt_id", "_source", "source_key"], errors="ignore").assign(source_key=key)
        frame = frame.sort_values("t_start", kind="stable")
        written = []
        months = frame["t_start"].dt.tz_convert("UTC").dt.strftime("%Y-%m")
        for month, part in frame.groupby(months, sort=True):
            partition = data_partition(kind, belt_id, month)
            self._write_table(f"{partition}/{PART}{key}.parquet", pa.Table.from_pandas(part, preserve_index=False))
            written.append(partition)
        return written

    def retire_source(self, partition: str, key: str) -> None:
        """Remove the rows of input ``key`` from a data partition (its old parts, once reprocessed).

        Its part is deleted; where compacted files may hold rows of it, a part with no rows
        takes its place, which hides them (:mod:`monitor.store.snapshot`) until compaction
        drops them.
        """
        directory = self.root / partition
        names = set(os.listdir(directory)) if directory.is_dir() else set()
        rel = f"{partition}/{PART}{key}.parquet"
        if any(is_compacted(n) for n in names):
            self._write_table(rel, TOMBSTONE_SCHEMA.empty_table())
        elif f"{PART}{key}.parquet" in names:
            self.retire([rel])

    def append_log(self, kind: str, belt_id: str, frame: pd.DataFrame) -> list[str]:
        """Stage records of one belt (``bins``, ``drift`` split by month, or ``alerts``), with ``commit``."""
        if frame.empty:
            return []
        frame = frame.drop(columns=["belt_id"], errors="ignore").assign(commit=self.number)
        if kind in MONTHLY_LOGS:
            groups = frame.groupby(frame[MONTHLY_LOGS[kind]].map(month_of), sort=True)
        elif kind == "alerts":
            groups = [(None, frame)]
        else:
            raise ValueError(f"kind must be one of {', '.join(LOG_KINDS)}")
        written = []
        for month, part in groups:
            partition = log_partition(kind, belt_id, month)
            self._write_table(f"{partition}/{PART}{self.number:08d}.parquet",
                              pa.Table.from_pandas(part, preserve_index=False))
            written.append(partition)
        return written

    def append_alerts(self, belt_id: str, records) -> list[str]:
        """Stage alert records (:meth:`monitor.detection.Alert.to_record`) of one belt."""
        records = list(records)
        frame = pd.DataFrame({
            "level": [r["level"] for r in records], "cause": [r["cause"] for r in records],
            "t_first": [r["t_first"] for r in records], "t_raised": [r["t_raised"] for r in records],
            "t_last": [r["t_last"] for r in records], "open": [bool(r.get("open")) for r in records],
            "record": [json.dumps(r, sort_keys=True) for r in records],
        })
        return self.append_log("alerts", belt_id, frame)

    def write_ledger_day(self, day: str, table: pa.Table) -> None:
        """Stage the whole ledger of one day (it replaces the committed one)."""
        self._write_table(f"{LEDGER_DIR}/{day}.parquet", table, partition=False)

    def write_compacted(self, partition: str, index: int, table: pa.Table) -> str:
        """Stage a compacted file of a partition; return its relative path."""
        rel = f"{partition}/{COMPACT}{self.number:08d}-{index:03d}.parquet"
        self._write_table(rel, table)
        return rel

    # -- small files -----------------------------------------------------------------------
    def put_json(self, relative_path: str, value, compact: bool = False) -> None:
        """Stage a small JSON file (a belt's state, the outbox, the ledger summary; ``compact``: no layout)."""
        text = json.dumps(value, sort_keys=True, separators=(",", ":")) if compact else \
            json.dumps(value, sort_keys=True, indent=1)
        self._write_text(relative_path, text)

    def put_belt_table(self, belt_id: str, name: str, frame: pd.DataFrame) -> None:
        """Stage a belt's small table ``_belts/<belt_id>.<name>.parquet`` (e.g. what its drift tracker holds open)."""
        self._write_table(f"{BELTS_DIR}/{check_belt_id(belt_id)}.{name}.parquet",
                          pa.Table.from_pandas(frame, preserve_index=False), partition=False)

    def write_side_file(self, relative_path: str, text: str) -> None:
        """Stage a small text file (e.g. a copy of a baseline) to publish at ``relative_path``."""
        rel = Path(relative_path)
        if rel.is_absolute() or ".." in rel.parts or rel.parts[0] in DATA_KINDS + LOG_KINDS or \
                rel.name.startswith("_") or rel.parts[0].startswith("_"):
            raise ValueError(f"not a side-file path: {relative_path}")
        self._write_text(relative_path, text)

    def retire(self, relative_paths) -> None:
        """Delete these committed files at commit."""
        self.retired.update(str(p) for p in relative_paths)

    # -- commit ----------------------------------------------------------------------------
    def commit(self, count_as_run: bool = True) -> Head:
        """Make the commit visible, atomically with respect to a kill (module docstring); return the new head.

        ``count_as_run`` False for a bookkeeping commit (notifications sent, compaction).
        """
        self._list_partitions()
        clash = self.retired & self._staged
        if clash:
            raise ValueError(f"a commit cannot both write and retire {sorted(clash)[0]}")
        head = replace(self.head, commit=self.number, runs=self.head.runs + int(count_as_run))
        atomic_write_text(self.directory / "_commit.json",
                          json.dumps({"commit": self.number, "retired": sorted(self.retired)}, indent=1))
        atomic_write_text(self.directory / HEAD, head_text(head))
        for directory in sorted({(self.directory / rel).parent for rel in self._staged}):
            fsync_path(directory)
        fsync_path(self.directory)
        self._checkpoint("staged")
        atomic_write_text(self.directory / "_COMPLETE", "")
        self._checkpoint("complete")
        publish(self.root, self.directory, self._checkpoint)
        return head

    def discard(self) -> None:
        """Give the commit up (nothing was published)."""
        shutil.rmtree(self.directory, ignore_errors=True)
        with contextlib.suppress(OSError):
            self.directory.parent.rmdir()

    # -- internals -------------------------------------------------------------------------
    def _list_partitions(self) -> None:
        """Stage the file list (:data:`FILE_LIST`) of every partition this commit writes to or retires from."""
        retired: dict[str, set] = {}
        for rel in self.retired:
            parent, _, name = rel.rpartition("/")
            if is_data_file(name):
                retired.setdefault(parent, set()).add(name)
        for partition in sorted(self.partitions | set(retired)):
            if partition.split("/", 1)[0] not in DATA_KINDS + LOG_KINDS:
                continue
            files = {}
            for directory in (self.root / partition, self.directory / partition):
                with contextlib.suppress(FileNotFoundError, NotADirectoryError), os.scandir(directory) as entries:
                    files.update((e.name, e.stat().st_size) for e in entries
                                 if e.is_file() and is_data_file(e.name) and PARTIAL_MARK not in e.name)
            for name in retired.get(partition, ()):
                files.pop(name, None)
            rel = f"{partition}/{FILE_LIST}"
            if files:
                self._write_text(rel, json.dumps({"files": dict(sorted(files.items()))}, separators=(",", ":")))
            elif (self.root / rel).exists():
                self.retired.add(rel)

    def _write_table(self, rel: str, table: pa.Table, partition: bool = True) -> None:
        target = self.directory / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        with atomic_output(target) as tmp:
            pq.write_table(table, tmp, row_group_size=ROW_GROUP_ROWS)
        self._staged.add(rel)
        if partition:
            self.partitions.add(rel.rsplit("/", 1)[0])

    def _write_text(self, rel: str, text: str) -> None:
        target = self.directory / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(target, text)
        self._staged.add(rel)


def staged_files(run_dir: Path) -> list[str]:
    """Relative paths of the files a staging directory publishes (not its own bookkeeping, nor temporaries)."""
    out = []
    for p in run_dir.rglob("*"):
        rel = p.relative_to(run_dir).as_posix()
        if p.is_file() and rel not in _BOOKKEEPING and PARTIAL_MARK not in p.name:
            out.append(rel)
    return sorted(out)


def publish(root: Path, run_dir: Path, checkpoint) -> None:
    """Step 3 of the protocol; idempotent, so a killed publish can be repeated."""
    record_path = run_dir / "_commit.json"
    if not record_path.exists():  # killed while removing the staging directory: all was published
        _remove(run_dir)
        return
    try:
        record = json.loads(record_path.read_text())
    except json.JSONDecodeError as exc:  # written atomically before _COMPLETE: cannot be torn
        raise InputDataError(f"{record_path}: damaged commit record ({exc})") from None
    touched = set()
    for rel in staged_files(run_dir):
        target = root / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        os.replace(run_dir / rel, target)
        touched.add(target.parent)
        checkpoint("published-part")
    for rel in record.get("retired", []):
        with contextlib.suppress(FileNotFoundError):
            (root / rel).unlink()
        parent = (root / rel).parent
        with contextlib.suppress(OSError):
            parent.rmdir()  # a partition left empty
        touched.add(parent if parent.exists() else parent.parent)
    for directory in sorted(d for d in touched if d.exists()):
        fsync_path(directory)
    if (run_dir / HEAD).exists():
        os.replace(run_dir / HEAD, root / HEAD)
        fsync_path(root)
    checkpoint("published-manifest")
    record_path.unlink()
    _remove(run_dir)


def _remove(run_dir: Path) -> None:
    shutil.rmtree(run_dir, ignore_errors=True)
    with contextlib.suppress(OSError):
        run_dir.parent.rmdir()  # _staging, when no other run is in it


def recover(root: Path, checkpoint) -> list[str]:
    """Finish or discard what a killed commit left in ``_staging``; one line per staging directory."""
    staging = root / STAGING
    done = []
    if not staging.is_dir():
        return done
    for run_dir in sorted(p for p in staging.iterdir() if p.is_dir()):
        if (run_dir / "_COMPLETE").exists():
            publish(root, run_dir, checkpoint)
            done.append(f"rolled forward the interrupted commit {run_dir.name}")
        else:
            shutil.rmtree(run_dir)
            done.append(f"discarded the unfinished commit {run_dir.name}")
    with contextlib.suppress(OSError):
        staging.rmdir()
    return done
