"""The store's small bookkeeping files, read with their structure checked.

A belt's state (``_belts/<id>.json``), the outbox, the ledger's summary and days and the head
are read by every run and by ``status``; one that does not parse, or parses to something of
another shape (``[1, 2, 3]`` for a belt state), is refused with one line naming the file and
the command that repairs it (:class:`monitor.errors.InputDataError`, exit status 3).
"""
from __future__ import annotations

import json
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from monitor.errors import InputDataError

__all__ = ["damaged", "read_json", "belt_state_problem", "outbox_problem", "summary_problem", "read_ledger_table",
           "read_parquet_file", "LEDGER_SCHEMA"]

LEDGER_SCHEMA = pa.schema([
    ("path", pa.string()), ("key", pa.string()), ("size", pa.int64()), ("mtime_ns", pa.int64()),
    ("sha256", pa.string()), ("status", pa.string()), ("error", pa.string()), ("lost", pa.list_(pa.string())),
    ("parts", pa.list_(pa.string())), ("windows", pa.int64()), ("rejects", pa.int64()), ("commit", pa.int64()),
])
_ALERT_FIELDS = ("belt_id", "level", "cause", "t_first")


def _store_of(path: Path) -> Path:
    """The store's root for a bookkeeping file (also one staged under ``_staging/<run>/``)."""
    parts = path.parts
    for marker in ("_staging", "_belts", "_ledger"):
        if marker in parts:
            return Path(*parts[:parts.index(marker)])
    return path.parent


def damaged(path: Path, what: str, detail: str) -> InputDataError:
    """The one-line error of a damaged bookkeeping file, with the command that repairs it."""
    detail = " ".join(str(detail).split())[:160]
    return InputDataError(f"{path}: damaged {what} ({detail}); 'belt-monitor store verify --repair "
                          f"{_store_of(Path(path))}' rebuilds it")


def read_json(path: Path, what: str, problem=None):
    """The JSON of a bookkeeping file, checked by ``problem(value) -> str | None``.

    Raises
    ------
    InputDataError
        It does not parse, or ``problem`` finds something wrong (:func:`damaged`).
    """
    try:
        value = json.loads(Path(path).read_bytes())
    except (ValueError, UnicodeDecodeError) as exc:
        raise damaged(path, what, exc) from None
    why = problem(value) if problem is not None else None
    if why:
        raise damaged(path, what, why)
    return value


def _typed(value: dict, key: str, types, optional: bool = True) -> str | None:
    if key not in value:
        return None if optional else f"no '{key}'"
    item = value[key]
    if item is None and optional:
        return None
    return None if isinstance(item, types) and not isinstance(item, bool) else f"'{key}' is {type(item).__name__}"


def _alert_problem(record) -> str | None:
    if not isinstance(record, dict) or not all(isinstance(record.get(k), str) for k in _ALERT_FIELDS):
        return f"an alert record is not an object with {', '.join(_ALERT_FIELDS)}"
    return None


def belt_state_problem(value) -> str | None:
    """What is wrong with a belt state's JSON (None when nothing is)."""
    if not isinstance(value, dict):
        return f"a {type(value).__name__}, not an object"
    for key, types in (("state", dict), ("counts", dict), ("open_alerts", list), ("level", str), ("cause", str),
                       ("last_data", str), ("last_reject", str), ("risk", (int, float)), ("description", dict),
                       ("notes", list), ("baseline", str), ("drift", dict)):
        why = _typed(value, key, types)
        if why:
            return why
    counts = value.get("counts") or {}
    if not all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in counts.values()):
        return "'counts' are not counts"
    return next(filter(None, map(_alert_problem, value.get("open_alerts") or ())), None)


def outbox_problem(value) -> str | None:
    """What is wrong with the outbox's JSON (None when nothing is)."""
    if not isinstance(value, dict) or not isinstance(value.get("pending"), list):
        return "not an object with a 'pending' list"
    return next(filter(None, map(_alert_problem, value["pending"])), None)


def summary_problem(value) -> str | None:
    """What is wrong with the ledger summary's JSON (None when nothing is)."""
    if not isinstance(value, dict) or not isinstance(value.get("days", {}), dict):
        return "not an object with a 'days' object"
    for day, entry in value.get("days", {}).items():
        if not isinstance(entry, dict) or not (entry.get("dirty") is True or (
                isinstance(entry.get("files"), int) and isinstance(entry.get("digest"), str))):
            return f"day {day!r} is not a count and a digest"
    return None


def read_ledger_table(path: Path, metadata_only: bool = False) -> pa.Table | None:
    """A ledger day's table (its footer and schema only, when ``metadata_only``: then None).

    Raises
    ------
    InputDataError
        Not Parquet, or not of the ledger's columns (:func:`damaged`).
    """
    try:
        schema = pq.read_schema(path)
        missing = [f.name for f in LEDGER_SCHEMA if f.name not in schema.names]
        if missing:
            raise damaged(path, "ledger day", f"no column(s) {', '.join(missing)}")
        return None if metadata_only else pq.read_table(path)
    except (pa.ArrowException, OSError) as exc:
        if isinstance(exc, FileNotFoundError):
            raise
        raise damaged(path, "ledger day", f"{type(exc).__name__}: {exc}") from None


def read_parquet_file(path: Path, what: str) -> pa.Table:
    """A small bookkeeping table (e.g. a belt's open drift windows).

    Raises
    ------
    InputDataError
        Not readable as Parquet (:func:`damaged`).
    """
    try:
        return pq.read_table(path)
    except (pa.ArrowException, OSError) as exc:
        if isinstance(exc, FileNotFoundError):
            raise
        raise damaged(path, what, f"{type(exc).__name__}: {exc}") from None
