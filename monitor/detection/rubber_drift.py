"""Drift of the rubber's own parameters: ``E_m1``, ``E_m2`` and ``eta_m`` against the M/f/T laws, per period.

A single window hardly determines ``E_m2`` and ``eta_m`` at the laws' low ``w tau``
(docs/physics.md §5); the windows of a period (a day by default) spread over several
frequencies, amplitudes and temperatures, and together they do. Each window ``i`` has an
expected rubber, the laws at its operating point (:class:`monitor.physics.laws.CombinedLaw`)
times the belt's commissioning ratios (the ``reference``, fitted the same way on its
commissioning windows, so that a belt which differs from the paper's specimen reads 1 while it
is as commissioned). One ratio per parameter, measured / expected, is fitted to every window's
``(q0, E', E'')`` by generalised least squares with the window's 3x3 covariance (from the
``_se`` and ``corr_*`` columns), Gauss-Newton on the log ratios:

    E_m1 = r1 E_m1,i,   E_m2 = r2 E_m2,i,   eta_m = r3 eta_m,i,
    (q0, E', E'')_i = standard linear solid of these at w_i          (docs/physics.md §1).

The covariance of the ratios is that of the fit, widened by ``chi2/dof`` when the windows scatter
more than their covariances say (the ratio model does not hold exactly, e.g. for a gain error).
A degumming of debonded fraction ``d`` with dissipation gain ``g`` is exactly such a ratio
change: ``(1 - d, 1 - d, 1 + g d)`` (§7); a load-cell gain error is not (§6: the cords' known
share is subtracted first, so the rubber moves by other factors).

A ratio whose standard error exceeds ``max_relative_se`` is reported as NaN with the reason in
``note`` (typically ``E_m2`` and ``eta_m`` of a period whose windows share one low frequency):
the data do not determine it.

:class:`RubberDriftTracker` accumulates a stream of windows per belt and period;
:func:`fit_ratios` is one period's fit. The rows are ``drift.parquet`` (:data:`DRIFT_COLUMNS`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc

from monitor.errors import InputDataError
from monitor.identification.frames import as_table, column
from monitor.physics.laws import CombinedLaw
from monitor.times import times_ns

__all__ = ["RATIO_PARAMETERS", "DRIFT_COLUMNS", "RubberDriftSettings", "RubberRatios", "fit_ratios",
           "RubberDriftTracker"]

#: The rubber parameters whose ratios are tracked, in order.
RATIO_PARAMETERS = ("E_m1", "E_m2", "eta_m")
_LAW_NAMES = ("E_m1_MPa", "E_m2_MPa", "eta_m_MPa_s")
_OBSERVED = ("relaxed_MPa", "storage_MPa", "loss_MPa")
_CORRELATIONS = ((0, 1, "corr_relaxed_storage"), (0, 2, "corr_relaxed_loss"), (1, 2, "corr_storage_loss"))
_NEEDED = ("t_start", "t_end", "amplitude_mm", "frequency_Hz", "temperature_C", *_OBSERVED, *(f"{o}_se" for o in _OBSERVED))

#: Columns of ``drift.parquet``, in order.
DRIFT_COLUMNS = (
    "belt_id", "period_start", "period_end", "n_windows", "frequency_min_Hz", "frequency_max_Hz",
    *(name for p in RATIO_PARAMETERS for name in (f"{p}_ratio", f"{p}_ratio_se")),
    "corr_E_m1_E_m2", "corr_E_m1_eta_m", "corr_E_m2_eta_m", "chi2", "dof", "reference", "complete", "note",
)


@dataclass(frozen=True)
class RubberDriftSettings:
    """How the windows are grouped and when a ratio counts as determined.

    Parameters
    ----------
    period_s : float
        Length of a period (UTC-aligned): a day by default.
    min_windows : int
        Fewest windows a period needs for a fit.
    max_relative_se : float
        A ratio whose standard error exceeds this (as a fraction of 1) is reported as
        undetermined: 0.05, a 95 % interval wider than ±10 %, which cannot show the few
        percent a degumming changes. The laws fix how each parameter varies with the
        operating point, so the three ratios are determined even at one frequency in
        principle (``E_m2`` then mostly through ``q0``); how well depends on ``w tau`` and on
        the spread of the frequencies (docs/physics.md §5), which is what the standard error
        says.
    max_chi2_per_dof : float
        Above it the note says the windows do not fit one set of ratios (their errors are
        widened by ``chi2/dof`` whatever its value).
    """

    period_s: float = 86_400.0
    min_windows: int = 10
    max_relative_se: float = 0.05
    max_chi2_per_dof: float = 2.0

    def __post_init__(self) -> None:
        if not self.period_s > 0 or self.min_windows < 2 or not self.max_relative_se > 0:
            raise ValueError("period_s and max_relative_se must be positive, min_windows at least 2")


@dataclass(frozen=True)
class RubberRatios:
    """One fit of the three ratios.

    Attributes
    ----------
    values : ndarray, (3,)
        ``E_m1, E_m2, eta_m`` measured / expected (NaN where undetermined).
    covariance : ndarray, (3, 3)
        Of the ratios (of the fitted ones, before any is set to NaN).
    chi2 : float
    dof : int
    n_windows : int
    frequency_range_Hz : tuple of float
    note : str
        Why a ratio is NaN ("" when all are determined).
    """

    values: np.ndarray
    covariance: np.ndarray
    chi2: float
    dof: int
    n_windows: int
    frequency_range_Hz: tuple[float, float]
    note: str = ""

    @property
    def standard_errors(self) -> np.ndarray:
        return np.sqrt(np.diag(self.covariance))


def _observations(w: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """``(q0, E', E'')`` of each window and their 3x3 covariance."""
    obs = np.stack([w[c].to_numpy(dtype=float) for c in _OBSERVED], axis=1)
    se = np.stack([w[f"{c}_se"].to_numpy(dtype=float) for c in _OBSERVED], axis=1)
    corr = np.broadcast_to(np.eye(3), (len(w), 3, 3)).copy()
    for i, j, name in _CORRELATIONS:
        if name in w:
            corr[:, i, j] = corr[:, j, i] = w[name].to_numpy(dtype=float)
    return obs, corr * se[:, :, None] * se[:, None, :]


def _disjoint(w: pd.DataFrame) -> np.ndarray:
    """Positions of windows that share no samples: in time order, each one starting at or after the
    end of the last kept (rolling windows overlap by all but one period; their errors are nearly
    the same, and a fit that took them as independent would state too small an uncertainty)."""
    order = np.argsort(times_ns(w["t_start"]), kind="stable")
    starts, ends = times_ns(w["t_start"])[order], times_ns(w["t_end"])[order]
    keep, last_end = [], None
    for k, (a, b) in enumerate(zip(starts.tolist(), ends.tolist())):
        if last_end is None or a >= last_end:
            keep.append(order[k])
            last_end = b
    return np.asarray(keep, dtype=np.int64)


def _model(log_ratio: np.ndarray, expected: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """``(q0, E', E'')`` of the standard linear solids ``exp(log_ratio) * expected`` at ``omega``, (n, 3)."""
    e1, e2, eta = (expected * np.exp(log_ratio)).T
    q0 = e1 * e2 / (e1 + e2)
    x2 = (omega * eta / (e1 + e2)) ** 2
    delta = e1 - q0
    return np.stack([q0, q0 + delta * x2 / (1 + x2), delta * np.sqrt(x2) / (1 + x2)], axis=1)


def fit_ratios(windows, law: CombinedLaw, reference=None, settings: RubberDriftSettings | None = None) -> RubberRatios:
    """The ratios of one period's windows (module docstring).

    Parameters
    ----------
    windows : DataFrame or pyarrow.Table
        Accepted windows of one belt (``windows.parquet`` columns: operating point, the
        observables with ``_se`` and ``corr_*``).
    law : CombinedLaw
        The M/f/T laws.
    reference : sequence of float, optional
        The belt's commissioning ratios (default 1, 1, 1: against the laws themselves).
    settings : RubberDriftSettings, optional

    Returns
    -------
    RubberRatios

    Raises
    ------
    InputDataError
        Too few usable windows, or a fit that does not converge.
    """
    s = settings or RubberDriftSettings()
    w = windows.to_pandas() if isinstance(windows, pa.Table) else windows
    missing = [c for c in _NEEDED if c not in w]
    if missing:
        raise InputDataError(f"windows lack column(s) {', '.join(missing)} for the rubber's drift")
    w = w.iloc[_disjoint(w)]
    obs, cov = _observations(w)
    M, f, T = (w[c].to_numpy(dtype=float) for c in ("amplitude_mm", "frequency_Hz", "temperature_C"))
    T = np.where(np.isfinite(T), T, np.mean(law.laws["temperature_C"]["E_m1_MPa"].domain))
    ok = (np.all(np.isfinite(obs), axis=1) & np.all(np.isfinite(cov), axis=(1, 2)) & np.isfinite(M) & (f > 0)
          & np.all(np.linalg.eigvalsh(np.where(np.isfinite(cov), cov, 0.0)) > 0, axis=1))
    if ok.sum() < s.min_windows:
        raise InputDataError(f"{int(ok.sum())} usable windows, fewer than the {s.min_windows} a period needs")
    obs, cov, M, f, T = obs[ok], cov[ok], M[ok], f[ok], T[ok]
    prediction = law.predict(M, f, T).values
    expected = np.stack([prediction[name] for name in _LAW_NAMES], axis=1)
    expected = expected * np.asarray(reference if reference is not None else (1.0, 1.0, 1.0), dtype=float)
    omega = 2 * np.pi * f
    whiten = np.linalg.inv(np.linalg.cholesky(cov))

    def residual(theta):
        return np.einsum("nij,nj->ni", whiten, obs - _model(theta, expected, omega)).ravel()

    theta = np.zeros(3)
    for _ in range(60):
        r = residual(theta)
        J = np.empty((r.size, 3))
        for j in range(3):
            h = np.zeros(3)
            h[j] = 1e-6
            J[:, j] = (residual(theta - h) - residual(theta + h)) / 2e-6  # d(model)/d theta, whitened
        step, *_ = np.linalg.lstsq(J, r, rcond=None)
        step = np.clip(step, -0.5, 0.5)
        theta = theta + step
        if np.all(np.abs(step) < 1e-10):
            break
    else:
        raise InputDataError("the ratio fit did not converge")
    r = residual(theta)
    chi2, dof = float(r @ r), int(r.size - 3)
    scale = max(1.0, chi2 / dof) if dof > 0 else 1.0
    cov_log = np.linalg.pinv(J.T @ J) * scale
    ratios = np.exp(theta)
    cov_ratio = cov_log * np.outer(ratios, ratios)  # delta method from the log ratios
    values, notes = ratios.copy(), []
    se = np.sqrt(np.diag(cov_ratio))
    if dof >= 10 and chi2 / dof > s.max_chi2_per_dof:
        notes.append(f"the windows do not fit one set of ratios (chi2/dof {chi2 / dof:.1f}): the rubber changed "
                     "within the period, or not as a scaling of the laws (e.g. a load-cell gain error)")
    for k, name in enumerate(RATIO_PARAMETERS):
        if not se[k] <= s.max_relative_se:
            values[k] = np.nan
            notes.append(f"{name} undetermined: standard error {se[k]:.2g} of the ratio, with frequencies "
                         f"{f.min():.3g}-{f.max():.3g} Hz")
    return RubberRatios(values, cov_ratio, chi2, dof, int(ok.sum()), (float(f.min()), float(f.max())), "; ".join(notes))


@dataclass
class _Period:
    index: int
    parts: list = field(default_factory=list)


class RubberDriftTracker:
    """The ratios of every belt and period of a stream of windows (``drift.parquet``).

    Parameters
    ----------
    law : CombinedLaw, optional
        Default: the paper's refit laws.
    references : dict, optional
        ``{belt_id: (r1, r2, r3)}`` commissioning ratios (belts without one are compared with
        the laws themselves, noted in the ``reference`` column).
    settings : RubberDriftSettings, optional
    """

    def __init__(self, law: CombinedLaw | None = None, references: dict | None = None,
                 settings: RubberDriftSettings | None = None):
        self.law = law or CombinedLaw.from_paper()
        self.references = dict(references or {})
        self.settings = settings or RubberDriftSettings()
        self._open: dict[str, _Period] = {}
        self._rows: list[dict] = []

    def add(self, windows) -> None:
        """Windows of one or several belts, in time order per belt."""
        table = as_table(windows)
        if table.num_rows == 0:
            return
        period_ns = self.settings.period_s * 1e9
        for belt_id in sorted(map(str, pc.unique(table.column("belt_id")).to_pylist())):
            rows = table.filter(pc.equal(pc.cast(table.column("belt_id"), pa.large_string()), belt_id))
            index = np.floor(column(rows, "t_start") / period_ns).astype(np.int64)
            for k in np.unique(index).tolist():
                part = rows.filter(pa.array(index == k))
                current = self._open.get(belt_id)
                if current is not None and current.index != k:
                    self._close(belt_id, current, complete=True)
                    current = None
                if current is None:
                    current = self._open[belt_id] = _Period(k)
                current.parts.append(part)

    def finish(self) -> pd.DataFrame:
        """Every period's row, the still open ones fitted with what they hold (``complete`` False)."""
        for belt_id, period in sorted(self._open.items()):
            self._close(belt_id, period, complete=False)
        self._open = {}
        frame = pd.DataFrame(self._rows, columns=list(DRIFT_COLUMNS))
        return frame.astype({"n_windows": "int64", "dof": "int64", "complete": "bool"})

    def _close(self, belt_id: str, period: _Period, complete: bool) -> None:
        windows = pa.concat_tables(period.parts)
        period_ns = int(self.settings.period_s * 1e9)
        start = pd.Timestamp(period.index * period_ns, tz="UTC")
        reference = self.references.get(belt_id)
        row = {"belt_id": belt_id, "period_start": start, "period_end": start + pd.Timedelta(period_ns, "ns"),
               "n_windows": windows.num_rows, "reference": "commissioning" if reference is not None else "laws",
               "complete": complete}
        try:
            fit = fit_ratios(windows, self.law, reference, self.settings)
        except InputDataError as exc:
            row.update({name: math.nan for name in DRIFT_COLUMNS if name not in row and name != "note"})
            row.update(dof=0, note=str(exc))
        else:
            se = fit.standard_errors
            corr = fit.covariance / np.outer(se, se)
            row.update(frequency_min_Hz=fit.frequency_range_Hz[0], frequency_max_Hz=fit.frequency_range_Hz[1],
                       chi2=fit.chi2, dof=fit.dof, note=fit.note, corr_E_m1_E_m2=corr[0, 1], corr_E_m1_eta_m=corr[0, 2],
                       corr_E_m2_eta_m=corr[1, 2])
            for k, name in enumerate(RATIO_PARAMETERS):
                row[f"{name}_ratio"] = float(fit.values[k])
                row[f"{name}_ratio_se"] = float(se[k]) if np.isfinite(fit.values[k]) else math.nan
            row["n_windows"] = fit.n_windows
        self._rows.append(row)
