"""Atomic file writes: a reader sees the old file or the complete new one, never a part.

Every writer goes through :func:`atomic_output`: the content is written to a temporary name in
the target's directory (same file system, so the rename is atomic), flushed to disk
(``fsync``), renamed over the target with :func:`os.replace`, and the directory entry is
flushed too. If writing fails, the temporary file is removed and the target is left as it was.

Use :func:`atomic_write_text` / :func:`atomic_write_bytes` for content in memory, and
:func:`atomic_output` for writers that want a path (``frame.to_parquet(tmp)``).
"""
from __future__ import annotations

import hashlib
import os
import uuid
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

__all__ = ["atomic_output", "atomic_write_text", "atomic_write_bytes", "fsync_path", "file_sha256", "PARTIAL_MARK"]

#: Part of every temporary name (``.<name>.<random>.partial``), e.g. to clean up after a kill.
PARTIAL_MARK = ".partial"


def file_sha256(path: str | Path) -> str:
    """The SHA-256 digest of a file's content, hexadecimal (read in 1 MiB blocks)."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def fsync_path(path: str | Path) -> None:
    """Flush a file, or a directory's entries, to disk."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextmanager
def atomic_output(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path``; on leaving the block it replaces ``path``.

    Parameters
    ----------
    path : path
        The file to (re)write; its directory must exist.

    Yields
    ------
    Path
        Where to write. On normal exit it is flushed to disk and renamed to ``path``; on an
        exception it is removed and ``path`` is untouched.

    Examples
    --------
    >>> with atomic_output(out_dir / "bins.parquet") as tmp:   # doctest: +SKIP
    ...     frame.to_parquet(tmp, index=False)
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}{PARTIAL_MARK}")
    try:
        yield tmp
        fsync_path(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    if hasattr(os, "O_DIRECTORY"):  # POSIX: make the rename itself durable
        fsync_path(path.parent)


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_output`); return ``path``."""
    path = Path(path)
    with atomic_output(path) as tmp:
        tmp.write_bytes(data)
    return path


def atomic_write_text(path: str | Path, text: str, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically (see :func:`atomic_output`); return ``path``."""
    return atomic_write_bytes(path, text.encode(encoding))
