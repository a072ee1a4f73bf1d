"""Compaction: the many small files of a partition merged into a few large ones, by a staged commit.

A partition is a belt's month of windows, rejects or bins, or a belt's alerts. Compacting it
reads its live rows exactly as a reader does (:mod:`monitor.store.reading`: parts superseding
compacted rows of their source, the latest record of each bin or alert), sorts them (data by
``t_start`` then source; records by their key), writes them as ``c-<commit>-<n>.parquet``
files of at most ``max_file_bytes`` (in memory; on disk they are smaller), and retires every
file it read, in one staged commit per partition (:mod:`monitor.store.commit`). So a kill at
any instant leaves the partition as it was or compacted, and readers see the same rows before,
during and after.

The ledger needs no compaction: each day of it is one file (:mod:`monitor.store.ledger`).
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass

import pyarrow as pa

from monitor.store.layout import DATA_KINDS, KINDS, is_compacted, part_key
from monitor.store.reading import read_log_partition, read_partition
from monitor.store.snapshot import Snapshot

__all__ = ["CompactionReport", "partitions_to_compact", "compact_partitions", "DEFAULT_MAX_FILE_BYTES",
           "partition_files"]

#: Compacted files hold at most this many bytes of rows in memory (about a quarter of it on disk).
DEFAULT_MAX_FILE_BYTES = 512 * 2**20


@dataclass(frozen=True)
class CompactionReport:
    """What a compaction did."""

    partitions: int = 0
    files_before: int = 0
    files_after: int = 0
    bytes_before: int = 0
    bytes_after: int = 0
    elapsed_s: float = 0.0

    def line(self) -> str:
        """One line for a person."""
        if not self.partitions:
            return "nothing to compact"
        return (f"compacted {self.partitions} partition(s): {self.files_before} file(s) "
                f"({self.bytes_before / 2**20:.1f} MiB) into {self.files_after} ({self.bytes_after / 2**20:.1f} MiB) "
                f"in {self.elapsed_s:.1f} s")

    def __add__(self, other: "CompactionReport") -> "CompactionReport":
        return CompactionReport(*(a + b for a, b in zip(
            (self.partitions, self.files_before, self.files_after, self.bytes_before, self.bytes_after, self.elapsed_s),
            (other.partitions, other.files_before, other.files_after, other.bytes_before, other.bytes_after,
             other.elapsed_s))))


def partition_files(root, partition: str) -> list[str]:
    """Names of the data files of a partition (parts and compacted files)."""
    try:
        names = os.listdir(os.path.join(root, partition))
    except (FileNotFoundError, NotADirectoryError):
        return []
    return sorted(n for n in names if part_key(n) is not None or is_compacted(n))


def _all_partitions(root, kinds, belts) -> list[str]:
    out = []
    for kind in kinds:
        base = os.path.join(root, kind)
        if not os.path.isdir(base):
            continue
        for belt_dir in sorted(os.listdir(base)):
            if not belt_dir.startswith("belt_id=") or (belts and belt_dir.split("=", 1)[1] not in belts):
                continue
            if kind == "alerts":
                out.append(f"{kind}/{belt_dir}")
                continue
            for month_dir in sorted(os.listdir(os.path.join(base, belt_dir))):
                if month_dir.startswith("month="):
                    out.append(f"{kind}/{belt_dir}/{month_dir}")
    return out


def partitions_to_compact(root, min_files: int = 2, candidates=None, kinds=KINDS, belts=None) -> list[str]:
    """Partitions holding at least ``min_files`` files (2 at the least: a single file is as compact as it gets).

    Parameters
    ----------
    root : path
    min_files : int
    candidates : iterable of str, optional
        Only these partitions (e.g. the ones a run wrote); default every partition of ``kinds``.
    kinds : tuple of str
    belts : collection of str, optional
    """
    partitions = sorted(set(candidates)) if candidates is not None else _all_partitions(root, kinds, belts)
    out = []
    for partition in partitions:
        if partition.split("/", 1)[0] not in kinds:
            continue
        names = partition_files(root, partition)
        if len(names) >= max(int(min_files), 2):
            out.append(partition)
    return out


def compact_partitions(store, partitions, max_file_bytes: int = DEFAULT_MAX_FILE_BYTES, progress=None) -> CompactionReport:
    """Compact each partition in a staged commit of its own; the caller holds the store's lock.

    Parameters
    ----------
    store : ResultsStore
    partitions : iterable of str
    max_file_bytes : int
    progress : callable, optional
        Called with 1 after each partition.
    """
    total = CompactionReport()
    for partition in partitions:
        total = total + _compact_one(store, partition, max_file_bytes)
        if progress is not None:
            progress(1)
    return total


def _compact_one(store, partition: str, max_file_bytes: int) -> CompactionReport:
    started = time.perf_counter()
    names = partition_files(store.root, partition)
    if not names:
        return CompactionReport()
    kind = partition.split("/", 1)[0]
    snap = Snapshot(store.root)
    if kind in DATA_KINDS:
        table = read_partition(snap, partition, sources=True)
        if table is not None:
            table = table.sort_by([("t_start", "ascending"), ("source_key", "ascending")])
    else:
        table = read_log_partition(snap, partition, kind)
    before = sum(os.path.getsize(os.path.join(store.root, partition, n)) for n in names)
    run = store.begin()
    written = []
    if table is not None and table.num_rows:
        chunks = max(1, math.ceil(table.nbytes / max(int(max_file_bytes), 1)))
        rows = math.ceil(table.num_rows / chunks)
        for i in range(chunks):
            chunk = table.slice(i * rows, rows)
            if chunk.num_rows:
                written.append(run.write_compacted(partition, i, _plain(chunk)))
    run.retire(f"{partition}/{n}" for n in names)
    run.commit(count_as_run=False)
    after = sum(os.path.getsize(os.path.join(store.root, rel)) for rel in written)
    return CompactionReport(1, len(names), len(written), before, after, time.perf_counter() - started)


def _plain(table: pa.Table) -> pa.Table:
    """The table without the pandas metadata of its first source (its index may not match any more)."""
    return table.replace_schema_metadata(None)
