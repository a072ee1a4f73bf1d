"""Replay at the speed of reading: whole ``belt-monitor replay`` processes against the bare read.

Recordings of one belt at 20 Hz, zstd, packed blocks, as loggers write them (simulated with
``monitor.datasets``):

* **continuous**: 10 days of continuous logging in 10 s blocks, the operating point (M, f)
  changing every hour (17 M samples per channel); also 5 days, to show memory flat in length;
* **bursty**: 30 days of 10-minute bursts every 2 hours in 10 s blocks, M and f new per burst
  (360 bursts, 4.3 M samples per channel);
* **1 s blocks**: 20 M samples per channel of continuous logging in 1 s blocks at one operating
  point (many small messages: the per-message cost of the bare read).

Each is measured in fresh processes:

* **bare**: in-process ``mcap.reader.make_reader(...).iter_messages(log_time_order=False)``,
  ``json.loads`` of each payload and ``base64`` decoding into ``np.frombuffer`` - the least a
  reader must do, nothing else (start-up excluded);
* **read**: :func:`monitor.iotools.recording.read_recordings` alone (aligned chunks), for context;
* **replay**: the whole process ``belt-monitor replay FILE --out DIR`` with default options
  (detection with the paper's laws, report, results.mcap), wall time including start-up;
* **no detection**: the same with ``--no-detection``, for context.

Each measurement runs ``--repeat`` times (default 2; the machine may be shared) and the fastest
run is shown. Ratios are bare seconds / replay seconds (targets: at least 0.5 continuous, 0.3
bursty, 1.0 with 1 s blocks). Peak memory is the high-water mark of the measured process's
resident set (target under 500 MB, flat in the recording's length).

Run: ``python -m benchmarks.bench_replay [--quick] [--keep DIR] [--repeat N]``.
"""
from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

FS = 20.0


def _belt(schedule: dict) -> list:
    return [{"belt_id": "bench", "schedule": {
        "offset_mm": 1.9, "temperature_C": {"daily": {"mean": 20.0, "amplitude": 15.0, "peak": "15:00"}}, **schedule}}]


def _cases(quick: bool) -> list[tuple[str, dict]]:
    """The recordings measured: ``(name, scenario mapping)``; a tenth as long with ``quick``."""
    scale = 0.1 if quick else 1.0
    moving = {"amplitude_mm": {"random": [0.75, 1.5], "per": "1h"}, "frequency_Hz": {"random": [0.02, 0.12], "per": "1h"}}
    per_burst = {"amplitude_mm": {"random": [0.75, 1.5]}, "frequency_Hz": {"random": [0.02, 0.12]}}
    packed = {"sample_rate_hz": FS, "message": "packed", "compression": "zstd"}
    cases = []
    for days in (10 * scale, 5 * scale):
        cases.append((f"continuous {days:g} d", {
            "name": f"continuous-{days:g}d", "start": "2024-01-01T00:00:00Z", "duration": f"{days * 24:g}h",
            "seed": 11, "recording": {**packed, "block_s": 10.0}, "logging": {"mode": "continuous"},
            "belts": _belt(moving)}))
    cases.append((f"bursty {30 * scale:g} d", {
        "name": f"bursty-{30 * scale:g}d", "start": "2024-01-01T00:00:00Z", "duration": f"{30 * scale * 24:g}h",
        "seed": 12, "recording": {**packed, "block_s": 10.0},
        "logging": {"mode": "bursts", "every": "2h", "burst": "10min"}, "belts": _belt(per_burst)}))
    samples = int(20_000_000 * scale)
    cases.append(("1 s blocks", {
        "name": f"blocks-1s-{samples}", "start": "2024-01-01T00:00:00Z", "duration": samples / FS, "seed": 13,
        "recording": {**packed, "block_s": 1.0}, "logging": {"mode": "continuous"},
        "belts": _belt({"amplitude_mm": 1.25, "frequency_Hz": 0.1})}))
    return cases


def _generate(directory: Path, mapping: dict) -> Path:
    from monitor.datasets import Scenario, write_scenario

    path = directory / f"{mapping['name']}.mcap"
    if not path.exists():
        start = time.perf_counter()
        write_scenario(Scenario.from_mapping(mapping), path)
        print(f"  generated {path.name}: {path.stat().st_size / 1e6:.1f} MB in {time.perf_counter() - start:.0f} s",
              flush=True)
    return path


def _child_bare(path: str) -> dict:
    import base64

    import numpy as np
    from mcap.reader import make_reader

    start = time.perf_counter()
    counts = {}
    with open(path, "rb") as handle:
        for _, channel, message in make_reader(handle).iter_messages(log_time_order=False):
            obj = json.loads(message.data)
            if "values_b64" in obj:
                n = np.frombuffer(base64.b64decode(obj["values_b64"]), dtype=obj["dtype"]).size
            elif "values" in obj:
                n = len(obj["values"])
            else:
                n = 1
            counts[channel.topic] = counts.get(channel.topic, 0) + n
    elapsed = time.perf_counter() - start
    return {"seconds": elapsed, "samples": counts.get("/belt/bench/tension", 0)}


def _child_read(path: str) -> dict:
    from monitor.iotools.recording import read_recordings

    start = time.perf_counter()
    reader = read_recordings(path)
    for _ in reader:
        pass
    return {"seconds": time.perf_counter() - start, "samples": reader.report.belts["bench"].samples["tension"]}


def _child_cli(*argv: str) -> dict:
    """``belt-monitor ARGV`` in this process (its peak memory is the command's); the parent times it."""
    from pipelines.cli import main as belt_monitor

    code = belt_monitor(list(argv))
    return {"exit": code}


def _peak_rss_MB() -> float:
    """High-water mark of this process's resident set (``VmHWM``; ``ru_maxrss`` would include
    the memory of the parent the process was forked from)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _run_child(*args: str) -> dict:
    """A measurement in a fresh process: its result, wall time (start-up included) and peak memory."""
    start = time.perf_counter()
    out = subprocess.run([sys.executable, "-m", "benchmarks.bench_replay", "--child", *args],
                         capture_output=True, text=True, check=True)
    result = json.loads(out.stdout.strip().splitlines()[-1])
    result["wall_s"] = time.perf_counter() - start
    return result


def _measure(path: Path, out_dir: Path, repeat: int) -> dict:
    """Each measurement ``repeat`` times in turn (the machine is shared): the fastest run, the largest peak."""
    commands = {
        "bare": ("bare", str(path)),
        "read": ("read", str(path)),
        "replay": ("cli", "replay", str(path), "--out", str(out_dir), "--quiet"),
        "no_detection": ("cli", "replay", str(path), "--out", str(out_dir), "--quiet", "--no-detection"),
    }
    runs = {kind: [] for kind in commands}
    for _ in range(repeat):
        for kind, args in commands.items():
            runs[kind].append(_run_child(*args))
    out = {}
    for kind, results in runs.items():
        best = dict(min(results, key=lambda r: r.get("seconds", r["wall_s"])))
        best["seconds"] = best.get("seconds", best["wall_s"])
        best["peak_MB"] = max(r["peak_MB"] for r in results)
        out[kind] = best
    summary = json.loads((out_dir / "summary.json").read_text())
    out["windows"] = summary["totals"]["windows"]
    return out


def _row(name: str, m: dict) -> str:
    bare = m["bare"]["seconds"]
    return (f"{name:<15} {m['bare']['samples']:>11,d} {m['bytes'] / 1e6:>7.1f} {bare:>7.2f} {m['read']['seconds']:>7.2f} "
            f"{m['no_detection']['seconds']:>8.2f} {m['replay']['seconds']:>8.2f} {bare / m['replay']['seconds']:>6.2f} "
            f"{m['bare']['peak_MB']:>7.0f} {m['replay']['peak_MB']:>7.0f} {m['windows']:>8,d}")


def main(argv: list[str]) -> int:
    if argv and argv[0] == "--child":
        kind, *rest = argv[1:]
        result = {"bare": _child_bare, "read": _child_read, "cli": _child_cli}[kind](*rest)
        result["peak_MB"] = _peak_rss_MB()
        print(json.dumps(result))
        return 0
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="recordings a tenth as long")
    parser.add_argument("--keep", type=Path, help="keep (and reuse) the generated recordings in this directory")
    parser.add_argument("--repeat", type=int, default=2, help="runs of each measurement; the fastest is shown")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="bench-replay-") as tmp:
        directory = args.keep or Path(tmp)
        directory.mkdir(parents=True, exist_ok=True)
        print(f"recordings: 1 belt, {FS:g} Hz, packed blocks, zstd; in {directory}", flush=True)
        results = []
        for name, mapping in _cases(args.quick):
            path = _generate(directory, mapping)
            m = _measure(path, Path(tmp) / f"out-{mapping['name']}", max(args.repeat, 1))
            m["bytes"] = path.stat().st_size
            results.append((name, m))
        print()
        print("bare: in-process mcap read + json + base64 (s); read: monitor.iotools.recording alone;")
        print("replay: the whole process `belt-monitor replay FILE --out DIR` (detection, report, results.mcap);")
        print("no det.: the same with --no-detection; ratio: bare s / replay s; MB: peak resident memory")
        print(f"{'recording':<15} {'samples':>11} {'MB':>7} {'bare s':>7} {'read s':>7} {'no det. s':>8} {'replay s':>8} "
              f"{'ratio':>6} {'bare MB':>7} {'rep. MB':>7} {'windows':>8}")
        for name, m in results:
            print(_row(name, m))
        print()
        targets = {"continuous": 0.5, "bursty": 0.3, "1 s blocks": 1.0}
        for name, m in results:
            target = next(v for k, v in targets.items() if name.startswith(k))
            ratio = m["bare"]["seconds"] / m["replay"]["seconds"]
            print(f"{name}: ratio {ratio:.2f} (target >= {target}), peak memory {m['replay']['peak_MB']:.0f} MB "
                  f"(target < 500 MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
