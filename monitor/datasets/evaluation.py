"""Window-level synthetic belts for evaluating detection, with their truth.

A faster companion of the recordings of :mod:`monitor.datasets.simulation`: it produces the
windows and rejects frames the replay would write, without writing and reading MCAP: bursts of
sinusoidal loading (a few minutes every hour, as a bursty logger records), each at its own
amplitude ``M`` and frequency ``f`` drawn across the laws' domain, temperature cycling daily, the
rubber following :class:`monitor.physics.laws.CombinedLaw` at each burst's ``(M, f, T)``. Each
burst is simulated in the time domain (:func:`monitor.physics.simulate.simulate_force`, the model
of docs/physics.md §1, starting relaxed at the offset), white noise is added to force and
displacement, the first period (start-up transient) is skipped, and rolling windows of ``K``
periods stepping one period are fitted (:func:`monitor.physics.fourier.fit_rolling`) and
identified (:func:`monitor.physics.inversion.identify`).

Conditions, all optional, in the vocabulary of the recordings' scenarios:

* ``degumming`` - :class:`monitor.datasets.degumming.Degumming`, the recordings' degumming model
  (docs/physics.md §7), with ``t`` from the scenario start.
* ``faults`` - :class:`monitor.datasets.faults.Fault` values, as in a scenario's
  ``[[belts.faults]]``: ``gain`` (measured tension ``(1 + gain)`` x true), ``noise`` (extra white
  noise of ``std`` on tension and/or displacement, on top of the belt's own) and ``dropout``
  (a lost burst; with ``loss_probability`` / ``gap_probability``, drawn per burst: lost, or a gap
  of 20-50 % whose overlapping windows are rejected with reason ``gap``). A burst takes the
  faults active at its start, for its whole length. Other kinds need a recording.

The truth frame has one row per burst: operating point, true rubber, ``stiffness_loss`` (``d``),
``gain_error``, ``fault`` (``bad_data`` while a noise or dropout fault is active), ``lost``,
and the true log change of each whole-belt observable of :mod:`monitor.detection.deviations`
relative to the same belt healthy and calibrated (``true_dev_*``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from monitor.datasets.degumming import Degumming
from monitor.datasets.faults import Fault
from monitor.datasets.parsing import DAY_S
from monitor.detection import OBSERVABLES, whole_belt_log
from monitor.errors import ConfigError
from monitor.physics.description import BeltDescription
from monitor.physics.fourier import fit_rolling
from monitor.physics.inversion import identify
from monitor.physics.laws import CombinedLaw
from monitor.physics.simulate import SimulationState, simulate_force

__all__ = ["EvaluationScenario", "EvaluationData", "generate", "EVALUATION_FAULTS"]

#: Fault kinds the window-level generator simulates.
EVALUATION_FAULTS = ("gain", "noise", "dropout")
#: Faults that make a burst's data bad (the truth's ``fault``).
_DATA_FAULTS = ("noise", "dropout")


@dataclass(frozen=True)
class EvaluationScenario:
    """One synthetic belt over some days (see the module docstring).

    Parameters
    ----------
    belt_id : str
    start : str
        ISO-8601 UTC start.
    days : float
    burst_interval_s, burst_duration_s : float
        A burst of ``burst_duration_s`` every ``burst_interval_s`` (at least ``K + 1`` periods).
    sample_rate_Hz : float
    force_noise_N, displacement_noise_mm : float
        White noise standard deviations.
    amplitude_range_mm, frequency_range_Hz : (float, float)
        Each burst's ``M`` and ``f`` are uniform in these ranges (``f`` snapped to a whole
        number of samples per period).
    offset_margin_mm : float
        ``x0 = M + offset_margin_mm`` (as in the paper's tables).
    temperature_mean_C, temperature_swing_C : float
        Daily cycle ``mean + swing sin(2 pi (hour - 9) / 24)``.
    temperature_noise_C : float
        Noise of the temperature sensor.
    periods_per_window : int
        ``K``.
    seed : int
    law_source : str
        Truth law: ``"refit"`` or ``"printed"``.
    belt : BeltDescription
        Geometry and cords (default the ST1600 specimen).
    degumming : Degumming, optional
    faults : tuple of Fault
        Of the kinds :data:`EVALUATION_FAULTS`, on tension and/or displacement.
    """

    belt_id: str = "belt-1"
    start: str = "2024-03-01T00:00:00Z"
    days: float = 30.0
    burst_interval_s: float = 3600.0
    burst_duration_s: float = 300.0
    sample_rate_Hz: float = 20.0
    force_noise_N: float = 15.0
    displacement_noise_mm: float = 0.001
    amplitude_range_mm: tuple[float, float] = (0.75, 1.5)
    frequency_range_Hz: tuple[float, float] = (0.02, 0.12)
    offset_margin_mm: float = 0.5
    temperature_mean_C: float = 20.0
    temperature_swing_C: float = 19.5
    temperature_noise_C: float = 0.3
    periods_per_window: int = 3
    seed: int = 0
    law_source: str = "refit"
    belt: BeltDescription = field(default_factory=BeltDescription)
    degumming: Degumming | None = None
    faults: tuple = ()

    def __post_init__(self) -> None:
        for fault in self.faults:
            if not isinstance(fault, Fault):
                raise ConfigError(f"faults: expected Fault values, got {fault!r}")
            if fault.kind not in EVALUATION_FAULTS or fault.channel == "temperature":
                raise ConfigError(f"the window-level generator simulates {', '.join(EVALUATION_FAULTS)} faults on "
                                  f"tension and displacement, not {fault.kind} on {fault.channel}: write a scenario")



@dataclass(frozen=True)
class EvaluationData:
    """Frames of a generated scenario.

    Attributes
    ----------
    windows : DataFrame
        As ``windows.parquet``: identification columns plus ``belt_id, t_start, t_end,
        temperature_C``.
    rejects : DataFrame
        ``belt_id, t_start, t_end, reason, detail``.
    truth : DataFrame
        One row per burst (see the module docstring).
    """

    windows: pd.DataFrame
    rejects: pd.DataFrame
    truth: pd.DataFrame


def generate(scenario: EvaluationScenario) -> EvaluationData:
    """Simulate, fit and identify every burst of ``scenario``.

    Returns
    -------
    EvaluationData
    """
    s = scenario
    rng = np.random.default_rng(s.seed)
    law = CombinedLaw.from_paper(s.law_source)
    belt_desc = BeltDescription(belt_id=s.belt_id, belt_type=s.belt.belt_type, geometry=s.belt.geometry,
                                cords=s.belt.cords)
    start_ns = pd.Timestamp(s.start).tz_convert("UTC").value
    fs, K = s.sample_rate_Hz, s.periods_per_window
    n_bursts = int(math.floor(s.days * DAY_S / s.burst_interval_s))
    windows, rejects, truth = [], [], []
    faults = s.faults
    for i in range(n_bursts):
        t_burst = i * s.burst_interval_s
        on = [fault for fault in faults if fault.active(t_burst)]  # for the whole burst
        M = rng.uniform(*s.amplitude_range_mm)
        samples_per_period = int(round(fs / rng.uniform(*s.frequency_range_Hz)))
        f = fs / samples_per_period
        hour = (t_burst / 3600.0) % 24.0
        T = s.temperature_mean_C + s.temperature_swing_C * math.sin(2 * math.pi * (hour - 9.0) / 24.0)
        T_measured = T + rng.normal(0.0, s.temperature_noise_C)
        x0 = M + s.offset_margin_mm
        d = float(s.degumming.fraction(t_burst)) if s.degumming else 0.0
        gain = float(sum(fault.param("gain") for fault in on if fault.kind == "gain"))
        bad = any(fault.kind in _DATA_FAULTS for fault in on)
        healthy = law.predict(M, f, T).rubber()
        rubber = s.degumming.apply(healthy, d) if s.degumming else healthy
        n_periods = max(int(math.floor(s.burst_duration_s * f)), K + 1)
        n = n_periods * samples_per_period
        t = np.arange(n) / fs
        omega = 2 * math.pi * f
        x = x0 + M * np.sin(omega * t)
        belt = belt_desc.belt(rubber)
        force = simulate_force(belt, t, x, M * omega * np.cos(omega * t), SimulationState.relaxed(belt, x0)).force_N
        force = (1.0 + gain) * force + rng.normal(0.0, _noise(s.force_noise_N, on, "tension"), n)
        x_meas = x + rng.normal(0.0, _noise(s.displacement_noise_mm, on, "displacement"), n)
        lost, gaps = _dropouts(on, rng, n)
        gaps = [(a / fs, b / fs) for a, b in gaps]
        row = dict(t=pd.Timestamp(start_ns + int(t_burst * 1e9), tz="UTC"), belt_id=s.belt_id, amplitude_mm=M,
                   frequency_Hz=f, offset_mm=x0, temperature_C=T, E_m1_MPa=rubber.E_m1_MPa,
                   E_m2_MPa=rubber.E_m2_MPa, eta_m_MPa_s=rubber.eta_m_MPa_s, relaxed_MPa=rubber.q0,
                   storage_MPa=float(rubber.storage_modulus(omega)), loss_MPa=float(rubber.loss_modulus(omega)),
                   stiffness_loss=d, gain_error=gain, fault="bad_data" if bad else None, lost=bool(lost))
        true_dev = whole_belt_log(belt_desc, rubber, M, f) - whole_belt_log(belt_desc, healthy, M, f) + math.log1p(gain)
        row.update({f"true_dev_{name}": float(v) for name, v in zip(OBSERVABLES, true_dev)})
        truth.append(row)
        if lost:
            continue
        skip = samples_per_period  # the start-up transient
        disp_fit = fit_rolling(x_meas[skip:], fs, f, samples_per_period, K)
        force_fit = fit_rolling(force[skip:], fs, f, samples_per_period, K)
        ident = identify(disp_fit, force_fit, belt_desc.geometry, belt_desc.cords)
        j = np.arange(len(ident))
        w_start = t_burst + (skip + j * samples_per_period) / fs
        w_end = w_start + K * samples_per_period / fs
        reason = ident.reason.copy()
        detail = ident.detail.copy()
        for gap in gaps:
            hit = (w_start - t_burst < gap[1]) & (w_end - t_burst > gap[0])
            reason[hit] = "gap"
            detail[hit] = "window overlaps a dropout of the signals"
        accepted = np.array([r is None for r in reason], dtype=bool)
        to_ts = lambda secs: pd.to_datetime(start_ns + np.round(secs * 1e9).astype(np.int64), utc=True)  # noqa: E731
        if np.any(accepted):
            frame = ident.take(accepted).to_frame()
            frame.insert(0, "belt_id", s.belt_id)
            frame.insert(1, "t_start", to_ts(w_start[accepted]))
            frame.insert(2, "t_end", to_ts(w_end[accepted]))
            frame["temperature_C"] = T_measured
            windows.append(frame)
        if np.any(~accepted):
            rejects.append(pd.DataFrame({
                "belt_id": s.belt_id, "t_start": to_ts(w_start[~accepted]), "t_end": to_ts(w_end[~accepted]),
                "reason": [str(r) for r in reason[~accepted]], "detail": [str(v) for v in detail[~accepted]],
            }))
    stamp = "datetime64[ns, UTC]"
    empty_rejects = pd.DataFrame({"belt_id": pd.Series([], dtype=str), "t_start": pd.Series([], dtype=stamp),
                                  "t_end": pd.Series([], dtype=stamp), "reason": pd.Series([], dtype=str),
                                  "detail": pd.Series([], dtype=str)})
    return EvaluationData(
        pd.concat(windows, ignore_index=True) if windows else pd.DataFrame(),
        pd.concat(rejects, ignore_index=True) if rejects else empty_rejects,
        pd.DataFrame(truth),
    )


def _noise(base: float, on: list, channel: str) -> float:
    """Noise standard deviation of ``channel``: the belt's own and the active noise faults' together."""
    extra = [fault.param("std") for fault in on if fault.kind == "noise" and fault.applies_to(channel)]
    return math.sqrt(base * base + sum(e * e for e in extra)) if extra else base


def _dropouts(on: list, rng: np.random.Generator, n: int) -> tuple[bool, list]:
    """Whether a burst of ``n`` samples is lost, and otherwise its gaps (sample positions)."""
    gaps = []
    for fault in on:
        if fault.kind != "dropout":
            continue
        if not fault.random_dropout:
            return True, []
        lost, gap = fault.draw_dropout(rng, n)
        if lost:
            return True, []
        if gap is not None:
            gaps.append(gap)
    return False, gaps
