"""Scheduled monitoring jobs: new recordings in, the results store and alerts out.

``belt-monitor job run JOB.toml`` (spec format in :mod:`pipelines.jobspec`):

1. take the job's lock (a second run exits with a clear message) and finish or discard
   what a killed run left behind (:meth:`monitor.store.ResultsStore.recover`);
2. find the input files that are new or changed since the last run and have settled;
3. identify them, one task per file, on an engine: in this process (``local``) or on a
   dask.distributed cluster (``dask``); a task is :func:`process_file` (the replay without
   detection), so both engines give identical windows;
4. run detection over the new windows in time order, one task per belt on the same engine
   (:func:`detect_belt`; belts are independent), each resuming from its state committed by
   the previous run (so seven daily runs give the windows, risks and alerts of one run over
   the week);
5. commit windows, rejects, alerts, the new state and the list of processed files in one
   staged commit (a kill at any point leaves the store as before or as after);
6. notify each new alert once committed: append it to the alerts file and run the alert
   command (at-least-once: a kill between the commit and the notification re-sends it).

Each input file is processed on its own: a window never spans two files. Late data (windows
older than what detection has already processed for that belt, e.g. a file that arrives a
day late or is rewritten) is stored with ``late_data`` true and no detection columns.
"""
from __future__ import annotations

import hashlib
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from monitor.detection import (
    Alert,
    BeltState,
    DetectionParameters,
    Detector,
    DetectorState,
    alert_key,
    alerts_to_jsonl,
    baseline_for,
    merge_alert_records,
)
from monitor.errors import InputDataError
from monitor.identification.stream import identify_frames
from monitor.iotools.detection_files import read_baselines
from monitor.iotools.recording import read_recordings
from monitor.physics.description import BeltDescription
from monitor.store import ResultsStore
from monitor.times import iso_utc, times_ns
from pipelines.engines import make_engine
from pipelines.jobspec import JobSpec
from pipelines.notify import notify

__all__ = ["FileOutcome", "process_file", "BeltDetection", "detect_belt", "run_job", "JobRunReport", "select_new_files",
           "file_key"]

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
        for belt_id, b in sorted(self.belts.items()):
            out.append(f"  belt {belt_id}: {b['level']}" + (f" ({b['cause']})" if b.get("cause") else "")
                       + f", last data {b['last_data']}")
        for a in self.new_alerts:
            out.append(f"  ALERT {a['belt_id']}: {a['level']} ({a['cause']}) from {a['t_first']}")
        return out


def select_new_files(spec: JobSpec, manifest: dict, now: float | None = None) -> tuple[list[Path], list[Path]]:
    """Files to process (new or changed since their last processing) and files not yet settled."""
    now = time.time() if now is None else now
    todo, unsettled = [], []
    for path in spec.input_files():
        st = path.stat()
        if now - st.st_mtime < spec.settle_s:
            unsettled.append(path)
            continue
        known = manifest["files"].get(str(path.resolve()))
        if known and known["size"] == st.st_size and known["mtime_ns"] == st.st_mtime_ns:
            continue
        if known and known["size"] == st.st_size and known.get("sha256") == _digest(path):
            continue  # touched, not changed
        todo.append(path)
    return todo, unsettled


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
    if len(w) or len(r):
        detected = detector.update(w if len(w) else None, r if len(r) else None)  # extra columns pass through
        detected = detected.assign(late_data=False) if len(detected) else detected
    result = detector.finish()
    if len(result.rejects) and len(windows):
        sources = windows[["belt_id", "t_start", "t_end", "_source"]].drop_duplicates(["belt_id", "t_start", "t_end"])
        rejects = _concat([rejects, result.rejects.merge(sources, on=["belt_id", "t_start", "t_end"], how="left")])
    belt_state = result.state.belts.get(belt_id)
    return BeltDetection(belt_id, _concat([detected, late]), rejects,
                         None if belt_state is None else belt_state.to_dict(),
                         tuple(a.to_record() for a in result.alerts), result.bins, tuple(result.notes), len(late))


def _detection_tasks(outcomes, manifest, baselines, descriptions):
    """Arguments of :func:`detect_belt` for every belt with new data."""
    states = (manifest.get("detector_state") or {}).get("belts", {})
    windows = _concat([o.windows.assign(_source=o.key) for o in outcomes if len(o.windows)])
    rejects = _concat([o.rejects.assign(_source=o.key) for o in outcomes if len(o.rejects)])
    belts = sorted({str(b) for frame in (windows, rejects) if "belt_id" in frame for b in frame["belt_id"]})
    columns = ([], [], [], [], [])
    for belt_id in belts:
        baseline = baseline_for(belt_id, baselines, BeltDescription.from_mapping(descriptions.get(belt_id, {})))
        for column, value in zip(columns, (
            belt_id,
            windows[windows["belt_id"] == belt_id] if len(windows) else windows,
            rejects[rejects["belt_id"] == belt_id] if len(rejects) else rejects,
            baseline,
            states.get(belt_id),
        )):
            column.append(value)
    return columns


def _combined_state(manifest, detections) -> dict:
    """The detector state of the whole fleet: the belts of this run updated, the others kept."""
    previous = manifest.get("detector_state") or {}
    state = DetectorState.from_dict(previous) if previous else DetectorState(parameters=DetectionParameters().to_dict())
    belts = dict(state.belts)
    for d in detections:
        if d.state is not None:
            belts[d.belt_id] = BeltState.from_dict(d.state)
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
        manifest = store.manifest()
        todo, unsettled = select_new_files(spec, manifest, now)
        baselines, baseline_texts = _baselines(spec)
        overrides = {b: dict(c.overrides) for b, c in spec.belts.items() if c.overrides}
        bar = _progress(len(todo), progress)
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
            detections = engine.map(detect_belt, *_detection_tasks(outcomes, manifest, baselines, descriptions))
        finally:
            if bar is not None:
                bar.close()
            if own_engine:
                engine.close()
        windows = _concat([d.windows for d in detections])
        rejects = _concat([d.rejects for d in detections])
        bins = _concat([d.bins for d in detections])
        late = sum(d.late for d in detections)
        new_records = [Alert.from_record(a) for d in detections for a in d.alerts]
        notes = tuple(n for d in detections for n in d.notes)

        run = store.begin()
        _stage_files(run, outcomes, windows, rejects, manifest)
        for belt_id, text in baseline_texts.items():
            run.write_side_file(f"baselines/{belt_id}.json", text)
        previous = [Alert.from_record(r) for r in manifest.get("alerts", [])]
        merged = merge_alert_records(previous + new_records)
        known = {a.key for a in previous}
        new = [a.to_record() for a in merged if a.key not in known]
        run.manifest["alerts"] = [a.to_record() for a in merged]
        run.manifest["pending_notifications"] = list(manifest.get("pending_notifications", [])) + new
        run.manifest["detector_state"] = _combined_state(manifest, detections)
        belts = _belt_entries(manifest.get("belts", {}), descriptions, baselines, windows, bins)
        run.manifest["belts"] = belts
        run.commit(alerts_jsonl=alerts_to_jsonl(merged))
        _send_pending(store, spec, stream, alerts_to_jsonl(merged))
    unusable = {o.path: o.error for o in outcomes if o.error}
    return JobRunReport(
        processed=tuple(o.path for o in outcomes), skipped_unsettled=tuple(map(str, unsettled)), unusable=unusable,
        windows=int((~windows["late_data"]).sum()) if len(windows) else 0, rejects=len(rejects), late_windows=late,
        new_alerts=tuple(new), recovered=recovered,
        belts={b: {"level": e.get("level", "ok"), "cause": e.get("cause"), "last_data": e.get("last_data")}
               for b, e in belts.items()},
        elapsed_s=time.perf_counter() - started, notes=notes,
    )


def _stage_files(run, outcomes, windows: pd.DataFrame, rejects: pd.DataFrame, manifest: dict) -> None:
    """Stage each processed file's parts (per belt and day) and its manifest entry; retire the parts
    an earlier processing of the same file wrote that this one does not overwrite."""
    for o in outcomes:
        resolved = str(Path(o.path).resolve())
        parts = []
        for kind, frame in (("windows", windows), ("rejects", rejects)):
            if not len(frame):
                continue
            mine = frame[frame["_source"] == o.key]
            for belt_id, part in mine.groupby("belt_id", sort=True):
                parts += run.write_parts(kind, str(belt_id), part.drop(columns=["_source"]), key=o.key)
        old = manifest["files"].get(resolved, {}).get("parts", [])
        run.retire(set(old) - set(parts))
        run.manifest["files"][resolved] = {
            "size": o.size, "mtime_ns": o.mtime_ns, "sha256": o.sha256, "key": o.key,
            "parts": parts, "error": o.error, "lost": list(o.lost), "run": manifest["runs"] + 1,
            "windows": int((windows["_source"] == o.key).sum()) if len(windows) else 0,
        }


def _belt_entries(previous: dict, descriptions: dict, baselines: dict, windows: pd.DataFrame,
                  bins: pd.DataFrame) -> dict:
    """Each belt's entry of the manifest: last data, description, baseline source, level and cause now."""
    belts = dict(previous)
    for belt_id in sorted(set(descriptions) | set(belts)):
        entry = dict(belts.get(belt_id, {}))
        mine = windows[windows["belt_id"] == belt_id] if len(windows) else windows
        if len(mine):
            entry["last_data"] = iso_utc(mine["t_end"].max())
        if belt_id in descriptions:
            entry["description"] = descriptions[belt_id]
        entry["baseline"] = "learned" if belt_id in baselines else "paper"
        mine_bins = bins[bins["belt_id"] == belt_id] if len(bins) else bins
        if len(mine_bins):
            last = mine_bins.iloc[-1]
            entry["level"] = str(last["alert_level"])
            entry["cause"] = None if pd.isna(last["cause"]) else str(last["cause"])
        entry.setdefault("level", "ok")
        belts[belt_id] = entry
    return belts


def _send_pending(store: ResultsStore, spec: JobSpec, stream, alerts_jsonl: str) -> None:
    """Notify the committed pending alerts; commit those sent as no longer pending."""
    pending = store.manifest().get("pending_notifications", [])
    sent = notify(spec, pending, stream) if pending else []
    if sent:
        done = {alert_key(a) for a in sent}
        run = store.begin()
        run.manifest["pending_notifications"] = [a for a in pending if alert_key(a) not in done]
        run.commit(alerts_jsonl=alerts_jsonl, count_as_run=False)


def _progress(total: int, show: bool | None):
    show = sys.stderr.isatty() if show is None else show
    if not show or total == 0:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="file", desc="job", file=sys.stderr, leave=False)
