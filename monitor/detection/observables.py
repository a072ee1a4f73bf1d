"""Whole-belt observables of each window, with their covariance (docs/physics.md §6).

Detection is driven by quantities that are well determined in every regime (docs/physics.md §5),
taken for the **whole belt** (cords and rubber together), where the signatures of the causes
are clean:

================  ===========================  =====================================
observable        definition                   unit
================  ===========================  =====================================
static stiffness  ``k_s = a0 / x0``            N/mm
dynamic stiffness ``k_d = b1 / M``             N/mm (the storage stiffness)
damping coeff.    ``c = a1 / (w M)``           N*s/mm (the loss stiffness over ``w``)
================  ===========================  =====================================

They are handled as natural logarithms, so a deviation of 0.01 is a 1 % change and a
load-cell gain error ``g`` moves all three by ``log(1 + g)``. The whole-belt loss factor is
``a1/b1 = w c / k_d``; its log change is ``dev(c) - dev(k_d)``.

Each quantity is an affine function of the rubber observable the inversion reports
(``k_s = S_c E_f/L + (S_m/L) q0``, ``k_d = S_c E_f/L + (S_m/L) E'``,
``w c = S_c w eta_f/L + (S_m/L) E''``), so their covariance is ``(S_m/L)^2`` times the covariance
of ``(q0, E', E'')``, which the windows carry as standard errors and correlations.

:func:`whole_belt_log` gives the same observables from the belt model (cords, geometry and a
rubber, :meth:`monitor.physics.model.Belt.steady_state`), for baselines and for the truth of
simulations; :func:`degumming_loss_factor_ratio` the loss-factor rise a degumming implies at an
operating point (docs/physics.md §7).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from monitor.errors import InputDataError
from monitor.identification.frames import column, column_names
from monitor.physics.description import BeltDescription
from monitor.physics.model import BeltGeometry, StandardLinearSolid

__all__ = [
    "OBSERVABLES",
    "REQUIRED_COLUMNS",
    "whole_belt_log",
    "degumming_loss_factor_ratio",
    "Observations",
    "observe",
]

#: Names of the whole-belt observables, in column order of every array here.
OBSERVABLES: tuple[str, ...] = ("static_stiffness", "dynamic_stiffness", "damping_coefficient")

#: Columns a windows frame must have for detection.
REQUIRED_COLUMNS: tuple[str, ...] = (
    "belt_id", "t_start", "t_end", "frequency_Hz", "amplitude_mm", "offset_mm", "temperature_C",
    "a0_N", "a1_N", "b1_N", "relaxed_MPa_se", "storage_MPa_se", "loss_MPa_se",
    "corr_relaxed_storage", "corr_relaxed_loss", "corr_storage_loss",
)

#: Smallest standard error allowed on a log observable (keeps covariances invertible).
_SE_FLOOR = 1e-9


def whole_belt_log(belt: BeltDescription, rubber: StandardLinearSolid, amplitude_mm, frequency_Hz) -> np.ndarray:
    """Log whole-belt observables (:data:`OBSERVABLES`) of a belt with ``rubber`` at ``M``, ``f``.

    ``log(a0/x0), log(b1/M), log(a1/(w M))`` of the steady state (:meth:`monitor.physics.model.Belt.steady_state`);
    none depends on the offset ``x0``.

    Parameters
    ----------
    belt : BeltDescription
        Cords and geometry.
    rubber : StandardLinearSolid or StandardLinearSolidArray
        Scalars, or arrays broadcasting with ``amplitude_mm`` and ``frequency_Hz``.
    amplitude_mm, frequency_Hz : float or ndarray
        ``M`` and ``f``.

    Returns
    -------
    ndarray, (..., 3)
    """
    M = np.asarray(amplitude_mm, dtype=float)
    omega = 2 * np.pi * np.asarray(frequency_Hz, dtype=float)
    coef = belt.belt(rubber).steady_state(M, frequency_Hz, 1.0)  # a0 per mm of offset at x0 = 1 mm
    return np.log(np.stack(np.broadcast_arrays(coef.a0_N, coef.b1_N / M, coef.a1_N / (omega * M)), axis=-1))


def degumming_loss_factor_ratio(log_values, frequency_Hz, belt: BeltDescription, damping_gain: float = 0.0) -> np.ndarray:
    """Rise of the whole-belt log loss factor per unit fall of the log stiffness in an early degumming.

    Degumming (docs/physics.md §7, :class:`monitor.datasets.degumming.Degumming`) scales the rubber's
    springs by ``1 - d`` and its dashpot by ``1 + g d``, i.e.
    ``E*(w) -> (1 - d) E*(w (1 + g d)/(1 - d))``. To first order in ``d`` the relaxed modulus falls
    by ``d q0`` and

        dE' = -d [E' - (1 + g) w dE'/dw],     dE'' = -d [E'' - (1 + g) w dE''/dw],

    where for a standard linear solid with ``x = w tau = (E' - q0)/E''`` (docs/physics.md §2, §7)
    ``w dE'/dw = 2 x E''/(1 + x^2)`` and ``w dE''/dw = E'' (1 - x^2)/(1 + x^2)``. The rubber's
    ``q0, E', E''`` at each point are those the given whole-belt observables imply once the cords'
    known part is removed, so the ratio follows the baseline it is computed from (learned or the
    paper's). It is the loss-factor change ``dlog c - dlog k_d`` over minus the stiffness change,
    the plain mean of ``dlog k_s`` and ``dlog k_d``; ``g = 0`` (damping unchanged) gives the
    smallest ratio of any ``g >= 0``. Over the laws' domain it runs from about 0.70 (f 0.12 Hz,
    M 0.75 mm, where ``w tau`` reaches 0.4) to 1.00 (f 0.02 Hz) for ``g = 0``; an exact finite
    ``d`` of 5 % gives up to 2.5 % less than this first-order value.

    Parameters
    ----------
    log_values : ndarray, (..., 3)
        Log whole-belt observables (:data:`OBSERVABLES`) of the healthy belt, e.g. a baseline's.
    frequency_Hz : ndarray, (...)
    belt : BeltDescription
        Cords and geometry.
    damping_gain : float
        ``g``.

    Returns
    -------
    ndarray, (...)
        The ratio; 1 (the limit without dispersion) where the observables imply no rubber
        stiffness to lose.
    """
    k_static, k_dynamic, damping = np.moveaxis(np.exp(np.asarray(log_values, dtype=float)), -1, 0)
    g, cords = belt.geometry, belt.cords
    omega = 2 * np.pi * np.asarray(frequency_Hz, dtype=float)
    area = g.matrix_area_mm2 / g.gauge_length_mm
    cord_stiffness = g.total_cord_area_mm2 * cords.modulus_MPa / g.gauge_length_mm
    relaxed = (k_static - cord_stiffness) / area
    storage = (k_dynamic - cord_stiffness) / area
    loss = omega * (damping - g.total_cord_area_mm2 * cords.damping_MPa_s / g.gauge_length_mm) / area
    with np.errstate(divide="ignore", invalid="ignore"):
        x = np.where((loss > 0) & (storage > relaxed), (storage - relaxed) / loss, 0.0)
        lag = 1.0 + damping_gain
        d_static = -area * relaxed / k_static
        d_dynamic = -area * (storage - lag * 2 * x * loss / (1 + x**2)) / k_dynamic
        d_damping = -area * (loss - lag * loss * (1 - x**2) / (1 + x**2)) / (omega * damping)
        stiffness = (d_static + d_dynamic) / 2
        ratio = (d_damping - d_dynamic) / -stiffness
    return np.where(np.isfinite(ratio) & (stiffness < 0), ratio, 1.0)


def _require(frame, columns) -> None:
    present = set(column_names(frame))
    missing = [c for c in columns if c not in present]
    if missing:
        raise InputDataError(f"windows lack column(s) {', '.join(missing)} needed for detection")


@dataclass(frozen=True)
class Observations:
    """Whole-belt observables of a batch of windows (natural logs), with covariance.

    Attributes
    ----------
    log_values : ndarray, (n, 3)
        ``log`` of :data:`OBSERVABLES`.
    covariance : ndarray, (n, 3, 3)
        Covariance of ``log_values`` from the identification.
    amplitude_mm, frequency_Hz, temperature_C : ndarray, (n,)
        Operating point ``M, f, T`` (``T`` may be NaN when not measured).
    rubber_share : ndarray, (n,)
        Share of the rubber in the static stiffness, ``S_m q0 / (L k_s)``: a degumming that
        lowers the rubber springs by ``d`` lowers ``k_s`` by ``rubber_share * d``.
    valid : ndarray of bool, (n,)
        False where a stiffness or the damping is not positive and finite (such a window
        cannot be compared with a baseline and counts as rejected).
    """

    log_values: np.ndarray
    covariance: np.ndarray
    amplitude_mm: np.ndarray
    frequency_Hz: np.ndarray
    temperature_C: np.ndarray
    rubber_share: np.ndarray
    valid: np.ndarray

    def __len__(self) -> int:
        return self.log_values.shape[0]


def observe(windows, geometry: BeltGeometry) -> Observations:
    """Whole-belt observables of every window, with their covariance.

    Parameters
    ----------
    windows : DataFrame or pyarrow.Table
        Accepted windows (columns of :meth:`monitor.physics.inversion.Identification.to_frame`).
    geometry : BeltGeometry
        The belt's section, for the factor ``S_m / L`` between the rubber observables and
        the whole-belt stiffnesses.

    Returns
    -------
    Observations
    """
    _require(windows, [c for c in REQUIRED_COLUMNS if c not in ("belt_id", "t_start", "t_end")])
    col = {name: column(windows, name, float) for name in REQUIRED_COLUMNS[3:]}
    relaxed = (column(windows, "relaxed_MPa", float) if "relaxed_MPa" in column_names(windows)
               else np.full(len(windows), np.nan))
    omega = 2 * np.pi * col["frequency_Hz"]
    M, x0 = col["amplitude_mm"], col["offset_mm"]
    with np.errstate(divide="ignore", invalid="ignore"):
        k = np.stack([col["a0_N"] / x0, col["b1_N"] / M, col["a1_N"] / M], axis=1)  # N/mm
        c = k / np.stack([np.ones_like(omega), np.ones_like(omega), omega], axis=1)
        valid = np.all(np.isfinite(c) & (c > 0), axis=1)
        log_values = np.where(valid[:, None], np.log(np.where(c > 0, c, 1.0)), 0.0)
        scale = geometry.matrix_area_mm2 / geometry.gauge_length_mm
        se = scale * np.stack([col["relaxed_MPa_se"], col["storage_MPa_se"], col["loss_MPa_se"]], axis=1) / k
    se = np.where(np.isfinite(se), np.maximum(se, _SE_FLOOR), np.inf)
    valid &= np.all(np.isfinite(se), axis=1)
    se = np.where(valid[:, None], se, 1.0)
    corr = np.ones((len(windows), 3, 3))
    for (i, j), name in {(0, 1): "corr_relaxed_storage", (0, 2): "corr_relaxed_loss", (1, 2): "corr_storage_loss"}.items():
        r = np.clip(np.nan_to_num(col[name], nan=0.0), -1.0, 1.0)
        corr[:, i, j] = corr[:, j, i] = r
    cov = corr * se[:, :, None] * se[:, None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        share = scale * relaxed / k[:, 0]
    return Observations(log_values, cov, M, col["frequency_Hz"], col["temperature_C"], share, valid)
