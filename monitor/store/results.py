"""The results store of scheduled jobs: partitioned Parquet, exactly-once commits, bookkeeping of flat cost.

Layout: :mod:`monitor.store.layout`. Every change is a staged commit
(:mod:`monitor.store.commit`): a kill at any instant leaves the store as it was or as it will
be, and :meth:`ResultsStore.recover` finishes or discards what a killed commit left. Readers
see one commit, never a mixture (:mod:`monitor.store.snapshot`), and read only the partitions
a query needs (:mod:`monitor.store.reading`).

What a run reads and writes does not grow with the store's history:

* the **ledger** of processed files is kept by day of the files' modification time with a
  digest per day (:mod:`monitor.store.ledger`): a run reads the records of only the days in
  which something changed;
* each **belt's current state** (detector state, last data, level and cause, latest risk,
  baseline, description, open alerts, counts) is a small JSON file, ``_belts/<id>.json``,
  rewritten only by a commit that has data of that belt;
* **alerts**, the hourly **evidence bins** and the rubber's daily **drift** ratios are records
  appended as parts (the latest record of each episode, bin or period wins); alerts waiting to
  be notified are in ``_outbox.json``;
* rows of windows and rejects go to ``part-<key>.parquet`` per input file, belt and month; part
  names derive from the input's path, so processing a file again replaces its parts.

Compaction (:mod:`monitor.store.compaction`) merges a partition's parts into a few large files
in the same kind of commit.
"""
from __future__ import annotations

import contextlib
import json
import uuid
from pathlib import Path

import pandas as pd

from monitor.errors import InputDataError
from monitor.store.bookkeeping import belt_state_problem, outbox_problem, read_json, read_parquet_file
from monitor.store.commit import StagedRun, hold_lock, recover, writing
from monitor.store.compaction import DEFAULT_MAX_FILE_BYTES, CompactionReport, compact_partitions, partitions_to_compact
from monitor.store.layout import BELTS_DIR, HEAD, KINDS, OUTBOX, STAGING, Head, check_belt_id, read_head
from monitor.store.ledger import FileRecord, LedgerPlan, plan, read_records, stage
from monitor.store.reading import read_data, read_log
from monitor.store.snapshot import Snapshot, read_consistent

__all__ = ["ResultsStore", "StoreView"]


class ResultsStore:
    """A results store rooted at a directory (created when first committed to).

    Parameters
    ----------
    root : path
    checkpoint : callable, optional
        Called with the name of each step of the commit protocol
        (:data:`monitor.store.CHECKPOINTS`) as it is reached; the default does nothing. The
        kill tests pass one that stops the process.
    """

    def __init__(self, root: str | Path, checkpoint=None):
        self.root = Path(root)
        if checkpoint is not None:
            self.checkpoint = checkpoint

    @staticmethod
    def checkpoint(name: str) -> None:
        """Called at each step of the commit protocol; does nothing."""

    def _hook(self, name: str) -> None:
        self.checkpoint(name)

    # -- state of the store ------------------------------------------------------------------
    def exists(self) -> bool:
        """Whether anything was ever committed here."""
        return (self.root / HEAD).exists() or (self.root / "_manifest.json").exists()

    def head(self) -> Head:
        """The committed head (refuses a store of another layout with :class:`InputDataError`)."""
        return read_head(self.root)

    def require(self) -> "ResultsStore":
        """This store, if it is one of this layout (for readers).

        Raises
        ------
        InputDataError
            Not a results store, or one of another layout.
        """
        if not self.exists():
            raise InputDataError(f"{self.root}: not a results store (no {HEAD}); run 'belt-monitor job run' first")
        self.head()
        return self

    def check(self) -> "ResultsStore":
        """This store, if its bookkeeping files are sound (the cheap part of :meth:`verify`).

        Raises
        ------
        InputDataError
            One is damaged: the line names it and the command that repairs it.
        """
        from monitor.store.verify import require_sound_bookkeeping

        require_sound_bookkeeping(self.root)
        return self

    def verify(self):
        """Every check of ``belt-monitor store verify`` (:func:`monitor.store.verify.verify_store`)."""
        from monitor.store.verify import verify_store

        return verify_store(self.root)

    def repair(self) -> list[str]:
        """Repair what :meth:`verify` finds (:func:`monitor.store.verify.repair_store`); hold the lock."""
        from monitor.store.verify import repair_store

        return repair_store(self)

    # -- writing -----------------------------------------------------------------------------
    @contextlib.contextmanager
    def lock(self, holder: str = "job"):
        """Hold the store's lock for a run or a compaction.

        Raises
        ------
        JobLockedError
            Another process holds it.
        StoreWriteError
            The store cannot be written (disk full, read-only), when taking the lock or while holding it.
        """
        with hold_lock(self.root, holder), writing(self.root):
            yield self

    def recover(self) -> list[str]:
        """Finish or discard what a killed commit left in ``_staging`` (one line per commit); hold the lock."""
        self.head()
        return recover(self.root, self._hook)

    def begin(self, name: str | None = None) -> StagedRun:
        """Start a commit: files go to a fresh staging directory until :meth:`StagedRun.commit`; hold the lock.

        Raises
        ------
        RuntimeError
            A decided commit is still to be published (call :meth:`recover` first).
        """
        head = self.head()
        staging = self.root / STAGING
        if staging.is_dir() and any((p / "_COMPLETE").exists() for p in staging.iterdir()):
            raise RuntimeError(f"{self.root}: a decided commit is still to be published; recover() first")
        name = name or f"commit-{head.commit + 1:08d}-{uuid.uuid4().hex[:8]}"
        directory = self.root / STAGING / name
        directory.mkdir(parents=True)
        return StagedRun(self.root, directory, head, self._hook)

    def mark_notified(self, pending: list[dict]) -> None:
        """Commit the outbox as ``pending``: what is left after an alert was delivered; hold the lock.

        Called right after each delivery: the ``notified`` checkpoint, then a bookkeeping
        commit of its own, so a kill re-sends at most the alert just delivered.
        """
        self.checkpoint("notified")
        run = self.begin()
        run.put_json(OUTBOX, {"pending": list(pending)})
        run.commit(count_as_run=False)

    def ledger_plan(self, listing) -> LedgerPlan:
        """What the ledger says of a listing of the inputs (:func:`monitor.store.ledger.plan`)."""
        return plan(Snapshot(self.root), listing)

    def record_files(self, run: StagedRun, the_plan: LedgerPlan, records) -> dict:
        """Stage the ledger records of a run's files and the next summary (:func:`monitor.store.ledger.stage`)."""
        return stage(run, Snapshot(self.root), the_plan, records)

    def compact(self, min_files: int = 2, candidates=None, kinds=KINDS, belts=None,
                max_file_bytes: int = DEFAULT_MAX_FILE_BYTES, progress=None) -> CompactionReport:
        """Compact every partition with at least ``min_files`` files (of ``candidates``, if given); hold the lock."""
        partitions = partitions_to_compact(self.root, min_files, candidates, kinds, belts)
        return compact_partitions(self, partitions, max_file_bytes, progress)

    # -- reading -----------------------------------------------------------------------------
    def snapshot(self) -> Snapshot:
        """The store as one commit shows it (:class:`monitor.store.snapshot.Snapshot`)."""
        return Snapshot(self.root)

    def consistent(self, read):
        """``read(view)`` with a :class:`StoreView` of one commit: several reads that agree with each other."""
        return read_consistent(self.root, lambda snap: read(StoreView(snap)))

    def read(self, kind: str, belt_id: str | None = None, since=None, columns: list[str] | None = None,
             time_column: str = "t_start", sources: bool = False) -> pd.DataFrame:
        """:meth:`StoreView.read` of the latest commit."""
        return self.consistent(lambda v: v.read(kind, belt_id, since, columns, time_column, sources))

    def bins(self, belt_id: str | None = None, since=None) -> pd.DataFrame:
        """:meth:`StoreView.bins` of the latest commit."""
        return self.consistent(lambda v: v.bins(belt_id, since))

    def drift(self, belt_id: str | None = None, since=None) -> pd.DataFrame:
        """:meth:`StoreView.drift` of the latest commit."""
        return self.consistent(lambda v: v.drift(belt_id, since))

    def alerts(self, belt_id: str | None = None, since=None) -> list[dict]:
        """:meth:`StoreView.alerts` of the latest commit."""
        return self.consistent(lambda v: v.alerts(belt_id, since))

    def belts(self) -> dict[str, dict]:
        """:meth:`StoreView.belts` of the latest commit."""
        return self.consistent(lambda v: v.belts())

    def belt(self, belt_id: str) -> dict | None:
        """:meth:`StoreView.belt` of the latest commit."""
        return self.consistent(lambda v: v.belt(belt_id))

    def outbox(self) -> list[dict]:
        """Alert records committed and not yet notified."""
        return self.consistent(lambda v: v.outbox())

    def belt_table(self, belt_id: str, name: str) -> pd.DataFrame | None:
        """:meth:`StoreView.belt_table` of the latest commit."""
        return self.consistent(lambda v: v.belt_table(belt_id, name))

    def processed_files(self) -> dict[str, FileRecord]:
        """The latest ledger record of every processed file (reads the whole ledger)."""
        return read_consistent(self.root, read_records)


class StoreView:
    """Reads of one commit of a store (made by :meth:`ResultsStore.consistent`)."""

    def __init__(self, snap: Snapshot):
        self.snap = snap

    def read(self, kind: str, belt_id: str | None = None, since=None, columns: list[str] | None = None,
             time_column: str = "t_start", sources: bool = False) -> pd.DataFrame:
        """Rows of windows or rejects, sorted by ``belt_id, t_start``.

        Parameters
        ----------
        kind : {"windows", "rejects"}
        belt_id : str, optional
        since : Timestamp, optional
            Keep rows with ``time_column >= since``; earlier months are not read.
        columns : list of str, optional
            Read only these (and ``belt_id``).
        time_column : str
            ``t_start`` (default) or ``t_end``.
        sources : bool
            Keep ``source_key``, the key of the input file of each row.
        """
        if kind not in ("windows", "rejects"):
            raise ValueError("kind must be windows or rejects")
        belts = None if belt_id is None else [belt_id]
        return read_data(self.snap, kind, belts, since, columns, time_column, sources)

    def bins(self, belt_id: str | None = None, since=None) -> pd.DataFrame:
        """The latest record of each evidence bin (``bin_start >= since``), sorted by belt and ``bin_start``."""
        frame = read_log(self.snap, "bins", None if belt_id is None else [belt_id], since)
        return frame.drop(columns=["commit"], errors="ignore")

    def drift(self, belt_id: str | None = None, since=None) -> pd.DataFrame:
        """The rubber's ratios to the laws per belt and day (``drift.parquet`` columns,
        :data:`monitor.detection.rubber_drift.DRIFT_COLUMNS`; the latest record of each period,
        ``period_end >= since``), sorted by belt and ``period_start``."""
        frame = read_log(self.snap, "drift", None if belt_id is None else [belt_id], since)
        if not len(frame):
            return frame
        return frame[["belt_id", *(c for c in frame.columns if c not in ("belt_id", "commit"))]]

    def alerts(self, belt_id: str | None = None, since=None) -> list[dict]:
        """The latest record of every alert episode (``t_last >= since``), by belt and ``t_first``."""
        frame = read_log(self.snap, "alerts", None if belt_id is None else [belt_id], since)
        return [json.loads(text) for text in frame["record"]] if len(frame) else []

    def belts(self) -> dict[str, dict]:
        """``{belt_id: current state}`` of every belt (reads ``_belts/`` only)."""
        return {name[:-len(".json")]: read_json(path, "belt state", belt_state_problem)
                for name, path in self.snap.files(BELTS_DIR).items() if name.endswith(".json")}

    def belt(self, belt_id: str) -> dict | None:
        """One belt's current state (None if the store has no such belt)."""
        path = self.snap.path(f"{BELTS_DIR}/{check_belt_id(belt_id)}.json")
        return None if path is None else read_json(path, "belt state", belt_state_problem)

    def belt_table(self, belt_id: str, name: str) -> pd.DataFrame | None:
        """A belt's small table ``_belts/<belt_id>.<name>.parquet`` (:meth:`StagedRun.put_belt_table`), or None."""
        path = self.snap.path(f"{BELTS_DIR}/{check_belt_id(belt_id)}.{name}.parquet")
        return None if path is None else read_parquet_file(path, "belt table").to_pandas()

    def outbox(self) -> list[dict]:
        """Alert records committed and not yet notified."""
        path = self.snap.path(OUTBOX)
        return [] if path is None else list(read_json(path, "outbox", outbox_problem)["pending"])


