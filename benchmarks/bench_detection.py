"""Degumming detection on simulated belts: false alarms, detection times, causes, an oracle.

Every belt is commissioned on its own healthy week (the seven days before its evaluation
period, its own noise) and then evaluated on 30 days of hourly 5-minute bursts at 20 Hz, M and
f drawn across the laws' domain, temperature cycling daily within 0-40 degC, 15 N force noise.
Two sources of data (``--source``):

* ``scenario`` (default): the replay issue's scenarios - MCAP recordings written by
  :func:`monitor.datasets.scenario.write_scenario`, replayed by :func:`pipelines.replay.replay` with the
  detector (:class:`monitor.detection.Detector`), exactly as ``belt-monitor replay
  --baseline`` runs;
* ``synthetic``: the window-level generator :mod:`monitor.datasets.evaluation` (same physics core, no
  MCAP), faster.

Figures:

(a) healthy: counts of watch / warning / alarm episodes (target: no warning, no alarm);
(b) degumming from day 10, loss growing linearly to 5 % by day 20: the first warning and the
    first alarm (when the evidence was complete, ``t_raised``) and the loss then (targets:
    warning before 1 %, alarm before 2 %), with the cause;
(c) a naive detector on the same data: a fixed threshold on the raw hourly static stiffness
    (no M/f/T compensation), set either at the drop that 2 % degumming causes or at 3
    commissioning standard deviations: its false alarms on (a) and its detection on (b);
(d) the delay of the first warning and alarm against an oracle CUSUM that knows the true
    post-change mean of every bin: the log-likelihood-ratio CUSUM with each bin's true shift
    ``delta`` (in bin standard errors) on the same bin statistics. Its sum is on another scale
    than ours (``k = 1``: for ``delta = 2`` it is twice ours), so it is compared at an equal
    in-control false-alarm rate: its threshold gives it, by Siegmund's approximation, the
    in-control average run length of our CUSUM at our threshold, for the shift it tracks at its
    crossing (solved to a fixed point); the ratio of the delays (target at most 1.5);
(e) a 3 % load-cell gain error from day 10 (cause must be ``calibration``, not
    ``degumming``) and a week of noisy (150 N), gappy data from day 10 (cause
    ``data_quality``).

It also prints the speed of detection (windows per second), for the evaluation windows and for
one batch four times as long (equal rates: the work is linear in the batch).

Run: ``python -m benchmarks.bench_detection [--quick] [--source scenario|synthetic]``
(quick: 16 days, onset day 4).
"""
from __future__ import annotations

import argparse
import math
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pandas as pd

from monitor.datasets import DAY_S, Degumming, EvaluationScenario, Fault, generate
from monitor.detection import (
    DETECTION_COLUMNS,
    OBSERVABLES,
    DetectionParameters,
    Detector,
    alerts_from_jsonl,
    fit_baseline,
    whole_belt_log,
)
from monitor.physics.description import BeltDescription
from monitor.physics.laws import CombinedLaw
from monitor.physics.model import StandardLinearSolidArray
from monitor.times import times_ns

START = pd.Timestamp("2024-03-01T00:00:00+00:00")
BAD_NOISE_N = 150.0


@dataclass
class Case:
    """One belt: commissioning, evaluation data, detection result, and its truth per bin."""

    baseline: object
    commissioning_windows: pd.DataFrame
    windows: pd.DataFrame
    bins: pd.DataFrame
    alerts: list
    true_change: pd.Series  # mean true log change of the two stiffnesses, per bin index
    detect_s: float  # detection alone, on the evaluation windows
    data_s: float  # simulation, commissioning and baseline fit
    replay_s: float | None  # the evaluation replay with detection (scenario source only)
    inputs: pd.DataFrame  # the evaluation windows as detection receives them


def bin_index(times, bin_s: float) -> np.ndarray:
    return np.floor(times_ns(times) / (bin_s * 1e9)).astype(np.int64)


# --- the synthetic source ---------------------------------------------------------------------

def synthetic_case(belt_id, seed, days, conditions, params) -> Case:
    t0 = time.perf_counter()
    base = EvaluationScenario(belt_id=belt_id, start=(START - pd.Timedelta(days=7)).isoformat(), days=7, seed=seed)
    com = generate(base)
    baseline = fit_baseline(com.windows, rejects=com.rejects, bin_s=params.drift.bin_s)
    kw = {}
    if "degumming" in conditions:
        kw["degumming"] = conditions["degumming"]
    faults = []
    if "gain" in conditions:
        onset, gain = conditions["gain"]
        faults.append(Fault.of("gain", start_s=onset * DAY_S, gain=gain))
    if "bad" in conditions:
        start_day, length = conditions["bad"]
        faults += [Fault.of("noise", start_day * DAY_S, length * DAY_S, "tension", std=BAD_NOISE_N),
                   Fault.of("dropout", start_day * DAY_S, length * DAY_S, "both", loss_probability=0.3,
                            gap_probability=0.5)]
    kw["faults"] = tuple(faults)
    data = generate(replace(base, start=START.isoformat(), days=days, seed=seed + 1000, **kw))
    t1 = time.perf_counter()
    res = Detector({belt_id: baseline}, params).process(data.windows, data.rejects)
    t2 = time.perf_counter()
    truth = data.truth
    change = (truth["true_dev_static_stiffness"] + truth["true_dev_dynamic_stiffness"]) / 2
    true_change = pd.Series(change.to_numpy(), index=bin_index(truth["t"], params.drift.bin_s)).groupby(level=0).mean()
    return Case(baseline, com.windows, res.windows, res.bins, list(res.alerts), true_change, t2 - t1, t1 - t0, None,
                data.windows)


# --- the scenario source (MCAP recordings through the replay) ----------------------------------

def scenario_mapping(belt_id: str, start: pd.Timestamp, days: float, seed: int, conditions: dict) -> dict:
    belt = {
        "belt_id": belt_id,
        "noise": {"tension_N": 15.0, "displacement_mm": 0.001, "temperature_C": 0.05},
        "schedule": {"amplitude_mm": {"random": [0.75, 1.5]}, "frequency_Hz": {"random": [0.02, 0.12]},
                     "offset_mm": 1.9, "temperature_C": {"daily": {"mean": 20.0, "amplitude": 19.5, "peak": "15:00"}}},
        "faults": [],
    }
    if "degumming" in conditions:
        deg = conditions["degumming"]
        belt["degumming"] = {"onset": deg.onset_s, "rate_per_day": deg.rate_per_day, "max": deg.maximum,
                             "dissipation_gain": deg.dissipation_gain}
    if "gain" in conditions:
        onset, gain = conditions["gain"]
        belt["faults"].append({"kind": "gain", "start": onset * DAY_S, "gain": gain})
    if "bad" in conditions:
        start_day, length = conditions["bad"]
        belt["faults"].append({"kind": "noise", "start": start_day * DAY_S, "duration": length * DAY_S, "std": BAD_NOISE_N})
        rng = np.random.default_rng(seed)
        for t in np.sort(rng.uniform(start_day * DAY_S, (start_day + length) * DAY_S, 60)):
            belt["faults"].append({"kind": "dropout", "start": float(t), "duration": float(rng.uniform(60, 3600))})
    return {"name": belt_id, "start": start.isoformat(), "duration": days * DAY_S, "seed": seed,
            "recording": {"sample_rate_hz": 20.0, "message": "packed", "dtype": "float32", "block_s": 1.0,
                          "compression": "zstd", "temperature_every_s": 60.0},
            "logging": {"mode": "bursts", "every": "1h", "burst": "5min"},
            "belts": [belt]}


def true_change_from_truth(truth: pd.DataFrame, bin_s: float) -> pd.Series:
    """True log change of the whole-belt stiffnesses against the healthy, calibrated belt."""
    M, f, T = (truth[c].to_numpy(dtype=float) for c in ("amplitude_mm", "frequency_Hz", "temperature_C"))
    law = CombinedLaw.from_paper().predict(M, f, T).values
    healthy = StandardLinearSolidArray(law["E_m1_MPa"], law["E_m2_MPa"], law["eta_m_MPa_s"])
    actual = StandardLinearSolidArray(*(truth[c].to_numpy(dtype=float) for c in ("E_m1_MPa", "E_m2_MPa", "eta_m_MPa_s")))
    belt = BeltDescription()
    r = whole_belt_log(belt, actual, M, f) - whole_belt_log(belt, healthy, M, f)
    change = (r[:, 0] + r[:, 1]) / 2 + np.log1p(truth["gain_error"].to_numpy(dtype=float))
    return pd.Series(change, index=bin_index(truth["time"], bin_s)).groupby(level=0).mean()


def scenario_case(belt_id, seed, days, conditions, params) -> Case:
    from monitor.datasets import Scenario, write_scenario
    from monitor.detection import Detector
    from monitor.identification.stream import identify_frames
    from monitor.iotools.recording import read_recordings
    from pipelines.baselines import fit_baselines
    from pipelines.replay import replay

    with tempfile.TemporaryDirectory(prefix="bench-detection-") as tmp:
        tmp = Path(tmp)
        t0 = time.perf_counter()
        com_rec, _ = write_scenario(Scenario.from_mapping(scenario_mapping(belt_id, START - pd.Timedelta(days=7), 7, seed, {})),
                                    tmp / "commissioning.mcap")
        commissioning = identify_frames(read_recordings([com_rec]))
        baseline = fit_baselines(commissioning.windows, commissioning.rejects, commissioning.descriptions,
                                 bin_s=params.drift.bin_s)[belt_id]
        com_windows = commissioning.windows
        rec, truth_path = write_scenario(Scenario.from_mapping(scenario_mapping(belt_id, START, days, seed + 1000, conditions)),
                                         tmp / "evaluation.mcap")
        t1 = time.perf_counter()
        replay([rec], tmp / "evaluation", detector=Detector({belt_id: baseline}, params), results_mcap=False,
               progress=False)
        t2 = time.perf_counter()
        out = tmp / "evaluation"
        windows = pd.read_parquet(out / "windows.parquet")
        bins = pd.read_parquet(out / "bins.parquet")
        alerts = alerts_from_jsonl((out / "alerts.jsonl").read_text())
        true_change = true_change_from_truth(pd.read_parquet(truth_path), params.drift.bin_s)
    # the replay time includes reading, windowing and identification: detection alone is
    # timed on the windows it produced
    inputs = windows.drop(columns=list(DETECTION_COLUMNS))
    t3 = time.perf_counter()
    Detector({belt_id: baseline}, params).process(inputs)
    detect_s = time.perf_counter() - t3
    return Case(baseline, com_windows, windows, bins, alerts, true_change, detect_s, t1 - t0, t2 - t1, inputs)


# --- figures ------------------------------------------------------------------------------------

def first(alerts, levels):
    hits = [a for a in alerts if a.level in levels]
    return min(hits, key=lambda a: a.t_raised) if hits else None


def days_since_start(iso: str) -> float:
    return (pd.Timestamp(iso) - START).total_seconds() / DAY_S


def naive(commissioning_windows: pd.DataFrame, windows: pd.DataFrame, threshold_drop: float | None, bin_s: float):
    """Hourly mean raw static stiffness against a fixed threshold below the commissioning mean."""
    def hourly(frame):
        k = np.log(frame["a0_N"].to_numpy() / frame["offset_mm"].to_numpy())
        return pd.Series(k).groupby(bin_index(frame["t_start"], bin_s)).mean()

    ref = hourly(commissioning_windows)
    drop = threshold_drop if threshold_drop is not None else 3 * ref.std()
    values = hourly(windows)
    return drop, values[values < ref.mean() - drop]


def siegmund_arl(h: float, k: float) -> float:
    """In-control average run length of ``S <- max(0, S + x - k)``, ``x ~ N(0, 1)``, threshold ``h``.

    Siegmund's approximation (Siegmund 1985, ch. X): ``(e^(2kb) - 2kb - 1) / (2k^2)``, ``b = h + 1.166``.
    """
    b = h + 1.166
    return (math.exp(2 * k * b) - 2 * k * b - 1) / (2 * k * k)


def oracle_threshold(arl: float, delta: float) -> float:
    """Threshold of the LLR CUSUM ``S <- max(0, S + delta x - delta^2/2)`` with in-control ARL ``arl``.

    ``S / delta`` is the CUSUM of :func:`siegmund_arl` with ``k = delta/2`` and threshold
    ``h / delta``; solved for ``h``.
    """
    from scipy.optimize import brentq

    return brentq(lambda h: math.log(siegmund_arl(h / delta, delta / 2)) - math.log(arl), 1e-9, 200.0)


def oracle_crossing(bins: pd.DataFrame, true_change: pd.Series, threshold: float, bin_s: float):
    """First bin (its end, and the true shift there) at which the LLR CUSUM with every bin's true shift crosses."""
    b = bin_index(bins["bin_start"], bin_s)
    S = 0.0
    for i in range(len(bins)):
        z, se = bins["z"].iloc[i], bins["stiffness_change_se"].iloc[i]
        if not np.isfinite(z):
            continue
        delta = -true_change.get(b[i], 0.0) / se  # the true mean of -z: positive for softening
        S = max(0.0, S + delta * (-z) - delta**2 / 2)
        if S >= threshold:
            return bins["t_last"].iloc[i], delta
    return None, None


def oracle_at_equal_arl(bins, true_change, h: float, k: float, bin_s: float):
    """The oracle's crossing at the in-control ARL of our CUSUM (``k``, ``h``): (time, its threshold, its shift)."""
    arl = siegmund_arl(h, k)
    delta, seen = 2 * k, []  # start from our reference shift
    for _ in range(50):
        threshold = oracle_threshold(arl, delta)
        t, at = oracle_crossing(bins, true_change, threshold, bin_s)
        if t is None or at in seen:  # none, or a fixed point (or a cycle of crossing bins)
            return t, threshold, delta
        seen.append(at)
        delta = at
    return t, threshold, delta


def batch_speed(case: Case, params, copies: int) -> float:
    """Windows per second of one batch of ``copies`` back-to-back copies of the windows (update and finish)."""
    w = case.inputs
    span = times_ns(w["t_end"]).max() - times_ns(w["t_start"]).min()
    shift = pd.Timedelta(int(np.ceil(span / 86400e9)), "D")
    tiled = pd.concat([w.assign(t_start=w["t_start"] + i * shift, t_end=w["t_end"] + i * shift) for i in range(copies)],
                      ignore_index=True)
    detector = Detector({case.baseline.belt.belt_id: case.baseline}, params)
    # one window two days earlier first: the isolation forest is fitted then, outside the timing
    detector.update(w.head(1).assign(t_start=w["t_start"].iloc[0] - pd.Timedelta("2D"),
                                     t_end=w["t_end"].iloc[0] - pd.Timedelta("2D")))
    t0 = time.perf_counter()
    detector.update(tiled)
    detector.finish()
    return len(tiled) / (time.perf_counter() - t0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="16 days with the change from day 4")
    ap.add_argument("--source", choices=("scenario", "synthetic"), default="scenario",
                    help="MCAP recordings through the replay (default) or the window-level generator")
    args = ap.parse_args(argv)
    days, onset = (16.0, 4.0) if args.quick else (30.0, 10.0)
    params = DetectionParameters()
    bin_s = params.drift.bin_s
    ramp = Degumming(onset_s=onset * DAY_S, rate_per_day=0.005, maximum=0.05, dissipation_gain=1.0)  # 5 % in 10 days
    cases = {
        "a_healthy": ("belt-healthy", 11, {}),
        "b_degumming": ("belt-degumming", 21, {"degumming": ramp}),
        "e_gain": ("belt-gain", 31, {"gain": (onset, 0.03)}),
        "e_bad_data": ("belt-bad-data", 41, {"bad": (onset, 7.0)}),
    }
    make = scenario_case if args.source == "scenario" else synthetic_case
    print(f"source: {args.source}; {days:g} days of hourly 5-min bursts at 20 Hz, 15 N noise, "
          "each belt commissioned on its own healthy week")
    results = {}
    for key, (belt_id, seed, cond) in cases.items():
        results[key] = case = make(belt_id, seed, days, cond, params)
        cv = case.baseline.commissioning.cross_validation
        print(f"  {key}: {len(case.windows)} windows; baseline from {case.baseline.commissioning.n_bins} bins, degrees "
              f"{[cv[o]['degree'] for o in OBSERVABLES]}, spread % {np.round(100 * np.sqrt(np.diag(case.baseline.spread)), 4).tolist()}"
              f"; simulation and commissioning {case.data_s:.1f} s"
              + (f", evaluation replay with detection {case.replay_s:.1f} s" if case.replay_s is not None else ""))
    n = sum(len(c.windows) for c in results.values())
    det_s = sum(c.detect_s for c in results.values())
    print(f"detection speed: {n / det_s:,.0f} windows/s ({det_s:.1f} s for {n:,} windows, detection alone)")
    b = results["b_degumming"]
    one, four = batch_speed(b, params, 1), batch_speed(b, params, 4)
    print(f"detection of one batch: {len(b.inputs):,} windows {one:,.0f} windows/s; {4 * len(b.inputs):,} windows "
          f"{four:,.0f} windows/s (linear in the batch when equal)")

    def episodes(case, level):
        return sum(a.level == level for a in case.alerts)

    a = results["a_healthy"]
    print(f"\n(a) healthy, {days:g} days:")
    print(f"    episodes: watch {episodes(a, 'watch')}, warning {episodes(a, 'warning')}, alarm {episodes(a, 'alarm')}"
          f"  [target: no warning, no alarm] max CUSUM {a.bins[['cusum_softening', 'cusum_stiffening']].max().max():.2f}, "
          f"bin z: mean {a.bins.z.mean():+.3f}, sd {a.bins.z.std():.3f}")

    print(f"\n(b) degumming from day {onset:g}, linear to 5 % by day {onset + 10:g}:")
    for name, levels, target in (("warning", ("warning", "alarm"), 0.01), ("alarm", ("alarm",), 0.02)):
        alert = first(b.alerts, levels)
        if alert is None:
            print(f"    first {name}: none  [target: before {100 * target:g} %: MISSED]")
            continue
        day = days_since_start(alert.t_raised)
        loss = float(ramp.fraction(day * DAY_S))
        ok = "ok" if loss < target else "MISSED"
        print(f"    first {name}: {alert.t_raised[:19]} (day {day:.3f}, {24 * (day - onset):.1f} h after onset), "
              f"loss {100 * loss:.3f} %, cause {alert.cause}  [target: before {100 * target:g} %: {ok}]")
    print(f"    causes of all alerts: {sorted({x.cause for x in b.alerts})}")
    last = b.alerts[-1].evidence["latest"] if b.alerts else {}
    print(f"    at the end: stiffness {last.get('stiffness_change_percent')} % (se {last.get('stiffness_change_se_percent')}), "
          f"loss factor {last.get('loss_factor_change_percent')} % (se {last.get('loss_factor_change_se_percent')}); "
          f"rubber stiffness loss: mean since the change began {last.get('rubber_stiffness_loss_percent')} % (truth "
          f"{100 * float(np.mean(ramp.fraction(np.linspace(onset, days, 2001) * DAY_S))):.2f} %), last hour "
          f"{last.get('current_rubber_stiffness_loss_percent')} % (se {last.get('current_rubber_stiffness_loss_se_percent')}; "
          f"truth {100 * float(ramp.fraction(days * DAY_S)):.2f} %)")

    print("\n(c) naive detector (fixed threshold on the raw hourly static stiffness, no M/f/T compensation):")
    share = float(np.nanmedian(b.bins["rubber_share"]))
    onset_s = START.value / 1e9 + onset * DAY_S
    for label, drop in (("at the 2 % degumming drop", 0.02 * share), ("at 3 commissioning sd", None)):
        d_a, alarms_a = naive(a.commissioning_windows, a.windows, drop, bin_s)
        _, alarms_b = naive(b.commissioning_windows, b.windows, drop, bin_s)
        after = alarms_b[alarms_b.index * bin_s >= onset_s]
        when = f"day {(after.index[0] * bin_s - START.value / 1e9) / DAY_S:.2f}" if len(after) else "never"
        print(f"    threshold {label} ({100 * d_a:.2f} % below the commissioning mean): false alarms on (a) "
              f"{len(alarms_a)} of {a.bins.shape[0]} hours; first alarm on (b) after the onset: {when}")

    k = params.drift.allowance
    print("\n(d) detection delay against an oracle CUSUM knowing the true post-change mean, at our in-control ARL")
    print(f"    (oracle: LLR CUSUM with each bin's true shift delta; its threshold gives the in-control ARL of our "
          f"k = {k:g} CUSUM at our h, Siegmund's approximation, for the delta at its crossing):")
    onset_ts = START + pd.Timedelta(days=onset)
    hours = lambda t: (pd.Timestamp(t) - onset_ts).total_seconds() / 3600  # noqa: E731
    for name, levels, h in (("warning", ("warning", "alarm"), params.threshold.thresholds[1]),
                            ("alarm", ("alarm",), params.threshold.thresholds[2])):
        alert = first(b.alerts, levels)
        t_oracle, h_oracle, delta = oracle_at_equal_arl(b.bins, b.true_change, h, k, bin_s)
        crossed = b.bins.loc[b.bins["cusum_softening"] >= h, "t_last"]
        if alert is None or t_oracle is None or crossed.empty:
            print(f"    {name}: not detected (ours {alert}, oracle {t_oracle})")
            continue
        ours, tracker, best = hours(alert.t_raised), hours(crossed.iloc[0]), hours(t_oracle)
        print(f"    {name} (our h = {h:g}, in-control ARL {siegmund_arl(h, k):,.0f} bins): oracle threshold {h_oracle:.2f} "
              f"(delta {delta:.2f}; {h_oracle / delta:.2f} on our scale) crosses at {best:.2f} h; our CUSUM at "
              f"{tracker:.2f} h (ratio {tracker / best:.2f}); our alert (with persistence) at {ours:.2f} h, "
              f"ratio {ours / best:.2f}  [target <= 1.5]")

    fault_end = onset_ts + pd.Timedelta(days=7)
    for key, expected in (("e_gain", "calibration"), ("e_bad_data", "data_quality")):
        case = results[key]
        label = f"3 % gain error from day {onset:g}" if key == "e_gain" else f"noisy, gappy week from day {onset:g}"
        during = [x for x in case.alerts if key == "e_gain" or onset_ts <= pd.Timestamp(x.t_raised) < fault_end]
        causes = sorted({x.cause for x in during})
        verdict = "ok" if causes == [expected] else "CHECK"
        scope = "" if key == "e_gain" else " raised during the bad week"
        print(f"\n(e) {label}: causes of the alerts{scope} {causes} [expected only {expected!r}: {verdict}]")
        for x in case.alerts:
            print(f"    {x.level:8s} {x.cause:13s} raised {x.t_raised[:16]}, last {x.t_last[:16]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
