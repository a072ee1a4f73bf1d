"""Reading a job's results store: the fleet's status and a belt's maintenance report."""
from __future__ import annotations

from pathlib import Path

import pandas as pd

from monitor.errors import InputDataError
from monitor.store import ResultsStore

__all__ = ["fleet_status", "format_status", "belt_report"]

#: Data quality is summarised over this span before each belt's last data.
QUALITY_SPAN = pd.Timedelta("24h")


def _open_store(root) -> ResultsStore:
    store = ResultsStore(root)
    if not store.manifest_path.exists():
        raise InputDataError(f"{root}: not a results store (no _manifest.json); run 'belt-monitor job run' first")
    return store


def fleet_status(root) -> list[dict]:
    """One row per belt: last data, last risk, alert level and cause, data quality, open alerts."""
    store = _open_store(root)
    manifest = store.manifest()
    open_alerts: dict = {}
    for record in manifest.get("alerts", []):
        if record.get("open"):
            open_alerts.setdefault(record["belt_id"], []).append(f"{record['level']} ({record['cause']})")
    rows = []
    for belt_id, entry in sorted(manifest.get("belts", {}).items()):
        w = store.read("windows", belt_id=belt_id, columns=["t_end", "risk", "late_data"], last_days=2)
        r = store.read("rejects", belt_id=belt_id, columns=["t_end", "reason"], last_days=2)
        row = {"belt_id": belt_id, "last_data": entry.get("last_data"), "level": entry.get("level", "ok"),
               "cause": entry.get("cause"), "baseline": entry.get("baseline"), "risk": None,
               "windows_24h": 0, "rejects_24h": 0, "reject_fraction_24h": None, "main_reject_reason": None,
               "open_alerts": open_alerts.get(belt_id, [])}
        if len(w):
            live = w[~w["late_data"].astype(bool)] if "late_data" in w else w
            if len(live) and "risk" in live:
                row["risk"] = round(float(live["risk"].iloc[-1]), 3)
            end = w["t_end"].max()
            row["windows_24h"] = int((w["t_end"] > end - QUALITY_SPAN).sum())
            if len(r):
                recent = r[r["t_end"] > end - QUALITY_SPAN]
                row["rejects_24h"] = len(recent)
                if len(recent):
                    row["main_reject_reason"] = str(recent["reason"].value_counts().index[0])
            total = row["windows_24h"] + row["rejects_24h"]
            row["reject_fraction_24h"] = round(row["rejects_24h"] / total, 3) if total else None
        rows.append(row)
    return rows


def format_status(rows: list[dict]) -> str:
    """A fixed-width table of :func:`fleet_status`."""
    if not rows:
        return "no belts in the store yet"
    heads = ["belt", "last data", "level", "cause", "risk", "windows 24h", "rejected 24h", "open alerts"]
    cells = []
    for r in rows:
        rejected = "-" if r["reject_fraction_24h"] is None else f"{100 * r['reject_fraction_24h']:.0f} %"
        if r["main_reject_reason"]:
            rejected += f" ({r['main_reject_reason']})"
        cells.append([
            r["belt_id"], (r["last_data"] or "-")[:19].replace("T", " "), r["level"], r["cause"] or "-",
            "-" if r["risk"] is None else f"{r['risk']:.2f}", str(r["windows_24h"]), rejected,
            ", ".join(r["open_alerts"]) or "-",
        ])
    widths = [max(len(h), *(len(c[i]) for c in cells)) for i, h in enumerate(heads)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(heads, widths))]
    lines += ["  ".join(c.ljust(w) for c, w in zip(row, widths)) for row in cells]
    return "\n".join(lines)


def belt_report(root, belt_id: str, since: str | None = None, out: str | Path = "report.html") -> Path:
    """Regenerate a belt's maintenance report from the store.

    Detection is run again over every window and reject the store holds for the belt, from
    the start, with the baseline the job used (kept in the store): the same bins and alerts as
    the runs that wrote it (late data, which those runs stored without detection, is included
    in its place). ``since`` limits what the report shows.
    """
    from monitor.detection import Detector, baseline_for
    from monitor.identification.frames import empty_windows_frame
    from monitor.iotools.detection_files import read_baselines
    from monitor.physics.description import BeltDescription
    from monitor.reports.maintenance import write_maintenance_report

    store = _open_store(root)
    manifest = store.manifest()
    if belt_id not in manifest.get("belts", {}):
        known = ", ".join(sorted(manifest.get("belts", {}))) or "none"
        raise InputDataError(f"{root}: no belt {belt_id!r} in the store (belts: {known})")
    windows = store.read("windows", belt_id=belt_id)
    rejects = store.read("rejects", belt_id=belt_id)
    keep = [c for c in empty_windows_frame().columns if c in windows.columns]
    windows = windows[keep] if len(windows) else windows
    if len(rejects):
        rejects = rejects[rejects["reason"] != "non_positive_stiffness"]  # the detector adds these again
    baseline_file = store.root / "baselines" / f"{belt_id}.json"
    own = read_baselines(baseline_file) if baseline_file.exists() else {}
    description = BeltDescription.from_mapping(manifest["belts"][belt_id].get("description", {}))
    baseline = baseline_for(belt_id, own, description)
    result = Detector({belt_id: baseline}).process(windows, rejects)
    bins, alerts = result.bins, list(result.alerts)
    if since is not None:
        try:
            start = pd.Timestamp(since)
        except ValueError:
            raise InputDataError(f"--since: not a date: {since!r}") from None
        start = start.tz_localize("UTC") if start.tzinfo is None else start.tz_convert("UTC")
        bins = bins[bins["bin_start"] >= start] if len(bins) else bins
        alerts = [a for a in alerts if pd.Timestamp(a.t_last) >= start]
    return write_maintenance_report(Path(out), bins, alerts, {belt_id: baseline.describe()}, result.notes,
                                    title=f"Belt {belt_id}: condition report")

