"""The files a replay writes besides the windows: detection's alerts, state, bins and report.

Each is written atomically (:mod:`monitor.iotools.files`): a reader sees the previous file or
the complete new one.

* ``drift.parquet`` - the rubber's ``E_m1, E_m2, eta_m`` against the M/f/T laws per day
  (:mod:`monitor.detection.rubber_drift`), from the commissioning ratios of a learned baseline;
* ``alerts.jsonl`` - one record per alert episode (:mod:`monitor.detection.alerts`);
* ``report.html`` - the maintenance report (:mod:`monitor.reports.maintenance`);
* ``detection_state.json`` - the detector's state, to resume a later run from (``--state``);
* ``bins.parquet`` - the hourly evidence the report is drawn from;
* ``baseline.json`` - the baselines learned from the recording's first days, when belts were
  self-commissioned (:mod:`monitor.detection.self_commissioning`); give it as ``--baseline`` to
  resume a replay with ``--state``.

Each belt's verdict (:func:`monitor.detection.verdict.belt_verdict`) goes into the report and,
through :func:`belt_verdicts`, into ``summary.json``.
"""
from __future__ import annotations

from pathlib import Path

import pandas as pd

from monitor.detection import alerts_to_jsonl, baselines_to_json
from monitor.detection.verdict import Verdict, VerdictPolicy, belt_verdict
from monitor.iotools.detection_files import write_state
from monitor.iotools.files import atomic_output, atomic_write_text
from monitor.reports.maintenance import write_maintenance_report

__all__ = ["REPLAY_OUTPUTS", "DETECTION_OUTPUTS", "SELF_COMMISSIONED_BASELINE", "belt_verdicts",
           "write_detection_outputs"]

#: Files the replay writes in its output directory.
REPLAY_OUTPUTS = {
    "windows": "windows.parquet",
    "rejects": "rejects.parquet",
    "drift": "drift.parquet",
    "summary": "summary.json",
    "results": "results.mcap",
}
#: Files detection adds.
DETECTION_OUTPUTS = {"alerts": "alerts.jsonl", "report": "report.html", "state": "detection_state.json",
                     "bins": "bins.parquet"}
#: The file of the baselines a replay learned from the recording's first days.
SELF_COMMISSIONED_BASELINE = "baseline.json"


def belt_verdicts(result, described: dict, counts: dict, *, bin_s: float, data_lost: bool = False, lost_lines=(),
                  policy: VerdictPolicy | None = None) -> dict[str, Verdict]:
    """Every detected belt's verdict.

    Parameters
    ----------
    result : monitor.detection.DetectionResult
    described : dict
        ``{belt_id: baseline.describe()}``.
    counts : dict
        ``{belt_id: {"windows", "rejects", "reject_reasons"}}`` of the run.
    bin_s : float
        Detection's bin width, s.
    data_lost, lost_lines
        What reading the recordings lost.
    policy : VerdictPolicy, optional
    """
    bins = result.bins
    out = {}
    for belt_id in sorted(described):
        rows = bins[bins["belt_id"] == belt_id].sort_values("bin_start") if len(bins) else bins
        alerts = [a for a in result.alerts if a.belt_id == belt_id]
        out[belt_id] = belt_verdict(belt_id, rows, alerts, described[belt_id], counts.get(belt_id, {}), bin_s=bin_s,
                                    data_lost=data_lost, lost_lines=lost_lines, policy=policy)
    return out


def write_detection_outputs(out_dir: str | Path, result, described: dict, verdicts: dict | None = None,
                            provenance: dict | None = None, learned: dict | None = None,
                            drift: pd.DataFrame | None = None) -> dict:
    """Write detection's files into ``out_dir``; return the ``"stage"`` entry of ``summary.json``.

    Parameters
    ----------
    out_dir : path
    result : monitor.detection.DetectionResult
        What :meth:`monitor.detection.Detector.finish` returned.
    described : dict
        ``{belt_id: baseline.describe()}`` of the belts detected.
    verdicts : dict, optional
        ``{belt_id: Verdict}`` (:func:`belt_verdicts`), shown first in the report.
    provenance : dict, optional
        What the report names as its origin (:func:`monitor.reports.maintenance.render_maintenance_report`).
    learned : dict, optional
        ``{belt_id: LearnedBaseline}`` learned by the run (self-commissioning), written to
        ``baseline.json``.
    drift : DataFrame, optional
        The rubber's daily ratios (``drift.parquet``), plotted in the report.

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
    if learned:
        paths["baseline"] = out_dir / SELF_COMMISSIONED_BASELINE
        atomic_write_text(paths["baseline"], baselines_to_json(learned.values()) + "\n")
    write_maintenance_report(paths["report"], result.bins, result.alerts, described, result.notes,
                             verdicts={b: v.to_dict() for b, v in (verdicts or {}).items()}, provenance=provenance,
                             drift=drift)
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
