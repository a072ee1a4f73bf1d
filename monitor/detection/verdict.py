"""A belt's verdict: what the detection of a run allows one to say about it, in plain words.

A maintenance planner reads one statement per belt: its level and cause now, whether there was
enough accepted data to make a statement at all, what the belt was judged against, what to do,
and what the data was like. :func:`belt_verdict` builds it from detection's bins and alerts, the
baseline's description and the run's counts; ``summary.json``, the report and the terminal show
the same :class:`Verdict`.

* **Evidence.** A statement needs ``min_evidence_hours`` of accepted data (bins holding accepted
  windows, times the bin width): with less, a change of the size detection raises a warning
  for cannot have been seen, so the verdict is ``insufficient`` and never "no action".
* **Baseline.** ``own`` (commissioning, ``belt-monitor baseline fit``), ``self-commissioned``
  (the run's first days, :mod:`monitor.detection.self_commissioning`: damage already present
  then is invisible) or ``paper`` (the paper's specimen, not this belt: no damage can be
  stated or excluded, and alerts go no higher than watch).
* **Projection.** For a degumming at warning or alarm, the rubber's stiffness loss (debonded
  fraction, :func:`monitor.detection.cause.debonded_fraction`) of the bins since the change
  began is fitted by weighted least squares against time (its scatter widening the errors when
  larger than they state); the date the line reaches ``projection_target_percent`` is given as
  its 95 % interval (Fieller's, from the line's level and rate and their covariance), none when
  the rate is not significantly positive.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np
import pandas as pd

from monitor.detection.cause import debonded_fraction
from monitor.identification.gates import GATE_REASONS
from monitor.identification.windower import SEGMENT_REASONS
from monitor.physics.inversion import REASONS as INVERSION_REASONS
from monitor.times import iso_utc, times_ns

__all__ = ["VerdictPolicy", "Projection", "Verdict", "belt_verdict", "REJECT_MEANINGS", "BASELINE_SOURCES", "ACTIONS"]

#: What each reject reason means: segmentation, quality gates, inversion, detection.
REJECT_MEANINGS: dict[str, str] = {
    **SEGMENT_REASONS, **GATE_REASONS, **INVERSION_REASONS,
    "non_positive_stiffness": "a whole-belt stiffness (a0/x0 or b1/M) or the damping a1/(wM) is not positive",
}
#: The values of ``Verdict.baseline``.
BASELINE_SOURCES = ("own", "self-commissioned", "paper")

_NS_PER_DAY = 86_400e9
_Z95 = 1.959964


@dataclass(frozen=True)
class VerdictPolicy:
    """When a verdict may be stated, and what it projects.

    Parameters
    ----------
    min_evidence_hours : float
        Accepted data needed for a statement. Twelve hours: half a daily temperature cycle, and
        several times the two bins a level needs to be raised; on less, a statement that
        nothing changed would rest on a few operating points.
    projection_target_percent : float
        Rubber stiffness loss (debonded fraction, %) whose date is projected.
    projection_min_bins : int
        Bins with a usable stiffness change, since the change began, needed for a trend.
    """

    min_evidence_hours: float = 12.0
    projection_target_percent: float = 5.0
    projection_min_bins: int = 6


@dataclass(frozen=True)
class Projection:
    """When the rubber's stiffness loss reaches the target at the current rate.

    Attributes
    ----------
    target_loss_percent : float
    earliest, latest : str
        ISO-8601 UTC bounds of the date's 95 % interval (``latest`` empty when unbounded).
    rate_percent_per_day, rate_se_percent_per_day : float
    loss_now_percent : float
        The fitted loss at the last bin.
    """

    target_loss_percent: float
    earliest: str
    latest: str
    rate_percent_per_day: float
    rate_se_percent_per_day: float
    loss_now_percent: float

    def sentence(self) -> str:
        """The projection in words."""
        target = f"{self.target_loss_percent:g} %"
        if self.loss_now_percent >= self.target_loss_percent:
            return (f"The rubber's stiffness loss has passed {target} (its trend since the change began is at "
                    f"{self.loss_now_percent:.1f} % now).")
        rate = f"{self.rate_percent_per_day:.2f} ± {_Z95 * self.rate_se_percent_per_day:.2f} % a day"
        when = (f"between {_day(self.earliest)} and {_day(self.latest)}" if self.latest
                else f"from {_day(self.earliest)} on (no later bound: the rate is barely significant)")
        return f"At the current rate ({rate}) the rubber's stiffness loss reaches {target} {when}."


@dataclass(frozen=True)
class Verdict:
    """One belt's verdict (see the module docstring); :meth:`to_dict` is its ``summary.json`` entry."""

    belt_id: str
    level: str
    cause: str | None
    evidence: str
    evidence_hours: float
    required_hours: float
    baseline: str
    commissioning: dict | None
    headline: str
    action: str
    statements: tuple[str, ...] = ()
    projection: Projection | None = None
    data: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """JSON-ready, without ``belt_id`` (the key it is filed under)."""
        out = asdict(self)
        del out["belt_id"]
        out["statements"] = list(self.statements)
        return out

    def lines(self) -> list[str]:
        """The verdict as the terminal prints it."""
        d = self.data
        head = f"{self.belt_id}: {self.headline}  [evidence {self.evidence}, {self.evidence_hours:.1f} h; baseline {self.baseline}]"
        out = [head, f"  {self.action}"]
        out += [f"  {s}" for s in self.statements]
        if d:
            out.append(f"  data: {d['windows']} windows, {d['rejects']} rejected ({100 * d['reject_fraction']:.1f} %)"
                       + ("; data lost in reading (see summary.json)" if d.get("lost") else ""))
        return out


def belt_verdict(belt_id: str, bins: pd.DataFrame, alerts, baseline: dict, counts: dict, *, bin_s: float,
                 data_lost: bool = False, lost_lines=(), policy: VerdictPolicy | None = None) -> Verdict:
    """The verdict on one belt.

    Parameters
    ----------
    belt_id : str
    bins : DataFrame
        The belt's rows of :attr:`monitor.detection.DetectionResult.bins`, in time order (may be
        empty).
    alerts : sequence of Alert
        The belt's alert episodes.
    baseline : dict
        ``describe()`` of the belt's baseline (``kind``, and for a learned one ``origin`` and
        ``commissioning_period``, ``commissioning_windows``, ``commissioning_bins``).
    counts : dict
        ``{"windows": n, "rejects": n, "reject_reasons": {reason: n}}`` of the run.
    bin_s : float
        Width of detection's bins, s.
    data_lost : bool
        Whether reading the recording lost data.
    lost_lines : sequence of str
        What was lost, in words.
    policy : VerdictPolicy, optional

    Returns
    -------
    Verdict
    """
    policy = policy or VerdictPolicy()
    source = _baseline_source(baseline)
    if len(bins):
        last = bins.iloc[-1]
        level, cause = str(last["alert_level"]), (None if pd.isna(last["cause"]) else str(last["cause"]))
        hours = float((bins["n_windows"] > 0).sum()) * bin_s / 3600.0
    else:
        level, cause, hours = "ok", None, 0.0
    sufficient = hours >= policy.min_evidence_hours
    commissioning = None
    if source != "paper" and baseline.get("commissioning_period"):
        t_from, t_to = baseline["commissioning_period"]
        commissioning = {"from": t_from, "to": t_to, "windows": int(baseline.get("commissioning_windows", 0)),
                         "bins": int(baseline.get("commissioning_bins", 0))}
    projection = None
    if cause == "degumming" and level in ("warning", "alarm"):
        projection = project_loss(bins, alerts, policy)
    statements = _statements(bins, alerts, source, commissioning, projection)
    action = _action(level, cause, source, sufficient, hours, policy, commissioning, projection)
    headline = ("NOT ENOUGH DATA" if level == "ok" and not sufficient
                else level.upper() + (f" — {cause}" if cause else ""))
    if source == "paper":
        headline += " (no baseline of its own)"
    return Verdict(belt_id, level, cause, "sufficient" if sufficient else "insufficient", round(hours, 2),
                   policy.min_evidence_hours, source, commissioning, headline, action, tuple(statements), projection,
                   _data_block(counts, data_lost, lost_lines))


def project_loss(bins: pd.DataFrame, alerts, policy: VerdictPolicy) -> Projection | None:
    """When the rubber's stiffness loss reaches the target at the current rate (module docstring)."""
    since = next((a.evidence.get("latest", {}).get("change_since") for a in reversed(list(alerts))
                  if a.cause == "degumming"), None)
    rows = bins
    if since:
        rows = bins[times_ns(bins["bin_start"]) >= times_ns([since])[0] - int(3600e9)]
    change = rows["stiffness_change"].to_numpy(dtype=float, na_value=np.nan)
    se = rows["stiffness_change_se"].to_numpy(dtype=float, na_value=np.nan)
    share = rows["rubber_share"].to_numpy(dtype=float, na_value=np.nan)
    t_days = times_ns(rows["t_last"]) / _NS_PER_DAY
    ok = np.isfinite(change) & np.isfinite(se) & (se > 0) & np.isfinite(share) & (share > 0)
    if ok.sum() < policy.projection_min_bins:
        return None
    loss, loss_se = np.array([debonded_fraction(c, s, e) for c, s, e in zip(change[ok], share[ok], se[ok])]).T
    t = t_days[ok]
    w = 1.0 / np.maximum(loss_se, 1e-12) ** 2
    t_now = t[-1]
    X = np.column_stack([np.ones_like(t), t - t_now])
    cov = np.linalg.inv(X.T @ (X * w[:, None]))
    level_now, rate = cov @ (X.T @ (w * loss))
    # the scatter about the line when it exceeds the stated errors (bins are not independent)
    resid = loss - X @ np.array([level_now, rate])
    scale = max(1.0, float(resid @ (w * resid)) / max(len(t) - 2, 1))
    cov = cov * scale
    if not rate > _Z95 * math.sqrt(cov[1, 1]):
        return None
    target = policy.projection_target_percent / 100.0
    now_ns = int(times_ns(rows["t_last"])[-1])
    earliest, latest = _fieller(level_now - target, rate, cov)

    def at(days: float) -> str:
        return iso_utc(now_ns + int(max(days, 0.0) * _NS_PER_DAY))

    return Projection(policy.projection_target_percent, at(earliest), at(latest) if math.isfinite(latest) else "",
                      round(100 * rate, 4), round(100 * math.sqrt(cov[1, 1]), 4), round(100 * level_now, 3))


def _fieller(a: float, r: float, cov: np.ndarray) -> tuple[float, float]:
    """The 95 % interval of the time ``u`` at which ``a + r u = 0`` (Fieller's): the ``u`` where zero lies in
    the line's 95 % band, from the quadratic ``(a + r u)^2 = z^2 var(a + r u)``."""
    z2 = _Z95**2
    qa = r * r - z2 * cov[1, 1]
    qb = 2.0 * (a * r - z2 * cov[0, 1])
    qc = a * a - z2 * cov[0, 0]
    disc = qb * qb - 4.0 * qa * qc
    if qa <= 0 or disc < 0:  # the rate is not significant: no bounded interval
        return -a / r, math.inf
    root = math.sqrt(disc)
    return (-qb - root) / (2 * qa), (-qb + root) / (2 * qa)


def _baseline_source(baseline: dict) -> str:
    if baseline.get("kind") == "paper":
        return "paper"
    return "self-commissioned" if baseline.get("origin") == "self-commissioning" else "own"


def _day(iso: str) -> str:
    return iso[:10]


def _statements(bins, alerts, source, commissioning, projection) -> list[str]:
    out = []
    measured = bins.dropna(subset=["stiffness_change"]) if len(bins) else bins
    if len(measured):
        last = measured.iloc[-1]
        half = _Z95 * 100 * float(last["stiffness_change_se"])
        out.append(f"Stiffness against the baseline in the last hour with data ({last['bin_start']:%Y-%m-%d %H:%M} UTC): "
                   f"{100 * float(last['stiffness_change']):+.2f} % (95 % interval ± {half:.2f} %).")
    latest = next((a.evidence.get("latest", {}) for a in reversed(list(alerts)) if a.cause == "degumming"), {})
    if "current_rubber_stiffness_loss_percent" in latest:
        out.append(f"Estimated loss of the rubber's stiffness (debonded fraction): "
                   f"{latest['current_rubber_stiffness_loss_percent']:.2f} % "
                   f"(95 % interval ± {_Z95 * latest['current_rubber_stiffness_loss_se_percent']:.2f} %).")
    if projection is not None:
        out.append(projection.sentence())
    if source == "self-commissioned" and commissioning:
        out.append(f"Judged against its own first days, {commissioning['from'][:16].replace('T', ' ')} to "
                   f"{commissioning['to'][:16].replace('T', ' ')} UTC ({commissioning['windows']} windows): damage "
                   "already present then is part of that normal and cannot be seen.")
    elif source == "own" and commissioning:
        out.append(f"Judged against its commissioning, {commissioning['from'][:10]} to {commissioning['to'][:10]} "
                   f"({commissioning['windows']} windows).")
    elif source == "paper":
        out.append("Judged against the paper's specimen, not this belt: its deviations show how the belt differs "
                   "from that specimen, so no damage can be stated or excluded, and alerts go no higher than watch.")
    return out


#: What to do, by cause and level, in plain words (the verdict adds the timing of a degumming).
ACTIONS = {
    "degumming": {
        "alarm": "Inspect the belt at the next stop: the rubber is losing stiffness and dissipating more energy, the "
                 "signature of rubber coming away from the steel cords (degumming).",
        "warning": "Schedule an inspection at the next planned stop: the belt shows the early signature of degumming.",
        "watch": "No action yet; the belt is being watched for a possible early degumming.",
    },
    "calibration": {
        "alarm": "Check the load cell before anything else: stiffness and damping changed by the same factor, which a "
                 "gain error of the tension measurement causes; the belt itself shows no sign of degumming.",
        "warning": "Check the load-cell calibration: the readings scale as a gain error would make them.",
        "watch": "No action yet; the tension readings may be drifting in scale.",
    },
    "data_quality": {
        "alarm": "Repair the instrumentation: the data is too poor to judge the belt.",
        "warning": "Repair the instrumentation: many windows are rejected, noisy or missing, so the belt's condition "
                   "cannot be judged reliably until the data is good again.",
        "watch": "Check the sensors and the logger: the data quality has dropped.",
    },
    "out_of_domain": {
        "watch": "No action on the belt: it runs outside the loads, speeds or temperatures it was commissioned at, "
                 "where the baseline cannot say what is normal. Recommission if this is the new normal.",
    },
    "unexplained": {
        "alarm": "Have an engineer review the data: the belt changed in a way that fits neither degumming nor a "
                 "calibration error.",
        "warning": "Have an engineer review the data: a significant change that fits no known signature.",
        "watch": "No action yet; a change without a known signature is being watched.",
    },
}


def _action(level, cause, source, sufficient, hours, policy, commissioning, projection) -> str:
    short = (f"Only {hours:.1f} h of accepted data ({policy.min_evidence_hours:g} h are needed for a statement on "
             "the belt).")
    if source == "paper" and cause not in ("data_quality", "out_of_domain"):
        base = ("No damage can be stated or excluded: the belt has no baseline of its own and is judged against the "
                "paper's specimen. Commission it (belt-monitor baseline fit on healthy data, or a replay of at least "
                "its first days without --baseline) to monitor it.")
        return base if sufficient else f"{short} {base}"
    if level == "ok":
        if not sufficient:
            return f"No statement on the belt yet. {short} Keep the logger running; see the rejects below."
        if source == "self-commissioned":
            return ("No action: the belt behaves as it did in its own first days, against which it is judged "
                    "(damage already present then cannot be seen).")
        return "No action: the belt behaves as it did at commissioning."
    text = ACTIONS.get(cause or "", {}).get(level) or "Have an engineer review the data."
    if cause == "degumming" and level in ("warning", "alarm"):
        if projection is None:
            text += " No trend can be measured yet: re-assess after the next day of data."
        elif projection.loss_now_percent < projection.target_loss_percent:
            text += (f" Plan it before {_day(projection.earliest)}: at the current rate a "
                     f"{projection.target_loss_percent:g} % loss of the rubber's stiffness may be reached from then.")
    if not sufficient:
        text += f" {short}"
    return text


def _data_block(counts: dict, data_lost: bool, lost_lines) -> dict:
    windows, rejects = int(counts.get("windows", 0)), int(counts.get("rejects", 0))
    total = windows + rejects
    reasons = sorted(counts.get("reject_reasons", {}).items(), key=lambda kv: (-kv[1], kv[0]))
    return {
        "windows": windows, "rejects": rejects, "reject_fraction": round(rejects / total, 4) if total else 0.0,
        "lost": bool(data_lost), "lost_lines": list(lost_lines),
        "reject_reasons": [{"reason": r, "count": int(n), "fraction": round(n / total, 4) if total else 0.0,
                            "meaning": REJECT_MEANINGS.get(r, "")} for r, n in reasons],
    }
