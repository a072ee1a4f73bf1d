"""What a recording may hold: the ranges of decoded values and the caps on sizes, with the reason for each.

Everything here is checked where the value is decoded (:mod:`~monitor.iotools.recording.payload`,
:mod:`~monitor.iotools.recording.container`); a message outside a range is rejected, a chunk or
message above a cap is refused, and each is counted in the
:class:`~monitor.iotools.recording.summary.RecordingReport` with its reason, so nothing
impossible reaches identification and nothing is dropped silently. The bounds are wide: they
separate what a measurement can be from what only damage or a bug produces, not good data from
bad (the quality gates do that). The belt description's ranges are in
:data:`monitor.physics.description.BELT_LIMITS` (physics imports nothing from here); all of them
are tabled in ``docs/robustness.md``.
"""
from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "Range",
    "MIN_TIME_NS",
    "MAX_TIME_NS",
    "MIN_SAMPLE_RATE_HZ",
    "MAX_SAMPLE_RATE_HZ",
    "SAMPLE_RANGES",
    "MAX_CHUNK_BYTES",
    "MAX_MESSAGE_BYTES",
    "MAX_BLOCK_SAMPLES",
    "MAX_SMALL_RECORD_BYTES",
    "sane_time_ns",
]


@dataclass(frozen=True)
class Range:
    """A closed range of a physical quantity and why it is bounded so."""

    low: float
    high: float
    unit: str
    reason: str

    def text(self) -> str:
        return f"[{self.low:g}, {self.high:g}] {self.unit}"


_NS = 1_000_000_000

#: Earliest message time accepted: the Unix epoch. A logger whose clock was never set writes
#: times from 1970: they are kept (MCAP times are unsigned, so nothing earlier can be written).
MIN_TIME_NS = 0
#: Latest message time accepted: 2100-01-01T00:00:00Z. Times are int64 ns, which end in 2262;
#: a sum of two times (a window's midpoint) must fit too, which ends in 2116 (2^62 ns). No data
#: recorded by this monitor is dated after 2100, and the margin to 2116 is more than any block.
MAX_TIME_NS = 4_102_444_800 * _NS

#: Lowest block sample rate: one sample per 10^4 s (2.8 h). Belts are loaded at 0.01-1 Hz and
#: temperature is logged at most once a minute (0.017 Hz) in blocks; a slower block is no
#: measurement of either, and its interval (10^13 ns) keeps every sample time an exact int64.
MIN_SAMPLE_RATE_HZ = 1.0e-4
#: Highest block sample rate: 1 MHz. Load cells and displacement transducers are logged at Hz
#: to kHz rates; above 1 MHz the interval (1000 ns) is too coarse for integer-ns sample times.
MAX_SAMPLE_RATE_HZ = 1.0e6

#: Ranges of the samples of each channel (NaN, a sensor's "no value", is not a range violation:
#: the quality gates reject the windows it falls in; +-inf is).
SAMPLE_RANGES: dict[str, Range] = {
    "tension": Range(-1.0e9, 1.0e9, "N",
                     "a thousand meganewtons, 30 times the breaking force of the strongest belts "
                     "(ST10000, 3.2 m wide: 32 MN); either sign, for load-cell offsets"),
    "displacement": Range(-1.0e8, 1.0e8, "mm",
                          "100 km, more than the length of any conveyor (the longest flights are about "
                          "20 km); a belt's extension is far smaller"),
    "temperature": Range(-100.0, 400.0, "degC",
                         "below -100 degC is colder than any air on Earth (-89 degC) and -273.15 degC is "
                         "absolute zero; belt rubber chars above 300-400 degC (heat-resistant belts are "
                         "rated to 200 degC)"),
}

#: Largest uncompressed chunk: 64 MiB, 16 times the 1-4 MiB chunks MCAP loggers write (this
#: project's writer: 1 MiB). A larger claim is damage or a decompression bomb; decompression
#: itself is bounded by the chunk's declared size, so a chunk that lies costs no more.
MAX_CHUNK_BYTES = 64 * 2**20
#: Largest message payload: 16 MiB, a packed block of 1.5 million float64 samples, or a JSON
#: list of a million (a block is normally 1 s of samples: a few kB). Decoding a JSON message
#: costs about 10 times its size in memory: 16 MiB keeps that far below the replay's budget.
MAX_MESSAGE_BYTES = 16 * 2**20
#: Most samples in one block message: 2^20 (a day at 12 Hz; a block is normally a second of
#: samples). The time of a block's last sample is held to :data:`MAX_TIME_NS` as well.
MAX_BLOCK_SAMPLES = 1 << 20
#: Largest schema / channel / metadata record: 16 MiB (they are normally under a kilobyte).
MAX_SMALL_RECORD_BYTES = 16 * 2**20


def sane_time_ns(value) -> int | None:
    """``value`` when it is a time a recording can hold (:data:`MIN_TIME_NS`..:data:`MAX_TIME_NS`), else None.

    Times read from damaged framing (a chunk header, a record misread as a message) can be
    anything; they are reported only when they could be true.
    """
    if value is None:
        return None
    value = int(value)
    return value if MIN_TIME_NS <= value <= MAX_TIME_NS else None
