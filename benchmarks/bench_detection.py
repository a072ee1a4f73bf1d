"""Degumming detection on simulated belts: false alarms, detection times, causes, an oracle.

Every belt is commissioned on its own healthy week (the seven days before its evaluation
period, its own noise) and then evaluated on 30 days of hourly 5-minute bursts, M and f drawn
across the laws' domain, temperature cycling daily within 0-40 degC, 15 N force noise
(``monitor.evaluation``: window-level simulation through the physics core):

(a) healthy: counts of watch / warning / alarm episodes (target: no warning, no alarm);
(b) degumming from day 10, loss growing linearly to 5 % by day 20: the first warning and the
    first alarm (when the evidence was complete, ``t_raised``) and the loss then (targets:
    warning before 1 %, alarm before 2 %), with the cause;
(c) a naive detector on the same data: a fixed threshold on the raw hourly static stiffness
    (no M/f/T compensation), set either at the drop that 2 % degumming causes or at 3
    commissioning standard deviations: its false alarms on (a) and its detection on (b);
(d) the delay of the first warning and alarm against an oracle CUSUM that knows the true
    post-change mean of every bin (the log-likelihood-ratio CUSUM with the true shift, on the
    same bin statistics, same thresholds): their ratio (target at most 1.5);
(e) a 3 % load-cell gain error from day 10 (cause must be ``calibration``, not
    ``degumming``) and a week of noisy (150 N), gappy data from day 10 (cause
    ``data_quality``).

It also prints the speed of detection (windows per second).

Run: ``python -m benchmarks.bench_detection [--quick]`` (quick: 16 days, onset day 4).
"""
from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np
import pandas as pd

from monitor.baseline import fit_baseline
from monitor.deviation import OBSERVABLES, times_ns
from monitor.detection import Detector, DetectionParameters
from monitor.evaluation import DAY_S, DataFault, Degumming, EvaluationScenario, GainError, generate

START = pd.Timestamp("2024-03-01T00:00:00+00:00")


def commissioned(belt_id: str, seed: int, days: float, **conditions):
    """Commission a belt on its healthy week, then generate its evaluation period."""
    base = EvaluationScenario(belt_id=belt_id, start=(START - pd.Timedelta(days=7)).isoformat(), days=7, seed=seed)
    com = generate(base)
    baseline = fit_baseline(com.windows, belt=None, rejects=com.rejects)
    scenario = replace(base, start=START.isoformat(), days=days, seed=seed + 1000, **conditions)
    return com, baseline, scenario, generate(scenario)


def first(alerts, levels):
    hits = [a for a in alerts if a.level in levels]
    return min(hits, key=lambda a: a.t_raised) if hits else None


def days_since_start(iso: str) -> float:
    return (pd.Timestamp(iso) - START).total_seconds() / DAY_S


def naive(commissioning_windows: pd.DataFrame, windows: pd.DataFrame, threshold_drop: float | None, bin_s: float):
    """Hourly mean raw static stiffness against a fixed threshold below the commissioning mean."""
    def hourly(frame):
        k = np.log(frame["a0_N"].to_numpy() / frame["offset_mm"].to_numpy())
        bins = np.floor(times_ns(frame["t_start"]) / (bin_s * 1e9)).astype(np.int64)
        s = pd.Series(k).groupby(bins).mean()
        return s

    ref = hourly(commissioning_windows)
    drop = threshold_drop if threshold_drop is not None else 3 * ref.std()
    values = hourly(windows)
    alarms = values[values < ref.mean() - drop]
    return drop, alarms


def oracle_delay(bins: pd.DataFrame, truth: pd.DataFrame, threshold: float, bin_s: float):
    """First bin end at which the LLR CUSUM with the true shift of every bin crosses ``threshold``."""
    tb = np.floor(times_ns(truth["t"]) / (bin_s * 1e9)).astype(np.int64)
    true_change = pd.Series(
        (truth["true_dev_static_stiffness"].to_numpy() + truth["true_dev_dynamic_stiffness"].to_numpy()) / 2, index=tb
    ).groupby(level=0).mean()
    b = np.floor(times_ns(bins["bin_start"]) / (bin_s * 1e9)).astype(np.int64)
    S = 0.0
    for i in range(len(bins)):
        z, se = bins["z"].iloc[i], bins["stiffness_change_se"].iloc[i]
        if not np.isfinite(z):
            continue
        delta = -true_change.get(b[i], 0.0) / se  # true mean of -z: positive for softening
        S = max(0.0, S + delta * (-z) - delta**2 / 2)
        if S >= threshold:
            return bins["t_last"].iloc[i]
    return None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="16 days with the change from day 4")
    args = ap.parse_args(argv)
    days, onset = (16.0, 4.0) if args.quick else (30.0, 10.0)
    params = DetectionParameters()
    bin_s = params.drift.bin_s
    ramp = Degumming(onset_day=onset, ramp_days=10.0, final_loss=0.05)
    cases = {
        "a_healthy": ("belt-healthy", 11, {}),
        "b_degumming": ("belt-degumming", 21, {"degumming": ramp}),
        "e_gain": ("belt-gain", 31, {"gain_error": GainError(onset, 0.03)}),
        "e_bad_data": ("belt-bad-data", 41, {"data_fault": DataFault(onset, 7.0)}),
    }
    print(f"scenarios: {days:g} days of hourly 5-min bursts at 20 Hz, 15 N noise, each belt commissioned on its own healthy week")
    results, commissioning = {}, {}
    gen_s = det_s = n_windows = 0.0
    for key, (belt_id, seed, cond) in cases.items():
        t0 = time.perf_counter()
        com, baseline, scenario, data = commissioned(belt_id, seed, days, **cond)
        t1 = time.perf_counter()
        res = Detector({belt_id: baseline}, params).process(data.windows, data.rejects)
        t2 = time.perf_counter()
        gen_s += t1 - t0
        det_s += t2 - t1
        n_windows += len(data.windows)
        results[key] = (baseline, scenario, data, res)
        commissioning[key] = com
        cv = baseline.commissioning.cross_validation
        print(f"  {key}: {len(data.windows)} windows, {len(data.rejects)} rejects; baseline degrees "
              f"{[cv[o]['degree'] for o in OBSERVABLES]}, spread % {np.round(100 * np.sqrt(np.diag(baseline.spread)), 4).tolist()}")
    print(f"detection speed: {n_windows / det_s:,.0f} windows/s ({det_s:.1f} s for {n_windows:,.0f} windows; "
          f"generation {gen_s:.1f} s)")

    def episodes(res, level):
        return sum(a.level == level for a in res.alerts)

    _, _, data_a, res_a = results["a_healthy"]
    print("\n(a) healthy 30 days:" if not args.quick else "\n(a) healthy:")
    print(f"    episodes: watch {episodes(res_a, 'watch')}, warning {episodes(res_a, 'warning')}, alarm {episodes(res_a, 'alarm')}"
          f"  [target: no warning, no alarm] max CUSUM {res_a.bins[['cusum_softening', 'cusum_stiffening']].max().max():.2f}, "
          f"bin z: mean {res_a.bins.z.mean():+.3f}, sd {res_a.bins.z.std():.3f}")

    baseline_b, scen_b, data_b, res_b = results["b_degumming"]
    print("\n(b) degumming from day %g, linear to 5 %% by day %g:" % (onset, onset + 10))
    for name, levels, target in (("warning", ("warning", "alarm"), 0.01), ("alarm", ("alarm",), 0.02)):
        a = first(res_b.alerts, levels)
        if a is None:
            print(f"    first {name}: none  [target: before {100 * target:g} %]")
            continue
        day = days_since_start(a.t_raised)
        loss = float(ramp.loss(day))
        ok = "ok" if loss < target else "MISSED TARGET"
        print(f"    first {name}: {a.t_raised} (day {day:.3f}, {24 * (day - onset):.1f} h after onset), loss {100 * loss:.3f} %, "
              f"cause {a.cause}  [target: before {100 * target:g} %: {ok}]")
    causes_b = sorted({a.cause for a in res_b.alerts})
    print(f"    causes of all alerts: {causes_b}")
    last = res_b.alerts[-1].evidence["latest"]
    print(f"    at the end: stiffness {last.get('stiffness_change_percent')} % (se {last.get('stiffness_change_se_percent')}), "
          f"loss factor {last.get('loss_factor_change_percent')} % (se {last.get('loss_factor_change_se_percent')}), "
          f"rubber stiffness loss: mean since the change began {last.get('rubber_stiffness_loss_percent')} % (truth "
          f"{100 * float(np.mean(ramp.loss(np.linspace(onset, days, 2001)))):.2f} %), current (EWMA) "
          f"{last.get('current_rubber_stiffness_loss_percent')} % (truth {100 * float(ramp.loss(days)):.2f} %)")

    com_a, com_b = commissioning["a_healthy"], commissioning["b_degumming"]
    print("\n(c) naive detector (fixed threshold on the raw hourly static stiffness, no M/f/T compensation):")
    share = float(np.nanmedian(res_b.bins["rubber_share"]))
    for label, drop in (("at the 2 % degumming drop", 0.02 * share), ("at 3 commissioning sd", None)):
        d_a, alarms_a = naive(com_a.windows, data_a.windows, drop, bin_s)
        d_b, alarms_b = naive(com_b.windows, data_b.windows, drop, bin_s)
        after = alarms_b[alarms_b.index * bin_s >= START.value / 1e9 + onset * DAY_S]
        first_b = (f"day {(after.index[0] * bin_s - START.value / 1e9) / DAY_S:.2f}" if len(after) else "never")
        print(f"    threshold {label} ({100 * d_a:.2f} % below the commissioning mean): false alarms on (a) "
              f"{len(alarms_a)} of {len(res_a.bins)} hours; first alarm on (b) after the onset: {first_b}")

    print("\n(d) detection delay against an oracle CUSUM knowing the true post-change mean:")
    onset_ts = START + pd.Timedelta(days=onset)
    for name, levels, h in (("warning", ("warning", "alarm"), params.threshold.thresholds[1]),
                            ("alarm", ("alarm",), params.threshold.thresholds[2])):
        a = first(res_b.alerts, levels)
        t_oracle = oracle_delay(res_b.bins, data_b.truth, h, bin_s)
        crossed = res_b.bins.loc[res_b.bins["cusum_softening"] >= h, "t_last"]
        if a is None or t_oracle is None or crossed.empty:
            print(f"    {name}: not detected (ours {a}, oracle {t_oracle})")
            continue
        hours = lambda t: (pd.Timestamp(t) - onset_ts).total_seconds() / 3600  # noqa: E731
        ours, tracker, best = hours(a.t_raised), hours(crossed.iloc[0]), hours(t_oracle)
        print(f"    {name} (h = {h:g}): oracle {best:.2f} h; our CUSUM crosses at {tracker:.2f} h (ratio {tracker / best:.2f}); "
              f"our alert (with persistence) at {ours:.2f} h, ratio {ours / best:.2f}  [target <= 1.5]")

    fault_end = onset_ts + pd.Timedelta(days=7)
    for key, expected in (("e_gain", "calibration"), ("e_bad_data", "data_quality")):
        _, scen, data, res = results[key]
        label = f"3 % gain error from day {onset:g}" if key == "e_gain" else f"noisy, gappy week from day {onset:g}"
        during = [a for a in res.alerts if key == "e_gain" or onset_ts <= pd.Timestamp(a.t_raised) < fault_end]
        causes = sorted({a.cause for a in during})
        verdict = "ok" if causes == [expected] else "CHECK"
        scope = "" if key == "e_gain" else " raised during the bad week"
        print(f"\n(e) {label}: causes of the alerts{scope} {causes} [expected only {expected!r}: {verdict}]")
        for a in res.alerts:
            print(f"    {a.level:8s} {a.cause:13s} raised {a.t_raised[:16]}, last {a.t_last[:16]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
