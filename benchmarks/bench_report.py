"""The maintenance report's cost on a month of one belt: rendering alone, from a replay's outputs.

A 30-day bursty recording of one belt (10-minute bursts every 2 hours at 20 Hz, the bursty case
of :mod:`benchmarks.bench_replay`) is replayed once with default options; its hourly bins,
alerts, rubber drift, verdict and baseline are then rendered into the HTML report ``--repeat``
times (figures, tables, the whole page), the fastest shown (target: at most 0.5 s).

Run: ``python -m benchmarks.bench_report [--quick] [--from DIR] [--repeat N]`` (``--from``: the output
directory of an earlier ``belt-monitor replay``, to skip the simulation and the replay).
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd


def _replay_month(directory: Path, quick: bool = False) -> Path:
    """Simulate the bursty month (3 days if ``quick``) and replay it into ``directory/out``; the output directory."""
    from benchmarks.bench_replay import _cases, _generate
    from pipelines.cli import main as belt_monitor

    mapping = next(m for name, m in _cases(quick=quick) if name.startswith("bursty"))
    recording = _generate(directory, mapping)
    out = directory / "out"
    start = time.perf_counter()
    belt_monitor(["replay", str(recording), "--out", str(out), "--quiet", "--no-results-mcap"])
    print(f"  replayed {recording.name} in {time.perf_counter() - start:.1f} s", flush=True)
    return out


def _inputs(out: Path) -> dict:
    """What the replay handed its report, read back from its files."""
    from monitor.detection import alerts_from_jsonl
    from monitor.iotools.detection_files import read_baselines

    summary = json.loads((out / "summary.json").read_text())
    drift, learned = out / "drift.parquet", out / "baseline.json"
    return {
        "bins": pd.read_parquet(out / "bins.parquet"),
        "alerts": alerts_from_jsonl((out / "alerts.jsonl").read_text()),
        "baselines": {b: bl.describe() for b, bl in read_baselines(learned).items()} if learned.exists() else None,
        "verdicts": {b: v["verdict"] for b, v in summary["belts"].items() if v.get("verdict")},
        "drift": pd.read_parquet(drift) if drift.exists() else None,
    }


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--from", dest="source", type=Path, metavar="DIR", help="outputs of an earlier replay")
    parser.add_argument("--repeat", type=int, default=5, help="renderings; the fastest is shown")
    parser.add_argument("--quick", action="store_true", help="3 days instead of 30")
    args = parser.parse_args(argv)
    from monitor.reports.maintenance import render_maintenance_report

    with tempfile.TemporaryDirectory(prefix="bench-report-") as tmp:
        out = args.source or _replay_month(Path(tmp), args.quick)
        data = _inputs(out)
        belts = sorted(set(data["bins"]["belt_id"]))
        times = []
        for _ in range(max(args.repeat, 1)):
            start = time.perf_counter()
            html = render_maintenance_report(data["bins"], data["alerts"], data["baselines"], verdicts=data["verdicts"],
                                             drift=data["drift"])
            times.append(time.perf_counter() - start)
        days = (data["bins"]["bin_start"].max() - data["bins"]["bin_start"].min()) / pd.Timedelta("1D")
        print(f"report of {len(belts)} belt over {days:.1f} days ({len(data['bins'])} hourly bins, "
              f"{len(data['alerts'])} alerts, {0 if data['drift'] is None else len(data['drift'])} drift days): "
              f"{min(times):.3f} s fastest of {len(times)} (median {sorted(times)[len(times) // 2]:.3f} s), "
              f"{len(html) / 1e3:.0f} kB of HTML  [target: <= 0.5 s]")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
