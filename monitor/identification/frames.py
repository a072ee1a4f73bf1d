"""The frames identification writes: columns and types of ``windows.parquet`` and ``rejects.parquet``.

Times are columns of integer ns since the epoch, stored as ``timestamp[ns, UTC]``
(docs/contract.md). :class:`WindowBatch` is what the windower hands out per chunk.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from monitor.physics.description import BeltDescription
from monitor.physics.fourier import HarmonicFit
from monitor.physics.inversion import identify

__all__ = [
    "WINDOW_HEAD_TYPES", "WINDOW_DIAGNOSTIC_TYPES", "REJECT_TYPES", "WINDOW_COLUMNS", "REJECT_COLUMNS",
    "WindowBatch", "typed_frame", "empty_windows_frame", "empty_rejects_frame",
]

_TIME = "time"  # a column of int ns since the epoch, stored as timestamp[ns, UTC]


#: Columns of ``windows.parquet`` this module adds before the identification's own, and their types.
WINDOW_HEAD_TYPES = {
    "belt_id": "string", "segment": "int64", "epoch": "int64", "t_start": _TIME, "t_end": _TIME,
    "n_samples": "int64", "sample_rate_Hz": "float64", "temperature_C": "float64",
    "temperature_flag": "string", "temperature_age_s": "float64",
}


#: Columns of ``windows.parquet`` after the identification's own: the window's diagnostics.
WINDOW_DIAGNOSTIC_TYPES = {
    name: "float64"
    for name in ("frequency_se_Hz", "timing_jitter", "amplitude_spread", "offset_spread", "phase_spread_rad", "spike_score")
}


#: Columns of ``rejects.parquet`` and their types.
REJECT_TYPES = {
    "belt_id": "string", "segment": "int64", "t_start": _TIME, "t_end": _TIME, "reason": "string",
    "detail": "string", "frequency_Hz": "Float64",
}


#: Columns of ``windows.parquet`` this module adds before the identification's own.
WINDOW_COLUMNS = tuple(WINDOW_HEAD_TYPES)


#: Columns of ``rejects.parquet``.
REJECT_COLUMNS = tuple(REJECT_TYPES)


@dataclass(frozen=True)
class WindowBatch:
    """Windows of one belt from one chunk.

    Attributes
    ----------
    windows : DataFrame
        Accepted windows, time ordered.
    rejects : DataFrame
        Rejected windows and stretches, time ordered.
    """

    windows: pd.DataFrame
    rejects: pd.DataFrame

    @property
    def empty(self) -> bool:
        return self.windows.empty and self.rejects.empty


def _time_column(values_ns) -> pd.Series:
    return pd.Series(pd.to_datetime(np.asarray(values_ns, dtype=np.int64), unit="ns", utc=True))


def typed_frame(types: dict, values: dict) -> pd.DataFrame:
    """A frame with the columns of ``types`` (in its order and with its types) from ``values``."""
    if values.keys() != types.keys():
        raise ValueError(f"columns {sorted(values)} given for {sorted(types)}")
    return pd.DataFrame({
        name: _time_column(values[name]) if kind == _TIME else pd.Series(values[name], dtype=kind)
        for name, kind in types.items()
    })


def empty_rejects_frame() -> pd.DataFrame:
    """A rejects frame with no rows and the right column types."""
    return _EMPTY_REJECTS.copy()


_EMPTY_REJECTS = typed_frame(REJECT_TYPES, {name: [] for name in REJECT_TYPES})


def empty_windows_frame() -> pd.DataFrame:
    """A windows frame with no rows (the columns of a real one, float where unknown)."""
    if not _EMPTY_WINDOWS:
        _EMPTY_WINDOWS.append(_empty_windows())
    return _EMPTY_WINDOWS[0].copy()


_EMPTY_WINDOWS: list[pd.DataFrame] = []


def _empty_windows() -> pd.DataFrame:
    empty_fit = HarmonicFit(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros(0), np.zeros(0),
                            np.zeros((0, 2)), np.zeros(0, dtype=np.int64))
    frame = identify(empty_fit, empty_fit, BeltDescription().geometry, BeltDescription().cords).to_frame()
    head = typed_frame(WINDOW_HEAD_TYPES, {name: [] for name in WINDOW_HEAD_TYPES})
    extra = typed_frame(WINDOW_DIAGNOSTIC_TYPES, {name: [] for name in WINDOW_DIAGNOSTIC_TYPES})
    return pd.concat([head, frame, extra], axis=1)
