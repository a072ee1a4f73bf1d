"""Detection in a scheduled job: each belt's new windows, resumed from its committed state.

A task per belt (:func:`detect_belt`, run on the job's engine; belts are independent): the
detector resumed from the belt's state, late windows set apart, and the rubber's daily ratios to
the laws (:class:`monitor.detection.rubber_drift.RubberDriftTracker`) resumed from the stored
windows of the belt's open day. Learned baselines are read once per file and built only for
belts with new data (:class:`JobBaselines`), so belts without data cost nothing.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from monitor.detection import BeltState, DetectionParameters, Detector, DetectorState, baseline_for
from monitor.detection.learned_baseline import baselines_from_json
from monitor.detection.rubber_drift import RubberDriftTracker
from monitor.errors import InputDataError
from monitor.physics.description import BeltDescription
from monitor.store import ResultsStore
from monitor.times import iso_utc, times_ns
from pipelines.jobspec import JobSpec

#: The belt's file (``_belts/<id>.<DRIFT_OPEN>.parquet``) of the windows of its open drift period.
DRIFT_OPEN = "drift-open"

__all__ = ["DRIFT_OPEN", "BeltDetection", "detect_belt", "JobBaselines", "detection_tasks", "carried_windows", "belts_with_data",
           "fleet_detector_state", "concat", "belt_ids"]


def belt_ids(frame: pd.DataFrame) -> set:
    """The belt ids of a frame's rows."""
    return set(map(str, frame["belt_id"].unique())) if len(frame) and "belt_id" in frame else set()


class JobBaselines:
    """The job's learned baselines: each file read once, a belt's baseline built only when it has new data.

    A fleet's baseline file may hold hundreds of belts; building every belt's baseline on every
    run, or reading the file once per belt, made each belt cost time whether or not it had data.
    """

    def __init__(self, spec: JobSpec):
        self._docs: dict[Path, dict] = {}
        self._paths: dict[str, Path] = {}
        self._built: dict = {}
        for belt_id, config in spec.belts.items():
            if config.baseline is None:
                continue
            doc = self._doc(Path(config.baseline))
            if belt_id not in doc["belts"]:
                raise InputDataError(f"{config.baseline} holds no baseline for belt {belt_id} "
                                     f"(it has {', '.join(sorted(doc['belts']))})"[:400])
            self._paths[belt_id] = Path(config.baseline)

    def _doc(self, path: Path) -> dict:
        if path not in self._docs:
            try:
                doc = json.loads(path.read_text())
            except FileNotFoundError:
                raise InputDataError(f"{path}: baseline file not found") from None
            except (OSError, ValueError) as exc:
                raise InputDataError(f"{path}: not a baseline file ({type(exc).__name__}: {exc})"[:400]) from None
            if not isinstance(doc, dict) or not isinstance(doc.get("belts"), dict):
                raise InputDataError(f"{path}: not a baseline file (no 'belts' object)")
            self._docs[path] = doc
        return self._docs[path]

    def text(self, belt_id: str) -> str | None:
        """The belt's own baseline document (JSON), or None when it has none."""
        path = self._paths.get(belt_id)
        if path is None:
            return None
        doc = self._docs[path]
        return json.dumps(dict(doc, belts={belt_id: doc["belts"][belt_id]}), sort_keys=True, indent=1)

    def of(self, belt_ids) -> dict:
        """``{belt_id: LearnedBaseline}`` of those of ``belt_ids`` that have one."""
        for belt_id in belt_ids:
            if belt_id in self._paths and belt_id not in self._built:
                try:
                    self._built[belt_id] = baselines_from_json(self.text(belt_id))[belt_id]
                except InputDataError as exc:
                    raise InputDataError(f"{self._paths[belt_id]}: {exc}"[:400]) from None
        return {b: self._built[b] for b in belt_ids if b in self._built}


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
    drift : DataFrame
        The rubber's ratio rows (``drift.parquet`` columns) of the periods this run's windows
        fall in (the last one open: ``complete`` false).
    drift_state : dict or None
        ``{"open": ISO start of the open period}`` afterwards (None: unchanged, no new windows).
    drift_open : DataFrame or None
        The windows of the open period (the columns the drift reads), which the next run's join.
    """

    belt_id: str
    windows: pd.DataFrame
    rejects: pd.DataFrame
    state: dict | None
    alerts: tuple
    bins: pd.DataFrame
    notes: tuple
    late: int
    drift: pd.DataFrame = field(default_factory=pd.DataFrame)
    drift_state: dict | None = None
    drift_open: pd.DataFrame | None = None


def detect_belt(belt_id: str, windows: pd.DataFrame, rejects: pd.DataFrame, baseline, state: dict | None,
                carried: pd.DataFrame | None = None) -> BeltDetection:
    """Detection over one belt's new windows in time order, resumed from its state.

    Belts are independent, so each is one task of the engine. Rows keep their ``_source``
    column (the key of the file they came from). The rubber's drift
    (:class:`monitor.detection.rubber_drift.RubberDriftTracker`) resumes likewise: ``carried``
    holds the windows of the belt's open period as the last run left them (:func:`carried_windows`,
    only the columns the drift reads), which the new windows join, so that runs split at any
    instant give the rows of one run. Late windows take no part in it, as in detection.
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
        rejects = concat([rejects, result.rejects.merge(sources, on=["belt_id", "t_start", "t_end"], how="left")])
    belt_state = result.state.belts.get(belt_id)
    drift, drift_state, drift_open = _rubber_drift(belt_id, detected, carried, baseline)
    return BeltDetection(belt_id, concat([detected, late]), rejects,
                         None if belt_state is None else belt_state.to_dict(),
                         tuple(a.to_record() for a in result.alerts), result.bins, tuple(result.notes), len(late),
                         drift, drift_state, drift_open)


#: The window columns the rubber's drift reads (the same types whether read from the store or just detected).
_DRIFT_INPUT = ("belt_id", "t_start", "t_end", "amplitude_mm", "frequency_Hz", "temperature_C",
                *(f"{c}{se}" for c in ("relaxed_MPa", "storage_MPa", "loss_MPa") for se in ("", "_se")),
                "corr_relaxed_storage", "corr_relaxed_loss", "corr_storage_loss")


def _rubber_drift(belt_id: str, detected: pd.DataFrame, carried: pd.DataFrame | None, baseline):
    """The drift rows of the periods of the new windows, the tracker's state after them, and the
    windows of its open period."""
    if not len(detected):
        return pd.DataFrame(), None, None
    reference = getattr(baseline, "rubber_reference", None)
    tracker = RubberDriftTracker(references={belt_id: reference} if reference is not None else None)
    frames = [_drift_input(f) for f in (carried, detected) if f is not None and len(f)]
    for frame in frames:
        tracker.add(frame)
    rows = tracker.finish()
    opened = rows["period_start"].iloc[-1]
    kept = concat(frames)
    return rows, {"open": iso_utc(opened)}, kept[kept["t_start"] >= opened].reset_index(drop=True)


def _drift_input(frame: pd.DataFrame) -> pd.DataFrame:
    """The columns the drift reads, of the same types whether just detected or carried from the last run."""
    frame = frame[[c for c in _DRIFT_INPUT if c in frame]].sort_values("t_start", kind="stable")
    return frame.astype({"belt_id": object, **{c: float for c in _DRIFT_INPUT[3:] if c in frame}})


def carried_windows(store: ResultsStore, belts: dict, belt_ids) -> dict:
    """``{belt_id: windows of its open drift period}`` of the belts about to be detected, as the last run left them."""
    out = {}
    for belt_id in belt_ids:
        if ((belts.get(belt_id) or {}).get("drift") or {}).get("open"):
            frame = store.belt_table(belt_id, DRIFT_OPEN)
            if frame is not None:
                out[belt_id] = frame
    return out


def belts_with_data(outcomes) -> set:
    """Belts with windows or rejects in these outcomes."""
    return {b for o in outcomes for b in belt_ids(o.windows) | belt_ids(o.rejects)}


def detection_tasks(outcomes, belts: dict, baselines, descriptions, carried: dict):
    """Arguments of :func:`detect_belt` for every belt with new data (a belt without any costs nothing)."""
    windows = concat([o.windows.assign(_source=o.key) for o in outcomes if len(o.windows)])
    rejects = concat([o.rejects.assign(_source=o.key) for o in outcomes if len(o.rejects)])
    ids = sorted(belts_with_data(outcomes))
    columns = ([], [], [], [], [], [])
    for belt_id in ids:
        baseline = baseline_for(belt_id, baselines, BeltDescription.from_mapping(descriptions.get(belt_id, {})))
        for column, value in zip(columns, (
            belt_id,
            windows[windows["belt_id"] == belt_id] if len(windows) else windows,
            rejects[rejects["belt_id"] == belt_id] if len(rejects) else rejects,
            baseline,
            (belts.get(belt_id) or {}).get("state"),
            carried.get(belt_id),
        )):
            column.append(value)
    return columns


def fleet_detector_state(store: ResultsStore) -> dict:
    """The detector state of the whole fleet (``DetectorState.to_dict()``), from the belts' committed states."""
    belts = {b: BeltState.from_dict(r["state"]) for b, r in store.belts().items() if r.get("state")}
    return DetectorState(belts, DetectionParameters().to_dict()).to_dict()


def concat(frames) -> pd.DataFrame:
    """The frames that have rows, one after another (an empty frame when none has)."""
    frames = [f for f in frames if len(f)]
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()
