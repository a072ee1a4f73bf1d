"""Replay recorded MCAP logs: stream, window, identify, write (``belt-monitor replay``).

Wiring only (the parts live in :mod:`monitor.iotools.recording`, :mod:`monitor.identification.windower`,
:mod:`monitor.iotools.results_mcap`):

    files -> read_recordings -> AlignedChunk (per belt, segment) -> BeltWindower
          -> WindowBatch (windows, rejects, per belt in time order)
          -> window_sink.update(windows, rejects) -> windows   [optional stage, e.g. detection]
          -> windows.parquet, rejects.parquet, results.mcap (streamed), summary.json

Memory is bounded by the chunk and window sizes: Parquet row groups and MCAP chunks are
written as batches arrive. Every output is written to a temporary name in ``out_dir`` and
renamed when complete, so a failed run leaves no half-written file.

The optional stage (``window_sink``) is any object with
``update(windows: DataFrame, rejects: DataFrame) -> DataFrame`` (called with the batches of
one belt in time order; batches of several belts interleave; the returned frame is written),
optionally ``describe(belt_id: str, description: BeltDescription)``, called once per belt
before its first batch with the description the windows were identified with (geometry and
cords, from the recording or the belt file), optionally ``take_rejects() -> DataFrame``,
called after each ``update`` for the windows the stage dropped (rows of ``rejects.parquet``,
written there), and optionally ``finish(out_dir: Path)`` or
``finish()``, called once at the end (before the outputs are renamed into place, so a stage
may write its own files in ``out_dir``). What it returns is kept in
:attr:`ReplayResult.stage`; plain JSON data goes into ``summary.json`` under ``"stage"``; the
per-belt alert counts come from its ``"alerts"`` entry (a ``{belt_id: n}`` mapping) or
``alerts`` attribute (a sequence of alerts with a ``belt_id``). A plain callable
``f(windows, rejects) -> windows`` is accepted too.
"""
from __future__ import annotations

import inspect
import json
import os
import sys
import time
from collections import Counter
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Iterable

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from monitor import __version__
from monitor.errors import ConfigError
from monitor.identification.frames import empty_rejects_frame, empty_windows_frame
from monitor.identification.settings import WindowSettings
from monitor.identification.windower import BeltWindower
from monitor.iotools.recording import RecordingReport, TopicMap, read_recordings
from monitor.iotools.results_mcap import ResultsWriter
from monitor.times import iso_utc

__all__ = ["ReplayResult", "replay", "OUTPUT_NAMES", "format_summary", "SUMMARY_SCHEMA_VERSION"]

#: Files written in the output directory.
OUTPUT_NAMES = {
    "windows": "windows.parquet",
    "rejects": "rejects.parquet",
    "summary": "summary.json",
    "results": "results.mcap",
}
SUMMARY_SCHEMA_VERSION = 1
_ROW_GROUP = 50_000


@dataclass(frozen=True)
class ReplayResult:
    """What a replay did.

    Attributes
    ----------
    out_dir : Path
    outputs : dict
        ``{name: path}`` of the files written.
    belts : dict
        ``{belt_id: {"windows": n, "rejects": n, "alerts": n, "reject_reasons": {...}}}``.
    report : RecordingReport
        What the reading found and lost.
    summary : dict
        The content of ``summary.json``.
    elapsed_s : float
    stage : object
        What the stage's ``finish`` returned (``None`` without a stage).
    """

    out_dir: Path
    outputs: dict
    belts: dict
    report: RecordingReport
    summary: dict
    elapsed_s: float
    stage: object = None

    @property
    def windows(self) -> int:
        return sum(b["windows"] for b in self.belts.values())

    @property
    def rejects(self) -> int:
        return sum(b["rejects"] for b in self.belts.values())


class _ParquetStream:
    """Row groups appended as frames arrive; schema from the first frame."""

    def __init__(self, path: Path, empty: pd.DataFrame):
        self.path = path
        self.empty = empty
        self.writer: pq.ParquetWriter | None = None
        self.pending: list[pd.DataFrame] = []
        self.rows = 0
        self._pending_rows = 0

    def add(self, frame: pd.DataFrame) -> None:
        if frame.empty:
            return
        self.pending.append(frame)
        self._pending_rows += len(frame)
        if self._pending_rows >= _ROW_GROUP:
            self._flush()

    def _flush(self) -> None:
        if not self.pending:
            return
        frame = pd.concat(self.pending, ignore_index=True)
        self.pending, self._pending_rows = [], 0
        if self.writer is None:
            table = pa.Table.from_pandas(frame, preserve_index=False)
            self.writer = pq.ParquetWriter(self.path, table.schema)
        else:
            table = pa.Table.from_pandas(frame, schema=self.writer.schema, preserve_index=False)
        self.writer.write_table(table)
        self.rows += len(frame)

    def close(self) -> None:
        self._flush()
        if self.writer is None:
            self.empty.to_parquet(self.path, index=False)
        else:
            self.writer.close()

    def abort(self) -> None:
        if self.writer is not None:
            self.writer.close()


def _sink_calls(window_sink):
    """``(update, finish)`` of a stage; ``finish(out_dir)`` even when the stage's takes no argument."""
    if window_sink is None:
        return None, None
    update = getattr(window_sink, "update", None)
    if update is None:
        if not callable(window_sink):
            raise ConfigError("window_sink must be callable or have an update(windows, rejects) method")
        return window_sink, None
    finish = getattr(window_sink, "finish", None)
    if finish is None:
        return update, None
    try:
        takes_dir = bool(inspect.signature(finish).parameters)
    except (TypeError, ValueError):
        takes_dir = True
    return update, (finish if takes_dir else (lambda out_dir: finish()))


def _alert_counts(stage_result) -> dict:
    """``{belt_id: n}`` from a stage's result: a dict's ``"alerts"`` mapping, or an ``alerts`` sequence."""
    if isinstance(stage_result, dict):
        alerts = stage_result.get("alerts", {})
        if isinstance(alerts, dict):
            return {str(k): int(v) for k, v in alerts.items()}
    else:
        alerts = getattr(stage_result, "alerts", None)
    counts: Counter = Counter()
    for alert in alerts or ():
        belt = alert.get("belt_id") if isinstance(alert, dict) else getattr(alert, "belt_id", None)
        if belt is not None:
            counts[str(belt)] += 1
    return dict(counts)


def replay(
    paths: str | Path | Iterable[str | Path],
    out_dir: str | Path,
    *,
    topic_map: TopicMap | dict | None = None,
    belt_file: str | Path | None = None,
    belt_config: tuple | None = None,
    settings: WindowSettings | None = None,
    window_sink=None,
    results_mcap: bool = True,
    chunk_samples: int = 1 << 18,
    progress: bool | None = None,
) -> ReplayResult:
    """Replay recordings into ``out_dir`` (the work of ``belt-monitor replay``).

    Parameters
    ----------
    paths : path or iterable of paths
        MCAP files; several files of one logger replay as one time-ordered stream.
    out_dir : path
        Created if needed; ``windows.parquet``, ``rejects.parquet``, ``summary.json`` and
        ``results.mcap`` are written there.
    topic_map : TopicMap or dict, optional
        Topics not named ``/belt/<id>/<channel>``.
    belt_file : path, optional
        Belt descriptions overriding the recording's (:func:`monitor.physics.description.load_belt_file`).
    belt_config : (BeltDescription or None, dict), optional
        The same, already loaded: a default description and ``{belt_id: overrides}``.
    settings : WindowSettings, optional
    window_sink : optional
        A stage run on each batch of windows before it is written (see the module docstring).
    results_mcap : bool
        Also write ``results.mcap``.
    chunk_samples : int
        Samples per aligned chunk (memory per belt and channel: 8 bytes each).
    progress : bool, optional
        Show a progress bar on stderr; default when stderr is a terminal.

    Returns
    -------
    ReplayResult

    Raises
    ------
    InputDataError
        When the input cannot be used at all (exit status 3 on the command line).
    """
    started = time.perf_counter()
    settings = settings or WindowSettings()
    update, finish = _sink_calls(window_sink)
    describe = getattr(window_sink, "describe", None)  # a stage may want each belt's description
    take_rejects = getattr(window_sink, "take_rejects", None)  # windows the stage could not use
    reader = read_recordings(paths, topic_map=topic_map, belt_file=belt_file, belt_config=belt_config,
                             chunk_samples=chunk_samples,
                             temperature_lookahead_s=settings.temperature_max_age_s)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    final = {name: out_dir / file for name, file in OUTPUT_NAMES.items() if results_mcap or name != "results"}
    temp = {name: path.with_name(f".{path.name}.partial-{os.getpid()}") for name, path in final.items()}
    windows_out = _ParquetStream(temp["windows"], empty_windows_frame())
    rejects_out = _ParquetStream(temp["rejects"], empty_rejects_frame())
    results_out = ResultsWriter(temp["results"]) if results_mcap else None
    windowers: dict[str, BeltWindower] = {}
    counts: dict[str, dict] = {}
    total_bytes = sum(u.data_length for scan in reader.scans for u in scan.units)
    show = sys.stderr.isatty() if progress is None else progress
    bar = _progress_bar(total_bytes, show)
    reader.on_progress = bar.update if bar is not None else None
    stage_summary = None
    try:
        def emit(belt_id: str, batch) -> None:
            tally = counts.setdefault(belt_id, _new_tally())
            windows, rejects = batch.windows, batch.rejects
            if update is not None and not (windows.empty and rejects.empty):
                windows = update(windows, rejects)
                if take_rejects is not None:
                    dropped = take_rejects()
                    if len(dropped):
                        rejects = pd.concat([rejects, dropped], ignore_index=True)
            if not windows.empty:
                tally["windows"] += len(windows)
                tally["temperature_flags"].update(windows["temperature_flag"].astype(str))
                first, last = windows["t_start"].iloc[0], windows["t_end"].iloc[-1]
                tally["first"] = first if tally["first"] is None else tally["first"]
                tally["last"] = last
                windows_out.add(windows)
                if results_out is not None:
                    results_out.write(windows)
            if not rejects.empty:
                tally["rejects"] += len(rejects)
                tally["reasons"].update(rejects["reason"].astype(str))
                rejects_out.add(rejects)

        for chunk in reader:
            windower = windowers.get(chunk.belt_id)
            if windower is None:
                description, _ = reader.description(chunk.belt_id)
                windower = windowers[chunk.belt_id] = BeltWindower(description, settings)
                if describe is not None:
                    describe(chunk.belt_id, description)
            emit(chunk.belt_id, windower.process(chunk))
        for belt_id, windower in windowers.items():
            emit(belt_id, windower.finish())
        if finish is not None:
            stage_summary = finish(out_dir)
        windows_out.close()
        rejects_out.close()
        if results_out is not None:
            results_out.close()
        report = reader.report
        summary = _summary(reader.paths, report, counts, settings, windowers, stage_summary, final,
                           time.perf_counter() - started)
        temp["summary"].write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
        for name, path in temp.items():
            os.replace(path, final[name])
    except BaseException:
        windows_out.abort()
        rejects_out.abort()
        if results_out is not None:
            results_out.abort()
        for path in temp.values():
            path.unlink(missing_ok=True)
        raise
    finally:
        if bar is not None:
            bar.close()
    belts = {belt_id: summary["belts"][belt_id]["counts"] for belt_id in summary["belts"]}
    return ReplayResult(out_dir, final, belts, report, summary, time.perf_counter() - started, stage_summary)


def _new_tally() -> dict:
    """What a replay counts per belt."""
    return {"windows": 0, "rejects": 0, "reasons": Counter(), "temperature_flags": Counter(), "first": None,
            "last": None}


def _progress_bar(total: int, show: bool):
    if not show:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="B", unit_scale=True, desc="replay", file=sys.stderr, leave=False)


def _summary(paths, report: RecordingReport, counts, settings, windowers, stage_summary, final, elapsed) -> dict:
    alerts = _alert_counts(stage_summary)
    recorded = report.to_dict()
    belts = {}
    for belt_id, belt in recorded["belts"].items():
        tally = counts.get(belt_id) or _new_tally()
        windower = windowers.get(belt_id)
        belts[belt_id] = {
            "counts": {
                "windows": tally["windows"],
                "rejects": tally["rejects"],
                "alerts": int(alerts.get(belt_id, 0)),
                "reject_reasons": dict(sorted(tally["reasons"].items())),
            },
            "temperature_flags": dict(sorted(tally["temperature_flags"].items())),
            "first_window": None if tally["first"] is None else iso_utc(tally["first"]),
            "last_window": None if tally["last"] is None else iso_utc(tally["last"]),
            "peak_window_buffer_samples": windower.peak_buffered_samples if windower else 0,
            **belt,
        }
    totals = {
        "windows": sum(b["counts"]["windows"] for b in belts.values()),
        "rejects": sum(b["counts"]["rejects"] for b in belts.values()),
        "alerts": sum(b["counts"]["alerts"] for b in belts.values()),
    }
    return {
        "schema_version": SUMMARY_SCHEMA_VERSION,
        "generator": f"belt-monitor {__version__} replay",
        "created": iso_utc(time.time_ns()),
        "inputs": recorded["files"],
        "complete": all(f["complete"] for f in recorded["files"]) and not recorded["losses"],
        "data_lost": report.data_lost,
        "lost": report.lost_lines(),
        "totals": totals,
        "belts": belts,
        "ignored_topics": recorded["ignored_topics"],
        "losses": recorded["losses"],
        "invalid_messages": recorded["invalid_messages"],
        "invalid_examples": recorded["invalid_examples"],
        "warnings": recorded["warnings"],
        "detection": "none" if stage_summary is None else "stage",
        "stage": _json_ready(stage_summary),
        "settings": asdict(settings),
        "outputs": {name: path.name for name, path in final.items()},
        "elapsed_s": round(elapsed, 3),
    }


def _json_ready(value):
    """A stage's result for summary.json: kept when it is plain JSON data, else described."""
    if value is None:
        return None
    try:
        json.dumps(value, allow_nan=False)
        return value
    except (TypeError, ValueError):
        return {"result": type(value).__name__}


def format_summary(result: ReplayResult) -> str:
    """The short end-of-run summary printed on stderr."""
    lines = []
    s = result.summary
    lines.append(f"replayed {len(s['inputs'])} file(s) in {result.elapsed_s:.1f} s -> {result.out_dir}")
    for belt_id, belt in s["belts"].items():
        c = belt["counts"]
        reasons = ", ".join(f"{n} {r}" for r, n in sorted(c["reject_reasons"].items(), key=lambda kv: -kv[1])[:4])
        span = f"{belt['first'] or '?'} .. {belt['last'] or '?'}"
        lines.append(
            f"  belt {belt_id}: {c['windows']} windows, {c['rejects']} rejected"
            + (f" ({reasons})" if reasons else "")
            + f"; {belt['segments']} segment(s), {span}"
        )
    if s["ignored_topics"]:
        lines.append(f"  ignored topics: {', '.join(s['ignored_topics'])}")
    for line in s["lost"]:
        lines.append(f"  LOST: {line}")
    for line in s["warnings"]:
        lines.append(f"  note: {line}")
    return "\n".join(lines)
