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
from functools import cache

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc

from monitor.detection.deviations import Deviations, loss_factor_change, stiffness_change
from monitor.detection.evidence import BinAssessment
from monitor.detection.hysteresis import LEVELS
from monitor.detection.observables import OBSERVABLES
from monitor.identification.frames import column_names, empty_table, empty_windows_frame, rejects_schema, windows_schema

__all__ = ["DETECTION_COLUMNS", "detection_columns", "with_detection_columns", "with_outcome",
           "detected_windows_schema", "dropped_rows"]

#: Columns :meth:`monitor.detection.detector.Detector.update` adds to the windows.
DETECTION_COLUMNS: tuple[str, ...] = (
    *(f"dev_{name}{suffix}" for name in OBSERVABLES for suffix in ("", "_se")),
    "stiffness_change", "stiffness_change_se", "loss_factor_change", "loss_factor_change_se",
    "in_baseline_domain", "isolation_risk", "risk", "alert_level", "cause",
)
#: pandas types of the columns detection adds (all others float64).
_PANDAS_TYPES = {"in_baseline_domain": "bool", "alert_level": "string", "cause": "string"}
_DROPPED_DETAIL = "a whole-belt stiffness or the damping coefficient is not positive"
#: Arrow types of the columns detection adds.
_TYPES = {name: pa.bool_() if name == "in_baseline_domain" else pa.large_string() if name in ("alert_level", "cause")
          else pa.float64() for name in DETECTION_COLUMNS}


@cache
def detected_windows_schema() -> pa.Schema:
    """The Arrow schema of ``windows.parquet`` with detection (and the pandas metadata of its frame)."""
    frame = empty_windows_frame()
    for name in DETECTION_COLUMNS:
        frame[name] = pd.Series([], dtype=_PANDAS_TYPES.get(name, "float64"))
    return pa.Schema.from_pandas(frame, preserve_index=False)


def detection_columns(dev: Deviations, isolation: np.ndarray, assessments: Sequence[BinAssessment],
                      index: np.ndarray) -> dict[str, np.ndarray]:
    """The values of :data:`DETECTION_COLUMNS` for windows, in the order of ``dev``.

    Parameters
    ----------
    dev : Deviations
        The windows' deviations.
    isolation : ndarray
        Their isolation risk.
    assessments : sequence of BinAssessment
        Of the bins the windows fall in.
    index : ndarray of int
        Window ``i`` takes the risk, level and cause of ``assessments[index[i]]``.

    Returns
    -------
    dict
        ``{column: ndarray}`` (levels and causes as object arrays, a cause ``None`` where ok).
    """
    cov = dev.covariance
    sd = np.sqrt(np.diagonal(cov, axis1=1, axis2=2))
    out = {}
    for j, name in enumerate(OBSERVABLES):
        out[f"dev_{name}"] = np.where(dev.valid, dev.residual[:, j], np.nan)
        out[f"dev_{name}_se"] = np.where(dev.valid, sd[:, j], np.nan)
    out["stiffness_change"], out["stiffness_change_se"] = stiffness_change(dev.residual, cov)
    out["loss_factor_change"], out["loss_factor_change_se"] = loss_factor_change(dev.residual, cov)
    out["in_baseline_domain"] = np.asarray(dev.in_domain, dtype=bool)
    out["isolation_risk"] = np.asarray(isolation, dtype=float)
    out["risk"] = np.array([a.risk for a in assessments], dtype=float)[index]
    out["alert_level"] = np.array([LEVELS[a.level] for a in assessments], dtype=object)[index]
    out["cause"] = np.array([a.cause for a in assessments], dtype=object)[index]
    return out


def with_detection_columns(windows: pa.Table, values: dict[str, np.ndarray]) -> pa.Table:
    """``windows`` with :data:`DETECTION_COLUMNS` set to ``values`` (replaced where present).

    Windows with the columns of a replay get the schema of ``windows.parquet`` with detection
    (:func:`detected_windows_schema`).
    """
    schema = detected_windows_schema()
    arrays = [pa.array(values[name], type=_TYPES[name], from_pandas=True) for name in DETECTION_COLUMNS]
    if windows.column_names == windows_schema().names:  # a replay's windows
        return pa.Table.from_arrays(windows.columns + arrays, schema=schema)
    for name, array in zip(DETECTION_COLUMNS, arrays):
        if name in windows.column_names:
            windows = windows.set_column(windows.column_names.index(name), name, array)
        else:
            windows = windows.append_column(name, array)
    if windows.column_names == schema.names:
        windows = pa.Table.from_arrays(windows.columns, schema=schema)
    return windows


def with_outcome(windows: pa.Table, assessment: BinAssessment) -> pa.Table:
    """``windows`` of one bin with that bin's risk, alert level and cause (:class:`BinAssessment`)."""
    n = windows.num_rows
    level = LEVELS[assessment.level]
    for name, array in (("risk", pa.array(np.full(n, assessment.risk, dtype=float))),
                        ("alert_level", pa.array([level] * n, type=pa.large_string())),
                        ("cause", pa.array([assessment.cause] * n, type=pa.large_string()))):
        windows = windows.set_column(windows.column_names.index(name), windows.schema.field(name), array)
    return windows


def dropped_rows(windows: pa.Table) -> pa.Table:
    """Reject rows for windows detection cannot use: the columns and types of ``rejects.parquet``.

    ``segment`` and ``frequency_Hz`` are there when the windows have them (a replay's always
    do); no windows give an empty table of every column of ``rejects.parquet``.
    """
    n = windows.num_rows
    if n == 0:
        return empty_table(rejects_schema())
    schema = rejects_schema()
    present = set(column_names(windows))
    arrays, fields = [], []
    for field in schema:
        if field.name in ("segment", "frequency_Hz") and field.name not in present:
            continue
        if field.name == "reason":
            array = pa.array(["non_positive_stiffness"] * n, type=field.type)
        elif field.name == "detail":
            array = pa.array([_DROPPED_DETAIL] * n, type=field.type)
        else:
            array = pc.cast(windows.column(field.name), field.type)
        arrays.append(array)
        fields.append(field)
    if len(fields) == len(schema):
        return pa.Table.from_arrays(arrays, schema=schema)
    return pa.Table.from_arrays(arrays, schema=pa.schema(fields))
