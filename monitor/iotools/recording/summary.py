"""What a reading of recordings found, used and lost: :class:`RecordingReport`."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from monitor.identification.samples import TemperatureSamples
from monitor.iotools.recording.container import Loss
from monitor.physics.description import BeltDescription
from monitor.times import iso_utc

__all__ = ["FileSummary", "BeltSummary", "RecordingReport"]


@dataclass(frozen=True)
class FileSummary:
    """One input file.

    Attributes
    ----------
    path : str
    size_bytes : int
    complete : bool
        The file ends with a footer (it was closed properly).
    units : int
        Chunks (or ranges of unchunked records) found.
    units_lost : int
        Of which could not be read.
    """

    path: str
    size_bytes: int
    complete: bool
    units: int
    units_lost: int


@dataclass(frozen=True)
class BeltSummary:
    """One belt of the recording.

    Attributes
    ----------
    belt_id : str
    description : BeltDescription
    description_source : str
        ``recording``, ``config``, ``recording+config`` or ``default`` (ST1600 specimen).
    topics : dict
        ``{channel: topic}``.
    samples : dict
        ``{channel: samples accepted}`` (temperature included).
    repeated, conflicting, overlapping : dict
        ``{channel: samples dropped}``: repeats of an accepted sample (same instant and
        value), samples at an accepted instant with another value, samples inside a span
        already covered.
    segments : int
    aligned_samples : int
        Samples put on the common grid of tension and displacement.
    first_ns, last_ns : int or None
        First and last sample time of tension or displacement.
    temperature : TemperatureSamples
        The temperature series, at most one point per ``temperature_resolution_s``.
    temperature_invalid : int
        Non-finite temperature values dropped.
    peak_buffered_samples : int
        Most samples the belt's assembly held at once (a measure of the memory bound).
    description_warnings : tuple of str
        What of the recording's ``belt`` metadata was ignored or replaced by a default
        (:meth:`BeltDescription.from_metadata`).
    """

    belt_id: str
    description: BeltDescription
    description_source: str
    topics: dict
    samples: dict
    repeated: dict
    conflicting: dict
    overlapping: dict
    segments: int
    aligned_samples: int
    first_ns: int | None
    last_ns: int | None
    temperature: TemperatureSamples
    temperature_invalid: int
    peak_buffered_samples: int
    description_warnings: tuple = ()

    def to_dict(self) -> dict:
        """JSON-ready summary (without the temperature series)."""
        temp = self.temperature
        return {
            "description": self.description.to_strings(),
            "description_source": self.description_source,
            "description_warnings": list(self.description_warnings),
            "topics": dict(self.topics),
            "samples": dict(self.samples),
            "dropped_samples": {
                "repeated": dict(self.repeated),
                "conflicting": dict(self.conflicting),
                "overlapping": dict(self.overlapping),
            },
            "segments": self.segments,
            "aligned_samples": self.aligned_samples,
            "first": iso_utc(self.first_ns),
            "last": iso_utc(self.last_ns),
            "temperature": {
                "points_kept": len(temp),
                "min_C": float(np.min(temp.values)) if len(temp) else None,
                "max_C": float(np.max(temp.values)) if len(temp) else None,
                "invalid_values": self.temperature_invalid,
            },
            "peak_buffered_samples": self.peak_buffered_samples,
        }


@dataclass(frozen=True)
class RecordingReport:
    """Everything a reading of recordings found, used and lost.

    Attributes
    ----------
    files : tuple of FileSummary
    belts : dict
        ``{belt_id: BeltSummary}`` for every belt with at least one channel.
    ignored_topics : dict
        ``{topic: messages}`` of topics that are not read: not belt channels, or belt channels
        in a message encoding other than json.
    losses : tuple of Loss
        Damaged or cut parts of files.
    invalid_messages : dict
        ``{topic: {reason: count}}`` of messages that break the contract's shapes.
    invalid_examples : dict
        ``{topic: detail}`` of the first invalid message of each topic.
    warnings : tuple of str
    messages : int
        Messages read on belt channels.
    complete : bool
        The reading went to the end of the input (the report is final).
    ignored_reasons : dict
        ``{topic: why}`` for every ignored topic.
    """

    files: tuple
    belts: dict
    ignored_topics: dict
    losses: tuple
    invalid_messages: dict
    invalid_examples: dict
    warnings: tuple
    messages: int
    complete: bool = False
    ignored_reasons: dict = field(default_factory=dict)

    @property
    def data_lost(self) -> bool:
        """True when anything was lost: damaged parts, invalid messages, conflicting samples."""
        return bool(self.losses or self.invalid_messages or any(
            sum(b.conflicting.values()) or sum(b.overlapping.values()) for b in self.belts.values()
        ))

    def lost_lines(self) -> list[str]:
        """One line per kind of loss, for a person."""
        lines = [f"{loss.file}: {loss.detail}" + _range(loss) for loss in self.losses]
        for topic, reasons in self.invalid_messages.items():
            counts = ", ".join(f"{n} {reason}" for reason, n in sorted(reasons.items()))
            lines.append(f"{topic}: invalid messages skipped ({counts}; first: {self.invalid_examples.get(topic, '')})")
        for belt in self.belts.values():
            for kind in ("conflicting", "overlapping"):
                for channel, n in getattr(belt, kind).items():
                    if n:
                        lines.append(f"belt {belt.belt_id} {channel}: {n} {kind} samples dropped (first kept)")
        return lines

    def to_dict(self) -> dict:
        """JSON-ready form (times ISO-8601 UTC)."""
        return {
            "files": [
                {"path": f.path, "bytes": f.size_bytes, "complete": f.complete, "chunks": f.units, "chunks_lost": f.units_lost}
                for f in self.files
            ],
            "belts": {belt_id: b.to_dict() for belt_id, b in self.belts.items()},
            "ignored_topics": dict(self.ignored_topics),
            "ignored_reasons": dict(self.ignored_reasons),
            "losses": [
                {
                    "file": loss.file, "kind": loss.kind, "detail": loss.detail, "offset": loss.offset,
                    "bytes": loss.n_bytes, "t_first": iso_utc(loss.t_first_ns), "t_last": iso_utc(loss.t_last_ns),
                }
                for loss in self.losses
            ],
            "invalid_messages": {t: dict(r) for t, r in self.invalid_messages.items()},
            "invalid_examples": dict(self.invalid_examples),
            "warnings": list(self.warnings),
            "messages": self.messages,
        }


def _range(loss: Loss) -> str:
    if loss.t_first_ns is None:
        return ""
    return f" [data from {iso_utc(loss.t_first_ns)} to {iso_utc(loss.t_last_ns)} lost]"


@dataclass
class ReportBuilder:
    """Mutable tallies kept while reading; :meth:`build` freezes them."""

    ignored_topics: dict = field(default_factory=dict)
    ignored_reasons: dict = field(default_factory=dict)
    losses: list = field(default_factory=list)
    invalid_messages: dict = field(default_factory=dict)
    invalid_examples: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    messages: int = 0

    def invalid(self, topic: str, reason: str, detail: str) -> None:
        reasons = self.invalid_messages.setdefault(topic, {})
        reasons[reason] = reasons.get(reason, 0) + 1
        self.invalid_examples.setdefault(topic, f"{reason}: {detail}" if detail else reason)

    def ignore(self, topic: str, reason: str) -> None:
        """A topic that is not read, and why (its messages are counted as they come)."""
        self.ignored_topics.setdefault(topic, 0)
        self.ignored_reasons.setdefault(topic, reason)

    def warn(self, line: str) -> None:
        if line not in self.warnings:
            self.warnings.append(line)
