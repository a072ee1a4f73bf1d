"""Scheduled monitoring jobs: new recordings in, the results store and alerts out.

``belt-monitor job run JOB.toml`` (spec format in :mod:`pipelines.jobspec`):

1. take the store's lock (a second run exits with a clear message) and finish or discard
   what a killed commit left behind (:meth:`monitor.store.ResultsStore.recover`);
2. list the inputs and find the files that are new or changed since the last run and have
   settled (:func:`select_new_files`; the ledger's records are read only for the days of
   modification in which something changed, :mod:`monitor.store.ledger`);
3. identify them, one task per file, on an engine: in this process (``local``) or on a
   dask.distributed cluster (``dask``); a task is :func:`process_file` (the replay without
   detection), so both engines give identical windows;
4. run detection over the new windows in time order, one task per belt on the same engine
   (:func:`detect_belt`; belts are independent), each resuming from the belt's state
   committed by the previous run (so seven daily runs give the windows, risks and alerts of
   one run over the week);
5. commit windows, rejects, the evidence bins, alerts, each belt's new state, the ledger
   records of the files and the alerts to notify in one staged commit (a kill at any point
   leaves the store as before or as after);
6. notify each new alert once committed: append it to the alerts file and run the alert
   command (at-least-once: a kill between the commit and the notification re-sends it);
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

import numpy as np
import pandas as pd
import pyarrow as pa

from monitor.detection import (
    Alert,
    BeltState,
    DetectionParameters,
    Detector,
    DetectorState,
    alert_key,
    baseline_for,
    merge_alert_records,
)
from monitor.errors import InputDataError, MonitorError
from monitor.identification.stream import identify_frames
from monitor.iotools.detection_files import read_baselines
from monitor.iotools.recording import read_recordings
from monitor.physics.description import BeltDescription
from monitor.store import FileRecord, InputFile, LedgerPlan, ResultsStore
from monitor.times import iso_utc, times_ns
from pipelines.engines import make_engine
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

    Runs on an engine's worker: it reads only ``path`` and returns plain data. Unusable
    input (not MCAP, no belt channel...) is not an error of the job: it is returned in
    ``error`` and the file is recorded as processed.
    """
    started = time.perf_counter()
    st = Path(path).stat()  # before reading: a change while it is read counts as new next time
    identity = (str(path), file_key(path), st.st_size, st.st_mtime_ns, _digest(Path(path)))
    try:
        reader = read_recordings([path], belt_config=(None, dict(belt_overrides or {})))
        frames = identify_frames(reader)
    except InputDataError as exc:
        return FileOutcome(*identity, pd.DataFrame(), pd.DataFrame(), error=str(exc),
                           elapsed_s=time.perf_counter() - started)
    report = reader.report
    descriptions = {b: s.description.to_strings() for b, s in report.belts.items()}
    return FileOutcome(*identity, frames.windows, frames.rejects, tuple(report.lost_lines()),
                       tuple(report.ignored_topics), descriptions, None, time.perf_counter() - started)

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

    def lines(self) -> list[str]:
        """A short summary for a person."""
        out = [f"processed {len(self.processed)} new file(s) in {self.elapsed_s:.1f} s: "
               f"{self.windows} windows, {self.rejects} rejected, {len(self.new_alerts)} new alert(s)"]
        out += [f"  recovery: {r}" for r in self.recovered]
        out += [f"  caution: {n}" for n in self.notes]
        out += [f"  unusable: {Path(p).name}: {why}" for p, why in self.unusable.items()]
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


def _baselines(spec: JobSpec) -> tuple[dict, dict]:
    """``{belt_id: baseline}`` and ``{belt_id: JSON text}`` of the job's learned baselines."""
    baselines, texts = {}, {}
    for belt_id, config in spec.belts.items():
        if config.baseline is None:
            continue
        found = read_baselines(config.baseline)
        if belt_id not in found:
            raise InputDataError(f"{config.baseline} holds no baseline for belt {belt_id} (it has {', '.join(sorted(found))})")
        baselines[belt_id] = found[belt_id]
        texts[belt_id] = Path(config.baseline).read_text()
    return baselines, texts


def _current_bin(state: DetectorState, belt_id: str, bin_s: float) -> float | None:
    """Start (ns) of the earliest bin detection can still accept for a belt."""
    belt = state.belts.get(belt_id)
    if belt is None:
        return None
    if belt.open_bin is not None:
        return belt.open_bin.bin * bin_s * 1e9
    if belt.last_bin is not None:
        return (belt.last_bin + 1) * bin_s * 1e9
    return None


@dataclass(frozen=True)
class BeltDetection:
    """Detection of one belt's new windows (returned by engine tasks; picklable).

    Attributes
    ----------
    belt_id : str
    windows : DataFrame
        The windows with the detection columns, and the late ones (``late_data`` true) without.
    rejects : DataFrame
        The belt's rejects and the detector's own.
    state : dict or None
        The belt's detector state afterwards (``BeltState.to_dict()``).
    alerts : tuple of dict
        Alert records of this run.
    bins : DataFrame
    notes : tuple of str
    late : int
        Windows older than what detection had already processed.
    """

    belt_id: str
    windows: pd.DataFrame
    rejects: pd.DataFrame
    state: dict | None
    alerts: tuple
    bins: pd.DataFrame
    notes: tuple
    late: int


def detect_belt(belt_id: str, windows: pd.DataFrame, rejects: pd.DataFrame, baseline, state: dict | None) -> BeltDetection:
    """Detection over one belt's new windows in time order, resumed from its state.

    Belts are independent, so each is one task of the engine. Rows keep their ``_source``
    column (the key of the file they came from).
    """
    parameters = DetectionParameters()
    resumed = DetectorState({belt_id: BeltState.from_dict(state)} if state else {}, parameters.to_dict())
    detector = Detector({belt_id: baseline}, parameters, resumed)
    w = windows.sort_values("t_start", kind="stable") if len(windows) else windows
    r = rejects.sort_values("t_start", kind="stable") if len(rejects) else rejects
    late = w.iloc[0:0]
    cutoff = _current_bin(detector.state, belt_id, parameters.drift.bin_s)
    if cutoff is not None:
        old_w = times_ns(w["t_start"]) < cutoff if len(w) else np.zeros(0, bool)
        old_r = times_ns(r["t_start"]) < cutoff if len(r) else np.zeros(0, bool)
        late = w[old_w].assign(late_data=True) if np.any(old_w) else late
        w, r = (w[~old_w] if len(w) else w), (r[~old_r] if len(r) else r)
    detected = pd.DataFrame()
    if len(w) or len(r):  # every window with its bin's outcome; extra columns pass through
        result = detector.process(w if len(w) else None, r if len(r) else None)
        detected = result.windows if result.windows is not None else detected
        detected = detected.assign(late_data=False) if len(detected) else detected
    else:
        result = detector.finish()
    if len(result.rejects) and len(windows):
        sources = windows[["belt_id", "t_start", "t_end", "_source"]].drop_duplicates(["belt_id", "t_start", "t_end"])
        rejects = _concat([rejects, result.rejects.merge(sources, on=["belt_id", "t_start", "t_end"], how="left")])
    belt_state = result.state.belts.get(belt_id)
    return BeltDetection(belt_id, _concat([detected, late]), rejects,
                         None if belt_state is None else belt_state.to_dict(),
                         tuple(a.to_record() for a in result.alerts), result.bins, tuple(result.notes), len(late))



def _detection_tasks(outcomes, belts: dict, baselines, descriptions):
    """Arguments of :func:`detect_belt` for every belt with new data."""
    windows = _concat([o.windows.assign(_source=o.key) for o in outcomes if len(o.windows)])
    rejects = _concat([o.rejects.assign(_source=o.key) for o in outcomes if len(o.rejects)])
    ids = sorted({str(b) for frame in (windows, rejects) if "belt_id" in frame for b in frame["belt_id"]})
    columns = ([], [], [], [], [])
    for belt_id in ids:
        baseline = baseline_for(belt_id, baselines, BeltDescription.from_mapping(descriptions.get(belt_id, {})))
        for column, value in zip(columns, (
            belt_id,
            windows[windows["belt_id"] == belt_id] if len(windows) else windows,
            rejects[rejects["belt_id"] == belt_id] if len(rejects) else rejects,
            baseline,
            (belts.get(belt_id) or {}).get("state"),
        )):
            column.append(value)
    return columns


def fleet_detector_state(store: ResultsStore) -> dict:
    """The detector state of the whole fleet (``DetectorState.to_dict()``), from the belts' committed states."""
    belts = {b: BeltState.from_dict(r["state"]) for b, r in store.belts().items() if r.get("state")}
    return DetectorState(belts, DetectionParameters().to_dict()).to_dict()


def _concat(frames) -> pd.DataFrame:
    frames = [f for f in frames if len(f)]
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()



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
        selection = select_new_files(spec, store, now)
        todo = selection.todo
        baselines, baseline_texts = _baselines(spec)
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
                detections = engine.map(detect_belt, *_detection_tasks(outcomes, belts, baselines, descriptions))
            finally:
                if bar is not None:
                    bar.close()
                if own_engine:
                    engine.close()
        else:
            descriptions = {}
        windows = _concat([d.windows for d in detections])
        rejects = _concat([d.rejects for d in detections])
        new: list[dict] = []
        compaction = None
        if outcomes or selection.touched or selection.plan.days_read:
            run = store.begin()
            records = _stage_files(run, outcomes, windows, rejects, selection.previous)
            store.record_files(run, selection.plan, records + list(selection.touched))
            new = _stage_belts(run, belts, detections, descriptions, baselines, baseline_texts)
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
    late = sum(d.late for d in detections)
    return JobRunReport(
        processed=tuple(o.path for o in outcomes), skipped_unsettled=tuple(map(str, selection.unsettled)),
        unusable=unusable, windows=int((~windows["late_data"].astype(bool)).sum()) if len(windows) else 0,
        rejects=len(rejects), late_windows=late, new_alerts=tuple(new), recovered=recovered,
        belts={b: {"level": e.get("level", "ok"), "cause": e.get("cause"), "last_data": e.get("last_data")}
               for b, e in belts.items()},
        elapsed_s=time.perf_counter() - started, notes=tuple(n for d in detections for n in d.notes),
        compaction=compaction,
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
        records.append(FileRecord(resolved, o.key, o.size, o.mtime_ns, o.sha256, "processed", o.error, tuple(o.lost),
                                  tuple(sorted(parts)), counts["windows"], counts["rejects"]))
    return records


def _stage_belts(run, belts: dict, detections, descriptions: dict, baselines: dict, texts: dict) -> list[dict]:
    """Stage the new state of every belt with new data, its bins and alerts; return the alerts never seen before."""
    detected = {d.belt_id: d for d in detections}
    new = []
    for belt_id in sorted(set(descriptions) | set(detected)):
        entry = dict(belts.get(belt_id) or {"belt_id": belt_id, "level": "ok", "cause": None, "risk": None,
                                            "counts": {"windows": 0, "rejects": 0, "late": 0}, "open_alerts": []})
        if belt_id in descriptions:
            entry["description"] = descriptions[belt_id]
        entry["baseline"] = "learned" if belt_id in baselines else "paper"
        if belt_id in texts:
            digest = hashlib.sha256(texts[belt_id].encode()).hexdigest()
            if entry.get("baseline_sha256") != digest:
                run.write_side_file(f"baselines/{belt_id}.json", texts[belt_id])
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
        run.put_json(f"_belts/{belt_id}.json", entry)
    return new


def _update_entry(entry: dict, d: "BeltDetection") -> None:
    """A belt's entry after its detection: state, last data, level and cause, latest risk, counts, notes."""
    entry["state"] = d.state if d.state is not None else entry.get("state")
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
    """Notify the committed pending alerts; commit those sent as no longer pending."""
    pending = store.outbox()
    sent = notify(spec, pending, stream) if pending else []
    if sent:
        done = {alert_key(a) for a in sent}
        run = store.begin()
        run.put_json("_outbox.json", {"pending": [a for a in pending if alert_key(a) not in done]})
        run.commit(count_as_run=False)


def _progress(total: int, show: bool | None):
    show = sys.stderr.isatty() if show is None else show
    if not show or total == 0:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="file", desc="job", file=sys.stderr, leave=False)
