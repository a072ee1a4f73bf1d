"""Fleet scale: a job over ten belts with a day each, on the local engine and on Dask.

Ten recordings (one belt-day each: continuous logging at 10 Hz, 864,000 samples per channel)
are processed by ``run_job`` into a fresh store with (a) the local engine, (b) a local dask
cluster of 1 worker and (c) of 2 workers; files and then belts (detection) are the engine's
tasks. Printed: wall time of each, the speed-up over the local engine, the cluster start-up
time, the per-file overhead of each engine (wall time of the file phase minus the tasks' own
time over the workers, per file) and the detection phase. The stores must be identical.

Run: ``python -m benchmarks.bench_jobs [--quick]`` (``--quick``: 4 belts, 2 hours each).
"""
from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

import pandas as pd

from monitor.datasets import Scenario, write_scenario
from monitor.store import ResultsStore
from pipelines.engines import DaskEngine, LocalEngine
from pipelines.job import process_file, run_job
from pipelines.jobspec import load_job_spec


def belt_day(belt: int, duration: str) -> dict:
    return {
        "name": f"belt{belt}", "start": "2024-03-01T00:00:00Z", "duration": duration, "seed": 100 + belt,
        "recording": {"sample_rate_hz": 10.0, "message": "packed", "dtype": "float32", "block_s": 2.0,
                      "compression": "zstd", "chunk_kib": 256, "temperature_every_s": 60.0},
        "logging": {"mode": "continuous"},
        "belts": [{"belt_id": f"belt-{belt:02d}",
                   "noise": {"tension_N": 15.0, "displacement_mm": 0.002, "temperature_C": 0.05},
                   "schedule": {"amplitude_mm": {"random": [0.75, 1.5], "per": "30min"},
                                "frequency_Hz": {"random": [0.04, 0.12], "per": "30min"},
                                "offset_mm": 1.9, "temperature_C": {"daily": {"mean": 20.0, "amplitude": 15.0, "peak": "15:00"}}}}],
    }


class TimedEngine:
    """Wraps an engine: times its file phase (``process_file``) and its detection phase."""

    def __init__(self, inner):
        self.inner = inner
        self.map_s = self.task_s = self.detect_s = 0.0
        self.n = 0

    def map(self, func, *iterables, progress=None):
        start = time.perf_counter()
        out = self.inner.map(func, *iterables, progress=progress)
        elapsed = time.perf_counter() - start
        if func is process_file:
            self.map_s, self.task_s, self.n = elapsed, sum(o.elapsed_s for o in out), len(out)
        else:
            self.detect_s = elapsed
        return out

    def close(self):
        self.inner.close()


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    n_belts, duration = (4, "2h") if args.quick else (10, "1d")
    with tempfile.TemporaryDirectory(prefix="bench-jobs-") as tmp:
        tmp = Path(tmp)
        inputs = tmp / "in"
        start = time.perf_counter()
        for b in range(n_belts):
            write_scenario(Scenario.from_mapping(belt_day(b, duration)), inputs / f"belt-{b:02d}.mcap")
        for p in inputs.glob("*.truth.parquet"):
            p.unlink()
        print(f"{n_belts} belts x {duration} at 10 Hz continuous; generated in {time.perf_counter() - start:.1f} s "
              f"({os.cpu_count()} cores)")
        results = {}
        for label, make in (("local", LocalEngine), ("dask, 1 worker", lambda: DaskEngine(workers=1)),
                            ("dask, 2 workers", lambda: DaskEngine(workers=2))):
            root = tmp / label.replace(" ", "").replace(",", "-")
            root.mkdir()
            (root / "job.toml").write_text(f'[job]\nname = "bench"\ninputs = ["{inputs}"]\nstore = "store"\n')
            t0 = time.perf_counter()
            engine = TimedEngine(make())
            startup = time.perf_counter() - t0
            t1 = time.perf_counter()
            report = run_job(load_job_spec(root / "job.toml"), engine=engine, progress=False)
            wall = time.perf_counter() - t1
            engine.close()
            workers = 2 if "2" in label else 1
            overhead = (engine.map_s - engine.task_s / workers) / engine.n
            results[label] = (wall, startup, overhead, engine.task_s, engine.detect_s, report.windows)
            store = ResultsStore(root / "store")
            results[label] += (store.read("windows").sort_values(["belt_id", "t_start"]).reset_index(drop=True),)
        base = results["local"][0]
        print("wall: the job run (files, detection per belt, commit); tasks: the files' own time, summed;")
        print("detect: the detection phase (one task per belt); overhead: file phase minus tasks/workers, per file")
        print(f"{'engine':<17}{'wall s':>8}{'speed-up':>10}{'start-up s':>12}{'overhead/file s':>17}{'tasks s':>9}"
              f"{'detect s':>10}{'windows':>9}")
        for label, (wall, startup, overhead, task_s, detect_s, windows, _) in results.items():
            print(f"{label:<17}{wall:>8.1f}{base / wall:>10.2f}{startup:>12.1f}{overhead:>17.3f}{task_s:>9.1f}"
                  f"{detect_s:>10.1f}{windows:>9}")
        ref = results["local"][-1]
        for label, value in results.items():
            pd.testing.assert_frame_equal(ref, value[-1])
        print("stores identical across engines: yes")
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
