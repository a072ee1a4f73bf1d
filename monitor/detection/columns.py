"""The columns detection adds to the windows, and the rows it adds to the rejects.

:data:`DETECTION_COLUMNS` are added to every usable window (``windows.parquet`` with detection,
docs/contract.md): its deviation per observable with its se, its stiffness and loss-factor
change, whether it lies in the baseline's domain, its isolation risk, and its bin's risk,
alert level and cause (:func:`add_window_columns`). Windows detection cannot use (a whole-belt
stiffness or the damping not positive) leave the windows and become rejects of reason
``non_positive_stiffness`` (:func:`dropped_rows`).
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from monitor.detection.deviations import Deviations, loss_factor_change, stiffness_change
from monitor.detection.evidence import BinAssessment
from monitor.detection.hysteresis import LEVELS
from monitor.detection.observables import OBSERVABLES
from monitor.identification.frames import empty_rejects_frame

__all__ = ["DETECTION_COLUMNS", "add_window_columns", "dropped_rows"]

#: Columns :meth:`monitor.detection.detector.Detector.update` adds to the windows.
DETECTION_COLUMNS: tuple[str, ...] = (
    *(f"dev_{name}{suffix}" for name in OBSERVABLES for suffix in ("", "_se")),
    "stiffness_change", "stiffness_change_se", "loss_factor_change", "loss_factor_change_se",
    "in_baseline_domain", "isolation_risk", "risk", "alert_level", "cause",
)


def add_window_columns(frame: pd.DataFrame, dev: Deviations, isolation: np.ndarray,
                       assessments: Sequence[BinAssessment], index: np.ndarray) -> None:
    """Add :data:`DETECTION_COLUMNS` to ``frame`` in place.

    Parameters
    ----------
    frame : DataFrame
        The windows, in the order of ``dev``.
    dev : Deviations
        Their deviations.
    isolation : ndarray
        Their isolation risk.
    assessments : sequence of BinAssessment
        Of the bins the windows fall in.
    index : ndarray of int
        Window ``i`` takes the risk, level and cause of ``assessments[index[i]]``.
    """
    cov = dev.covariance
    sd = np.sqrt(np.diagonal(cov, axis1=1, axis2=2))
    for j, name in enumerate(OBSERVABLES):
        frame[f"dev_{name}"] = np.where(dev.valid, dev.residual[:, j], np.nan)
        frame[f"dev_{name}_se"] = np.where(dev.valid, sd[:, j], np.nan)
    s, s_se = stiffness_change(dev.residual, cov)
    t, t_se = loss_factor_change(dev.residual, cov)
    frame["stiffness_change"], frame["stiffness_change_se"] = s, s_se
    frame["loss_factor_change"], frame["loss_factor_change_se"] = t, t_se
    frame["in_baseline_domain"] = dev.in_domain
    frame["isolation_risk"] = isolation
    frame["risk"] = np.array([a.risk for a in assessments], dtype=float)[index]
    frame["alert_level"] = pd.Series(np.array([LEVELS[a.level] for a in assessments], dtype=object)[index],
                                     index=frame.index, dtype="string")
    frame["cause"] = pd.Series(np.array([a.cause for a in assessments], dtype=object)[index], index=frame.index,
                               dtype="string")


def dropped_rows(windows: pd.DataFrame) -> pd.DataFrame:
    """Reject rows for windows detection cannot use: the columns and types of ``rejects.parquet``.

    ``segment`` and ``frequency_Hz`` are there when the windows have them (a replay's always
    do); no windows give an empty frame of every column of ``rejects.parquet``.
    """
    n = len(windows)
    if n == 0:
        return empty_rejects_frame()
    out = {"belt_id": pd.Series(windows["belt_id"] if n else [], dtype="string")}
    if "segment" in windows:
        out["segment"] = windows["segment"].astype("int64")
    for name in ("t_start", "t_end"):
        out[name] = windows[name] if n else pd.Series([], dtype="datetime64[ns, UTC]")
    out["reason"] = pd.Series(["non_positive_stiffness"] * n, dtype="string")
    out["detail"] = pd.Series(["a whole-belt stiffness or the damping coefficient is not positive"] * n, dtype="string")
    if "frequency_Hz" in windows:
        out["frequency_Hz"] = windows["frequency_Hz"].astype("Float64")
    return pd.DataFrame({k: pd.Series(v).reset_index(drop=True) for k, v in out.items()})
