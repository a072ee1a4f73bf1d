"""Reading a job's results store: each belt's latest state, the fleet's status and a belt's report.

Every reader reads only what it shows: :func:`latest_states` the belts' state files
(``_belts/<id>.json``, no windows at all), :func:`fleet_status` adds each belt's windows and
rejects of the last 24 h before its last data (only the month partitions, and inside them the
row groups, that can hold them), :func:`belt_report` one belt's evidence bins and alerts from
``--since`` on. None of them grows with the years a store holds.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from monitor.errors import InputDataError
from monitor.store import ResultsStore

__all__ = ["BeltLatest", "latest_states", "fleet_status", "format_status", "belt_report"]

#: Data quality is summarised over this span before each belt's last data.
QUALITY_SPAN = pd.Timedelta("24h")


@dataclass(frozen=True)
class BeltLatest:
    """A belt as the last run that had its data left it (from ``_belts/<id>.json``).

    Attributes
    ----------
    belt_id : str
    last_data : str or None
        End of its latest window (ISO-8601 UTC).
    level : str
        Alert level of its latest bin (``ok``, ``watch``, ``warning``, ``alarm``).
    cause : str or None
    risk : float or None
        Risk of its latest window with detection.
    baseline : str or None
        ``learned`` or ``paper``.
    description : dict
        The belt description used (docs/contract.md keys).
    open_alerts : tuple of dict
        Records of the alert episodes still open.
    counts : dict
        ``windows`` (with detection), ``rejects`` and ``late`` (windows stored without detection), in total.
    notes : tuple of str
        Detection's notes of that run (e.g. the paper-baseline caution).
    last_reject : str or None
    """

    belt_id: str
    last_data: str | None = None
    level: str = "ok"
    cause: str | None = None
    risk: float | None = None
    baseline: str | None = None
    description: dict = field(default_factory=dict)
    open_alerts: tuple = ()
    counts: dict = field(default_factory=dict)
    notes: tuple = ()
    last_reject: str | None = None

    @classmethod
    def from_entry(cls, belt_id: str, entry: dict) -> "BeltLatest":
        return cls(belt_id, entry.get("last_data"), entry.get("level", "ok"), entry.get("cause"), entry.get("risk"),
                   entry.get("baseline"), dict(entry.get("description") or {}), tuple(entry.get("open_alerts") or ()),
                   dict(entry.get("counts") or {}), tuple(entry.get("notes") or ()), entry.get("last_reject"))


def _open_store(root) -> ResultsStore:
    return ResultsStore(root).require()


def latest_states(root) -> list[BeltLatest]:
    """The latest state of every belt, by belt id, without reading any window."""
    return [BeltLatest.from_entry(b, e) for b, e in sorted(_open_store(root).belts().items())]


def fleet_status(root) -> list[dict]:
    """One row per belt: last data, last risk, alert level and cause, data quality, open alerts (of one commit)."""
    return _open_store(root).consistent(_status)


def _status(store) -> list[dict]:
    rows = []
    for belt in (BeltLatest.from_entry(b, e) for b, e in sorted(store.belts().items())):
        row = {"belt_id": belt.belt_id, "last_data": belt.last_data, "level": belt.level, "cause": belt.cause,
               "baseline": belt.baseline, "risk": belt.risk, "windows_24h": 0, "rejects_24h": 0,
               "reject_fraction_24h": None, "main_reject_reason": None,
               "open_alerts": [f"{a['level']} ({a['cause']})" for a in belt.open_alerts]}
        ends = [pd.Timestamp(t) for t in (belt.last_data, belt.last_reject) if t]
        if ends:
            start = max(ends) - QUALITY_SPAN + pd.Timedelta(1, "ns")  # t_end > end - 24 h
            w = store.read("windows", belt.belt_id, since=start, columns=["t_end"], time_column="t_end")
            r = store.read("rejects", belt.belt_id, since=start, columns=["t_end", "reason"], time_column="t_end")
            row["windows_24h"], row["rejects_24h"] = len(w), len(r)
            if len(r):
                row["main_reject_reason"] = str(r["reason"].value_counts().index[0])
            total = len(w) + len(r)
            row["reject_fraction_24h"] = round(len(r) / total, 3) if total else None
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

    The report is drawn from the evidence bins and alerts the job's runs committed (the very
    bins and alerts its detection produced, and notified), from ``since`` on: only the
    belt's partitions of those months are read. Late data (stored without detection) is
    counted in a note.
    """
    from monitor.detection import Alert, baseline_for
    from monitor.iotools.detection_files import read_baselines
    from monitor.physics.description import BeltDescription
    from monitor.reports.maintenance import write_maintenance_report

    store = _open_store(root)
    start = None
    if since is not None:
        try:
            start = pd.Timestamp(since)
        except ValueError:
            raise InputDataError(f"--since: not a date: {since!r}") from None
        start = start.tz_localize("UTC") if start.tzinfo is None else start.tz_convert("UTC")

    def read(view):
        try:
            entry = view.belt(belt_id)
        except InputDataError:  # not a name a belt can have
            entry = None
        if entry is None:
            return None, sorted(view.belts()), None
        return entry, view.bins(belt_id, since=start), view.alerts(belt_id, since=start)

    entry, bins, records = store.consistent(read)
    if entry is None:
        raise InputDataError(f"{root}: no belt {belt_id!r} in the store (belts: {', '.join(bins) or 'none'})")
    alerts = [Alert.from_record(a) for a in records]
    baseline_file = store.root / "baselines" / f"{belt_id}.json"
    own = read_baselines(baseline_file) if baseline_file.exists() else {}
    baseline = baseline_for(belt_id, own, BeltDescription.from_mapping(entry.get("description", {})))
    notes = list(entry.get("notes") or [])
    late = int((entry.get("counts") or {}).get("late", 0))
    if late:
        notes.append(f"{late} window(s) arrived after detection had passed their time: stored, not in this evidence")
    if len(bins) and "complete" in bins:
        bins = bins.assign(complete=bins["complete"].astype(bool))
    return write_maintenance_report(Path(out), bins, alerts, {belt_id: baseline.describe()}, tuple(notes),
                                    title=f"Belt {belt_id}: condition report")
