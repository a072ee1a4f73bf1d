"""Detection wired for replays: baselines, the detection stage, ``alerts.jsonl``, ``report.html``.

How ``belt-monitor replay ... --baseline BASELINE.json`` uses it (the replay owns the wiring)::

    stage = DetectionStage.from_files(baseline_path)          # None: the paper's laws, with a caution
    replay(paths, out_dir, window_sink=stage)

The replay calls ``stage.update(windows, rejects)`` with each batch of one belt, in time
order, and writes what it returns (the windows with ``risk``, ``alert_level``, ``cause`` and
the deviation columns) and, with the batch's rejects, the windows detection could not use
(``stage.take_rejects()``); then ``stage.finish(out_dir)``, which writes

* ``alerts.jsonl`` - one record per alert episode (:mod:`monitor.detection.alerts`);
* ``report.html`` - the maintenance report (:mod:`monitor.reports.maintenance`);
* ``detection_state.json`` - the detector's state, to resume a later run from
  (``DetectionStage.from_files(baseline, state_path=...)``);
* ``bins.parquet`` - the hourly evidence the report is drawn from;

and returns the ``"stage"`` entry of ``summary.json`` (alerts per belt, baselines used, notes).
Everything is written under a temporary name and renamed when complete.

Baselines (``belt-monitor baseline fit``): :func:`fit_baselines_from_recordings` replays healthy
commissioning recordings (without detection) and learns each belt's baseline from the windows,
rejects and description the replay produced; :func:`fit_baselines` does the same from frames
already at hand. :func:`write_baselines` / :func:`read_baselines` store them as one JSON file.
"""
from __future__ import annotations

import json
import sys
import tempfile
from contextlib import nullcontext
from pathlib import Path

import pandas as pd

from monitor.detection import (
    DetectionParameters,
    Detector,
    DetectorState,
    PaperBaseline,
    alerts_to_jsonl,
    baselines_from_json,
    baselines_to_json,
    fit_baseline,
)
from monitor.errors import InputDataError
from monitor.iotools.files import atomic_output, atomic_write_text
from monitor.physics.description import BeltDescription
from monitor.reports import write_maintenance_report

__all__ = ["OUTPUT_NAMES", "DetectionStage", "read_baselines", "write_baselines", "read_state", "fit_baselines",
           "fit_baselines_from_recordings", "DEMO"]

#: The bundled demonstration (``make demo``, :mod:`pipelines.demo`): a degumming recording and its belt's
#: commissioning baseline.
DEMO = {
    "recording": Path(__file__).resolve().parent.parent / "fixtures" / "recordings" / "degumming.mcap",
    "baseline": Path(__file__).resolve().parent.parent / "fixtures" / "baselines" / "b1.json",
}

#: Files the stage writes in the output directory.
OUTPUT_NAMES = {"alerts": "alerts.jsonl", "report": "report.html", "state": "detection_state.json", "bins": "bins.parquet"}


def read_baselines(path: str | Path) -> dict:
    """``{belt_id: LearnedBaseline}`` from a baseline JSON file.

    Raises
    ------
    InputDataError
        When the file is missing or not a baseline.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputDataError(f"baseline file not found: {path}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputDataError(f"cannot read baseline {path}: {exc}") from None
    try:
        return baselines_from_json(text)
    except InputDataError as exc:
        raise InputDataError(f"{path}: {exc}") from None


def write_baselines(path: str | Path, baselines) -> Path:
    """Write learned baselines as one JSON file (atomically)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return atomic_write_text(path, baselines_to_json(baselines) + "\n")


def fit_baselines(windows: pd.DataFrame, rejects: pd.DataFrame | None = None, descriptions=None, belt_ids=None,
                  bin_s: float | None = None, created_utc: str | None = None) -> dict:
    """Learn the baseline of every belt in healthy commissioning windows.

    Parameters
    ----------
    windows : DataFrame
        Accepted windows (``windows.parquet``) of one or several belts.
    rejects : DataFrame, optional
        Their rejects (for each belt's reference reject fraction).
    descriptions : mapping, optional
        ``{belt_id: BeltDescription}``; a belt without one is taken for the ST1600 specimen.
    belt_ids : sequence of str, optional
        Only these belts (default every belt in ``windows``).
    bin_s : float, optional
        Width of the time bins, s; default the detector's (:class:`monitor.detection.drift.DriftParameters`).
    created_utc : str, optional
        Creation time to record (default now).

    Returns
    -------
    dict
        ``{belt_id: LearnedBaseline}``, in the order of ``belt_ids`` (default sorted).

    Raises
    ------
    InputDataError
        No windows, a requested belt missing, or a belt's data not enough for a baseline.
    """
    if windows is None or windows.empty or "belt_id" not in windows:
        raise InputDataError("no accepted windows in the input: nothing to learn a baseline from")
    bin_s = DetectionParameters().drift.bin_s if bin_s is None else bin_s
    found = sorted(pd.unique(windows["belt_id"].astype(str)))
    wanted = list(belt_ids) if belt_ids else found
    missing = sorted(set(wanted) - set(found))
    if missing:
        raise InputDataError(f"belt(s) {', '.join(missing)} not in the input; found {', '.join(found)}")
    descriptions = descriptions or {}
    baselines = {}
    for belt_id in wanted:
        w = windows[windows["belt_id"].astype(str) == belt_id]
        r = rejects[rejects["belt_id"].astype(str) == belt_id] if rejects is not None and len(rejects) else None
        belt = descriptions.get(belt_id) or BeltDescription(belt_id=belt_id)
        baselines[belt_id] = fit_baseline(w, belt=belt, rejects=r, bin_s=bin_s, created_utc=created_utc)
    return baselines


def fit_baselines_from_recordings(paths, belt_file=None, created_utc: str | None = None, *, belt_ids=None,
                                  bin_s: float | None = None, out_dir=None) -> dict:
    """Replay healthy commissioning recordings and learn each belt's baseline (:func:`fit_baselines`).

    The replay runs without detection; each belt's description is the one it used (the
    recording's ``belt`` metadata with ``belt_file`` over it, as in ``summary.json``).

    Parameters
    ----------
    paths : sequence of path
        MCAP recordings of healthy operation covering the belts' operating range.
    belt_file : path, optional
        Belt descriptions overriding the recordings' (``[belt]``, ``[belts.<id>]``).
    created_utc : str, optional
        Creation time to record (default now).
    belt_ids : sequence of str, optional
        Only these belts.
    bin_s : float, optional
        Width of the time bins, s; default the detector's.
    out_dir : path, optional
        Where the replay writes ``windows.parquet``, ``rejects.parquet`` and ``summary.json``
        (kept); default a temporary directory, removed afterwards.

    Returns
    -------
    dict
        ``{belt_id: LearnedBaseline}``.
    """
    from pipelines.replay import replay

    where = nullcontext(out_dir) if out_dir is not None else tempfile.TemporaryDirectory(prefix="belt-monitor-baseline-")
    with where as directory:
        result = replay(paths, directory, belt_file=belt_file, results_mcap=False, progress=False)
        windows = pd.read_parquet(result.outputs["windows"])
        rejects = pd.read_parquet(result.outputs["rejects"])
    descriptions = {belt_id: BeltDescription.from_mapping(entry["description"])
                    for belt_id, entry in result.summary["belts"].items() if "description" in entry}
    return fit_baselines(windows, rejects, descriptions, belt_ids, bin_s, created_utc)


def read_state(path: str | Path) -> DetectorState:
    """A detector state written by :meth:`DetectionStage.finish`.

    Raises
    ------
    InputDataError
        When the file is missing, unreadable, not JSON or not a detector state (one line).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputDataError(f"detector state not found: {path}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputDataError(f"cannot read detector state {path}: {exc}") from None
    try:
        return DetectorState.from_dict(json.loads(text))
    except json.JSONDecodeError as exc:
        raise InputDataError(f"{path}: detector state is not valid JSON ({exc.msg})") from None
    except InputDataError as exc:
        raise InputDataError(f"{path}: {exc}") from None


class DetectionStage:
    """The replay's detection stage (``window_sink``): ``update`` per batch, ``finish`` at the end.

    Parameters
    ----------
    baselines : mapping, optional
        ``{belt_id: LearnedBaseline}``. Belts without one get the paper's laws, with the cords
        and geometry the replay tells :meth:`describe` (the ST1600 specimen's otherwise).
    parameters : DetectionParameters, optional
    state : DetectorState, optional
        To resume an earlier run.
    stream : file, optional
        Where cautions are printed once per belt (default stderr; None to stay silent).
    """

    def __init__(self, baselines=None, parameters: DetectionParameters | None = None, state: DetectorState | None = None,
                 stream="stderr"):
        self.detector = Detector(baselines, parameters, state)
        self.stream = sys.stderr if stream == "stderr" else stream  # looked up now, not at import
        self._cautioned: set = set()

    def describe(self, belt_id: str, description) -> None:
        """Tell the stage a belt's description (the replay knows it when it first meets the belt).

        A belt without a learned baseline then gets the paper's laws with its own cords and
        geometry instead of the ST1600 specimen's. Call before the belt's first batch.
        """
        if belt_id not in self.detector.baselines:
            self.detector.baselines[belt_id] = PaperBaseline.from_paper(belt=description)

    @classmethod
    def from_files(cls, baseline_path=None, state_path=None, **kwargs) -> "DetectionStage":
        """A stage from a baseline file (None: the paper's laws) and optionally a saved state."""
        baselines = read_baselines(baseline_path) if baseline_path is not None else {}
        state = read_state(state_path) if state_path is not None else None
        return cls(baselines, state=state, **kwargs)

    def update(self, windows: pd.DataFrame, rejects: pd.DataFrame) -> pd.DataFrame:
        """Detection columns for one batch (the replay's hook)."""
        if self.stream is not None:
            ids = set()
            for frame in (windows, rejects):
                if frame is not None and len(frame):
                    ids |= set(frame["belt_id"].astype(str))
            for belt_id in sorted(ids - self._cautioned):
                if self.detector.baseline_for(belt_id).kind == "paper":
                    print(f"belt-monitor: caution: belt {belt_id}: {self.detector.baseline_for(belt_id).describe()['caution']}",
                          file=self.stream)
                self._cautioned.add(belt_id)
        return self.detector.update(windows, rejects)

    def take_rejects(self) -> pd.DataFrame:
        """Windows the last batches lost to detection, as rows for ``rejects.parquet``.

        :meth:`update` returns only the windows detection can use; those it drops (reason
        ``non_positive_stiffness``) are handed out here once, with the columns and types of the
        replay's rejects (:meth:`monitor.detection.detector.Detector.take_rejects`). The replay calls it
        after each :meth:`update` and writes what it returns with the batch's rejects.
        """
        return self.detector.take_rejects()

    def finish(self, out_dir) -> dict:
        """Write the detection outputs into ``out_dir``; return the summary entry."""
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        result = self.detector.finish()
        paths = {name: out_dir / file for name, file in OUTPUT_NAMES.items()}
        atomic_write_text(paths["alerts"], alerts_to_jsonl(result.alerts))
        atomic_write_text(paths["state"], json.dumps(result.state.to_dict(), indent=1) + "\n")
        with atomic_output(paths["bins"]) as tmp:
            result.bins.to_parquet(tmp, index=False)
        belts = sorted(set(result.bins["belt_id"]) if len(result.bins) else set())
        described = {b: self.detector.baseline_for(b).describe() for b in belts}
        write_maintenance_report(paths["report"], result.bins, result.alerts, described, result.notes)
        alerts = {b: sum(a.belt_id == b for a in result.alerts) for b in belts}
        levels = {}
        for b in belts:
            last = result.bins[result.bins["belt_id"] == b].iloc[-1]
            levels[b] = {"level": str(last["alert_level"]), "cause": None if pd.isna(last["cause"]) else str(last["cause"])}
        return {
            "alerts": alerts,
            "now": levels,
            "baselines": {b: described[b]["kind"] for b in belts},
            "notes": list(result.notes),
            "detector_rejects": int(len(result.rejects)),
            "files": {name: str(p.name) for name, p in paths.items()},
        }
