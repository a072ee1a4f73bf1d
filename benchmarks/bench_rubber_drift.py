"""The rubber's daily ratios to the laws: how well a day determines E_m1, E_m2 and eta_m, against one window.

A bursty campaign (10-minute bursts every 2 h at 20 Hz, M 0.75-1.5 mm and f 0.02-0.12 Hz drawn per
burst, T cycling daily 0-40 degC, 15 N force noise) of a healthy belt, and the same belt degumming
(d = 2 % from the start, dissipation gain 1: truth ratios 0.98, 0.98, 1.02). Printed: the median
relative standard error of the daily ratios (:mod:`monitor.detection.rubber_drift`) beside the
median relative standard error of one window's E_m1, E_m2, eta_m (the single-window inversion),
the coverage of the daily 95 % intervals, and the degumming's daily ratios against their truth.

Run: ``python -m benchmarks.bench_rubber_drift [--quick]`` (quick: 10 days instead of 30).
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from monitor.datasets import Degumming, EvaluationScenario, generate
from monitor.detection.rubber_drift import RATIO_PARAMETERS, RubberDriftTracker
from monitor.physics.laws import CombinedLaw

_SINGLE = {"E_m1": "E_m1_MPa", "E_m2": "E_m2_MPa", "eta_m": "eta_m_MPa_s"}


def campaign(days: float, seed: int, degumming=None):
    return generate(EvaluationScenario(belt_id="bench", days=days, seed=seed, burst_interval_s=7200.0,
                                       burst_duration_s=600.0, degumming=degumming))


def daily(data):
    tracker = RubberDriftTracker(CombinedLaw.from_paper())
    tracker.add(data.windows)
    return tracker.finish()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="10 days instead of 30")
    days = 10.0 if ap.parse_args(argv).quick else 30.0
    started = time.perf_counter()
    healthy = campaign(days, 81)
    simulated = time.perf_counter() - started
    started = time.perf_counter()
    frame = daily(healthy)
    fitted = time.perf_counter() - started
    w = healthy.windows
    print(f"healthy bursty campaign: {days:g} days, {len(w)} accepted windows, {len(frame)} daily periods "
          f"(simulation {simulated:.1f} s, daily fits {fitted:.2f} s)")
    print("| parameter | one window: median relative se | one day: median relative se of the ratio | "
          "daily 95 % intervals holding 1 |")
    print("|---|---|---|---|")
    for p in RATIO_PARAMETERS:
        single = np.median(w[f"{_SINGLE[p]}_se"] / w[_SINGLE[p]].abs())
        ratio, se = frame[f"{p}_ratio"], frame[f"{p}_ratio_se"]
        covered = np.mean(np.abs(ratio - 1.0) < 1.959964 * se)
        print(f"| {p} | {100 * single:.3g} % | {100 * np.median(se):.3g} % | {100 * covered:.0f} % "
              f"({int(np.sum(np.abs(ratio - 1.0) < 1.959964 * se))} of {len(frame)}) |")
    undetermined = frame.note.str.contains("undetermined").sum()
    print(f"periods with a ratio undetermined: {undetermined} of {len(frame)}")

    d, g = 0.02, 1.0
    ramp = Degumming(onset_s=0.0, rate_per_day=1e6, maximum=d, dissipation_gain=g)
    degummed = daily(campaign(min(days, 10.0), 82, ramp)).iloc[1:]  # from day 2: the first burst is at d = 0
    truth = {"E_m1": 1 - d, "E_m2": 1 - d, "eta_m": 1 + g * d}
    print(f"\ndegumming d = {d:g}, g = {g:g} ({len(degummed)} days):")
    for p, value in truth.items():
        z = (degummed[f"{p}_ratio"] - value) / degummed[f"{p}_ratio_se"]
        print(f"  {p}: truth {value:.3f}, daily ratios {degummed[f'{p}_ratio'].mean():.4f} "
              f"(sd {degummed[f'{p}_ratio'].std():.4f}), |z| max {np.abs(z).max():.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
