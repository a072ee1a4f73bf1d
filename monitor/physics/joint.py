"""Joint identification of the rubber from windows at several frequencies.

One window at a low ``w tau`` hardly separates ``E_m2`` and ``eta_m`` (docs/physics.md §5).
Windows of one belt in one condition at *different* frequencies trace the relaxation curve
``E*(w)`` and condition all three parameters. The model, linear in ``(q0, Delta)`` for a
fixed relaxation time ``tau``:

    q0 = q0,   E'(w) = q0 + Delta (w tau)^2 / (1 + (w tau)^2),
    E''(w) = Delta (w tau) / (1 + (w tau)^2),

is fitted by generalised least squares to every window's ``(q0, E', E'')`` with its own
3x3 covariance: first ``tau`` by a profile over a log grid (``q0, Delta`` solved exactly for
each ``tau``), then all three polished by Gauss-Newton. ``E_m1 = q0 + Delta``,
``E_m2 = q0 E_m1 / Delta``, ``eta_m = tau (E_m1 + E_m2)``, with covariance by the delta method.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

from monitor.errors import InputDataError
from monitor.physics.inversion import Identification
from monitor.physics.model import StandardLinearSolid
from monitor.physics.uncertainty import propagate_covariance

__all__ = ["JointIdentification", "identify_jointly"]

_OBSERVABLES = ("relaxed_MPa", "storage_MPa", "loss_MPa")
PARAMETERS = ("E_m1_MPa", "E_m2_MPa", "eta_m_MPa_s")


@dataclass(frozen=True)
class JointIdentification:
    """Result of :func:`identify_jointly`.

    Attributes
    ----------
    values : ndarray, (3,)
        ``E_m1, E_m2, eta_m``.
    covariance : ndarray, (3, 3)
    chi2 : float
        Weighted residual sum of squares at the optimum.
    dof : int
        ``3 n - 3``.
    n_windows : int
    frequencies_Hz : ndarray
        Distinct frequencies pooled (rounded to 1e-6 Hz).
    """

    values: np.ndarray
    covariance: np.ndarray
    chi2: float
    dof: int
    n_windows: int
    frequencies_Hz: np.ndarray

    @property
    def standard_errors(self) -> np.ndarray:
        return np.sqrt(np.diag(self.covariance))

    @property
    def p_value(self) -> float:
        """Probability of a chi-square at least this large if the model holds."""
        return float(stats.chi2.sf(self.chi2, self.dof)) if self.dof > 0 else float("nan")

    @property
    def rubber(self) -> StandardLinearSolid:
        return StandardLinearSolid(*map(float, self.values))

    def as_dict(self) -> dict:
        se = self.standard_errors
        out = {name: float(v) for name, v in zip(PARAMETERS, self.values)}
        out.update({f"{name}_se": float(s) for name, s in zip(PARAMETERS, se)})
        out.update(chi2=self.chi2, dof=self.dof, n_windows=self.n_windows,
                   frequencies_Hz=[float(f) for f in self.frequencies_Hz])
        return out


def _whiteners(cov: np.ndarray) -> np.ndarray:
    """``W`` with ``W C W' = I`` for every 3x3 covariance (inverse Cholesky factor)."""
    chol = np.linalg.cholesky(cov)
    return np.linalg.inv(chol)


def _design(omega: np.ndarray, tau: float) -> np.ndarray:
    """Columns (q0, Delta) of the model for each window: (n, 3, 2)."""
    wt = omega * tau
    d = np.zeros((omega.size, 3, 2))
    d[:, :, 0] = [1.0, 1.0, 0.0]
    d[:, 1, 1] = wt**2 / (1 + wt**2)
    d[:, 2, 1] = wt / (1 + wt**2)
    return d


def _profile(omega, obs_w, W, tau):
    """Best (q0, Delta) and chi2 at one ``tau``."""
    A = np.einsum("nij,njk->nik", W, _design(omega, tau)).reshape(-1, 2)
    b = obs_w.reshape(-1)
    coef, *_ = np.linalg.lstsq(A, b, rcond=None)
    r = b - A @ coef
    return coef, float(r @ r)


def identify_jointly(identification: Identification, min_frequency_ratio: float = 1.5) -> JointIdentification:
    """Fit one standard linear solid to windows pooled across frequencies.

    Parameters
    ----------
    identification : Identification
        Windows of one belt in one condition; rejected windows are used too (their
        observables are valid even where a single-window inversion is not admissible).
    min_frequency_ratio : float
        The highest and lowest frequency must differ at least by this factor, or the three
        parameters are not jointly identifiable from frequency alone.

    Returns
    -------
    JointIdentification

    Raises
    ------
    InputDataError
        Too few windows, too narrow a frequency range, or no relaxation found.
    """
    obs = np.stack([identification[name] for name in _OBSERVABLES], axis=1)
    cov = identification.covariance_of(_OBSERVABLES)
    finite = np.all(np.isfinite(obs), axis=1) & np.all(np.isfinite(cov), axis=(1, 2))
    obs, cov = obs[finite], cov[finite]
    freq = identification.frequency_Hz[finite]
    if obs.shape[0] < 2:
        raise InputDataError("a joint identification needs at least two windows")
    if freq.max() < min_frequency_ratio * freq.min():
        raise InputDataError(
            f"frequencies span {freq.min():.4g}-{freq.max():.4g} Hz: too narrow to separate E_m2 and eta_m"
        )
    omega = 2 * np.pi * freq
    W = _whiteners(cov)
    obs_w = np.einsum("nij,nj->ni", W, obs)

    taus = np.logspace(-4, 3, 281) / np.median(omega)
    chi = np.array([_profile(omega, obs_w, W, tau)[1] for tau in taus])
    k = int(np.argmin(chi))
    if k == 0 or k == len(taus) - 1:
        raise InputDataError("no relaxation time within 1e-4..1e3 periods explains the windows")
    q0, delta = _profile(omega, obs_w, W, taus[k])[0]
    theta = np.array([q0, delta, np.log(taus[k])])

    def residual(th):
        q0_, d_, logtau = th
        wt = omega * np.exp(logtau)
        model = np.stack([np.full_like(wt, q0_), q0_ + d_ * wt**2 / (1 + wt**2), d_ * wt / (1 + wt**2)], axis=1)
        return np.einsum("nij,nj->ni", W, obs - model).reshape(-1)

    for _ in range(50):
        r = residual(theta)
        J = np.empty((r.size, 3))
        for j in range(3):
            h = 1e-7 * max(abs(theta[j]), 1e-3)
            e = np.zeros(3)
            e[j] = h
            J[:, j] = (residual(theta + e) - residual(theta - e)) / (2 * h)
        step, *_ = np.linalg.lstsq(J, r, rcond=None)
        theta = theta - step  # Gauss-Newton: minimise |r + J step|^2
        if np.all(np.abs(step) <= 1e-12 * np.maximum(np.abs(theta), 1.0)):
            break
    r = residual(theta)
    chi2 = float(r @ r)
    cov_theta = np.linalg.inv(J.T @ J)
    if theta[1] <= 0 or theta[0] <= 0:
        raise InputDataError("the pooled windows show no relaxation (Delta <= 0)")

    def to_parameters(z):
        q0_, d_, logtau = np.moveaxis(z, -1, 0)
        e1 = q0_ + d_
        e2 = q0_ * e1 / d_
        return np.stack([e1, e2, np.exp(logtau) * (e1 + e2)], axis=-1)

    values, cov_p = propagate_covariance(to_parameters, theta[None, :], cov_theta[None])
    return JointIdentification(
        values[0], cov_p[0], chi2, int(r.size - 3), int(obs.shape[0]), np.unique(np.round(freq, 6))
    )
