"""Replay recorded MCAP logs into an output directory (``belt-monitor replay``).

Wiring only: the reading is :func:`monitor.iotools.recording.read_recordings`, the
identification (and detection, as its stage) :class:`monitor.identification.stream.StreamIdentifier`;
this module adds the writers::

    files -> read_recordings -> StreamIdentifier(stage = detector) -> BeltBatch per chunk
          -> windows.parquet, rejects.parquet, results.mcap   (streamed, in row groups and chunks)
          -> detector.finish() -> alerts.jsonl, detection_state.json, bins.parquet, report.html
          -> summary.json

Memory is bounded by the chunk and window sizes. Every output is written under a temporary
name in ``out_dir`` and renamed when complete (:func:`monitor.iotools.files.atomic_output`),
so a failed run leaves the previous outputs as they were and no half-written file.
"""
from __future__ import annotations

import json
import sys
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from contextlib import ExitStack
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Iterable

import pyarrow as pa
import pyarrow.compute as pc
from threadpoolctl import threadpool_limits

from monitor import __version__
from monitor.detection.columns import detected_windows_schema
from monitor.detection.rubber_drift import RubberDriftTracker
from monitor.detection.self_commissioning import SelfCommissioning, SelfCommissioningStage
from monitor.identification.frames import column, rejects_schema, windows_schema
from monitor.identification.settings import WindowSettings
from monitor.identification.stream import StreamIdentifier
from monitor.iotools.files import atomic_output, file_sha256
from monitor.iotools.parquet import ParquetStream
from monitor.iotools.recording import RecordingReport, TopicMap, read_recordings
from monitor.iotools.recording.prefetch import PrefetchingReader
from monitor.iotools.results_mcap import DRIFT_TOPICS, ResultsWriter
from monitor.times import iso_utc
from pipelines.outputs import REPLAY_OUTPUTS, belt_verdicts, write_detection_outputs

__all__ = ["ReplayResult", "replay", "format_summary", "SUMMARY_SCHEMA_VERSION"]

SUMMARY_SCHEMA_VERSION = 1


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
    detection : monitor.detection.DetectionResult or None
        What detection produced (``None`` without a detector).
    """

    out_dir: Path
    outputs: dict
    belts: dict
    report: RecordingReport
    summary: dict
    elapsed_s: float
    detection: object = None

    @property
    def windows(self) -> int:
        return sum(b["windows"] for b in self.belts.values())

    @property
    def rejects(self) -> int:
        return sum(b["rejects"] for b in self.belts.values())


@dataclass
class _Tally:
    """What a replay counts per belt."""

    windows: int = 0
    rejects: int = 0
    reasons: Counter = None
    temperature_flags: Counter = None
    first: object = None
    last: object = None

    def __post_init__(self) -> None:
        self.reasons, self.temperature_flags = Counter(), Counter()

    def add(self, windows: pa.Table, rejects: pa.Table) -> None:
        if windows.num_rows:
            self.windows += windows.num_rows
            self.temperature_flags.update(_counts(windows.column("temperature_flag")))
            t_start = column(windows, "t_start")
            self.first = int(t_start[0]) if self.first is None else self.first
            self.last = int(column(windows, "t_end")[-1])
        if rejects.num_rows:
            self.rejects += rejects.num_rows
            self.reasons.update(_counts(rejects.column("reason")))


def _counts(values) -> dict:
    """``{value: count}`` of a string column."""
    return {str(row["values"]): int(row["counts"]) for row in pc.value_counts(values).to_pylist()}


def replay(
    paths: str | Path | Iterable[str | Path],
    out_dir: str | Path,
    *,
    topic_map: TopicMap | dict | None = None,
    belt_file: str | Path | None = None,
    belt_config: tuple | None = None,
    settings: WindowSettings | None = None,
    detector=None,
    results_mcap: bool = True,
    chunk_samples: int = 1 << 18,
    progress: bool | None = None,
    prefetch: bool = True,
    self_commissioning: SelfCommissioning | None = None,
    options: dict | None = None,
) -> ReplayResult:
    """Replay recordings into ``out_dir`` (the work of ``belt-monitor replay``).

    Parameters
    ----------
    paths : path or iterable of paths
        MCAP files; several files of one logger replay as one time-ordered stream.
    out_dir : path
        Created if needed; ``windows.parquet``, ``rejects.parquet``, ``summary.json`` and
        ``results.mcap`` are written there, and with a detector ``alerts.jsonl``,
        ``detection_state.json``, ``bins.parquet`` and ``report.html``.
    topic_map : TopicMap or dict, optional
        Topics not named ``/belt/<id>/<channel>``.
    belt_file : path, optional
        Belt descriptions overriding the recording's (:func:`monitor.iotools.config.load_belt_file`).
    belt_config : (BeltDescription or None, dict), optional
        The same, already loaded: a default description and ``{belt_id: overrides}``.
    settings : WindowSettings, optional
    detector : monitor.detection.Detector, optional
        Detection, run on every batch (its risk, level and cause columns are written).
    results_mcap : bool
        Also write ``results.mcap``.
    chunk_samples : int
        Samples per aligned chunk (memory per belt and channel: 8 bytes each).
    progress : bool, optional
        Show a progress bar on stderr; default when stderr is a terminal.
    prefetch : bool
        Read the recordings in a child process while this one identifies (both cores;
        :class:`monitor.iotools.recording.prefetch.PrefetchingReader`); the outputs are the same.
    self_commissioning : SelfCommissioning, optional
        With a detector: belts without a baseline of their own are judged against their own
        first days (:mod:`monitor.detection.self_commissioning`; the baselines learned are
        written to ``baseline.json``); without it they keep the paper's laws.
    options : dict, optional
        The options of the run as the report's provenance names them (``{name: text}``).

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
    reader = read_recordings(paths, topic_map=topic_map, belt_file=belt_file, belt_config=belt_config,
                             chunk_samples=chunk_samples, temperature_lookahead_s=settings.temperature_max_age_s)
    if prefetch:
        reader = PrefetchingReader(reader)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    final = {name: out_dir / file for name, file in REPLAY_OUTPUTS.items() if results_mcap or name != "results"}
    stage = detector
    if detector is not None and self_commissioning is not None:
        stage = SelfCommissioningStage(detector, self_commissioning)
    identifier = StreamIdentifier(reader, settings, stage)
    drift = RubberDriftTracker()
    digests = None
    if detector is not None:  # the report's provenance names the inputs by digest: computed beside the replay
        pool = ThreadPoolExecutor(1)
        digests = pool.submit(lambda: [file_sha256(p) for p in reader.paths])
        pool.shutdown(wait=False)  # the digest runs on; its result is awaited at the end
    tallies: dict[str, _Tally] = {}
    bar = _progress_bar(sum(u.data_length for scan in reader.scans for u in scan.units), progress)
    reader.on_progress = bar.update if bar is not None else None
    try:
        with ExitStack() as files:
            # the matrix products here are many and small: one BLAS thread each is faster, and the
            # second core reads (prefetch)
            files.enter_context(threadpool_limits(limits=1, user_api="blas"))
            temp = {name: files.enter_context(atomic_output(path)) for name, path in final.items()}
            windows_out = ParquetStream(temp["windows"], detected_windows_schema() if detector else windows_schema())
            rejects_out = ParquetStream(temp["rejects"], rejects_schema())
            results_out = ResultsWriter(temp["results"], metadata=_results_metadata(reader.paths, stage, options)) \
                if results_mcap else None
            try:
                for batch in identifier:
                    if batch.belt_id not in tallies:
                        drift.references[batch.belt_id] = _rubber_reference(stage, batch.belt_id)
                    tallies.setdefault(batch.belt_id, _Tally()).add(batch.windows, batch.rejects)
                    drift.add(batch.windows)
                    windows_out.add(batch.windows)
                    rejects_out.add(batch.rejects)
                    if results_out is not None:
                        results_out.write(batch.windows)
            except BaseException:
                for stream in (windows_out, rejects_out, results_out):
                    if stream is not None:
                        stream.abort()
                raise
            windows_out.close()
            rejects_out.close()
            rubber = drift.finish()
            rubber.to_parquet(temp["drift"], index=False)
            if results_out is not None:
                results_out.write(rubber.rename(columns={"period_start": "t_start", "period_end": "t_end"}),
                                  DRIFT_TOPICS)
                results_out.close()
            detection = stage_entry = verdicts = None
            report = reader.report
            if detector is not None:
                detection = stage.finish()
                described = {b: stage.baseline_for(b).describe() for b in identifier.descriptions}
                counts = {b: {"windows": t.windows, "rejects": t.rejects, "reject_reasons": dict(t.reasons)}
                          for b, t in tallies.items()}
                verdicts = belt_verdicts(detection, described, counts, bin_s=detector.parameters.drift.bin_s,
                                         data_lost=report.data_lost, lost_lines=report.lost_lines())
                learned = stage.baselines if isinstance(stage, SelfCommissioningStage) else None
                provenance = _provenance(reader.paths, digests.result(), described, options)
                stage_entry = write_detection_outputs(out_dir, detection, described, verdicts, provenance, learned,
                                                      rubber)
                final.update({name: out_dir / file for name, file in stage_entry["files"].items()})
                if isinstance(stage, SelfCommissioningStage):
                    stage_entry["self_commissioning"] = {b: asdict(o) for b, o in sorted(stage.outcomes.items())}
            summary = _summary(reader.paths, report, tallies, settings, identifier.peak_buffered_samples,
                               stage_entry, verdicts, final, time.perf_counter() - started)
            temp["summary"].write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
    finally:
        if bar is not None:
            bar.close()
    belts = {belt_id: summary["belts"][belt_id]["counts"] for belt_id in summary["belts"]}
    return ReplayResult(out_dir, final, belts, report, summary, time.perf_counter() - started, detection)


def _progress_bar(total: int, show: bool | None):
    if not (sys.stderr.isatty() if show is None else show):
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="B", unit_scale=True, desc="replay", file=sys.stderr, leave=True)


def _rubber_reference(stage, belt_id: str):
    """The commissioning ratios of the belt's rubber to the laws, when its baseline has them."""
    if stage is None:
        return None
    return getattr(stage.baseline_for(belt_id), "rubber_reference", None)


def _results_metadata(paths, stage, options: dict | None) -> dict[str, str]:
    """The metadata record of ``results.mcap``: the inputs, how belts are judged, the options."""
    judged = ("none (identification only)" if stage is None
              else "own first days where no baseline is given (self-commissioning)"
              if isinstance(stage, SelfCommissioningStage) else "given baselines, else the paper's laws")
    inputs = [{"name": Path(p).name, "bytes": Path(p).stat().st_size} for p in paths]
    return {"inputs": json.dumps(inputs), "baseline": judged, "options": json.dumps(dict(options or {}), sort_keys=True)}


def _provenance(paths, digests, described: dict, options: dict | None) -> dict:
    """What the report names as its origin: when, which version, the inputs, the baselines, the options."""
    return {
        "generated": iso_utc(time.time_ns()),
        "version": __version__,
        "inputs": [{"name": Path(p).name, "bytes": Path(p).stat().st_size, "sha256": d} for p, d in zip(paths, digests)],
        "baselines": {b: {k: d[k] for k in ("kind", "origin", "commissioning") if k in d} for b, d in described.items()},
        "options": dict(options or {}),
    }


def _summary(paths, report: RecordingReport, tallies, settings, peak_buffered, stage_entry, verdicts, final,
             elapsed) -> dict:
    alerts = (stage_entry or {}).get("alerts", {})
    recorded = report.to_dict()
    belts = {}
    for belt_id, belt in recorded["belts"].items():
        tally = tallies.get(belt_id) or _Tally()
        belts[belt_id] = {
            "counts": {
                "windows": tally.windows,
                "rejects": tally.rejects,
                "alerts": int(alerts.get(belt_id, 0)),
                "reject_reasons": dict(sorted(tally.reasons.items())),
            },
            "temperature_flags": dict(sorted(tally.temperature_flags.items())),
            "first_window": iso_utc(tally.first),
            "last_window": iso_utc(tally.last),
            "peak_window_buffer_samples": peak_buffered.get(belt_id, 0),
            **({"verdict": verdicts[belt_id].to_dict()} if verdicts and belt_id in verdicts else {}),
            **belt,
        }
    totals = {key: sum(b["counts"][key] for b in belts.values()) for key in ("windows", "rejects", "alerts")}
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
        "detection": "none" if stage_entry is None else "stage",
        "stage": stage_entry,
        "settings": asdict(settings),
        "outputs": {name: path.name for name, path in final.items()},
        "elapsed_s": round(elapsed, 3),
    }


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
    verdicts = {b: belt["verdict"] for b, belt in s["belts"].items() if "verdict" in belt}
    if verdicts:
        lines.append("verdict:")
    for belt_id, v in verdicts.items():
        lines.append(f"  {belt_id}: {v['headline']}  (evidence {v['evidence']}, {v['evidence_hours']:.1f} h of data; "
                     f"baseline {v['baseline']})")
        lines.append(f"    {v['action']}")
        lines.extend(f"    {text}" for text in v["statements"])
    if result.outputs.get("report"):
        lines.append(f"report: {result.outputs['report']}")
    return "\n".join(lines)
