"""Reading a job's results store: each belt's latest state, the fleet's status, a belt's report and the fleet page.

Every reader reads only what it shows: :func:`latest_states` the belts' state files
(``_belts/<id>.json``, no windows at all); :func:`fleet_status` adds each belt's baseline and
its windows and rejects of the 24 h before now (only the month partitions, and inside them the
row groups, that can hold them: none for a belt whose last data is older); :func:`belt_report`
one belt's evidence bins, alerts, reject reasons and the rubber's daily ratios from ``--since`` on; :func:`fleet_report`
the same for every belt, from ``--since`` or over the last :data:`FLEET_SPAN` of each belt's
data. None of them grows with the years a store holds.

"Now" is the clock's unless a caller passes ``now=``; a belt is *stale* when its last window,
accepted or rejected, ended longer than ``stale_after`` before it.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from datetime import timedelta
from pathlib import Path

import numpy as np
import pandas as pd

from monitor.errors import InputDataError
from monitor.reports.fleet import INDEX, FleetRow, age_text, belt_file_name, stale_for, write_fleet_page
from monitor.store import ResultsStore

__all__ = ["BeltLatest", "latest_states", "fleet_status", "format_status", "belt_report", "fleet_report", "utc_now",
           "QUALITY_SPAN", "STALE_AFTER", "FLEET_SPAN"]

#: Data quality is summarised over this span before now.
QUALITY_SPAN = pd.Timedelta("24h")
#: A belt without data for longer than this is stale (``--stale-after``).
STALE_AFTER = timedelta(hours=24)
#: Without ``--since``, the fleet page and its belt pages show this span up to each belt's last data.
FLEET_SPAN = pd.Timedelta("30D")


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

    @property
    def last_window(self) -> str | None:
        """End of its latest window, accepted or rejected (ISO-8601 UTC; None: no data yet)."""
        ends = [t for t in (self.last_data, self.last_reject) if t]
        return max(ends, key=pd.Timestamp) if ends else None


def _open_store(root) -> ResultsStore:
    return ResultsStore(root).require().check()


def latest_states(root) -> list[BeltLatest]:
    """The latest state of every belt, by belt id, without reading any window."""
    return [BeltLatest.from_entry(b, e) for b, e in sorted(_open_store(root).belts().items())]


def _utc(value) -> pd.Timestamp:
    stamp = pd.Timestamp(value)
    return stamp.tz_localize("UTC") if stamp.tzinfo is None else stamp.tz_convert("UTC")


def utc_now() -> pd.Timestamp:
    """The clock's time (UTC): the default "now" of every reader here."""
    return pd.Timestamp.now(tz="UTC")


def _now(now) -> pd.Timestamp:
    return utc_now() if now is None else _utc(now)


def _since(since) -> pd.Timestamp | None:
    if since is None:
        return None
    try:
        return _utc(since)
    except ValueError:
        raise InputDataError(f"--since: not a date: {since!r}") from None


def _own_baseline(view, belt_id: str, entry: dict) -> dict:
    """``{belt_id: LearnedBaseline}`` of the belt's own baseline (``baselines/<id>.json``), or ``{}``."""
    from monitor.iotools.detection_files import read_baselines

    path = view.snap.path(f"baselines/{belt_id}.json") if entry.get("baseline") == "learned" else None
    return read_baselines(path) if path is not None else {}


def _baseline(view, belt_id: str, entry: dict):
    """The baseline the belt is monitored with: its own when learned, else the paper's."""
    from monitor.detection import baseline_for
    from monitor.physics.description import BeltDescription

    own = _own_baseline(view, belt_id, entry)
    return baseline_for(belt_id, own, BeltDescription.from_mapping(entry.get("description") or {}))


def _source(view, belt_id: str, entry: dict) -> str:
    """``own``, ``self-commissioned`` or ``paper``: what the belt is compared with, as its verdict says it
    (without building the paper's baseline, which refits its laws)."""
    own = _own_baseline(view, belt_id, entry).get(belt_id)
    if own is None:
        return "paper"
    return "self-commissioned" if own.origin == "self-commissioning" else "own"


# -- status ------------------------------------------------------------------------------------
def fleet_status(root, now=None, stale_after: timedelta = STALE_AFTER) -> list[dict]:
    """One row per belt (of one commit): last data and whether it is stale, level, cause, risk, baseline, data
    quality of the 24 h before ``now``, open alerts.

    Parameters
    ----------
    root : path
    now : timestamp, optional
        What the 24 h and staleness count back from (default: the clock).
    stale_after : timedelta

    Returns
    -------
    list of dict
        ``belt_id``, ``last_data`` (latest accepted window), ``last_window`` (accepted or
        rejected), ``without_data_s`` (None: never had data), ``stale``, ``level``, ``cause``,
        ``baseline`` (``learned``/``paper``), ``baseline_source`` (``own``,
        ``self-commissioned``, ``paper``), ``risk``, ``windows_24h``, ``rejects_24h``,
        ``reject_fraction_24h``, ``main_reject_reason``, ``open_alerts``.
    """
    now = _now(now)
    return _open_store(root).consistent(lambda view: _status(view, now, stale_after))


def _status(view, now: pd.Timestamp, stale_after: timedelta) -> list[dict]:
    rows = []
    start = now - QUALITY_SPAN + pd.Timedelta(1, "ns")  # t_end > now - 24 h
    for belt_id, entry in sorted(view.belts().items()):
        belt = BeltLatest.from_entry(belt_id, entry)
        last = belt.last_window
        row = {"belt_id": belt_id, "last_data": belt.last_data, "last_window": last,
               "without_data_s": None if last is None else round((now - _utc(last)).total_seconds(), 1),
               "stale": stale_for(last, now, stale_after) is not None, "level": belt.level, "cause": belt.cause,
               "baseline": belt.baseline, "baseline_source": _source(view, belt_id, entry),
               "risk": belt.risk, "windows_24h": 0, "rejects_24h": 0, "reject_fraction_24h": None,
               "main_reject_reason": None,
               "open_alerts": [f"{a['level']} ({a['cause']})" for a in belt.open_alerts]}
        if last is not None and _utc(last) >= start:  # else nothing of the belt's can be in the span
            w = view.read("windows", belt_id, since=start, columns=["t_end"], time_column="t_end")
            r = view.read("rejects", belt_id, since=start, columns=["t_end", "reason"], time_column="t_end")
            w = w[w["t_end"] <= now] if len(w) else w
            r = r[r["t_end"] <= now] if len(r) else r
            row["windows_24h"], row["rejects_24h"] = len(w), len(r)
            if len(r):
                row["main_reject_reason"] = str(r["reason"].value_counts().index[0])
            total = len(w) + len(r)
            row["reject_fraction_24h"] = round(len(r) / total, 3) if total else None
        rows.append(row)
    return rows


def format_status(rows: list[dict], now=None, stale_after: timedelta | None = None) -> str:
    """A fixed-width table of :func:`fleet_status`; with ``now``, a last line saying what the counts count."""
    if not rows:
        return "no belts in the store yet"
    heads = ["belt", "last data", "stale", "level", "cause", "risk", "baseline", "windows 24h", "rejected 24h",
             "open alerts"]
    cells = []
    for r in rows:
        rejected = "-" if r["reject_fraction_24h"] is None else f"{100 * r['reject_fraction_24h']:.0f} %"
        if r["main_reject_reason"]:
            rejected += f" ({r['main_reject_reason']})"
        if r["without_data_s"] is None:
            stale = "no data yet"
        else:
            stale = f"yes, {age_text(timedelta(seconds=r['without_data_s']))}" if r["stale"] else "no"
        cells.append([
            r["belt_id"], (r["last_window"] or "-")[:19].replace("T", " "), stale, r["level"], r["cause"] or "-",
            "-" if r["risk"] is None else f"{r['risk']:.2f}", r["baseline_source"], str(r["windows_24h"]), rejected,
            ", ".join(r["open_alerts"]) or "-",
        ])
    widths = [max(len(h), *(len(c[i]) for c in cells)) for i, h in enumerate(heads)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(heads, widths)).rstrip()]
    lines += ["  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip() for row in cells]
    if now is not None:
        lines.append(f"24 h: before {_utc(now):%Y-%m-%d %H:%M} UTC"
                     + (f"; stale: no data for more than {age_text(stale_after)}" if stale_after is not None else ""))
    return "\n".join(lines)


# -- reports -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class _BeltData:
    """What a belt's pages are drawn from (read in one commit)."""

    belt_id: str
    entry: dict
    bins: pd.DataFrame
    alerts: list
    reasons: dict
    baseline: object
    drift: pd.DataFrame


def _read_belt(view, belt_id: str, entry: dict, start) -> _BeltData:
    from monitor.detection import Alert

    bins = view.bins(belt_id, since=start)
    if len(bins):
        bins = bins.sort_values("bin_start", kind="stable").reset_index(drop=True)
        if "complete" in bins:
            bins = bins.assign(complete=bins["complete"].astype(bool))
    rejects = view.read("rejects", belt_id, since=start, columns=["reason"])
    reasons = {str(k): int(n) for k, n in rejects["reason"].value_counts().items()} if len(rejects) else {}
    alerts = [Alert.from_record(a) for a in view.alerts(belt_id, since=start)]
    return _BeltData(belt_id, entry, bins, alerts, reasons, _baseline(view, belt_id, entry),
                     view.drift(belt_id, since=start))


def _provenance(root, now: pd.Timestamp, options: dict) -> dict:
    from monitor import __version__
    from monitor.times import iso_utc

    return {"generated": iso_utc(now), "version": __version__,
            "options": {"store": str(Path(root).resolve()), **{k: v for k, v in options.items() if v is not None}}}


#: The link atop each belt page of the fleet page, back to it.
FLEET_LINK = ("index.html", "All belts (fleet page)")


def _write_belt_page(data: _BeltData, out: Path, t_range, provenance: dict,
                     back_link: tuple[str, str] | None = None) -> dict:
    """Write the belt's maintenance report (its verdict first); return the verdict (``Verdict.to_dict``)."""
    from monitor.detection import DetectionParameters, belt_verdict
    from monitor.reports.maintenance import write_maintenance_report

    described = data.baseline.describe()
    counts = {"windows": int(data.bins["n_windows"].sum()) if len(data.bins) else 0,
              "rejects": sum(data.reasons.values()), "reject_reasons": data.reasons}
    verdict = belt_verdict(data.belt_id, data.bins, data.alerts, described, counts,
                           bin_s=DetectionParameters().drift.bin_s).to_dict()
    verdict["data"]["lost"] = None  # what reading the recordings lost is in the ledger, by file, not by belt
    notes = list(data.entry.get("notes") or [])
    late = int((data.entry.get("counts") or {}).get("late", 0))
    if late:
        notes.append(f"{late} window(s) arrived after detection had passed their time: stored, not in this evidence")
    write_maintenance_report(out, data.bins, data.alerts, {data.belt_id: described}, tuple(notes),
                             title=f"Belt {data.belt_id}: condition report", verdicts={data.belt_id: verdict},
                             provenance=provenance, t_range=t_range, drift=data.drift if len(data.drift) else None,
                             back_link=back_link)
    return verdict


def belt_report(root, belt_id: str, since: str | None = None, out: str | Path = "report.html", now=None) -> Path:
    """Regenerate a belt's maintenance report from the store.

    The report is drawn from the evidence bins and alerts the job's runs committed (the very
    bins and alerts its detection produced, and notified), from ``since`` on (the figures'
    time axis starts there): only the belt's partitions of those months are read. Its verdict
    comes first (:func:`monitor.detection.belt_verdict`), its provenance (store, version,
    generated ``now``) last; the rubber's daily ratios to the laws are plotted when the store
    holds them. Late data (stored without detection) is counted in a note.

    Raises
    ------
    InputDataError
        No such belt in the store, or ``since`` is not a date.
    """
    start, now = _since(since), _now(now)

    def read(view):
        try:
            entry = view.belt(belt_id)
        except InputDataError:  # not a name a belt can have
            entry = None
        if entry is None:
            return sorted(view.belts())
        return _read_belt(view, belt_id, entry, start)

    data = _open_store(root).consistent(read)
    if isinstance(data, list):
        raise InputDataError(f"{root}: no belt {belt_id!r} in the store (belts: {', '.join(data) or 'none'})")
    out = Path(out)
    _write_belt_page(data, out, (start, None) if start is not None else None,
                     _provenance(root, now, {"since": since}))
    return out


def fleet_report(root, out_dir: str | Path, since: str | None = None, stale_after: timedelta = STALE_AFTER,
                 now=None) -> Path:
    """Write the fleet page, ``out_dir/index.html``, and every belt's maintenance report beside it.

    Each belt's page is ``out_dir/<belt_file_name(id)>`` (:func:`monitor.reports.fleet.belt_file_name`),
    drawn as :func:`belt_report` draws it, from ``since`` on or, without it, over the last
    :data:`FLEET_SPAN` of the belt's data (so only those months are read). The fleet page
    shows each belt's level, cause, last data (stale after ``stale_after`` before ``now``),
    the trend of its stiffness change, its open alerts and its baseline, each linking to its page.

    Returns
    -------
    Path
        Of ``index.html``.
    """
    start, now = _since(since), _now(now)

    def read(view):
        out = []
        for belt_id, entry in sorted(view.belts().items()):
            last = BeltLatest.from_entry(belt_id, entry).last_window
            first = start if start is not None or last is None else _utc(last) - FLEET_SPAN
            out.append(_read_belt(view, belt_id, entry, first))
        return out

    belts = _open_store(root).consistent(read)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    shown = f"from {since}" if since is not None else f"the last {FLEET_SPAN.days} days of each belt's data"
    provenance = _provenance(root, now, {"shown": shown})
    rows = []
    for data in belts:
        name = belt_file_name(data.belt_id)
        verdict = _write_belt_page(data, out_dir / name, (start, None) if start is not None else None, provenance,
                                   FLEET_LINK)
        rows.append(_fleet_row(data, verdict, name))
    provenance["options"]["stale after"] = age_text(stale_after)
    return write_fleet_page(out_dir / INDEX, rows, now, stale_after, provenance, period=shown)


def _fleet_row(data: _BeltData, verdict: dict, page: str) -> FleetRow:
    from monitor.times import times_ns

    bins = data.bins
    t = np.zeros(0, dtype=np.int64)
    change = se = np.zeros(0)
    if len(bins):
        first, last = times_ns(bins["t_first"]), times_ns(bins["t_last"])
        t = first + (last - first) // 2
        change = 100 * pd.to_numeric(bins["stiffness_change"], errors="coerce").to_numpy(dtype=float, na_value=np.nan)
        se = 100 * pd.to_numeric(bins["stiffness_change_se"], errors="coerce").to_numpy(dtype=float, na_value=np.nan)
    known = np.flatnonzero(np.isfinite(change))
    latest = BeltLatest.from_entry(data.belt_id, data.entry)
    return FleetRow(data.belt_id, verdict["level"], verdict["cause"], verdict["headline"], latest.last_window,
                    len(latest.open_alerts), verdict["baseline"], t, change,
                    float(change[known[-1]]) if known.size else None,
                    float(se[known[-1]]) if known.size and np.isfinite(se[known[-1]]) else None, page)
