"""Risk of a bin: the tracked drift as a risk, fused with the isolation forest's.

**Threshold detector** (:class:`ThresholdDetector`) on the tracked drift
(:mod:`monitor.detection.drift`): the CUSUM sum ``S`` (the larger side) is turned into a drift
risk by a piecewise-linear map through ``(0, 0)``, ``(h_watch, 0.25)``, ``(h_warning, 0.5)``,
``(h_alarm, 0.75)``, ``(2 h_alarm, 1)``, defaults ``h = 4, 5, 7``. For a one-sided CUSUM with
``k = 1`` the mean number of healthy bins between false crossings (Siegmund's approximation,
``(e^(2kb) - 2kb - 1)/(2k^2)``, ``b = h + 1.166``) is about 1.5e4, 1.1e5 and 6e6: with hourly
bins a false watch every ~1.7 years per side, a false warning every ~13 years, a false alarm
never. A clipped bin adds at most ``clip - k = 3``, so no single bin raises an alert.

**Fusion** (:func:`fuse_risk`): ``risk = 1 - (1 - r_drift)(1 - w r_iso)``, ``w = 0.3``, with
``r_iso`` the bin's isolation risk (:mod:`monitor.detection.isolation`). The isolation forest
knows nothing of uncertainty or persistence, so it may raise a ``watch`` alone
(``w < 0.5``) and only corroborates the drift detector beyond that.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ThresholdDetector", "fuse_risk"]


@dataclass(frozen=True)
class ThresholdDetector:
    """CUSUM thresholds of the watch, warning and alarm levels, in standard deviations."""

    thresholds: tuple[float, float, float] = (4.0, 5.0, 7.0)

    def __post_init__(self) -> None:
        h = self.thresholds
        if len(h) != 3 or not 0 < h[0] < h[1] < h[2]:
            raise ValueError("thresholds must be three increasing positive numbers")

    def risk(self, cusum: float) -> float:
        """Drift risk of a CUSUM sum (piecewise linear, see the module docstring)."""
        h1, h2, h3 = self.thresholds
        return float(np.interp(cusum, [0.0, h1, h2, h3, 2 * h3], [0.0, 0.25, 0.5, 0.75, 1.0]))

    def risks(self, cusums) -> list[float]:
        """:meth:`risk` of many CUSUM sums at once (equal to it, value by value)."""
        h1, h2, h3 = self.thresholds
        return np.interp(np.asarray(cusums, float), [0.0, h1, h2, h3, 2 * h3], [0.0, 0.25, 0.5, 0.75, 1.0]).tolist()


def fuse_risk(drift_risk: float, isolation_risk: float, isolation_weight: float) -> float:
    """``1 - (1 - drift_risk)(1 - isolation_weight * isolation_risk)``."""
    return float(1.0 - (1.0 - drift_risk) * (1.0 - isolation_weight * isolation_risk))
