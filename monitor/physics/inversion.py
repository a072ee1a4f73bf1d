"""From fitted Fourier coefficients to moduli and damping, with propagated covariance.

The correct inversion (docs/physics.md §2), not the paper's eq. 4.8:

1. the displacement fit gives ``x0``, ``M`` and the phase of ``x = x0 + M sin(wt + phi)``;
   the force coefficients are rotated into that phase, giving the paper's ``a0, a1, b1``;
2. the cords' share (Kelvin, eq. 4.2 times ``n``) is removed:
   ``q0 = a0m L/(x0 S_m)``, ``E' = b1m L/(M S_m)``, ``E'' = a1m L/(M S_m)``;
3. ``w tau = (E' - q0)/E''``, ``Delta = E'' (1 + (w tau)^2)/(w tau)``,
   ``E_m1 = q0 + Delta``, ``E_m2 = q0 E_m1/Delta``, ``eta_m = tau (E_m1 + E_m2)``.

Erratum: the paper's closed forms (eq. 4.8) are not the inverse of eq. 4.7. On the
round-trip coefficients of section 4 they give E_m1 = 6762.7, E_m2 = 2523.2,
eta_m = 6.68e6 instead of 684.6, 2059.7, 5487.4 (:func:`paper_eq_4_8`, kept only to show it).

A window is admissible only when ``E'' > 0`` and ``E' > q0``; otherwise no standard linear
solid explains it and it is rejected with that reason (never returned as NaN).

``q0, E', E''`` and ``tan delta`` are well determined in every regime; ``E_m2`` and
``eta_m`` can be very uncertain when ``w tau`` is small (docs/physics.md §5).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pandas as pd

from monitor.physics.fourier import HarmonicFit
from monitor.physics.model import BeltGeometry, KelvinCords, StandardLinearSolid
from monitor.physics.uncertainty import propagate_covariance

__all__ = [
    "Identification",
    "QUANTITIES",
    "identify",
    "rubber_from_observables",
    "identify_single_cord",
    "paper_eq_4_8",
    "REASONS",
]

#: Quantities of an :class:`Identification`, in column order.
QUANTITIES: tuple[str, ...] = (
    "offset_mm",
    "amplitude_mm",
    "a0_N",
    "a1_N",
    "b1_N",
    "relaxed_MPa",
    "storage_MPa",
    "loss_MPa",
    "tan_delta",
    "E_m1_MPa",
    "E_m2_MPa",
    "eta_m_MPa_s",
)

#: Why a window can be rejected by the inversion, and what it means.
REASONS: dict[str, str] = {
    "non_finite": "the fit produced a non-finite coefficient",
    "no_oscillation": "displacement amplitude is not significantly above zero",
    "offset_not_positive": "mean displacement is not significantly positive, so q0 is undetermined",
    "loss_not_positive": "loss modulus E'' <= 0: energy is not dissipated as a solid would",
    "storage_not_above_relaxed": "storage modulus E' <= relaxed modulus q0: no standard linear solid fits",
}

#: Minimum ratio of a value to its standard error for amplitude and offset.
SIGNIFICANCE = 3.0


def rubber_from_observables(relaxed, storage, loss, omega):
    """Standard-linear-solid parameters from ``q0, E', E''`` at angular frequency ``omega``.

    Works on real or complex arrays (complex-step differentiable).

    Returns
    -------
    E_m1, E_m2, eta_m : ndarray
    """
    wtau = (storage - relaxed) / loss
    delta = loss * (1.0 + wtau**2) / wtau
    e1 = relaxed + delta
    e2 = relaxed * e1 / delta
    tau = wtau / omega
    return e1, e2, tau * (e1 + e2)


def _invert(u, omega, geometry: BeltGeometry):
    """Map inputs to :data:`QUANTITIES` (analytic; complex-step safe).

    ``u[..., :]`` = displacement (c0, c1, s1), force (c0, c1, s1), cord ``E_f``, ``eta_f``.
    """
    xc0, xc1, xs1, fc0, fc1, fs1, e_f, eta_f = np.moveaxis(u, -1, 0)
    L, S_m, S_c = geometry.gauge_length_mm, geometry.matrix_area_mm2, geometry.total_cord_area_mm2
    amplitude = np.sqrt(xc1**2 + xs1**2)
    # x = x0 + M sin(wt + phi): M sin(phi) = xc1, M cos(phi) = xs1
    b1 = (fc1 * xc1 + fs1 * xs1) / amplitude
    a1 = (fc1 * xs1 - fs1 * xc1) / amplitude
    a0 = fc0
    relaxed = (a0 - xc0 / L * S_c * e_f) * L / (xc0 * S_m)
    storage = (b1 - amplitude / L * S_c * e_f) * L / (amplitude * S_m)
    loss = (a1 - amplitude / L * S_c * omega * eta_f) * L / (amplitude * S_m)
    e1, e2, eta = rubber_from_observables(relaxed, storage, loss, omega)
    return np.stack(
        [xc0, amplitude, a0, a1, b1, relaxed, storage, loss, loss / storage, e1, e2, eta], axis=-1
    )


@dataclass(frozen=True)
class Identification:
    """Identified quantities of a batch of windows, each with its covariance.

    Attributes
    ----------
    frequency_Hz : ndarray, (n,)
    values : ndarray, (n, 12)
        Columns :data:`QUANTITIES`.
    covariance : ndarray, (n, 12, 12)
    reason : ndarray of object, (n,)
        ``None`` for an accepted window, else a key of :data:`REASONS`.
    detail : ndarray of object, (n,)
        The numbers behind a rejection, else ``None``.
    displacement_fit, force_fit : HarmonicFit
        The fits the identification was made from.
    """

    frequency_Hz: np.ndarray
    values: np.ndarray
    covariance: np.ndarray
    reason: np.ndarray
    detail: np.ndarray
    displacement_fit: HarmonicFit
    force_fit: HarmonicFit

    names: ClassVar[tuple[str, ...]] = QUANTITIES

    def __len__(self) -> int:
        return self.values.shape[0]

    def _index(self, name: str) -> int:
        try:
            return QUANTITIES.index(name)
        except ValueError:
            raise KeyError(f"unknown quantity {name!r}; known: {', '.join(QUANTITIES)}") from None

    def __getitem__(self, name: str) -> np.ndarray:
        return self.values[:, self._index(name)]

    def standard_error(self, name: str) -> np.ndarray:
        """Standard error of one quantity, (n,)."""
        i = self._index(name)
        return np.sqrt(np.maximum(self.covariance[:, i, i], 0.0))

    def covariance_of(self, names) -> np.ndarray:
        """Covariance block of the named quantities, (n, k, k)."""
        idx = [self._index(n) for n in names]
        return self.covariance[:, idx][:, :, idx]

    @property
    def accepted(self) -> np.ndarray:
        """Mask of admissible windows."""
        return np.array([r is None for r in self.reason], dtype=bool)

    def take(self, index) -> "Identification":
        """The windows selected by ``index`` (mask or integers)."""
        return Identification(
            self.frequency_Hz[index],
            self.values[index],
            self.covariance[index],
            self.reason[index],
            self.detail[index],
            self.displacement_fit.take(index),
            self.force_fit.take(index),
        )

    @classmethod
    def concat(cls, items) -> "Identification":
        """One identification holding the windows of several, in order."""
        items = list(items)
        if not items:
            raise ValueError("nothing to concatenate")
        return cls(
            np.concatenate([i.frequency_Hz for i in items]),
            np.concatenate([i.values for i in items]),
            np.concatenate([i.covariance for i in items]),
            np.concatenate([i.reason for i in items]),
            np.concatenate([i.detail for i in items]),
            HarmonicFit.concat(i.displacement_fit for i in items),
            HarmonicFit.concat(i.force_fit for i in items),
        )

    def rubber(self, i: int) -> StandardLinearSolid:
        """The identified rubber of window ``i`` (accepted windows only)."""
        if self.reason[i] is not None:
            raise ValueError(f"window {i} was rejected: {self.reason[i]}")
        return StandardLinearSolid(
            float(self["E_m1_MPa"][i]), float(self["E_m2_MPa"][i]), float(self["eta_m_MPa_s"][i])
        )

    def to_frame(self) -> pd.DataFrame:
        """Accepted windows as columns of the contract, each quantity with ``<name>_se`` (:meth:`to_columns`)."""
        return pd.DataFrame(self.to_columns())

    def to_columns(self) -> dict[str, np.ndarray]:
        """Accepted windows as columns of the contract, each quantity with ``<name>_se``.

        Also carries fit diagnostics and the correlations among ``relaxed``, ``storage`` and
        ``loss`` (needed to weight deviations by their full covariance).
        """
        keep = self.accepted
        sub = self.take(keep)
        cols: dict[str, np.ndarray] = {"frequency_Hz": sub.frequency_Hz}
        for name in QUANTITIES:
            cols[name] = sub[name]
        cols["r2"] = sub.force_fit.r2
        for name in QUANTITIES:
            cols[f"{name}_se"] = sub.standard_error(name)
        obs = ("relaxed_MPa", "storage_MPa", "loss_MPa")
        for a in range(3):
            for b in range(a + 1, 3):
                ia, ib = sub._index(obs[a]), sub._index(obs[b])
                denom = np.sqrt(sub.covariance[:, ia, ia] * sub.covariance[:, ib, ib])
                corr = np.divide(sub.covariance[:, ia, ib], denom, out=np.zeros(len(sub)), where=denom > 0)
                cols[f"corr_{obs[a][:-4]}_{obs[b][:-4]}"] = corr  # 0 for noiseless data, never NaN
        cols.update(_fit_diagnostics(sub.force_fit, "force", "N"))
        cols.update(_fit_diagnostics(sub.displacement_fit, "displacement", "mm"))
        return cols

    def rejections(self) -> pd.DataFrame:
        """Rejected windows: ``reason`` and ``detail``, with the frequency."""
        keep = ~self.accepted
        return pd.DataFrame(
            {
                "frequency_Hz": self.frequency_Hz[keep],
                "reason": [str(r) for r in self.reason[keep]],
                "detail": [str(d) for d in self.detail[keep]],
            }
        )


def _fit_diagnostics(fit: HarmonicFit, channel: str, unit: str) -> dict[str, np.ndarray]:
    out = {
        f"{channel}_r2": fit.r2,
        f"{channel}_residual_{unit}": fit.residual_std,
        f"{channel}_snr": fit.signal_to_noise,
        f"{channel}_harmonic2": fit.harmonic_distortion[:, 0],
        f"{channel}_harmonic3": fit.harmonic_distortion[:, 1],
    }
    if fit.max_abs_error is not None:
        out[f"{channel}_max_error_{unit}"] = fit.max_abs_error
    return out


def identify(
    displacement_fit: HarmonicFit,
    force_fit: HarmonicFit,
    geometry: BeltGeometry,
    cords: KelvinCords,
    cord_covariance=None,
) -> Identification:
    """Identify the rubber matrix of every window from its displacement and force fits.

    Parameters
    ----------
    displacement_fit, force_fit : HarmonicFit
        Fits of the same windows at the same frequency.
    geometry : BeltGeometry
    cords : KelvinCords
        Cord parameters, removed from the force before the rubber is identified.
    cord_covariance : array (2, 2), optional
        Covariance of (``E_f``, ``eta_f``); default zero (cords taken as known). A 1 % error
        in ``E_f`` moves ``E_m1`` by about -0.6 % at table-level values (docs/physics.md §5).

    Returns
    -------
    Identification
    """
    n = len(force_fit)
    if len(displacement_fit) != n:
        raise ValueError("displacement and force fits must cover the same windows")
    if not np.allclose(displacement_fit.frequency_Hz, force_fit.frequency_Hz, rtol=1e-12, atol=0):
        raise ValueError("displacement and force must be fitted at the same frequency")
    omega = 2 * np.pi * force_fit.frequency_Hz
    u = np.concatenate(
        [
            displacement_fit.coefficients,
            force_fit.coefficients,
            np.broadcast_to([cords.modulus_MPa, cords.damping_MPa_s], (n, 2)),
        ],
        axis=1,
    )
    cov_u = np.zeros((n, 8, 8))
    cov_u[:, :3, :3] = displacement_fit.covariance
    cov_u[:, 3:6, 3:6] = force_fit.covariance
    if cord_covariance is not None:
        cov_u[:, 6:, 6:] = np.asarray(cord_covariance, dtype=float)
    active = 8 if cord_covariance is not None else 6  # known cords need no derivative
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        values, cov = propagate_covariance(lambda z: _invert(z, omega, geometry), u, cov_u, active=active)
    reason, detail = _admissibility(values, cov)
    return Identification(
        force_fit.frequency_Hz.copy(), values, cov, reason, detail, displacement_fit, force_fit
    )


def _admissibility(values: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Reason (or None) and detail for every window; the first failed check is reported."""
    col = {name: i for i, name in enumerate(QUANTITIES)}
    v = {name: values[:, i] for name, i in col.items()}
    se = {name: np.sqrt(np.abs(cov[:, i, i])) for name, i in col.items()}
    gap = v["storage_MPa"] - v["relaxed_MPa"]
    with np.errstate(invalid="ignore"):
        checks = [
            ("non_finite", ~np.all(np.isfinite(values[:, : col["loss_MPa"] + 1]), axis=1),
             lambda i: "a fitted coefficient or observable is not finite"),
            ("no_oscillation", ~(v["amplitude_mm"] > SIGNIFICANCE * se["amplitude_mm"]),
             lambda i: f"M={v['amplitude_mm'][i]:.4g} mm (se {se['amplitude_mm'][i]:.2g})"),
            ("offset_not_positive", ~(v["offset_mm"] > SIGNIFICANCE * se["offset_mm"]),
             lambda i: f"x0={v['offset_mm'][i]:.4g} mm (se {se['offset_mm'][i]:.2g})"),
            ("loss_not_positive", ~(v["loss_MPa"] > 0),
             lambda i: f"E''={v['loss_MPa'][i]:.4g} MPa (se {se['loss_MPa'][i]:.2g})"),
            ("storage_not_above_relaxed", ~(gap > 0),
             lambda i: f"E'-q0={gap[i]:.4g} MPa (E'={v['storage_MPa'][i]:.6g}, q0={v['relaxed_MPa'][i]:.6g})"),
            ("non_finite", ~(np.all(np.isfinite(values), axis=1) & np.all(np.isfinite(cov), axis=(1, 2))),
             lambda i: "rubber parameters or their covariance are not finite"),
        ]
    n = values.shape[0]
    reason = np.full(n, None, dtype=object)
    detail = np.full(n, None, dtype=object)
    undecided = np.ones(n, dtype=bool)
    for name, failed, describe in checks:
        hit = np.flatnonzero(undecided & failed)
        for i in hit:
            reason[i], detail[i] = name, describe(i)
        undecided[hit] = False
    return reason, detail


def identify_single_cord(fit_displacement: HarmonicFit, fit_force: HarmonicFit, cord_diameter_mm: float, gauge_length_mm: float):
    """Cord parameters from a test of one cord alone (paper eq. 4.5, correct as printed).

    ``E_f = a0 L/(x0 S_f)``, ``eta_f = a1 L/(w S_f M)``.

    Returns
    -------
    values : ndarray, (n, 2)
        ``E_f`` (MPa), ``eta_f`` (MPa*s).
    covariance : ndarray, (n, 2, 2)
    """
    S_f = np.pi * cord_diameter_mm**2 / 4
    L = gauge_length_mm
    omega = 2 * np.pi * fit_force.frequency_Hz
    n = len(fit_force)
    u = np.concatenate([fit_displacement.coefficients, fit_force.coefficients], axis=1)
    cov_u = np.zeros((n, 6, 6))
    cov_u[:, :3, :3] = fit_displacement.covariance
    cov_u[:, 3:, 3:] = fit_force.covariance

    def cord(z):
        xc0, xc1, xs1, fc0, fc1, fs1 = np.moveaxis(z, -1, 0)
        amp = np.sqrt(xc1**2 + xs1**2)
        a1 = (fc1 * xs1 - fs1 * xc1) / amp
        return np.stack([fc0 * L / (xc0 * S_f), a1 * L / (omega * S_f * amp)], axis=-1)

    return propagate_covariance(cord, u, cov_u)


def paper_eq_4_8(a0, a1, b1, amplitude_mm, offset_mm, geometry: BeltGeometry):
    """The paper's printed closed forms (eq. 4.8), **wrong**; kept to demonstrate the erratum.

    Returns
    -------
    E_m1, E_m2, eta_m : float
        As printed; they do not invert eq. 4.7 (docs/physics.md §3).
    """
    L, S_m, M, x0 = geometry.gauge_length_mm, geometry.matrix_area_mm2, amplitude_mm, offset_mm
    e1 = L * (a1**2 * x0 + b1**2 * x0 + a0 * b1 * M) / (S_m * M * (x0 * b1 - a0 * M))
    d = a1**2 * x0 + b1**2 * x0**2 - 2 * a0 * b1 * x0 * M + a0**2 * M**2
    e2 = a0 * L * (a1**2 * x0 + b1**2 * x0 - a0 * b1 * M) / (S_m * d)
    eta = a0 * L * (a1**2 * x0 + b1**2 * x0 - a0 * b1 * M) ** 2 / (a1 * S_m * d)
    return e1, e2, eta
