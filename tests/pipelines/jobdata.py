"""Data for the job tests: a simulated week of two belts, split into daily (rotated) files; what a
store holds that must not depend on how the inputs were cut into runs or which engine ran them."""
from __future__ import annotations

import shutil
import textwrap
from pathlib import Path

import pandas as pd
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from monitor.datasets import Scenario, write_scenario
from monitor.store import ResultsStore
from pipelines.job import fleet_detector_state
from tests.helpers import BASELINE_B1

DAY_NS = 86_400 * 10**9

WEEK = {
    "name": "week", "start": "2024-03-01T00:00:00Z", "duration": "7d", "seed": 11,
    "recording": {"sample_rate_hz": 5.0, "message": "packed", "dtype": "float32", "block_s": 2.0,
                  "compression": "zstd", "chunk_kib": 64, "temperature_every_s": 30.0},
    "logging": {"mode": "bursts", "every": "2h", "burst": "3min"},
    "belts": [
        {"belt_id": "b1", "noise": {"tension_N": 15.0, "displacement_mm": 0.002, "temperature_C": 0.05},
         "schedule": {"amplitude_mm": {"random": [0.75, 1.5]}, "frequency_Hz": {"random": [0.04, 0.12]},
                      "offset_mm": 1.9, "temperature_C": {"daily": {"mean": 20.0, "amplitude": 15.0, "peak": "15:00"}}},
         "degumming": {"onset": "3d", "rate_per_day": 0.02, "max": 0.08}},
        {"belt_id": "b2", "noise": {"tension_N": 15.0, "displacement_mm": 0.002, "temperature_C": 0.05},
         "schedule": {"amplitude_mm": {"random": [0.75, 1.5]}, "frequency_Hz": {"random": [0.04, 0.12]},
                      "offset_mm": 1.9, "temperature_C": 20.0}},
    ],
}


def split_by_day(source: Path, out_dir: Path) -> list[Path]:
    """Rewrite a recording as one file per UTC day (as a logger that rotates at midnight)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    writers: dict[int, tuple] = {}
    with open(source, "rb") as fh:
        reader = make_reader(fh)
        metadata = [(m.name, dict(m.metadata)) for m in reader.iter_metadata()]
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            day = message.log_time // DAY_NS
            if day not in writers:
                handle = open(out_dir / f"logger-{day}.mcap", "wb")
                writer = Writer(handle, compression=CompressionType.ZSTD, chunk_size=1 << 16)
                writer.start()
                for name, values in metadata:
                    writer.add_metadata(name, values)
                writers[day] = (handle, writer, {}, {})
            handle, writer, schemas, channels = writers[day]
            if schema.id not in schemas:
                schemas[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = writer.register_channel(channel.topic, channel.message_encoding,
                                                               schemas[schema.id], dict(channel.metadata))
            writer.add_message(channels[channel.id], message.log_time, message.data, message.publish_time)
    for handle, writer, _, _ in writers.values():
        writer.finish()
        handle.close()
    return sorted(out_dir / f"logger-{d}.mcap" for d in writers)


def week_of_daily_files(out_dir: Path, days: int = 7) -> list[Path]:
    """Daily files of two belts (b1 degumming from day 3; seven days unless ``days``), and the truth beside them."""
    recording, _ = write_scenario(Scenario.from_mapping(dict(WEEK, duration=f"{days}d")), out_dir / "source" / "week.mcap")
    return split_by_day(recording, out_dir / "days")


def snapshot(store_root: Path) -> dict:
    """Everything a store holds that must not depend on how the inputs were cut into runs."""
    store = ResultsStore(store_root)
    windows = store.read("windows").sort_values(["belt_id", "t_start"], kind="stable").reset_index(drop=True)
    rejects = store.read("rejects").sort_values(["belt_id", "t_start", "reason"], kind="stable").reset_index(drop=True)
    bins = store.bins()
    return {"windows": windows, "rejects": rejects, "alerts": store.alerts(), "drift": store.drift(),
            "bins": bins[bins["complete"].astype(bool)].reset_index(drop=True),
            "state": fleet_detector_state(store), "files": sorted(Path(f).name for f in store.processed_files()),
            "belts": {b: {k: e.get(k) for k in ("last_data", "level", "cause", "risk", "counts", "open_alerts")}
                      for b, e in store.belts().items()}}


def assert_same(a: dict, b: dict) -> None:
    """Two :func:`snapshot` are equal."""
    pd.testing.assert_frame_equal(a["windows"], b["windows"])
    pd.testing.assert_frame_equal(a["rejects"], b["rejects"])
    pd.testing.assert_frame_equal(a["bins"], b["bins"])
    pd.testing.assert_frame_equal(a["drift"], b["drift"])
    assert a["alerts"] == b["alerts"]
    assert a["state"] == b["state"]
    assert a["files"] == b["files"]
    assert a["belts"] == b["belts"]


def rename_belt(source: Path, out: Path, old: str, new: str) -> Path:
    """A copy of a recording whose belt ``old`` is called ``new`` (topics ``/belt/<id>/...`` and the belt metadata)."""
    with open(source, "rb") as fh, open(out, "wb") as handle:
        reader = make_reader(fh)
        writer = Writer(handle, compression=CompressionType.ZSTD, chunk_size=1 << 16)
        writer.start()
        for m in reader.iter_metadata():
            writer.add_metadata(m.name, {k: (new if v == old else v) for k, v in m.metadata.items()})
        schemas, channels = {}, {}
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            if schema.id not in schemas:
                schemas[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                topic = channel.topic.replace(f"/belt/{old}/", f"/belt/{new}/")
                channels[channel.id] = writer.register_channel(topic, channel.message_encoding, schemas[schema.id],
                                                               dict(channel.metadata))
            writer.add_message(channels[channel.id], message.log_time, message.data, message.publish_time)
        writer.finish()
    return out


def make_job(root: Path, inputs: Path, extra: str = "") -> Path:
    """``root/job.toml``: the nightly job of ``inputs`` into ``root/store``, belt b1 with its own baseline,
    alerts to ``sent.jsonl`` and to a command appending to ``commands.log``; ``extra`` TOML appended."""
    spec = root / "job.toml"
    spec.write_text(textwrap.dedent(f"""
        [job]
        name = "nightly"
        inputs = ["{inputs}"]
        store = "store"
        [belts.b1]
        baseline = "{BASELINE_B1}"
        [alerts]
        file = "sent.jsonl"
        command = "cat >> commands.log && echo >> commands.log"
    """) + extra)
    return spec


def job_with_files(root: Path, files, extra: str = "") -> Path:
    """:func:`make_job` with ``files`` copied into ``root/in`` (its inputs); the spec's path."""
    inputs = root / "in"
    inputs.mkdir()
    for p in files:
        shutil.copy2(p, inputs / p.name)
    return make_job(root, inputs, extra)
