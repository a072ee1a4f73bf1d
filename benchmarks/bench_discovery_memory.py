"""Peak memory of ``belt-monitor discover`` on a lab CSV of a million rows.

The CSV holds the bursts of :mod:`benchmarks.bench_discovery_speed` (ten minutes at 20 Hz each,
frequency, amplitude and temperature in turn, 15 N of force noise), 84 of them: 1,008,084 rows
of ``time_s, displacement_mm, tension_N, temperature_C, run``. The command runs in a child
process; its peak resident set size (``getrusage`` of the children, as ``/usr/bin/time -v``
reports it) and wall time are printed. Target: a peak of at most about 500 MB.

Run: ``python -m benchmarks.bench_discovery_memory [--quick] [--bursts N] [--keep DIR]``.
"""
from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd

from benchmarks.bench_discovery_speed import programme
from monitor.datasets.discovery import simulate_recording


def write_csv(path: Path, bursts: int) -> int:
    """The lab CSV of ``bursts`` bursts; returns its number of rows."""
    record = simulate_recording(noise_N=15.0, seed=3, programme=programme(bursts), sample_rate_Hz=20.0,
                                rest_s=3000.0).record
    frame = pd.concat([pd.DataFrame({"time_s": r.t_s, "displacement_mm": r.displacement_mm, "tension_N": r.force_N,
                                     "temperature_C": r.temperature_C, "run": r.run_id}) for r in record.runs])
    frame.to_csv(path, index=False, float_format="%.6f")
    return len(frame)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bursts", type=int, default=84, help="bursts of 12,001 rows (default 84: a million rows)")
    parser.add_argument("--keep", type=Path, help="write the CSV and the output here (default: a temporary folder)")
    parser.add_argument("--quick", action="store_true", help="a tenth of the rows (8 bursts)")
    args = parser.parse_args(argv)
    if args.quick:
        args.bursts = 8
    with tempfile.TemporaryDirectory() as tmp:
        folder = args.keep or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        csv = folder / "lab.csv"
        rows = write_csv(csv, args.bursts)
        print(f"{csv}: {rows:,} rows, {csv.stat().st_size / 1e6:.0f} MB")
        command = [sys.executable, "-m", "monitor", "discover", str(csv), "--out", str(folder / "out")]
        start = time.perf_counter()
        done = subprocess.run(command, capture_output=True, text=True, check=False)
        wall = time.perf_counter() - start
        peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024  # kB on Linux
        print(done.stdout.strip() or done.stderr.strip())
        print(f"exit {done.returncode}; wall {wall:.1f} s; peak resident memory {peak_mb:.0f} MB")
        return int(done.returncode != 0 or peak_mb > 500)


if __name__ == "__main__":
    raise SystemExit(main())
