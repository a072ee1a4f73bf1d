"""The files a replay writes besides the windows: detection's alerts, state, bins and report.

Each is written atomically (:mod:`monitor.iotools.files`): a reader sees the previous file or
the complete new one.

* ``alerts.jsonl`` - one record per alert episode (:mod:`monitor.detection.alerts`);
* ``report.html`` - the maintenance report (:mod:`monitor.reports.maintenance`);
* ``detection_state.json`` - the detector's state, to resume a later run from (``--state``);
* ``bins.parquet`` - the hourly evidence the report is drawn from.
"""
from __future__ import annotations

from pathlib import Path

import pandas as pd

from monitor.detection import alerts_to_jsonl
from monitor.iotools.detection_files import write_state
from monitor.iotools.files import atomic_output, atomic_write_text
from monitor.reports.maintenance import write_maintenance_report

__all__ = ["REPLAY_OUTPUTS", "DETECTION_OUTPUTS", "write_detection_outputs"]

#: Files the replay writes in its output directory.
REPLAY_OUTPUTS = {
    "windows": "windows.parquet",
    "rejects": "rejects.parquet",
    "summary": "summary.json",
    "results": "results.mcap",
}
#: Files detection adds.
DETECTION_OUTPUTS = {"alerts": "alerts.jsonl", "report": "report.html", "state": "detection_state.json",
                     "bins": "bins.parquet"}


def write_detection_outputs(out_dir: str | Path, result, described: dict) -> dict:
    """Write detection's files into ``out_dir``; return the ``"stage"`` entry of ``summary.json``.

    Parameters
    ----------
    out_dir : path
    result : monitor.detection.DetectionResult
        What :meth:`monitor.detection.Detector.finish` returned.
    described : dict
        ``{belt_id: baseline.describe()}`` of the belts detected.

    Returns
    -------
    dict
        Alerts per belt, each belt's level and cause now, the baselines used, notes, the
        detector's rejects and the files written.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {name: out_dir / file for name, file in DETECTION_OUTPUTS.items()}
    atomic_write_text(paths["alerts"], alerts_to_jsonl(result.alerts))
    write_state(paths["state"], result.state)
    with atomic_output(paths["bins"]) as tmp:
        result.bins.to_parquet(tmp, index=False)
    belts = sorted(set(result.bins["belt_id"]) if len(result.bins) else set())
    described = {b: described[b] for b in belts}
    write_maintenance_report(paths["report"], result.bins, result.alerts, described, result.notes)
    levels = {}
    for b in belts:
        last = result.bins[result.bins["belt_id"] == b].iloc[-1]
        levels[b] = {"level": str(last["alert_level"]), "cause": None if pd.isna(last["cause"]) else str(last["cause"])}
    return {
        "alerts": {b: sum(a.belt_id == b for a in result.alerts) for b in belts},
        "now": levels,
        "baselines": {b: described[b]["kind"] for b in belts},
        "notes": list(result.notes),
        "detector_rejects": int(len(result.rejects)),
        "files": {name: str(p.name) for name, p in paths.items()},
    }
