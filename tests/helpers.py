"""Helpers of the tests: where the fixtures are, a small scenario builder, MCAP readers and writers."""
from __future__ import annotations

from pathlib import Path

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from monitor.datasets import Scenario, deep_merge
from monitor.iotools.recording.payload import SCHEMAS

#: The repository root, and its bundled data (``fixtures/``, rebuilt by ``make fixtures``).
REPO = Path(__file__).resolve().parents[1]
FIXTURES = REPO / "fixtures"
RECORDINGS = FIXTURES / "recordings"
BASELINE_B1 = FIXTURES / "baselines" / "b1.json"
#: A real DMA frequency/temperature sweep of a polymer (fixtures/data/dma-sweep, BSD-3-Clause).
DMA_SWEEP = FIXTURES / "data" / "dma-sweep" / "freq_user_raw.csv"
#: Real MCAP files that are not belt recordings (fixtures/data/mcap-foreign, Apache-2.0).
FOREIGN_MCAP = sorted((FIXTURES / "data" / "mcap-foreign").glob("*.mcap"))

#: A short bursty scenario: two 3-minute bursts at 20 Hz, constant conditions, packed blocks.
BASE_SCENARIO = {
    "name": "test",
    "start": "2024-03-01T00:00:00Z",
    "duration": "20min",
    "seed": 5,
    "recording": {"sample_rate_hz": 20.0, "message": "packed", "block_s": 1.0, "chunk_kib": 64},
    "logging": {"mode": "bursts", "every": "10min", "burst": "3min"},
    "belts": [{
        "belt_id": "b1",
        "schedule": {"amplitude_mm": 1.25, "frequency_Hz": 0.1, "offset_mm": 1.9, "temperature_C": 20.0},
    }],
}


def scenario(overrides: dict | None = None) -> Scenario:
    """:data:`BASE_SCENARIO` with ``overrides`` merged in (``belts`` keyed by id merge per belt)."""
    return Scenario.from_mapping(deep_merge(BASE_SCENARIO, overrides or {}))


def read_messages(path: Path) -> list[tuple[str, int, bytes]]:
    """``(topic, log_time, payload)`` of every message, in file order."""
    with open(path, "rb") as handle:
        return [(c.topic, m.log_time, m.data) for _, c, m in make_reader(handle).iter_messages(log_time_order=False)]


def read_metadata(path: Path) -> list[tuple[str, dict]]:
    with open(path, "rb") as handle:
        return [(m.name, dict(m.metadata)) for m in make_reader(handle).iter_metadata()]


def write_messages(path: Path, messages, metadata=(), chunk_size: int = 1 << 16,
                   compression: CompressionType = CompressionType.ZSTD, chunked: bool = True) -> Path:
    """Write ``(topic, log_time, payload)`` messages in the given order (one JSON channel per topic)."""
    with open(path, "wb") as handle:
        writer = Writer(handle, chunk_size=chunk_size, compression=compression, use_chunking=chunked)
        writer.start()
        schema = writer.register_schema("belt.Any", "jsonschema", SCHEMAS["belt.Scalar"])
        channels = {}
        for name, values in metadata:
            writer.add_metadata(name, values)
        for topic, log_time, payload in messages:
            if topic not in channels:
                channels[topic] = writer.register_channel(topic, "json", schema)
            writer.add_message(channels[topic], log_time, payload, log_time)
        writer.finish()
    return path
