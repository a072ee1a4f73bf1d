"""Window-level synthetic belts for evaluating detection, with their truth.

A faster companion of the MCAP recordings of :mod:`monitor.datasets.scenario`: it produces the windows
and rejects frames the replay would write, without writing and reading MCAP: bursts of sinusoidal loading
(a few minutes every hour, as a bursty logger records), each at its own amplitude ``M`` and
frequency ``f`` drawn across the laws' domain, temperature cycling daily, the rubber following
:class:`monitor.physics.laws.CombinedLaw` at each burst's ``(M, f, T)``. Each burst is simulated in
the time domain (:func:`monitor.physics.simulate.simulate_force`, starting relaxed at the offset),
white noise is added to force and displacement, the first period (start-up transient) is
skipped, and rolling windows of ``K`` periods stepping one period are fitted
(:func:`monitor.physics.fourier.fit_rolling`) and identified (:func:`monitor.physics.inversion.identify`).

Conditions, all optional:

* :class:`monitor.datasets.scenario.Degumming` - the recordings' degumming model, reused: a debonded
  fraction ``d(t)`` (``t`` from the scenario start), zero before the onset and then growing at
  ``rate_per_day`` up to ``maximum``, scales ``E_m1, E_m2`` by ``1 - d`` and ``eta_m`` by
  ``1 + g d``; cords unchanged.
* :class:`GainError` - measured tension ``(1 + gain)`` times the true tension from an onset.
* :class:`DataFault` - a period of bad data: more force noise, bursts lost entirely, and
  dropouts inside bursts (windows overlapping a dropout are rejected with reason ``gap``).

The truth frame has one row per burst: operating point, true rubber, ``stiffness_loss`` (``d``),
``gain_error``, ``fault``, and the true log change of each whole-belt observable of
:mod:`monitor.detection.deviations` relative to the same belt healthy and calibrated (``true_dev_*``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from monitor.datasets.scenario import Degumming
from monitor.detection import OBSERVABLES, whole_belt_log
from monitor.physics.description import BeltDescription
from monitor.physics.fourier import fit_rolling
from monitor.physics.inversion import identify
from monitor.physics.laws import CombinedLaw
from monitor.physics.simulate import SimulationState, simulate_force

__all__ = ["GainError", "DataFault", "EvaluationScenario", "EvaluationData", "generate"]

DAY_S = 86400.0


@dataclass(frozen=True)
class GainError:
    """Load-cell gain error: measured tension = (1 + gain) x true tension from ``onset_day``."""

    onset_day: float
    gain: float

    def at(self, day) -> np.ndarray:
        """Gain at the given days."""
        return np.where(np.asarray(day, dtype=float) >= self.onset_day, self.gain, 0.0)


@dataclass(frozen=True)
class DataFault:
    """A period of bad data.

    Parameters
    ----------
    start_day, days : float
        When and how long.
    force_noise_N : float
        Force noise standard deviation during the fault.
    burst_loss_probability : float
        Chance that a burst is lost entirely (a gap in the log).
    dropout_probability : float
        Chance that a burst has a dropout covering a random 20-50 % of it.
    """

    start_day: float
    days: float
    force_noise_N: float = 150.0
    burst_loss_probability: float = 0.3
    dropout_probability: float = 0.5

    def active(self, day: float) -> bool:
        """True during the fault."""
        return self.start_day <= day < self.start_day + self.days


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
    degumming, gain_error, data_fault : optional
    """

    belt_id: str = "belt-1"
    start: str = "2024-03-01T00:00:00+00:00"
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
    gain_error: GainError | None = None
    data_fault: DataFault | None = None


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
    belt_desc = BeltDescription(belt_id=s.belt_id, belt_type=s.belt.belt_type, geometry=s.belt.geometry, cords=s.belt.cords)
    start_ns = pd.Timestamp(s.start).tz_convert("UTC").value
    fs, K = s.sample_rate_Hz, s.periods_per_window
    n_bursts = int(math.floor(s.days * DAY_S / s.burst_interval_s))
    windows, rejects, truth = [], [], []
    for i in range(n_bursts):
        t_burst = i * s.burst_interval_s
        day = t_burst / DAY_S
        M = rng.uniform(*s.amplitude_range_mm)
        samples_per_period = int(round(fs / rng.uniform(*s.frequency_range_Hz)))
        f = fs / samples_per_period
        hour = (t_burst / 3600.0) % 24.0
        T = s.temperature_mean_C + s.temperature_swing_C * math.sin(2 * math.pi * (hour - 9.0) / 24.0)
        T_measured = T + rng.normal(0.0, s.temperature_noise_C)
        x0 = M + s.offset_margin_mm
        d = float(s.degumming.fraction(t_burst)) if s.degumming else 0.0
        gain = float(s.gain_error.at(day)) if s.gain_error else 0.0
        fault = s.data_fault is not None and s.data_fault.active(day)
        healthy = law.predict(M, f, T).rubber()
        rubber = s.degumming.apply(healthy, d) if s.degumming else healthy
        n_periods = max(int(math.floor(s.burst_duration_s * f)), K + 1)
        n = n_periods * samples_per_period
        t = np.arange(n) / fs
        omega = 2 * math.pi * f
        x = x0 + M * np.sin(omega * t)
        belt = belt_desc.belt(rubber)
        force = simulate_force(belt, t, x, M * omega * np.cos(omega * t), SimulationState.relaxed(belt, x0)).force_N
        noise_N = s.data_fault.force_noise_N if fault else s.force_noise_N
        force = (1.0 + gain) * force + rng.normal(0.0, noise_N, n)
        x_meas = x + rng.normal(0.0, s.displacement_noise_mm, n)
        lost = fault and rng.uniform() < s.data_fault.burst_loss_probability
        dropout = None
        if fault and not lost and rng.uniform() < s.data_fault.dropout_probability:
            length = rng.uniform(0.2, 0.5) * n
            begin = rng.uniform(0, n - length)
            dropout = (begin / fs, (begin + length) / fs)
        row = dict(t=pd.Timestamp(start_ns + int(t_burst * 1e9), tz="UTC"), belt_id=s.belt_id, amplitude_mm=M,
                   frequency_Hz=f, offset_mm=x0, temperature_C=T, E_m1_MPa=rubber.E_m1_MPa,
                   E_m2_MPa=rubber.E_m2_MPa, eta_m_MPa_s=rubber.eta_m_MPa_s, relaxed_MPa=rubber.q0,
                   storage_MPa=float(rubber.storage_modulus(omega)), loss_MPa=float(rubber.loss_modulus(omega)),
                   stiffness_loss=d, gain_error=gain, fault="bad_data" if fault else None, lost=bool(lost))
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
        if dropout is not None:
            hit = (w_start - t_burst < dropout[1]) & (w_end - t_burst > dropout[0])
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
    empty_rejects = pd.DataFrame({"belt_id": pd.Series([], dtype=str), "t_start": pd.Series([], dtype="datetime64[ns, UTC]"),
                                  "t_end": pd.Series([], dtype="datetime64[ns, UTC]"), "reason": pd.Series([], dtype=str),
                                  "detail": pd.Series([], dtype=str)})
    return EvaluationData(
        pd.concat(windows, ignore_index=True) if windows else pd.DataFrame(),
        pd.concat(rejects, ignore_index=True) if rejects else empty_rejects,
        pd.DataFrame(truth),
    )
