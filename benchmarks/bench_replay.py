"""Replay throughput and memory: bare MCAP read + decode against the full replay.

For each message shape (packed blocks, JSON blocks, scalars) a continuous recording of one belt
is simulated (``monitor.datasets.scenario``, 20 Hz, 1 s blocks, zstd), then measured in fresh processes:

* **bare**: ``mcap.reader.make_reader(...).iter_messages(log_time_order=False)``, ``json.loads``
  of each payload and, for packed blocks, ``base64`` decoding into ``np.frombuffer`` - the least a
  reader must do, nothing else;
* **read**: :func:`monitor.iotools.recording.read_recordings` alone (aligned chunks), for context;
* **replay**: :func:`pipelines.replay.replay` - reading, alignment, windows, quality gates,
  identification, ``windows.parquet``, ``rejects.parquet``, ``results.mcap``, ``summary.json``;
* **+detect**: the same with the detection stage, as ``belt-monitor replay`` runs by default
  (the paper's laws: deviations, drift, risk, alerts, the report).

Each measurement runs ``--repeat`` times (default 2; the machine may be shared) and the fastest
run is shown. Throughputs are samples per channel per second; the ratio is replay / bare (target: at least
0.5 on packed blocks). Peak memory is the high-water mark of the measuring process's resident set; packed
blocks are measured at two recording lengths to show that it does not grow with the length
(target: under 500 MB at both). The full run uses 20 million samples per channel for packed
blocks (11.6 days at 20 Hz); JSON blocks and scalars, much bigger and slower per sample, are
measured on shorter recordings (printed).

Run: ``python -m benchmarks.bench_replay [--quick] [--keep DIR]``.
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


def _scenario(samples: int, message: str):
    from monitor.datasets import Scenario

    return Scenario.from_mapping({
        "name": f"bench-{message}-{samples}",
        "start": "2024-01-01T00:00:00Z",
        "duration": samples / FS,
        "seed": 11,
        "recording": {"sample_rate_hz": FS, "message": message, "block_s": 1.0, "compression": "zstd"},
        "logging": {"mode": "continuous"},
        "belts": [{
            "belt_id": "bench",
            "schedule": {
                "amplitude_mm": 1.25, "frequency_Hz": 0.1, "offset_mm": 1.9,
                "temperature_C": {"daily": {"mean": 20.0, "amplitude": 15.0, "peak": "15:00"}},
            },
        }],
    })


def _bursty(days: float) -> str:
    """Generation and replay time of a bursty scenario like the detection evaluation's (one belt)."""
    from monitor.datasets import Scenario, write_scenario
    from pipelines.replay import replay

    scenario = Scenario.from_mapping({
        "name": "bursty", "start": "2024-01-01T00:00:00Z", "duration": f"{days}d", "seed": 12,
        "recording": {"sample_rate_hz": FS, "message": "packed"},
        "logging": {"mode": "bursts", "every": "1h", "burst": "5min"},
        "belts": [{"belt_id": "b1", "schedule": {
            "amplitude_mm": {"random": [0.75, 1.5]}, "frequency_Hz": {"random": [0.02, 0.12]}, "offset_mm": 1.9,
            "temperature_C": {"daily": {"mean": 20.0, "amplitude": 20.0, "peak": "15:00"}}}}],
    })
    with tempfile.TemporaryDirectory(prefix="bench-bursty-") as tmp:
        start = time.perf_counter()
        path, _ = write_scenario(scenario, Path(tmp) / "bursty.mcap")
        generated = time.perf_counter() - start
        start = time.perf_counter()
        result = replay(path, Path(tmp) / "out", progress=False)
        replayed = time.perf_counter() - start
    return (f"{days:g}-day bursty scenario (5 min every hour, {FS:g} Hz, M and f random, T daily 0-40 degC): "
            f"generation {generated:.1f} s, replay {replayed:.1f} s, {result.windows:,d} windows, "
            f"{result.rejects:,d} rejects")


def _generate(directory: Path, samples: int, message: str) -> Path:
    from monitor.datasets import write_scenario

    path = directory / f"bench-{message}-{samples}.mcap"
    if not path.exists():
        start = time.perf_counter()
        write_scenario(_scenario(samples, message), path)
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


def _child_replay(path: str, out: str) -> dict:
    from pipelines.replay import replay

    start = time.perf_counter()
    result = replay(path, out, progress=False)
    elapsed = time.perf_counter() - start
    belt = result.report.belts["bench"]
    return {"seconds": elapsed, "samples": belt.samples["tension"], "windows": result.windows,
            "rejects": result.rejects, "peak_buffered_samples": belt.peak_buffered_samples}


def _child_replay_detect(path: str, out: str) -> dict:
    from monitor.detection import Detector
    from pipelines.replay import replay

    start = time.perf_counter()
    result = replay(path, out, progress=False, detector=Detector())
    return {"seconds": time.perf_counter() - start, "samples": result.report.belts["bench"].samples["tension"]}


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
    out = subprocess.run([sys.executable, "-m", "benchmarks.bench_replay", "--child", *args],
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _measure(path: Path, out_dir: Path, repeat: int) -> dict:
    """Each measurement ``repeat`` times in turn (the machine is shared): the fastest run, the largest peak."""
    runs = {"bare": [], "read": [], "replay": [], "detect": []}
    for _ in range(repeat):
        runs["bare"].append(_run_child("bare", str(path)))
        runs["read"].append(_run_child("read", str(path)))
        runs["replay"].append(_run_child("replay", str(path), str(out_dir)))
        runs["detect"].append(_run_child("detect", str(path), str(out_dir)))
    out = {}
    for kind, results in runs.items():
        best = dict(min(results, key=lambda r: r["seconds"]))
        best["peak_MB"] = max(r["peak_MB"] for r in results)
        out[kind] = best
    return out


def _row(shape: str, m: dict) -> str:
    n = m["replay"]["samples"]
    rate = {kind: m[kind]["samples"] / m[kind]["seconds"] for kind in ("bare", "read", "replay", "detect")}
    return (f"{shape:<7} {n:>11,d} {m['bare']['seconds']:>7.1f} {rate['bare']:>10,.0f} {rate['read']:>10,.0f} "
            f"{m['replay']['seconds']:>7.1f} {rate['replay']:>10,.0f} {rate['replay'] / rate['bare']:>6.2f} "
            f"{rate['detect']:>10,.0f} {rate['detect'] / rate['bare']:>6.2f} "
            f"{m['bare']['peak_MB']:>7.0f} {m['replay']['peak_MB']:>7.0f} {m['detect']['peak_MB']:>7.0f} "
            f"{m['replay']['windows']:>8,d}")


def main(argv: list[str]) -> int:
    if argv and argv[0] == "--child":
        kind, *rest = argv[1:]
        result = {"bare": _child_bare, "read": _child_read, "replay": _child_replay,
                  "detect": _child_replay_detect}[kind](*rest)
        result["peak_MB"] = _peak_rss_MB()
        print(json.dumps(result))
        return 0
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smaller recordings (2M packed samples)")
    parser.add_argument("--keep", type=Path, help="keep (and reuse) the generated recordings in this directory")
    parser.add_argument("--repeat", type=int, default=2, help="runs of each measurement; the fastest is shown")
    args = parser.parse_args(argv)
    packed = 2_000_000 if args.quick else 20_000_000
    cases = [
        ("packed", "packed", packed),
        ("packed", "packed", packed // 2),
        ("block", "block", packed // 10),
        ("scalar", "scalar", packed // 100),
    ]
    with tempfile.TemporaryDirectory(prefix="bench-replay-") as tmp:
        directory = args.keep or Path(tmp)
        directory.mkdir(parents=True, exist_ok=True)
        print(f"recordings: 1 belt, {FS:g} Hz, 1 s blocks, zstd, continuous; in {directory}", flush=True)
        results = []
        for shape, message, samples in cases:
            path = _generate(directory, samples, message)
            results.append((shape, _measure(path, Path(tmp) / f"out-{message}-{samples}", max(args.repeat, 1))))
        print()
        print("samples per channel; rates in samples per channel per second; MB: peak resident memory")
        print("bare: mcap reader + json + base64; read: monitor.iotools.recording alone (aligned chunks); replay: everything;")
        print("+det: replay with detection (the CLI's default); ratios against bare")
        print(f"{'shape':<7} {'samples':>11} {'bare s':>7} {'bare/s':>10} {'read/s':>10} {'replay s':>7} {'replay/s':>10} "
              f"{'ratio':>6} {'+det/s':>10} {'ratio':>6} {'bare MB':>7} {'rep. MB':>7} {'det. MB':>7} {'windows':>8}")
        for shape, m in results:
            print(_row(shape, m))
        long, short = results[0][1], results[1][1]
        print()
        bare_rate = long['bare']['samples'] / long['bare']['seconds']
        print(f"packed ratio replay/bare: {long['replay']['samples'] / long['replay']['seconds'] / bare_rate:.2f} (target >= 0.5); "
              f"with detection {long['detect']['samples'] / long['detect']['seconds'] / bare_rate:.2f}")
        print(f"replay peak memory: {long['replay']['peak_MB']:.0f} MB at {long['replay']['samples']:,d} samples, "
              f"{short['replay']['peak_MB']:.0f} MB at {short['replay']['samples']:,d} (target < 500 MB, flat)")
        print(f"samples buffered at most by the reader: {long['replay']['peak_buffered_samples']:,d} and "
              f"{short['replay']['peak_buffered_samples']:,d}")
        print(_bursty(7 if args.quick else 30))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
