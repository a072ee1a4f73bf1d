"""Scheduled monitoring jobs: new recordings in, the results store and alerts out.

``belt-monitor job run JOB.toml`` (spec format in :mod:`pipelines.jobspec`):

1. take the store's lock (a second run exits with a clear message), finish or discard what a
   killed commit left behind (:meth:`monitor.store.ResultsStore.recover`) and check the
   store's bookkeeping files (:meth:`~monitor.store.ResultsStore.check`: a damaged one stops
   the run with one line pointing at ``belt-monitor store verify --repair``);
2. list the inputs and find the files that are new or changed since the last run and have
   settled (:func:`select_new_files`; the ledger's records are read only for the days of
   modification in which something changed, :mod:`monitor.store.ledger`);
3. identify them, one task per file, on an engine: in this process (``local``) or on a
   dask.distributed cluster (``dask``); a task is :func:`process_file` (the replay without
   detection), so both engines give identical windows;
4. run detection over the new windows in time order, one task per belt on the same engine
   (:func:`detect_belt`; belts are independent), each resuming from the belt's state
   committed by the previous run, and the rubber's daily ratios to the laws likewise (so
   seven daily runs give the windows, risks, alerts and drift rows of one run over the week);
5. commit windows, rejects, the evidence bins, alerts, the drift rows, each belt's new state, the ledger
   records of the files and the alerts to notify in one staged commit (a kill at any point
   leaves the store as before or as after);
6. notify each new alert once committed: append it to the alerts file, run the alert command,
   and mark it sent in a commit of its own (:meth:`monitor.store.ResultsStore.mark_notified`);
   a kill re-sends at most the one alert whose delivery it interrupted (:mod:`pipelines.notify`);
7. compact the partitions the run wrote that hold ``[compaction] parts`` files or more.

Each input file is processed on its own: a window never spans two files. Late data (windows
older than what detection has already processed for that belt, e.g. a file that arrives a
day late or is rewritten) is stored with ``late_data`` true and no detection columns.
"""
from __future__ import annotations

import hashlib
import os
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import pandas as pd
import pyarrow as pa

from monitor.detection import (
    Alert,
    alert_key,
    merge_alert_records,
)
from monitor.errors import InputDataError, MonitorError
from monitor.identification.stream import identify_frames
from monitor.iotools.recording import read_recordings
from monitor.store import FileRecord, InputFile, LedgerPlan, ResultsStore
from monitor.store.layout import belt_id_problem
from monitor.times import iso_utc
from pipelines.engines import make_engine
from pipelines.job_detection import (
    DRIFT_OPEN,
    BeltDetection,
    JobBaselines,
    belt_ids,
    belts_with_data,
    carried_windows,
    concat,
    detect_belt,
    detection_tasks,
    fleet_detector_state,
)
from pipelines.jobspec import JobSpec
from pipelines.notify import notify

__all__ = ["FileOutcome", "process_file", "BeltDetection", "detect_belt", "run_job", "JobRunReport", "select_new_files",
           "FileSelection", "file_key", "fleet_detector_state"]

def file_key(path: str | Path) -> str:
    """The deterministic key of an input file's parts (a digest of its resolved path)."""
    return hashlib.sha256(str(Path(path).resolve()).encode()).hexdigest()[:16]


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


@dataclass(frozen=True)
class FileOutcome:
    """What identifying one input file produced (returned by engine tasks; picklable).

    Attributes
    ----------
    path : str
    key : str
        :func:`file_key`.
    windows, rejects : DataFrame
        The replay's frames (no detection columns).
    lost : tuple of str
        What could not be read (truncation, corrupt chunks).
    ignored_topics : tuple of str
    descriptions : dict
        ``{belt_id: belt description mapping}`` used for the file.
    error : str or None
        Why the file could not be used at all (then the frames are empty).
    elapsed_s : float
    size, mtime_ns : int
        The file's size and modification time when it was read (a later change is new data).
    sha256 : str
        Digest of its content.
    """

    path: str
    key: str
    size: int
    mtime_ns: int
    sha256: str
    windows: pd.DataFrame
    rejects: pd.DataFrame
    lost: tuple = ()
    ignored_topics: tuple = ()
    descriptions: dict = field(default_factory=dict)
    error: str | None = None
    elapsed_s: float = 0.0


def process_file(path: str, belt_overrides: dict | None = None) -> FileOutcome:
    """Identify every window of one recording (the replay's core, without detection).

    Runs on an engine's worker: it reads only ``path`` and returns plain data. Whatever goes
    wrong with one file stays with that file: unusable input (not MCAP, no belt channel, an
    error while reading it) is returned in ``error`` and the file is recorded as unusable;
    the rows of a belt whose id cannot name a store partition
    (:func:`monitor.store.layout.belt_id_problem`) are dropped with the reason in ``lost``,
    and a file left with no belt is unusable for that reason.
    """
    started = time.perf_counter()
    st = Path(path).stat()  # before reading: a change while it is read counts as new next time
    identity = (str(path), file_key(path), st.st_size, st.st_mtime_ns, _digest(Path(path)))

    def unusable(reason: str) -> FileOutcome:
        return FileOutcome(*identity, pd.DataFrame(), pd.DataFrame(), error=reason[:400],
                           elapsed_s=time.perf_counter() - started)

    try:
        reader = read_recordings([path], belt_config=(None, dict(belt_overrides or {})))
        frames = identify_frames(reader)
    except InputDataError as exc:
        return unusable(" ".join(str(exc).split()))
    except MemoryError:  # the machine's state, not the file's: the run fails and the file is tried again
        raise
    except Exception as exc:  # noqa: BLE001 - one file's failure is that file's, not the job's
        return unusable(f"could not be read ({type(exc).__name__}: {' '.join(str(exc).split())[:200]})")
    report = reader.report
    windows, rejects = frames.windows, frames.rejects
    lost = list(report.lost_lines())
    descriptions = {b: s.description.to_strings() for b, s in report.belts.items()}
    refused = {b: why for b in sorted(set(descriptions) | belt_ids(windows) | belt_ids(rejects))
               if (why := belt_id_problem(b)) is not None}
    for belt_id, why in refused.items():
        n_w, n_r = (int((f["belt_id"].astype(str) == belt_id).sum()) if len(f) else 0 for f in (windows, rejects))
        lost.append(f"{why}: its {n_w} window(s) and {n_r} reject(s) were not stored")
        descriptions.pop(belt_id, None)
    if refused:
        windows, rejects = (f[~f["belt_id"].astype(str).isin(list(refused))] if len(f) else f for f in (windows, rejects))
        if not descriptions and not len(windows) and not len(rejects):
            return unusable("; ".join(refused.values()))
    return FileOutcome(*identity, windows, rejects, tuple(lost), tuple(report.ignored_topics), descriptions, None,
                       time.perf_counter() - started)


@dataclass(frozen=True)
class JobRunReport:
    """What one run of a job did."""

    processed: tuple
    skipped_unsettled: tuple
    unusable: dict
    windows: int
    rejects: int
    late_windows: int
    new_alerts: tuple
    recovered: tuple
    belts: dict
    elapsed_s: float
    notes: tuple = ()
    compaction: str | None = None
    lost: dict = field(default_factory=dict)

    def lines(self) -> list[str]:
        """A short summary for a person."""
        out = [f"processed {len(self.processed)} new file(s) in {self.elapsed_s:.1f} s: "
               f"{self.windows} windows, {self.rejects} rejected, {len(self.new_alerts)} new alert(s)"]
        out += [f"  recovery: {r}" for r in self.recovered]
        out += [f"  caution: {n}" for n in self.notes]
        out += [f"  unusable: {Path(p).name}: {why}" for p, why in self.unusable.items()]
        out += [f"  lost: {Path(p).name}: {line}" for p, lines in self.lost.items() for line in lines]
        if self.skipped_unsettled:
            out.append(f"  left for the next run (still being written): {len(self.skipped_unsettled)} file(s)")
        if self.late_windows:
            out.append(f"  late data: {self.late_windows} window(s) older than what was already monitored (stored, not detected)")
        if self.compaction:
            out.append(f"  store: {self.compaction}")
        for belt_id, b in sorted(self.belts.items()):
            out.append(f"  belt {belt_id}: {b['level']}" + (f" ({b['cause']})" if b.get("cause") else "")
                       + f", last data {b['last_data']}")
        for a in self.new_alerts:
            out.append(f"  ALERT {a['belt_id']}: {a['level']} ({a['cause']}) from {a['t_first']}")
        return out


@dataclass(frozen=True)
class FileSelection:
    """What a run is to do with its inputs (:func:`select_new_files`).

    Attributes
    ----------
    todo : tuple of Path
        New or changed files to process.
    unsettled : tuple of Path
        Files still being written (left for the next run).
    touched : tuple of FileRecord
        Files whose modification time changed but not their content: records to commit.
    previous : dict
        ``{resolved path: FileRecord}`` of the earlier processing of each changed file in ``todo``.
    plan : LedgerPlan
    """

    todo: tuple
    unsettled: tuple
    touched: tuple
    previous: dict
    plan: LedgerPlan


def select_new_files(spec: JobSpec, store: ResultsStore, now: float | None = None) -> FileSelection:
    """Files to process (new or changed since their last processing), and files not yet settled.

    Every input is listed (``stat``), but the ledger is read only for the days of modification
    whose digest changed (:func:`monitor.store.ledger.plan`). A file whose modification time
    changed but whose size and content did not (a touch, a copy) is recorded, not processed.
    """
    now = time.time() if now is None else now
    listing, paths, settled, folders = [], {}, {}, {}
    for path, st, link in spec.input_listing():
        if link:
            resolved = os.path.realpath(path)
        else:  # the folder resolved once for all its files
            folder, name = os.path.split(path)
            if folder not in folders:
                folders[folder] = os.path.realpath(folder)
            resolved = os.path.join(folders[folder], name)
        f = InputFile(resolved, st.st_size, st.st_mtime_ns)
        listing.append(f)
        paths[resolved], settled[resolved] = path, now - st.st_mtime >= spec.settle_s
    plan = store.ledger_plan(listing)
    todo, unsettled, touched, previous = [], [], [], {}
    for f in plan.new:
        (todo if settled[f.path] else unsettled).append(paths[f.path])
    for f, record in plan.changed:
        if not settled[f.path]:
            unsettled.append(paths[f.path])
        elif record.size == f.size and record.sha256 and _digest(Path(paths[f.path])) == record.sha256:
            touched.append(replace(record, mtime_ns=f.mtime_ns, status="touched"))
        else:
            todo.append(paths[f.path])
            previous[f.path] = record
    return FileSelection(tuple(map(Path, sorted(todo))), tuple(map(Path, sorted(unsettled))), tuple(touched),
                         previous, plan)


def run_job(spec: JobSpec, engine=None, progress: bool | None = None, stream=None, now: float | None = None) -> JobRunReport:
    """One run of a job (see the module docstring).

    Parameters
    ----------
    spec : JobSpec
    engine : LocalEngine or DaskEngine, optional
        Default: the spec's engine (created and closed here).
    progress : bool, optional
        A progress bar on stderr; default when stderr is a terminal.
    stream : file, optional
        Where warnings go (default stderr).
    now : float, optional
        The current time (for the settle check; tests).

    Raises
    ------
    JobLockedError
        Another run holds the job.
    """
    stream = sys.stderr if stream is None else stream
    started = time.perf_counter()
    store = ResultsStore(spec.store)
    own_engine = engine is None
    with store.lock(f"job {spec.name}"):
        recovered = tuple(store.recover())
        store.check()
        selection = select_new_files(spec, store, now)
        todo = selection.todo
        learned = JobBaselines(spec)
        overrides = {b: dict(c.overrides) for b, c in spec.belts.items() if c.overrides}
        belts = store.belts()
        bar = _progress(len(todo), progress)
        outcomes, detections = [], []
        if todo:
            engine = make_engine(spec.engine, spec.scheduler, spec.workers) if own_engine else engine
            try:
                outcomes = engine.map(process_file, [str(p) for p in todo], [overrides] * len(todo),
                                      progress=bar.update if bar is not None else None)
                if bar is not None:
                    bar.close()
                    bar = None
                descriptions = {}
                for o in outcomes:
                    descriptions.update(o.descriptions)
                baselines = learned.of(belts_with_data(outcomes) | set(descriptions))
                carried = carried_windows(store, belts, belts_with_data(outcomes))
                detections = engine.map(detect_belt, *detection_tasks(outcomes, belts, baselines, descriptions, carried))
            finally:
                if bar is not None:
                    bar.close()
                if own_engine:
                    engine.close()
        else:
            descriptions, baselines = {}, {}
        windows = concat([d.windows for d in detections])
        rejects = concat([d.rejects for d in detections])
        new: list[dict] = []
        compaction = None
        if outcomes or selection.touched or selection.plan.days_read:
            run = store.begin()
            records = _stage_files(run, outcomes, windows, rejects, selection.previous)
            store.record_files(run, selection.plan, records + list(selection.touched))
            new = _stage_belts(run, belts, detections, descriptions, baselines, learned)
            if new:
                run.put_json("_outbox.json", {"pending": store.outbox() + new})
            run.commit()
            belts = store.belts()
            _send_pending(store, spec, stream)
            if spec.compact_parts:
                compaction = _compact(store, spec, run.partitions)
        else:
            _send_pending(store, spec, stream)
    unusable = {o.path: o.error for o in outcomes if o.error}
    lost = {o.path: o.lost for o in outcomes if o.lost}
    late = sum(d.late for d in detections)
    return JobRunReport(
        processed=tuple(o.path for o in outcomes), skipped_unsettled=tuple(map(str, selection.unsettled)),
        unusable=unusable, windows=int((~windows["late_data"].astype(bool)).sum()) if len(windows) else 0,
        rejects=len(rejects), late_windows=late, new_alerts=tuple(new), recovered=recovered,
        belts={b: {"level": e.get("level", "ok"), "cause": e.get("cause"), "last_data": e.get("last_data")}
               for b, e in belts.items()},
        elapsed_s=time.perf_counter() - started, notes=tuple(n for d in detections for n in d.notes),
        compaction=compaction, lost=lost,
    )


def _stage_files(run, outcomes, windows: pd.DataFrame, rejects: pd.DataFrame, previous: dict) -> list[FileRecord]:
    """Stage each processed file's parts (per belt and month) and return its ledger record; the
    rows an earlier processing of the same file left in partitions this one does not write are retired."""
    records = []
    for o in outcomes:
        resolved = str(Path(o.path).resolve())
        parts, counts = [], {}
        for kind, frame in (("windows", windows), ("rejects", rejects)):
            mine = frame[frame["_source"] == o.key] if len(frame) else frame
            counts[kind] = len(mine)
            for belt_id, part in (mine.groupby("belt_id", sort=True) if len(mine) else ()):
                parts += run.write_parts(kind, str(belt_id), part, key=o.key)
        old = previous.get(resolved)
        for partition in sorted(set(old.parts) - set(parts)) if old is not None else ():
            run.retire_source(partition, old.key)
        status = "unusable" if o.error else "processed"
        records.append(FileRecord(resolved, o.key, o.size, o.mtime_ns, o.sha256, status, o.error, tuple(o.lost),
                                  tuple(sorted(parts)), counts["windows"], counts["rejects"]))
    return records


def _stage_belts(run, belts: dict, detections, descriptions: dict, baselines: dict, learned: JobBaselines) -> list[dict]:
    """Stage the new state of every belt with new data, its bins and alerts; return the alerts never seen before."""
    detected = {d.belt_id: d for d in detections}
    new = []
    for belt_id in sorted(set(descriptions) | set(detected)):
        entry = dict(belts.get(belt_id) or {"belt_id": belt_id, "level": "ok", "cause": None, "risk": None,
                                            "counts": {"windows": 0, "rejects": 0, "late": 0}, "open_alerts": []})
        if belt_id in descriptions:
            entry["description"] = descriptions[belt_id]
        entry["baseline"] = "learned" if belt_id in baselines else "paper"
        text = learned.text(belt_id) if belt_id in baselines else None
        if text is not None:
            digest = hashlib.sha256(text.encode()).hexdigest()
            if entry.get("baseline_sha256") != digest:
                run.write_side_file(f"baselines/{belt_id}.json", text)
                entry["baseline_sha256"] = digest
        d = detected.get(belt_id)
        if d is not None:
            _update_entry(entry, d)
            previous = {alert_key(a) for a in entry.get("open_alerts", [])}
            alerts = merge_alert_records(Alert.from_record(a) for a in d.alerts)
            records = [a.to_record() for a in alerts]
            new += [r for r in records if alert_key(r) not in previous]
            opened = {alert_key(a): a for a in entry.get("open_alerts", [])} | {alert_key(r): r for r in records}
            entry["open_alerts"] = [r for r in opened.values() if r.get("open")]
            if records:
                run.append_alerts(belt_id, records)
            if len(d.bins):
                run.append_log("bins", belt_id, d.bins)
            if len(d.drift):
                run.append_log("drift", belt_id, d.drift)
            if d.drift_open is not None:
                run.put_belt_table(belt_id, DRIFT_OPEN, d.drift_open)
        run.put_json(f"_belts/{belt_id}.json", entry)
    return new


def _update_entry(entry: dict, d: "BeltDetection") -> None:
    """A belt's entry after its detection: state, last data, level and cause, latest risk, counts, notes."""
    entry["state"] = d.state if d.state is not None else entry.get("state")
    entry["drift"] = d.drift_state if d.drift_state is not None else entry.get("drift")
    w = d.windows
    if len(w):
        last = iso_utc(w["t_end"].max())
        entry["last_data"] = max(filter(None, (entry.get("last_data"), last)), key=pd.Timestamp)
        live = w[~w["late_data"].astype(bool)] if "late_data" in w else w
        if len(live) and "risk" in live and live["risk"].notna().any():
            entry["risk"] = round(float(live.sort_values("t_start", kind="stable")["risk"].dropna().iloc[-1]), 3)
    if len(d.rejects):
        last = iso_utc(d.rejects["t_end"].max())
        entry["last_reject"] = max(filter(None, (entry.get("last_reject"), last)), key=pd.Timestamp)
    if len(d.bins):
        final = d.bins.iloc[-1]
        entry["level"] = str(final["alert_level"])
        entry["cause"] = None if pd.isna(final["cause"]) else str(final["cause"])
    counts = dict(entry.get("counts") or {})
    live_n = int((~w["late_data"].astype(bool)).sum()) if len(w) else 0
    counts = {"windows": counts.get("windows", 0) + live_n, "rejects": counts.get("rejects", 0) + len(d.rejects),
              "late": counts.get("late", 0) + d.late}
    entry["counts"] = counts
    entry["notes"] = list(d.notes)


def _compact(store: ResultsStore, spec: JobSpec, partitions) -> str | None:
    """Compact the partitions a run wrote that hold ``[compaction] parts`` files; one line, or None if none did."""
    try:
        report = store.compact(spec.compact_parts, candidates=partitions,
                               max_file_bytes=int(spec.compact_max_file_mb * 2**20))
    except pa.ArrowException as exc:  # e.g. parts whose columns cannot be unified
        raise MonitorError(f"the run was committed, but compacting its partitions failed ({type(exc).__name__}: "
                           f"{' '.join(str(exc).split())[:200]}); 'belt-monitor store compact' retries it") from None
    return report.line() if report.partitions else None


def _send_pending(store: ResultsStore, spec: JobSpec, stream) -> None:
    """Notify the committed pending alerts, each marked sent by a commit of its own once delivered."""
    pending = store.outbox()

    def sent(record: dict) -> None:
        pending[:] = [a for a in pending if alert_key(a) != alert_key(record)]
        store.mark_notified(pending)

    if pending:
        notify(spec, list(pending), stream, on_sent=sent)


def _progress(total: int, show: bool | None):
    show = sys.stderr.isatty() if show is None else show
    if not show or total == 0:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="file", desc="job", file=sys.stderr, leave=False)
