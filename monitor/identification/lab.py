"""Identification of a laboratory test: a sinusoidal tension/displacement record.

:func:`identify_record` (pure computation; :mod:`monitor.iotools.lab_csv` reads the CSV):

1. the loading frequency from the displacement (IEEE 1057 four-parameter sine fit);
2. the start-up transient skipped: a first pass identifies the relaxation time ``tau`` on the
   second half of the record and the start is skipped by ``max(skip_periods periods,
   transient_taus * tau)`` (a transient from rest decays as ``exp(-t/tau)``);
3. consecutive windows of ``periods`` periods (step ``step_periods``), each fitted at the
   common frequency on its own time stamps, then identified with covariance.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from monitor.errors import InputDataError
from monitor.physics.fourier import HarmonicFit, estimate_frequency, fit_harmonic
from monitor.physics.inversion import Identification, identify, identify_single_cord
from monitor.physics.model import BeltGeometry, KelvinCords

__all__ = ["LabRecord", "LabIdentification", "identify_record", "identify_cord_record", "cut_windows"]

MIN_SAMPLES_PER_PERIOD = 8


@dataclass(frozen=True)
class LabRecord:
    """One lab test record.

    Attributes
    ----------
    time_s, displacement_mm, tension_N : ndarray
    temperature_C : ndarray or None
    source : str
        Where it was read from (for messages).
    """

    time_s: np.ndarray
    displacement_mm: np.ndarray
    tension_N: np.ndarray
    temperature_C: np.ndarray | None = None
    source: str = "<memory>"

    def __post_init__(self) -> None:
        n = self.time_s.size
        if any(a.size != n for a in (self.displacement_mm, self.tension_N)):
            raise InputDataError(f"{self.source}: columns have different lengths")
        if self.temperature_C is not None and self.temperature_C.size != n:
            raise InputDataError(f"{self.source}: temperature column has a different length")
        steps = np.diff(self.time_s)
        if n >= 2 and not np.all(steps > 0):
            i = int(np.argmax(~(steps > 0)))
            raise InputDataError(f"{self.source}: time_s must increase strictly (row {i + 2} does not)")


@dataclass(frozen=True)
class LabIdentification:
    """Result of :func:`identify_record`.

    Attributes
    ----------
    frequency_Hz, frequency_se_Hz : float
    skipped_s : float
        Start-up time skipped.
    window_bounds_s : ndarray, (n, 2)
        Start and end time of every window.
    identification : Identification
        All windows, accepted or not.
    temperature_C : ndarray or None
        Mean temperature of every window.
    """

    frequency_Hz: float
    frequency_se_Hz: float
    skipped_s: float
    window_bounds_s: np.ndarray
    identification: Identification
    temperature_C: np.ndarray | None

    def windows(self) -> pd.DataFrame:
        """Accepted windows: time bounds, temperature and the identified quantities."""
        keep = self.identification.accepted
        frame = self.identification.to_frame()
        return pd.concat([self._bounds(keep), frame], axis=1)

    def rejects(self) -> pd.DataFrame:
        """Rejected windows with their reason."""
        keep = ~self.identification.accepted
        return pd.concat([self._bounds(keep), self.identification.rejections()], axis=1)

    def _bounds(self, mask: np.ndarray) -> pd.DataFrame:
        cols = {"t_start_s": self.window_bounds_s[mask, 0], "t_end_s": self.window_bounds_s[mask, 1]}
        if self.temperature_C is not None:
            cols["temperature_C"] = self.temperature_C[mask]
        return pd.DataFrame(cols)


def cut_windows(time_s: np.ndarray, start_s: float, window_s: float, step_s: float) -> list[tuple[int, int]]:
    """Index ranges ``[lo, hi)`` of consecutive windows of ``window_s`` seconds from ``start_s``."""
    bounds = []
    t0 = start_s
    end = time_s[-1]
    while t0 + window_s <= end + 0.5 * np.median(np.diff(time_s)):
        lo = int(np.searchsorted(time_s, t0 - 1e-9))
        hi = int(np.searchsorted(time_s, t0 + window_s - 1e-9))
        bounds.append((lo, hi))
        t0 += step_s
    return bounds


def _fits(record: LabRecord, bounds, frequency: float) -> tuple[HarmonicFit, HarmonicFit]:
    by_length: dict[int, list[int]] = {}
    for i, (lo, hi) in enumerate(bounds):
        by_length.setdefault(hi - lo, []).append(i)
    disp, force, order = [], [], []
    for length, idx in by_length.items():
        sl = [bounds[i] for i in idx]
        t = np.stack([record.time_s[lo:hi] for lo, hi in sl])
        disp.append(fit_harmonic(t, np.stack([record.displacement_mm[lo:hi] for lo, hi in sl]), frequency))
        force.append(fit_harmonic(t, np.stack([record.tension_N[lo:hi] for lo, hi in sl]), frequency))
        order += idx
    back = np.argsort(order)
    return HarmonicFit.concat(disp).take(back), HarmonicFit.concat(force).take(back)


def identify_record(
    record: LabRecord,
    geometry: BeltGeometry,
    cords: KelvinCords,
    periods: float = 3.0,
    step_periods: float | None = None,
    skip_s: float | None = None,
    skip_periods: float = 1.0,
    transient_taus: float = 10.0,
) -> LabIdentification:
    """Identify every window of ``periods`` periods of a lab record.

    Parameters
    ----------
    record : LabRecord
    geometry, cords : BeltGeometry, KelvinCords
    periods : float
        Window length in periods (default 3).
    step_periods : float, optional
        Step between window starts, in periods; default ``periods`` (independent windows).
    skip_s : float, optional
        Start-up time to skip; default automatic (see the module docstring).
    skip_periods, transient_taus : float
        The automatic skip: at least this many periods and this many relaxation times.

    Returns
    -------
    LabIdentification

    Raises
    ------
    InputDataError
        No oscillation, too few samples per period, or the record shorter than one window.
    """
    if periods <= 0 or (step_periods is not None and step_periods <= 0):
        raise InputDataError("window length and step must be positive numbers of periods")
    est = estimate_frequency(record.time_s, record.displacement_mm)
    f = est.frequency_Hz
    period = 1.0 / f
    duration = record.time_s[-1] - record.time_s[0]
    samples_per_period = record.time_s.size / (duration / period)
    if samples_per_period < MIN_SAMPLES_PER_PERIOD:
        raise InputDataError(
            f"{record.source}: {samples_per_period:.1f} samples per period at {f:.4g} Hz; need at least {MIN_SAMPLES_PER_PERIOD}"
        )
    window_s = periods * period
    step_s = (step_periods or periods) * period
    t0 = record.time_s[0]
    if duration < window_s:
        raise InputDataError(
            f"{record.source}: {duration:.4g} s of data is shorter than one window ({periods:g} periods = {window_s:.4g} s)"
        )
    if skip_s is None:
        skip_s = _automatic_skip(record, geometry, cords, f, window_s, skip_periods, transient_taus)
    start = t0 + skip_s
    bounds = cut_windows(record.time_s, start, window_s, step_s)
    if not bounds:
        raise InputDataError(
            f"{record.source}: nothing left after skipping {skip_s:.4g} s of start-up for windows of {window_s:.4g} s"
        )
    disp_fit, force_fit = _fits(record, bounds, f)
    ident = identify(disp_fit, force_fit, geometry, cords)
    times = np.array([(record.time_s[lo], record.time_s[hi - 1]) for lo, hi in bounds])
    temps = None
    if record.temperature_C is not None:
        temps = np.array([record.temperature_C[lo:hi].mean() for lo, hi in bounds])
    return LabIdentification(f, est.standard_error_Hz, float(skip_s), times, ident, temps)


def _automatic_skip(record, geometry, cords, f, window_s, skip_periods, transient_taus) -> float:
    """``max(skip_periods / f, transient_taus * tau)``, tau identified on the second half."""
    t0, t_end = record.time_s[0], record.time_s[-1]
    half = t0 + 0.5 * (t_end - t0)
    bounds = cut_windows(record.time_s, half, window_s, window_s) or cut_windows(record.time_s, t0, window_s, window_s)[-1:]
    disp_fit, force_fit = _fits(record, bounds, f)
    ident = identify(disp_fit, force_fit, geometry, cords)
    skip = skip_periods / f
    ok = ident.accepted
    if ok.any():
        wtau = (ident["storage_MPa"][ok] - ident["relaxed_MPa"][ok]) / ident["loss_MPa"][ok]
        tau = float(np.median(wtau)) / (2 * np.pi * f)
        skip = max(skip, transient_taus * tau)
    return float(min(skip, max(t_end - t0 - window_s, 0.0)))


def identify_cord_record(record: LabRecord, cord_diameter_mm: float, gauge_length_mm: float, periods: float = 3.0):
    """Cord parameters ``E_f, eta_f`` from a test of one cord alone (eq. 4.5), per window.

    Returns
    -------
    pandas.DataFrame
        ``t_start_s, t_end_s, frequency_Hz, cord_E_f_MPa, cord_eta_f_MPa_s`` and their ``_se``.
    """
    est = estimate_frequency(record.time_s, record.displacement_mm)
    window_s = periods / est.frequency_Hz
    bounds = cut_windows(record.time_s, record.time_s[0] + 1.0 / est.frequency_Hz, window_s, window_s)
    if not bounds:
        raise InputDataError(f"{record.source}: too short for one window of {periods:g} periods after one period of start-up")
    disp_fit, force_fit = _fits(record, bounds, est.frequency_Hz)
    values, cov = identify_single_cord(disp_fit, force_fit, cord_diameter_mm, gauge_length_mm)
    se = np.sqrt(np.diagonal(cov, axis1=1, axis2=2))
    return pd.DataFrame(
        {
            "t_start_s": [record.time_s[lo] for lo, _ in bounds],
            "t_end_s": [record.time_s[hi - 1] for _, hi in bounds],
            "frequency_Hz": est.frequency_Hz,
            "cord_E_f_MPa": values[:, 0],
            "cord_eta_f_MPa_s": values[:, 1],
            "cord_E_f_MPa_se": se[:, 0],
            "cord_eta_f_MPa_s_se": se[:, 1],
        }
    )
