"""Alert records: one per episode of one level and cause on one belt (``alerts.jsonl``).

An episode is a run of consecutive evidence bins at the same ``level`` (``watch``,
``warning``, ``alarm``) and ``cause``; an escalation from ``warning`` to ``alarm`` ends one
episode and starts another, so the first warning and the first alarm are separate records.

Record keys (docs/contract.md: ``belt_id``, ``level``, ``cause``, ``t_first``, ``t_last`` and the
evidence), all times ISO-8601 UTC:

* ``t_first`` - start of the first window of the first bin of the episode;
* ``t_raised`` - end of the last window of that bin: the moment the evidence was complete,
  i.e. when a live monitor would have raised the alert;
* ``t_last`` - end of the last window of the last bin of the episode;
* ``open`` - true when the episode was still running when processing stopped (a resumed run
  continues it and writes it again with the same ``t_first``; :func:`merge_alert_records`
  keeps the latest);
* ``n_bins``, ``peak_risk``;
* ``evidence`` - ``{"raised": {...}, "latest": {...}}``, the numbers behind the alert when it
  was raised and at its last bin (stiffness and loss-factor change with standard errors, the
  CUSUM sums, isolation risk, data quality, out-of-domain fraction, operating range, the
  reason for the cause).

An episode is identified across resumed runs by :func:`alert_key`, ``(belt_id, level, cause,
t_first)``, of an :class:`Alert` or of its record alike.
"""
from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace

from monitor.detection.hysteresis import LEVELS
from monitor.times import iso_utc

__all__ = ["Alert", "EpisodeTracker", "alert_key", "alerts_to_jsonl", "alerts_from_jsonl", "merge_alert_records"]

#: What identifies an episode across resumed runs.
_KEY_FIELDS = ("belt_id", "level", "cause", "t_first")


@dataclass(frozen=True)
class Alert:
    """One alert episode (see the module docstring for the fields)."""

    belt_id: str
    level: str
    cause: str
    t_first: str
    t_raised: str
    t_last: str
    n_bins: int = 1
    peak_risk: float = 0.0
    open: bool = True
    evidence: dict = field(default_factory=dict)

    @property
    def key(self) -> tuple[str, str, str, str]:
        """What identifies an episode across resumed runs (:func:`alert_key`)."""
        return alert_key(self)

    def extended(self, t_last: str, risk: float, latest: dict) -> "Alert":
        """The episode with one more bin."""
        evidence = dict(self.evidence, latest=latest)
        return replace(self, t_last=t_last, n_bins=self.n_bins + 1, peak_risk=max(self.peak_risk, risk), evidence=evidence)

    def closed(self) -> "Alert":
        """The episode marked finished."""
        return replace(self, open=False)

    def to_record(self) -> dict:
        """JSON-ready record."""
        return {"belt_id": self.belt_id, "level": self.level, "cause": self.cause, "t_first": self.t_first,
                "t_raised": self.t_raised, "t_last": self.t_last, "n_bins": self.n_bins,
                "peak_risk": round(self.peak_risk, 6), "open": self.open, "evidence": self.evidence}

    @classmethod
    def from_record(cls, record: dict) -> "Alert":
        """Inverse of :meth:`to_record`."""
        return cls(str(record["belt_id"]), str(record["level"]), str(record["cause"]), str(record["t_first"]),
                   str(record["t_raised"]), str(record["t_last"]), int(record.get("n_bins", 1)),
                   float(record.get("peak_risk", 0.0)), bool(record.get("open", False)), dict(record.get("evidence", {})))


class EpisodeTracker:
    """The open alert episode of one belt over a run of bins, its evidence made only for the bins it keeps.

    An episode closes when the level falls to ``ok`` or the level or cause changes; a bin at an
    alert level extends the open episode or opens one. The evidence of a bin (made by
    ``evidence`` from what :meth:`step` was given) is needed only for the bin that raised the
    episode and for its latest: so it is made for those alone, when the episode is handed out
    (:attr:`episode`, or closed). The result equals extending an :class:`Alert` bin by bin
    (:meth:`Alert.extended`).

    Parameters
    ----------
    belt_id : str
    episode : Alert or None
        The episode open before the run.
    evidence : callable
        The evidence of a bin from the ``item`` given to :meth:`step`.
    """

    def __init__(self, belt_id: str, episode: Alert | None, evidence: Callable[[object], dict]):
        self._belt_id, self._evidence = belt_id, evidence
        self._base, self._extra, self._peak, self._last = episode, 0, None, None

    def step(self, level: int, cause: str | None, t_first_ns: int, t_last_ns: int, risk: float, item) -> list[Alert]:
        """One more bin; the episode it closed, if any.

        Parameters
        ----------
        level : int
            The bin's alert level, an index into :data:`monitor.detection.hysteresis.LEVELS`.
        cause : str or None
            Its cause.
        t_first_ns, t_last_ns : int
            Its first window's start and last window's end, ns.
        risk : float
        item : object
            What ``evidence`` makes the bin's evidence from (kept only while the bin is the latest).

        Returns
        -------
        list of Alert
            The closed episode (none or one).
        """
        closed = []
        if self._base is not None and (level == 0 or (LEVELS[level], cause) != (self._base.level, self._base.cause)):
            closed.append(self.episode.closed())
            self._base, self._extra = None, 0
        if level > 0:
            if self._base is None:
                ev = self._evidence(item)
                t_last = iso_utc(t_last_ns)
                self._base = Alert(self._belt_id, LEVELS[level], cause, iso_utc(t_first_ns), t_last, t_last, 1, risk,
                                   True, {"raised": ev, "latest": ev})
            else:
                self._peak = max(self._base.peak_risk if self._extra == 0 else self._peak, risk)
                self._extra += 1
                self._last = (t_last_ns, item)
        return closed

    @property
    def episode(self) -> Alert | None:
        """The open episode after the bins so far."""
        if self._base is not None and self._extra:
            t_last_ns, item = self._last
            self._base = replace(self._base, t_last=iso_utc(t_last_ns), n_bins=self._base.n_bins + self._extra,
                                 peak_risk=self._peak, evidence=dict(self._base.evidence, latest=self._evidence(item)))
            self._extra = 0
        return self._base


def alert_key(alert: Alert | Mapping) -> tuple[str, str, str, str]:
    """``(belt_id, level, cause, t_first)`` of an :class:`Alert` or of its record (:meth:`Alert.to_record`).

    Two alerts with the same key are the same episode (a resumed run writes an open episode
    again); :func:`merge_alert_records` keeps the last of them.
    """
    if isinstance(alert, Mapping):
        return tuple(alert[name] for name in _KEY_FIELDS)
    return tuple(getattr(alert, name) for name in _KEY_FIELDS)


def alerts_to_jsonl(alerts) -> str:
    """One JSON object per line, in the given order."""
    return "".join(json.dumps(a.to_record(), sort_keys=True) + "\n" for a in alerts)


def alerts_from_jsonl(text: str) -> list[Alert]:
    """Inverse of :func:`alerts_to_jsonl` (blank lines ignored)."""
    return [Alert.from_record(json.loads(line)) for line in text.splitlines() if line.strip()]


def merge_alert_records(alerts) -> list[Alert]:
    """Merge alerts of resumed runs: the same episode (same :func:`alert_key`) keeps its last record.

    Parameters
    ----------
    alerts : iterable of Alert
        In processing order (older runs first).

    Returns
    -------
    list of Alert
        One per episode, ordered by belt and ``t_first``.
    """
    latest: dict = {}
    for a in alerts:
        latest[alert_key(a)] = a
    return sorted(latest.values(), key=lambda a: (a.belt_id, a.t_first, a.t_raised))
