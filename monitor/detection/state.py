"""What the detector remembers between bins and runs, as plain JSON (``detection_state.json``).

Per belt a :class:`BeltState`: the drift tracker, the three channels' levels, the current cause,
the open alert episode, the recent bins data quality looks back over and the bin still being
filled. :class:`DetectorState` holds them all with the detection parameters they were made
with. Every part is a small frozen value whose JSON layout follows its fields
(:mod:`monitor.detection.codec`), so a run can be saved and resumed exactly.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from monitor.detection.alerts import Alert
from monitor.detection.bins import BinAccumulator
from monitor.detection.codec import PlainData
from monitor.detection.drift import DriftState
from monitor.detection.hysteresis import LevelState
from monitor.detection.quality import BinCounts
from monitor.errors import InputDataError

__all__ = ["STATE_SCHEMA_VERSION", "BeltState", "DetectorState"]

#: Version of the detector state JSON (3: every value laid out by its fields, non-finite floats as strings).
STATE_SCHEMA_VERSION = 3


@dataclass(frozen=True)
class BeltState(PlainData):
    """Everything the detector remembers of one belt between bins and runs.

    Attributes
    ----------
    drift : DriftState
    condition, data_quality, domain : LevelState
        The three channels, as of the last completed bin.
    cause : str or None
        Current cause of the condition channel.
    episode : Alert or None
        The open alert episode.
    first_bin, last_bin : int or None
        Indices (``floor(t / bin_s)``) of the first and the last completed bin.
    recent : tuple of BinCounts
        The last ``history_bins`` completed bins with data, with their counts.
    open_bin : BinAccumulator or None
        The bin still being filled; it is completed when data of a later bin arrives.
    """

    drift: DriftState = field(default_factory=DriftState)
    condition: LevelState = field(default_factory=LevelState)
    data_quality: LevelState = field(default_factory=LevelState)
    domain: LevelState = field(default_factory=LevelState)
    cause: str | None = None
    episode: Alert | None = None
    first_bin: int | None = None
    last_bin: int | None = None
    recent: tuple[BinCounts, ...] = ()
    open_bin: BinAccumulator | None = None


@dataclass(frozen=True)
class DetectorState:
    """States of all belts, with the parameters they were made with.

    Attributes
    ----------
    belts : dict
        ``{belt_id: BeltState}``.
    parameters : dict
        :meth:`monitor.detection.detector.DetectionParameters.to_dict` of the run that made it.
    """

    belts: dict[str, BeltState] = field(default_factory=dict)
    parameters: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """Plain data (JSON-ready)."""
        return {"schema_version": STATE_SCHEMA_VERSION, "parameters": self.parameters,
                "belts": {k: v.to_dict() for k, v in sorted(self.belts.items())}}

    @classmethod
    def from_dict(cls, data: dict) -> "DetectorState":
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        InputDataError
            When ``data`` is not a detector state of the schema this version reads.
        """
        if not isinstance(data, dict):
            raise InputDataError(f"a detector state is a JSON object, not a {type(data).__name__}")
        if "belts" not in data or "parameters" not in data:
            what = ("a replay's summary; give the detection_state.json beside it" if "generator" in data
                    else "it lacks the 'belts' and 'parameters' of a detection_state.json")
            raise InputDataError(f"not a detector state: {what}")
        if data.get("schema_version") != STATE_SCHEMA_VERSION:
            raise InputDataError(f"detector state schema {data.get('schema_version')!r}; this version reads {STATE_SCHEMA_VERSION}")
        belts, parameters = data.get("belts"), data.get("parameters")
        if not isinstance(belts, dict) or not isinstance(parameters, dict):
            raise InputDataError("detector state lacks its 'belts' and 'parameters' objects")
        try:
            return cls({str(k): BeltState.from_dict(v) for k, v in belts.items()}, dict(parameters))
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise InputDataError(f"detector state is incomplete or malformed ({type(exc).__name__}: {exc})") from None
