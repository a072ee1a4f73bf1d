"""Where everything lives in a results store, and the head that says which layout it is.

Layout (version :data:`LAYOUT_VERSION`) under the store's root::

    _head.json                                         layout version, commit and run counters
    _lock                                              held (flock) by the job or compaction
    _staging/<run>/                                    a commit being written (same relative layout)
    _belts/<belt_id>.json                              each belt's current state
    _outbox.json                                       alerts committed but not yet notified
    _ledger/_summary.json                              per day of file modification: digest of the files known
    _ledger/<YYYY-MM-DD>.parquet                       the processed-file records of that day
    windows/belt_id=<id>/month=<YYYY-MM>/<file>        accepted windows
    rejects/belt_id=<id>/month=<YYYY-MM>/<file>        rejected windows
    bins/belt_id=<id>/month=<YYYY-MM>/<file>           the hourly evidence detection drew
    alerts/belt_id=<id>/<file>                         alert records, appended
    drift/belt_id=<id>/month=<YYYY-MM>/<file>          the rubber's daily ratios to the laws (drift.parquet rows)
    baselines/<belt_id>.json                           the baseline each belt was monitored with

Data files are ``part-<key>.parquet`` (written by a run; for windows and rejects ``<key>`` is
that of the input file the rows came from, for bins, alerts and drift the commit's number) and
``c-<commit>-<n>.parquet`` (written by compaction, :mod:`monitor.store.compaction`). Each
partition's ``_files.json`` lists its data files with their sizes, as the commit that last
changed the partition left them (``belt-monitor store verify`` checks them against it).
"""
from __future__ import annotations

import datetime as _dt
import json
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from monitor.errors import InputDataError
from monitor.store.bookkeeping import damaged, read_json

__all__ = ["LAYOUT_VERSION", "DATA_KINDS", "LOG_KINDS", "KINDS", "Head", "read_head", "head_text", "PART", "COMPACT",
           "data_partition", "log_partition", "month_of", "day_of_ns", "check_belt_id", "belt_id_problem",
           "MAX_BELT_ID_BYTES", "part_key", "is_compacted", "is_data_file", "FILE_LIST",
           "LEDGER_DIR", "MONTHLY_LOGS", "BELTS_DIR", "OUTBOX", "SUMMARY", "HEAD", "STAGING", "partition_belt"]

#: Version of the layout this code reads and writes (1 was a single ``_manifest.json``).
LAYOUT_VERSION = 2
#: Row data of the input files, partitioned by belt and month of ``t_start``.
DATA_KINDS = ("windows", "rejects")
#: Records appended by each run: the evidence bins (by belt and month of ``bin_start``), alerts (by
#: belt) and the rubber's drift (by belt and month of ``period_start``).
LOG_KINDS = ("bins", "alerts", "drift")
#: The record kinds partitioned by month, and the column that gives the month.
MONTHLY_LOGS = {"bins": "bin_start", "drift": "period_start"}
KINDS = DATA_KINDS + LOG_KINDS

HEAD = "_head.json"
STAGING = "_staging"
BELTS_DIR = "_belts"
OUTBOX = "_outbox.json"
LEDGER_DIR = "_ledger"
SUMMARY = f"{LEDGER_DIR}/_summary.json"
#: Prefixes of a run's part files and of compacted files.
PART, COMPACT = "part-", "c-"
#: In each partition: the name and size of every data file it holds as committed (for ``store verify``).
FILE_LIST = "_files.json"
_EPOCH = _dt.date(1970, 1, 1)
_DAY_NS = 86_400 * 10**9


@dataclass(frozen=True)
class Head:
    """What ``_head.json`` holds.

    Attributes
    ----------
    layout_version : int
    commit : int
        Number of the last published commit (0 for a new store).
    runs : int
        Job runs committed (bookkeeping commits, e.g. notifications sent or compaction, do not count).
    """

    layout_version: int = LAYOUT_VERSION
    commit: int = 0
    runs: int = 0


def read_head(root: Path) -> Head:
    """The committed head (a new store's when there is none).

    Raises
    ------
    InputDataError
        The store is of another layout (including the single-manifest layout 1), or its head is damaged.
    """
    path = Path(root) / HEAD
    if not path.exists():
        if (Path(root) / "_manifest.json").exists():
            raise InputDataError(f"{root}: a results store of layout 1 (_manifest.json); this version reads layout "
                                 f"{LAYOUT_VERSION}: process the recordings into a new store")
        return Head()
    data = read_json(path, "store head")
    version = data.get("layout_version") if isinstance(data, dict) else None
    if not isinstance(data, dict):
        raise damaged(path, "store head", "not an object with layout_version, commit and runs")
    if version != LAYOUT_VERSION:
        raise InputDataError(f"{root}: results store layout {version!r}; this version reads layout {LAYOUT_VERSION}")
    try:
        return Head(LAYOUT_VERSION, int(data["commit"]), int(data["runs"]))
    except (KeyError, TypeError, ValueError):
        raise damaged(path, "store head", "no commit and run counters") from None


def head_text(head: Head) -> str:
    """``_head.json``'s content."""
    return json.dumps({"layout_version": head.layout_version, "commit": head.commit, "runs": head.runs}, sort_keys=True)


#: Longest belt id in UTF-8 bytes: ``belt_id=<id>`` and ``<id>.json`` stay within a file name's 255 bytes.
MAX_BELT_ID_BYTES = 200


def belt_id_problem(belt_id) -> str | None:
    """Why a belt id cannot name a store partition (None when it can).

    Belt ids are path components of the store (``belt_id=<id>``, ``_belts/<id>.json``). An id
    that cannot be one (empty, longer than :data:`MAX_BELT_ID_BYTES` bytes, a separator, a
    control character such as NUL, a leading ``.`` or ``_``, not encodable) is refused rather
    than encoded: such an id comes from a damaged or foreign topic name, not from a belt, and an
    encoded or digested directory name would give a partition nobody can ask for by its id.
    The job refuses the belt's rows of that file, with this reason (:mod:`pipelines.job`).
    """
    text = str(belt_id)
    if not text:
        return "an empty belt id cannot name a store partition"
    try:
        size = len(text.encode("utf-8"))
    except UnicodeEncodeError:
        return f"belt id {text[:40]!r}... is not valid Unicode text and cannot name a store partition"
    shown = repr(text) if len(text) <= 60 else f"{text[:40]!r}... ({size} bytes)"
    if size > MAX_BELT_ID_BYTES:
        return f"belt id {shown} is longer than {MAX_BELT_ID_BYTES} bytes and cannot name a store partition"
    if "/" in text or "\\" in text or any(ord(c) < 32 or ord(c) == 127 for c in text):
        return f"belt id {shown} holds a path separator or a control character and cannot name a store partition"
    if text.startswith((".", "_")):
        return f"belt id {shown} starts with '.' or '_' and cannot name a store partition"
    return None


def check_belt_id(belt_id: str) -> str:
    """A belt id usable in a path (:func:`belt_id_problem`); returned as it is.

    Raises
    ------
    InputDataError
        It is not.
    """
    problem = belt_id_problem(belt_id)
    if problem is not None:
        raise InputDataError(problem)
    return str(belt_id)


def month_of(stamp) -> str:
    """``YYYY-MM`` (UTC) of a timestamp."""
    ts = pd.Timestamp(stamp)
    ts = ts.tz_localize("UTC") if ts.tzinfo is None else ts.tz_convert("UTC")
    return ts.strftime("%Y-%m")


def day_of_ns(ns: int) -> str:
    """``YYYY-MM-DD`` (UTC) of integer ns since the epoch (any sign)."""
    return (_EPOCH + _dt.timedelta(days=int(ns) // _DAY_NS)).isoformat()


def data_partition(kind: str, belt_id: str, month: str) -> str:
    """Relative directory of a belt's month of ``kind`` (windows, rejects or bins)."""
    return f"{kind}/belt_id={check_belt_id(belt_id)}/month={month}"


def log_partition(kind: str, belt_id: str, month: str | None = None) -> str:
    """Relative directory of appended records: bins and drift by belt and month, alerts by belt."""
    if kind in MONTHLY_LOGS:
        return data_partition(kind, belt_id, month)
    return f"{kind}/belt_id={check_belt_id(belt_id)}"


def partition_belt(partition: str) -> str:
    """The belt id of a partition's relative directory."""
    return partition.split("/")[1].split("=", 1)[1]


def part_key(name: str) -> str | None:
    """``<key>`` of a ``part-<key>.parquet`` file name (None for other files)."""
    if name.startswith(PART) and name.endswith(".parquet"):
        return name[len(PART):-len(".parquet")]
    return None


def is_compacted(name: str) -> bool:
    """A file written by compaction."""
    return name.startswith(COMPACT) and name.endswith(".parquet")


def is_data_file(name: str) -> bool:
    """A part or a compacted file (what a partition's :data:`FILE_LIST` lists)."""
    return part_key(name) is not None or is_compacted(name)
