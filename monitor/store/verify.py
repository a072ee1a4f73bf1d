"""Checking a results store, and repairing what can be rebuilt from its parts.

:func:`check_bookkeeping` is the cheap part, run by every job before it processes anything and
by ``status``: the head, the outbox, the ledger's summary and every belt's state parse and have
their shape. :func:`verify_store` adds every ledger day (footer and columns) and every
partition: each data file its ``_files.json`` lists exists, has the size listed and has a
readable Parquet footer (no rows are read), and no data file is there that the list does not
name. A partition written before file lists were kept has none: its files' footers are checked,
and that is a note, not damage.

:func:`repair_store` (``belt-monitor store verify --repair``) finishes an interrupted commit,
then, in staged commits (a kill leaves the store as it was or repaired):

* damaged data files are retired; the input files whose rows they held get a ``lost`` ledger
  record, so the next run processes them again (their windows come back; those older than
  what detection has already processed are stored as late data, without detection); evidence bins, alerts and drift records in a
  damaged file are lost for good, and said so;
* a damaged ledger day is retired: the files of that day are processed again next run (their
  parts, named after their paths, replace the old ones: nothing is doubled);
* a damaged ledger summary is emptied (the next run reads every day's ledger once);
* a damaged outbox is emptied (alerts committed but not yet notified are not sent; they are
  in the store's alerts);
* a damaged head is rebuilt from the highest commit number the store's files show;
* a belt's damaged table of its open drift day is removed (that day's ratios are fitted from
  the windows that follow only);
* the state of a belt whose state file is damaged, or whose rows were lost, is rebuilt from
  its parts: counts, last data, level and cause (its latest bin), risk, open alerts; a damaged
  one loses the detector's state (detection of its next data starts afresh).
"""
from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from monitor.errors import InputDataError
from monitor.iotools.files import PARTIAL_MARK, atomic_write_text
from monitor.store.bookkeeping import belt_state_problem, outbox_problem, read_json, read_ledger_table, summary_problem
from monitor.store.layout import (
    BELTS_DIR,
    DATA_KINDS,
    FILE_LIST,
    HEAD,
    KINDS,
    LEDGER_DIR,
    MONTHLY_LOGS,
    OUTBOX,
    STAGING,
    SUMMARY,
    Head,
    head_text,
    is_compacted,
    is_data_file,
    part_key,
    read_head,
)
from monitor.store.ledger import read_day, read_summary, stage_lost
from monitor.times import iso_utc

__all__ = ["Finding", "VerifyReport", "check_bookkeeping", "require_sound_bookkeeping", "verify_store", "repair_store",
           "partitions"]


@dataclass(frozen=True)
class Finding:
    """Something wrong with one file of a store (``path`` relative to the store's root)."""

    path: str
    problem: str

    def line(self) -> str:
        return f"{self.path}: {self.problem}"


@dataclass(frozen=True)
class VerifyReport:
    """What :func:`verify_store` found.

    Attributes
    ----------
    problems : tuple of Finding
        Damage (the store is sound when there is none).
    notes : tuple of str
        What is worth knowing and is not damage.
    checked : dict
        How many partitions, data files, ledger days and belt states were checked.
    """

    problems: tuple = ()
    notes: tuple = ()
    checked: dict = field(default_factory=dict)

    @property
    def sound(self) -> bool:
        return not self.problems

    def lines(self) -> list[str]:
        """One line per problem and note, and a last line saying what was checked."""
        counts = ", ".join(f"{n} {what}" for what, n in self.checked.items())
        verdict = "sound" if self.sound else f"{len(self.problems)} problem(s)"
        return ([f.line() for f in self.problems] + [f"note: {n}" for n in self.notes]
                + [f"checked {counts}: {verdict}"])


def _error_text(exc: Exception) -> str:
    """``damaged <what> (<detail>)`` of a :func:`monitor.store.bookkeeping.damaged` error (the path and hint left out)."""
    text = str(exc)
    head, sep, rest = text.partition(": damaged ")
    return (("damaged " + rest) if sep else text).split("; 'belt-monitor store verify", 1)[0]


def check_bookkeeping(root) -> list[Finding]:
    """The cheap check (module docstring): what is wrong with the head, outbox, ledger summary and belt states."""
    root = Path(root)
    found = []
    try:
        read_head(root)
    except InputDataError as exc:
        found.append(Finding(HEAD, _error_text(exc)))
    for rel, what, problem in ((OUTBOX, "outbox", outbox_problem), (SUMMARY, "ledger summary", summary_problem)):
        if (root / rel).is_file():
            found += _json_finding(root, rel, what, problem)
    belts = root / BELTS_DIR
    if belts.is_dir():
        for path in sorted(belts.iterdir()):
            if path.name.endswith(".json") and PARTIAL_MARK not in path.name:
                found += _json_finding(root, f"{BELTS_DIR}/{path.name}", "belt state", belt_state_problem)
    return found


def _json_finding(root: Path, rel: str, what: str, problem) -> list[Finding]:
    try:
        read_json(root / rel, what, problem)
    except InputDataError as exc:
        return [Finding(rel, _error_text(exc))]
    return []


def require_sound_bookkeeping(root) -> None:
    """:func:`check_bookkeeping`, raising the first problem in one line.

    Raises
    ------
    InputDataError
        Something is damaged (status 3): which file, and the command that repairs it.
    """
    found = check_bookkeeping(root)
    if found:
        more = f" (and {len(found) - 1} more)" if len(found) > 1 else ""
        raise InputDataError(f"{root}: {found[0].line()}{more}; run 'belt-monitor store verify --repair {root}'")


def partitions(root: Path) -> list[str]:
    """Every partition directory of the store (relative), by kind, belt and month."""
    out = []
    for kind in KINDS:
        base = root / kind
        if not base.is_dir():
            continue
        for belt_dir in sorted(p.name for p in base.iterdir() if p.is_dir() and p.name.startswith("belt_id=")):
            if kind in DATA_KINDS or kind in MONTHLY_LOGS:
                out += [f"{kind}/{belt_dir}/{m.name}" for m in sorted((base / belt_dir).iterdir())
                        if m.is_dir() and m.name.startswith("month=")]
            else:
                out.append(f"{kind}/{belt_dir}")
    return out


def _footer_problem(path: Path) -> str | None:
    try:
        pq.read_metadata(path)
    except (pa.ArrowException, OSError) as exc:
        return f"not readable as Parquet ({type(exc).__name__}: {' '.join(str(exc).split())[:120]})"
    return None


def _check_partition(root: Path, partition: str) -> tuple[list[Finding], list[str], int]:
    """Problems, notes and number of data files of one partition."""
    directory = root / partition
    present = {e.name: e.stat().st_size for e in os.scandir(directory)
               if e.is_file() and is_data_file(e.name) and PARTIAL_MARK not in e.name}
    found, notes = [], []
    listed = None
    if (directory / FILE_LIST).is_file():
        try:
            value = json.loads((directory / FILE_LIST).read_bytes())
            listed = value["files"]
            if not isinstance(listed, dict) or not all(isinstance(n, int) for n in listed.values()):
                raise ValueError("not an object of file sizes")
        except (ValueError, KeyError, TypeError, UnicodeDecodeError) as exc:
            found.append(Finding(f"{partition}/{FILE_LIST}", f"damaged file list ({exc})"[:200]))
            listed = None
    elif present:
        notes.append(f"{partition}: no {FILE_LIST} (written before file lists were kept): footers checked, sizes not")
    for name, size in sorted((listed or {}).items()):
        if name not in present:
            found.append(Finding(f"{partition}/{name}", "listed but missing"))
        elif present[name] != size:
            found.append(Finding(f"{partition}/{name}", f"{present[name]} bytes, {size} listed (truncated or rewritten)"))
        elif (why := _footer_problem(directory / name)) is not None:
            found.append(Finding(f"{partition}/{name}", why))
    for name in sorted(set(present) - set(listed or {})):
        why = _footer_problem(directory / name)
        if listed is not None:
            found.append(Finding(f"{partition}/{name}", "not in the partition's file list" + (f"; {why}" if why else "")))
        elif why is not None:
            found.append(Finding(f"{partition}/{name}", why))
    return found, notes, len(present)


def verify_store(root) -> VerifyReport:
    """Everything :func:`check_bookkeeping` checks, every ledger day and every partition (module docstring).

    Raises
    ------
    InputDataError
        Not a results store.
    """
    root = Path(root)
    if not (root / HEAD).is_file() and not (root / "_manifest.json").exists():
        raise InputDataError(f"{root}: not a results store (no {HEAD})")
    found, notes = check_bookkeeping(root), []
    staging = root / STAGING
    if staging.is_dir() and any(staging.iterdir()):
        notes.append(f"{STAGING}: an interrupted commit, which the next job run (or --repair) completes or discards")
    days = sorted((root / LEDGER_DIR).glob("*.parquet")) if (root / LEDGER_DIR).is_dir() else []
    for path in days:
        if PARTIAL_MARK in path.name:
            continue
        try:
            read_ledger_table(path, metadata_only=True)
        except InputDataError as exc:
            found.append(Finding(f"{LEDGER_DIR}/{path.name}", _error_text(exc)))
    for path in sorted((root / BELTS_DIR).glob("*.parquet")) if (root / BELTS_DIR).is_dir() else ():
        if PARTIAL_MARK not in path.name and (why := _footer_problem(path)) is not None:
            found.append(Finding(f"{BELTS_DIR}/{path.name}", why))
    all_partitions, files = partitions(root), 0
    for partition in all_partitions:
        f, n, count = _check_partition(root, partition)
        found, notes, files = found + f, notes + n, files + count
    belts = len(list((root / BELTS_DIR).glob("*.json"))) if (root / BELTS_DIR).is_dir() else 0
    return VerifyReport(tuple(found), tuple(notes), {"partitions": len(all_partitions), "data files": files,
                                                    "ledger days": len(days), "belt states": belts})


# -- repair ------------------------------------------------------------------------------------
_NUMBERED = re.compile(r"^(?:part-|c-)(\d{8})")


def _rebuilt_head(root: Path) -> Head:
    """A head whose commit is the highest commit number any file of the store shows."""
    highest = 0
    for dirpath, _, names in os.walk(root):
        if STAGING in Path(dirpath).relative_to(root).parts:
            continue
        for name in names:
            m = _NUMBERED.match(name)
            if m and (name.startswith("c-") or Path(dirpath).relative_to(root).parts[0] not in DATA_KINDS):
                highest = max(highest, int(m.group(1)))
            if name.endswith(".parquet") and Path(dirpath).name == LEDGER_DIR:
                try:
                    column = pq.read_table(Path(dirpath) / name, columns=["commit"])["commit"]
                    highest = max([highest, *[c for c in column.to_pylist() if c is not None]])
                except (pa.ArrowException, OSError, KeyError):
                    continue
    return Head(commit=highest, runs=highest)


def repair_store(store) -> list[str]:
    """Repair what :func:`verify_store` finds (module docstring); the caller holds the store's lock.

    Returns
    -------
    list of str
        What was done and what was lost, one line each.
    """
    root = store.root
    lines = []
    if any(f.path == HEAD for f in check_bookkeeping(root)):
        head = _rebuilt_head(root)
        atomic_write_text(root / HEAD, head_text(head))
        lines.append(f"{HEAD}: rebuilt (commit {head.commit}; the count of runs is now that number, an upper bound)")
    lines += [f"recovery: {line}" for line in store.recover()]
    report = verify_store(root)
    if report.sound:
        return lines + ["nothing else to repair"]
    bad = {f.path for f in report.problems}
    lost_sources, touched_belts = {}, set()
    run = store.begin()
    for finding in report.problems:
        partition, _, name = finding.path.rpartition("/")
        kind = partition.split("/", 1)[0]
        if kind not in KINDS:
            continue
        touched_belts.add(partition.split("/")[1].split("=", 1)[1])
        run.partitions.add(partition)  # its file list is written again
        if name == FILE_LIST or finding.problem.startswith("not in the partition's file list") and \
                "Parquet" not in finding.problem:
            lines.append(f"{finding.path}: listed again from the partition's readable files")
            continue
        if (root / finding.path).exists():
            run.retire([finding.path])
        if kind in DATA_KINDS:
            lost_sources.setdefault(partition, set()).add(part_key(name) if not is_compacted(name) else None)
        else:
            lines.append(f"{finding.path}: removed; its {kind} records are lost ({finding.problem})")
    summary = {} if SUMMARY in bad else read_summary(store.snapshot())
    if SUMMARY in bad:
        lines.append(f"{SUMMARY}: emptied; the next run reads every day's ledger once")
    for finding in report.problems:
        if finding.path.startswith(f"{LEDGER_DIR}/") and finding.path != SUMMARY:
            run.retire([finding.path])
            summary.pop(Path(finding.path).stem, None)
            lines.append(f"{finding.path}: removed; the files of that day are processed again by the next run "
                         "(their rows replace what the store holds of them)")
    records = _records(store, {f.path for f in report.problems})
    lost = [r for r in records.values() if any(p in lost_sources and (None in lost_sources[p] or r.key in lost_sources[p])
                                               for p in r.parts)]
    if lost:
        summary = stage_lost(run, store.snapshot(), lost, summary)
        lines.append(f"{len(lost)} input file(s) lost rows with the removed files: processed again by the next run "
                     f"(windows older than what detection has processed come back as late data): "
                     + ", ".join(sorted(Path(r.path).name for r in lost))[:200])
    if lost or SUMMARY in bad or any(f.path.startswith(f"{LEDGER_DIR}/") for f in report.problems):
        run.put_json(SUMMARY, {"days": dict(sorted(summary.items()))}, compact=True)
    for finding in report.problems:
        if finding.path.startswith(f"{BELTS_DIR}/") and finding.path.endswith(".parquet"):
            run.retire([finding.path])
            lines.append(f"{finding.path}: removed; the belt's open day of rubber drift is fitted from the windows "
                         "that follow only")
    if OUTBOX in bad:
        run.put_json(OUTBOX, {"pending": []})
        lines.append(f"{OUTBOX}: emptied; alerts committed but not yet notified will not be sent (they are in the "
                     "store's alerts)")
    run.commit(count_as_run=False)
    damaged_belts = {Path(f.path).stem for f in report.problems
                     if f.path.startswith(f"{BELTS_DIR}/") and f.path.endswith(".json")}
    if damaged_belts or touched_belts:
        lines += _rebuild_belts(store, damaged_belts, touched_belts - damaged_belts)
    return lines


def _records(store, damaged: set) -> dict:
    """The latest ledger record of every path, from the readable days."""
    from monitor.store.ledger import _latest

    snap = store.snapshot()
    rows = []
    for name in snap.files(LEDGER_DIR):
        if name.endswith(".parquet") and f"{LEDGER_DIR}/{name}" not in damaged:
            rows += read_day(snap, name[:-len(".parquet")])
    return {p: r for p, r in _latest(rows).items() if r.status not in ("moved", "lost")}


def _rebuild_belts(store, damaged: set, recount: set) -> list[str]:
    """Stage rebuilt states of the damaged belts, and recounted ones of those that lost rows, in one commit."""
    from monitor.store.results import StoreView

    view = StoreView(store.snapshot())
    run = store.begin()
    lines = []
    for belt_id in sorted(damaged | recount):
        old = None if belt_id in damaged else view.belt(belt_id)
        run.put_json(f"{BELTS_DIR}/{belt_id}.json", _belt_from_parts(view, belt_id, old, store.root))
        lines.append(f"{BELTS_DIR}/{belt_id}.json: " + (
            "rebuilt from the belt's parts; the detector's state was lost: detection of its next data starts afresh"
            if old is None else "counts, last data and risk recomputed from the belt's parts"))
    run.commit(count_as_run=False)
    return lines


def _belt_from_parts(view, belt_id: str, old: dict | None, root: Path) -> dict:
    """A belt's state from its windows, rejects, bins, alerts and drift (what ``old`` holds beyond them kept)."""
    w = view.read("windows", belt_id)
    r = view.read("rejects", belt_id, columns=["t_end"])
    late = w["late_data"].fillna(False).astype(bool) if len(w) and "late_data" in w else pd.Series(False, index=w.index)
    live = w[~late] if len(w) else w
    bins, drift = view.bins(belt_id), view.drift(belt_id)
    entry = dict(old or {"belt_id": belt_id, "state": None, "notes": [
        "state rebuilt by 'belt-monitor store verify --repair': detection restarted"]})
    entry["baseline"] = entry.get("baseline") or ("learned" if (root / "baselines" / f"{belt_id}.json").exists()
                                                   else "paper")
    entry["counts"] = {"windows": len(live), "rejects": len(r), "late": int(late.sum()) if len(w) else 0}
    entry["last_data"] = iso_utc(w["t_end"].max()) if len(w) else None
    entry["last_reject"] = iso_utc(r["t_end"].max()) if len(r) else None
    risks = live["risk"].dropna() if len(live) and "risk" in live else pd.Series(dtype=float)
    entry["risk"] = round(float(risks.iloc[-1]), 3) if len(risks) else None
    if old is None:
        final = bins.iloc[-1] if len(bins) else None
        entry["level"] = "ok" if final is None else str(final["alert_level"])
        entry["cause"] = None if final is None or pd.isna(final["cause"]) else str(final["cause"])
        entry["open_alerts"] = [a for a in view.alerts(belt_id) if a.get("open")]
        if len(drift):
            entry["drift"] = {"open": iso_utc(drift["period_start"].iloc[-1])}
    return entry
