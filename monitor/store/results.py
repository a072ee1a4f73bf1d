"""The results store of scheduled jobs: a partitioned Parquet dataset, written exactly once.

Layout under the store's root::

    windows/belt_id=<id>/date=<YYYY-MM-DD>/part-<key>.parquet   accepted windows
    rejects/belt_id=<id>/date=<YYYY-MM-DD>/part-<key>.parquet   rejected windows
    alerts.jsonl                                               every alert (rewritten at commit)
    _manifest.json                                             what is committed (see below)
    _staging/<run>/                                            a run being written
    _lock                                                      held (flock) by the running job

Commit protocol (so that a kill at any instant leaves the store consistent):

1. a run writes every new part under ``_staging/<run>/`` (same relative layout), plus the
   next manifest as ``_staging/<run>/_manifest.json``;
2. it then writes ``_staging/<run>/_COMPLETE`` (atomically): from here on the run is decided;
3. it moves each staged part into place (``os.replace``, atomic per file), deletes the parts
   its manifest retires, replaces ``_manifest.json`` and ``alerts.jsonl`` (atomically), and
   removes the staging directory.

On opening, :meth:`ResultsStore.recover` rolls a ``_COMPLETE`` staging directory forward
(step 3 again; every step is idempotent) and deletes an incomplete one. Part names are
deterministic (a key of the input file and the partition), so a rerun of the same input
overwrites a part instead of adding a second copy: nothing is lost, nothing is doubled.

The manifest records the processed input files (size, mtime, content digest, the parts they
produced), per-belt state (e.g. the detector's, to resume), the alert ids already emitted,
and the run counter.
"""
from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shutil
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from monitor.errors import InputDataError, JobLockedError
from monitor.iotools.files import PARTIAL_MARK, atomic_write_text, fsync_path

__all__ = ["ResultsStore", "StagedRun", "KINDS", "MANIFEST_VERSION", "CHECKPOINTS"]

#: The steps of the commit protocol at which :attr:`ResultsStore.checkpoint` is called (the kill
#: tests stop the process there): ``staged`` (parts written, not complete), ``complete`` (marker
#: written), ``published-part`` (after each part moved), ``published-manifest`` (manifest
#: replaced, staging not yet removed).
CHECKPOINTS = ("staged", "complete", "published-part", "published-manifest")

KINDS = ("windows", "rejects")
MANIFEST_VERSION = 1
_EMPTY_MANIFEST = {"manifest_version": MANIFEST_VERSION, "runs": 0, "files": {}, "belts": {}, "alerts": []}


class ResultsStore:
    """A results store rooted at a directory (created if missing).

    Parameters
    ----------
    root : path
    checkpoint : callable, optional
        Called with the name of each step of the commit protocol (:data:`CHECKPOINTS`) as it is
        reached; the default does nothing. The kill tests pass one that stops the process.
    """

    def __init__(self, root: str | Path, checkpoint=None):
        self.root = Path(root)
        if checkpoint is not None:
            self.checkpoint = checkpoint

    @staticmethod
    def checkpoint(name: str) -> None:
        """Called at each step of the commit protocol (:data:`CHECKPOINTS`); does nothing."""

    # -- locking ---------------------------------------------------------------------------
    @contextlib.contextmanager
    def lock(self, holder: str = "job"):
        """Hold the store's lock for the duration of a run.

        The lock is an ``flock`` on ``_lock``: the kernel releases it when the holder dies,
        so a killed run never leaves a stale lock behind.

        Raises
        ------
        JobLockedError
            Another process holds the lock.
        """
        self.root.mkdir(parents=True, exist_ok=True)
        path = self.root / "_lock"
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                who = os.pread(fd, 4096, 0).decode("utf-8", "replace").strip() or "another process"
                raise JobLockedError(f"{self.root} is in use by {who}; try again when it has finished") from None
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{holder} (pid {os.getpid()})".encode(), 0)
            yield self
        finally:
            os.close(fd)

    # -- manifest --------------------------------------------------------------------------
    @property
    def manifest_path(self) -> Path:
        return self.root / "_manifest.json"

    def manifest(self) -> dict:
        """The committed manifest (an empty one for a new store)."""
        if not self.manifest_path.exists():
            return json.loads(json.dumps(_EMPTY_MANIFEST))
        try:
            data = json.loads(self.manifest_path.read_text())
        except json.JSONDecodeError as exc:
            raise InputDataError(f"{self.manifest_path}: corrupt manifest ({exc})") from None
        if data.get("manifest_version") != MANIFEST_VERSION:
            raise InputDataError(
                f"{self.manifest_path}: manifest version {data.get('manifest_version')!r}, expected {MANIFEST_VERSION}"
            )
        return data

    # -- recovery --------------------------------------------------------------------------
    def recover(self) -> list[str]:
        """Finish or discard what a killed run left in ``_staging``.

        Returns
        -------
        list of str
            What was done, one line per staging directory.
        """
        staging = self.root / "_staging"
        done = []
        if not staging.is_dir():
            return done
        for run_dir in sorted(p for p in staging.iterdir() if p.is_dir()):
            if (run_dir / "_COMPLETE").exists():
                _publish(self, run_dir)
                done.append(f"rolled forward the interrupted run {run_dir.name}")
            else:
                shutil.rmtree(run_dir)
                done.append(f"discarded the unfinished run {run_dir.name}")
        with contextlib.suppress(OSError):
            staging.rmdir()
        return done

    # -- writing ---------------------------------------------------------------------------
    def begin(self, run_name: str | None = None) -> "StagedRun":
        """Start a run: parts go to a fresh staging directory until :meth:`StagedRun.commit`."""
        manifest = self.manifest()
        name = run_name or f"run-{manifest['runs'] + 1:06d}-{uuid.uuid4().hex[:8]}"
        run_dir = self.root / "_staging" / name
        run_dir.mkdir(parents=True)
        return StagedRun(self, run_dir, manifest)

    # -- reading ---------------------------------------------------------------------------
    def read(self, kind: str, belt_id: str | None = None, since: pd.Timestamp | None = None,
             columns: list[str] | None = None, last_days: int | None = None) -> pd.DataFrame:
        """Committed rows of one kind, sorted by ``belt_id, t_start``.

        Parameters
        ----------
        kind : {"windows", "rejects"}
        belt_id : str, optional
        since : Timestamp, optional
            Keep rows with ``t_start >= since`` (partitions of earlier days are not read).
        columns : list of str, optional
            Read only these (``t_start`` is always read).
        last_days : int, optional
            Read only each belt's latest ``last_days`` day partitions.
        """
        if kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}")
        base = self.root / kind
        if belt_id is not None:
            base = base / f"belt_id={belt_id}"
        files = sorted(base.rglob("part-*.parquet")) if base.exists() else []
        if since is not None:
            day = pd.Timestamp(since).tz_convert("UTC").strftime("%Y-%m-%d")
            files = [f for f in files if f.parent.name.split("=", 1)[1] >= day]
        if last_days is not None:
            by_belt: dict = {}
            for f in files:
                by_belt.setdefault(f.parent.parent.name, set()).add(f.parent.name)
            keep = {(b, d) for b, days in by_belt.items() for d in sorted(days)[-last_days:]}
            files = [f for f in files if (f.parent.parent.name, f.parent.name) in keep]
        if columns is not None:
            columns = list(dict.fromkeys(["t_start", *columns]))
        frames = []
        for f in files:
            present = None if columns is None else [c for c in columns if c in pq.read_schema(f).names]
            frame = pq.read_table(f, columns=present).to_pandas()
            rel = f.relative_to(self.root / kind).parts
            frame["belt_id"] = rel[0].split("=", 1)[1]
            frames.append(frame)
        if not frames:
            return pd.DataFrame()
        out = pd.concat(frames, ignore_index=True)
        if since is not None and "t_start" in out:
            out = out[out["t_start"] >= since]
        return out.sort_values(["belt_id", "t_start"], kind="stable").reset_index(drop=True)

    def alerts(self) -> list[dict]:
        """Every committed alert, in order."""
        return list(self.manifest().get("alerts", []))


@dataclass
class StagedRun:
    """A run being written. Nothing it does is visible until :meth:`commit`.

    Attributes
    ----------
    manifest : dict
        The manifest the commit will install; callers update ``files``, ``belts`` and
        ``alerts`` in it.
    """

    store: ResultsStore
    directory: Path
    manifest: dict
    retired: set = field(default_factory=set)

    def write_parts(self, kind: str, belt_id: str, frame: pd.DataFrame, key: str) -> list[str]:
        """Stage ``frame`` (rows of one belt) split by UTC day of ``t_start``.

        Returns
        -------
        list of str
            The parts' paths relative to the store root (to record in the manifest).
        """
        if kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}")
        if frame.empty:
            return []
        day = frame["t_start"].dt.tz_convert("UTC").dt.strftime("%Y-%m-%d")
        written = []
        for date, part in frame.groupby(day, sort=True):
            rel = Path(kind) / f"belt_id={belt_id}" / f"date={date}" / f"part-{key}.parquet"
            target = self.directory / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            table = pa.Table.from_pandas(part.drop(columns=["belt_id"], errors="ignore"), preserve_index=False)
            pq.write_table(table, target)
            written.append(str(rel))
        return written

    def write_side_file(self, relative_path: str, text: str) -> None:
        """Stage a small text file (e.g. a copy of a baseline) to publish at ``relative_path``."""
        rel = Path(relative_path)
        if rel.is_absolute() or ".." in rel.parts or rel.parts[0] in KINDS or rel.name.startswith("_"):
            raise ValueError(f"not a side-file path: {relative_path}")
        target = self.directory / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(target, text)

    def retire(self, relative_paths) -> None:
        """Delete these committed parts at commit (a reprocessed input's old parts)."""
        self.retired.update(relative_paths)

    def commit(self, alerts_jsonl: str | None = None, count_as_run: bool = True) -> None:
        """Make the run visible, atomically with respect to a kill (module docstring).

        ``count_as_run`` False for a bookkeeping commit that should not advance ``runs``.
        """
        if count_as_run:
            self.manifest["runs"] = int(self.manifest.get("runs", 0)) + 1
        self.manifest["retired"] = sorted(self.retired)
        atomic_write_text(self.directory / "_manifest.json", json.dumps(self.manifest, indent=1, sort_keys=True))
        if alerts_jsonl is not None:
            atomic_write_text(self.directory / "alerts.jsonl", alerts_jsonl)
        fsync_path(self.directory)
        self.store.checkpoint("staged")
        atomic_write_text(self.directory / "_COMPLETE", "")
        self.store.checkpoint("complete")
        _publish(self.store, self.directory)



def _publish(store: ResultsStore, run_dir: Path) -> None:
    """Step 3 of the commit protocol; idempotent, so a killed publish can be repeated.

    Every staged file except the run's own bookkeeping is moved to the same relative path
    under the root (parts, and any side files such as copies of baselines).
    """
    root = store.root
    if not (run_dir / "_manifest.json").exists():  # killed while removing the staging directory
        shutil.rmtree(run_dir, ignore_errors=True)
        with contextlib.suppress(OSError):
            run_dir.parent.rmdir()
        return
    staged_manifest = json.loads((run_dir / "_manifest.json").read_text())
    bookkeeping = {"_manifest.json", "_COMPLETE", "alerts.jsonl"}
    for staged in sorted(p for p in run_dir.rglob("*") if p.is_file()):
        rel = staged.relative_to(run_dir)
        if str(rel) in bookkeeping or PARTIAL_MARK in staged.name:  # not a temporary left by a kill
            continue
        target = root / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        os.replace(staged, target)
        store.checkpoint("published-part")
    for rel in staged_manifest.get("retired", []):
        with contextlib.suppress(FileNotFoundError):
            (root / rel).unlink()
    if (run_dir / "alerts.jsonl").exists():
        os.replace(run_dir / "alerts.jsonl", root / "alerts.jsonl")
    os.replace(run_dir / "_manifest.json", store.manifest_path)
    fsync_path(root)
    store.checkpoint("published-manifest")
    shutil.rmtree(run_dir)
    with contextlib.suppress(OSError):
        run_dir.parent.rmdir()  # _staging, when no other run is in it
