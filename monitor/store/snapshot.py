"""Consistent reads of a store that a job or a compaction may be committing to at the same time.

A reader does not list directories blindly: while a decided commit (``_staging/<run>/_COMPLETE``)
is being published, some of its files are already in place and others still staged, and the
files it retires are still there. :class:`Snapshot` shows the store *as it will be*: the
committed files, overlaid with the staged files of a decided commit, less the files that commit
retires. An undecided commit (no ``_COMPLETE``) is not shown at all.

:func:`read_consistent` runs a read against a snapshot and runs it again if the store moved on
meanwhile (its head, or the set of decided commits, changed), or a file vanished under it;
so a reader sees the rows of one commit, never a mixture, before, during and after a commit.
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path

from monitor.errors import InputDataError
from monitor.iotools.files import PARTIAL_MARK
from monitor.store.commit import staged_files
from monitor.store.layout import HEAD, STAGING

__all__ = ["Snapshot", "read_consistent"]


def _token(root: Path) -> tuple:
    try:
        head = (root / HEAD).read_bytes()
    except FileNotFoundError:
        head = b""
    staging = root / STAGING
    try:
        decided = tuple(sorted(p.name for p in staging.iterdir() if (p / "_COMPLETE").exists()))
    except FileNotFoundError:
        decided = ()
    return head, decided


class Snapshot:
    """The store as it is, or as it will be once a decided commit is published (module docstring)."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self._token = _token(self.root)
        self._overlay: dict[str, dict[str, Path]] = {}
        self._retired: set[str] = set()
        for name in self._token[1]:
            run_dir = self.root / STAGING / name
            try:
                record = json.loads((run_dir / "_commit.json").read_text())
            except (FileNotFoundError, ValueError):
                continue  # fully published meanwhile (the token tells)
            self._retired.update(record.get("retired", []))
            for rel in staged_files(run_dir):
                parent, _, leaf = rel.rpartition("/")
                self._overlay.setdefault(parent, {})[leaf] = run_dir / rel

    def changed(self) -> bool:
        """Whether the store moved on since the snapshot was taken."""
        return _token(self.root) != self._token

    def files(self, rel_dir: str) -> dict[str, Path]:
        """``{name: path}`` of the files directly in ``rel_dir`` (sorted by name)."""
        out = {}
        try:
            with os.scandir(self.root / rel_dir) as entries:
                for e in entries:
                    if e.is_file() and not e.name.startswith(".") and PARTIAL_MARK not in e.name:
                        out[e.name] = Path(e.path)
        except (FileNotFoundError, NotADirectoryError):
            pass
        out.update(self._overlay.get(rel_dir.rstrip("/"), {}))
        prefix = rel_dir.rstrip("/") + "/"
        return {n: out[n] for n in sorted(out) if prefix + n not in self._retired}

    def dirs(self, rel_dir: str) -> list[str]:
        """Names of the subdirectories of ``rel_dir`` that hold something (sorted)."""
        names = set()
        try:
            with os.scandir(self.root / rel_dir) as entries:
                names.update(e.name for e in entries if e.is_dir() and not e.name.startswith((".", "_")))
        except (FileNotFoundError, NotADirectoryError):
            pass
        prefix = rel_dir.rstrip("/") + "/"
        for parent in self._overlay:
            if parent.startswith(prefix):
                names.add(parent[len(prefix):].split("/", 1)[0])
        return sorted(names)

    def path(self, rel: str) -> Path | None:
        """Where the file ``rel`` is to be read from (None when there is none)."""
        parent, _, leaf = rel.rpartition("/")
        staged = self._overlay.get(parent, {}).get(leaf)
        if staged is not None:
            return staged
        if rel in self._retired:
            return None
        p = self.root / rel
        return p if p.is_file() else None


def read_consistent(root: str | Path, read, attempts: int = 100):
    """``read(snapshot)``, repeated until it ran against a store that did not change meanwhile.

    A file or staging directory that vanishes under the read (moved into place, retired or
    removed by the commit being published) makes it start again too.

    Raises
    ------
    InputDataError
        The store changed under every one of ``attempts`` reads.
    """
    failure = None
    for attempt in range(attempts):
        try:
            snap = Snapshot(root)  # a staging directory may be removed while it is listed: published
            result = read(snap)
        except FileNotFoundError as exc:
            failure = exc
            time.sleep(min(0.001 * attempt, 0.05))
            continue
        if not snap.changed():
            return result
    if failure is not None:
        raise failure
    raise InputDataError(f"{root}: the store kept changing while it was read; try again")
