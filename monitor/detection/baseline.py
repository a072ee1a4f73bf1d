"""The baseline interface: what detection needs of any baseline, and the values it exchanges.

A baseline gives the whole-belt observables (:mod:`monitor.detection.observables`) a healthy
belt shows at an operating point ``(M, f, T)``, with the spread of its error. Two kinds
implement :class:`Baseline`:

* :class:`monitor.detection.paper_baseline.PaperBaseline` - the paper's ST1600 laws through the
  belt model, a rough reference used when a belt has no baseline of its own (the fallback,
  :func:`monitor.detection.paper_baseline.baseline_for`);
* :class:`monitor.detection.learned_baseline.LearnedBaseline` - one belt's own baseline, learned
  from a healthy commissioning recording (:func:`monitor.detection.commissioning.fit_baseline`).

A prediction outside the baseline's :class:`OperatingDomain` is returned, flagged
``extrapolated``; detection does not accumulate evidence from such windows (their cause is
``out_of_domain``).

Missing temperature: the prediction is averaged over the temperature domain and the variance
of the prediction over that range is added to the spread (:func:`temperature_averaged`;
temperature matters little for this belt, Table 4, so the window stays usable).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from monitor.physics.description import BeltDescription
from monitor.physics.laws import VARIABLES
from monitor.physics.model import BeltGeometry

__all__ = [
    "Baseline",
    "BaselinePrediction",
    "OperatingDomain",
    "CommissioningSummary",
    "temperature_averaged",
    "SPREAD_FLOOR",
]

#: Temperatures at which the prediction is averaged when a window has no temperature.
_TEMPERATURE_GRID_POINTS = 9
#: Smallest variance of the spread of a log observable ((0.001 %)^2).
SPREAD_FLOOR = 1e-10


@dataclass(frozen=True)
class BaselinePrediction:
    """Baseline values at operating points.

    Attributes
    ----------
    log_values : ndarray, (n, 3)
        ``log`` of :data:`monitor.detection.observables.OBSERVABLES`.
    covariance : ndarray, (n, 3, 3)
        The baseline's spread at each point.
    extrapolated : ndarray of bool, (n,)
        True outside the baseline's domain.
    """

    log_values: np.ndarray
    covariance: np.ndarray
    extrapolated: np.ndarray


@dataclass(frozen=True)
class OperatingDomain:
    """A box of operating points ``(M, f, T)``.

    Parameters
    ----------
    amplitude_mm, frequency_Hz, temperature_C : (float, float)
        Closed ranges.
    tolerance : float
        Fraction of each range by which a point may lie outside and still count as inside.
    """

    amplitude_mm: tuple[float, float]
    frequency_Hz: tuple[float, float]
    temperature_C: tuple[float, float]
    tolerance: float = 0.0

    def contains(self, amplitude_mm, frequency_Hz, temperature_C) -> np.ndarray:
        """True where every variable lies in its range (a missing temperature counts as inside)."""
        values = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (amplitude_mm, frequency_Hz, temperature_C)))
        ok = np.ones(values[0].shape, dtype=bool)
        for k, ((lo, hi), v) in enumerate(zip(self.ranges(), values)):
            slack = (hi - lo) * self.tolerance + 1e-9 * max(abs(lo), abs(hi), 1.0)
            inside = (v >= lo - slack) & (v <= hi + slack)
            if k == 2:
                inside |= np.isnan(v)
            ok &= inside
        return ok

    def ranges(self) -> tuple[tuple[float, float], ...]:
        """The three ranges in :data:`monitor.physics.laws.VARIABLES` order."""
        return (self.amplitude_mm, self.frequency_Hz, self.temperature_C)

    def to_dict(self) -> dict:
        """Plain data."""
        return {var: list(r) for var, r in zip(VARIABLES, self.ranges())} | {"tolerance": self.tolerance}

    @classmethod
    def from_dict(cls, data: dict) -> "OperatingDomain":
        """Inverse of :meth:`to_dict`."""
        return cls(*(tuple(map(float, data[var])) for var in VARIABLES), float(data.get("tolerance", 0.0)))


def temperature_averaged(predict_log, M, f, T, domain: OperatingDomain):
    """``predict_log(M, f, T)`` with missing temperatures replaced by an average over the domain.

    Returns the log values (n, 3) and the extra covariance (n, 3, 3) of the prediction over
    the temperature range (zero where the temperature is known).
    """
    M, f, T = (np.asarray(a, dtype=float) for a in np.broadcast_arrays(M, f, T))
    values = np.zeros(M.shape + (3,))
    extra = np.zeros(M.shape + (3, 3))
    known = np.isfinite(T)
    if np.any(known):
        values[known] = predict_log(M[known], f[known], T[known])
    if np.any(~known):
        grid = np.linspace(*domain.temperature_C, _TEMPERATURE_GRID_POINTS)
        m, ff = M[~known], f[~known]
        stack = np.stack([predict_log(m, ff, np.full(m.shape, t)) for t in grid])  # (g, k, 3)
        mean = stack.mean(axis=0)
        dev = stack - mean
        values[~known] = mean
        extra[~known] = np.einsum("gki,gkj->kij", dev, dev) / grid.size
    return values, extra


@dataclass(frozen=True)
class CommissioningSummary:
    """What the commissioning data was and how well the baseline explains it.

    Part of the interface (:attr:`Baseline.commissioning`): detection takes from it the bin
    width the spread is that of and the references of data quality.

    Attributes
    ----------
    t_first, t_last : str
        ISO-8601 UTC span of the commissioning windows.
    n_windows, n_bins : int
        Windows used and time bins they fall in (distinct operating periods).
    bin_s : float
        Width of the time bins, s.
    bin_coverage : float
        Fraction of the bins between the first and last that hold data.
    reject_fraction : float or None
        Rejected / (rejected + accepted) windows, when the rejects were given.
    noise_reference_N : float or None
        Median residual standard deviation of the force fits (the healthy noise level).
    cross_validation : dict
        Per observable: out-of-fold RMS of the bin residuals for every degree tried, the
        degree chosen, and the fraction of commissioning bins beyond 3 standard deviations.
    """

    t_first: str
    t_last: str
    n_windows: int
    n_bins: int
    bin_s: float
    bin_coverage: float
    reject_fraction: float | None
    noise_reference_N: float | None
    cross_validation: dict = field(default_factory=dict)


@runtime_checkable
class Baseline(Protocol):
    """What detection needs of a baseline (both kinds implement it).

    Attributes
    ----------
    kind : str
        ``"paper"`` or ``"learned"`` (shown in reports and in the alerts' evidence).
    is_fallback : bool
        True for the paper's laws standing in for a belt's own baseline: its deviations reflect
        the belt as much as its condition, and detection notes
        :data:`monitor.detection.paper_baseline.PAPER_CAUTION`.
    belt : BeltDescription
        Cords and geometry.
    spread : ndarray, (3, 3)
        Covariance of the baseline's error at an operating point (of average leverage, for a
        learned baseline).
    commissioning : CommissioningSummary or None
        The commissioning data it was learned from (None for the paper's): the bin width its
        spread is that of, the reference reject fraction and force noise of data quality.
    isolation_training : ndarray, (m, 3), or None
        Standardised commissioning deviations the isolation forest is trained on (None: no
        isolation forest).
    """

    kind: str
    is_fallback: bool
    belt: BeltDescription
    spread: np.ndarray
    commissioning: CommissioningSummary | None
    isolation_training: np.ndarray | None

    @property
    def geometry(self) -> BeltGeometry:
        """The belt's section."""

    @property
    def level_covariance(self) -> np.ndarray:
        """Uncertainty of the baseline's level, common to every window, (3, 3)."""

    @property
    def domain(self) -> OperatingDomain:
        """Operating points at which the predictions are not extrapolations."""

    def predict(self, amplitude_mm, frequency_Hz, temperature_C) -> BaselinePrediction:
        """Baseline at operating points (1-D arrays of one length; a NaN temperature is averaged over)."""

    def describe(self) -> dict:
        """What a report shows about this baseline (JSON-ready; ``kind`` among the keys)."""
