"""First-order Fourier fit of windows, batched, with covariance and goodness of fit.

A window ``y(t)`` is fitted by least squares with

    y(t) ~ c0 + c1 cos(w t) + s1 sin(w t)          (paper eq. 4.3)

at a known angular frequency ``w``; ``t`` is measured from the first sample of the window.
The 2nd and 3rd harmonics are not part of the fit: their content *in the residual* is
reported as a distortion diagnostic.

Everything is computed from sufficient statistics: the projections ``P = y @ X`` of each
window on the design ``X = [1, cos wt, sin wt, cos 2wt, sin 2wt, cos 3wt, sin 3wt]``, the
sum of squares ``y.y`` and the Gram matrix ``G = X'X``. Windows on one time grid share ``X``
and ``G``, so a batch costs one matrix product; rolling windows made of whole blocks reuse
block projections (:func:`fit_rolling`), so each sample is read once.

The parameter covariance is ``s^2 (X'X)^-1`` with ``s^2 = RSS/(m-3)``, the least-squares
covariance under white noise (which attains the Cramer-Rao bound, docs/physics.md §5).
The frequency, when estimated from the displacement channel (:func:`estimate_frequency`,
IEEE 1057 four-parameter sine fit), is then treated as known.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from monitor.errors import InputDataError

__all__ = [
    "HarmonicFit",
    "HarmonicBasis",
    "FrequencyEstimate",
    "fit_harmonic",
    "fit_rolling",
    "BlockProjections",
    "project_blocks",
    "fit_blocks",
    "estimate_frequency",
    "N_DESIGN",
]

#: Columns of the design: offset, then (cos, sin) of harmonics 1, 2, 3.
N_DESIGN = 7


def harmonic_design(t_s, omega) -> np.ndarray:
    """Design ``[1, cos wt, sin wt, cos 2wt, sin 2wt, cos 3wt, sin 3wt]``.

    Parameters
    ----------
    t_s : ndarray, shape (..., m)
        Times from the start of each window.
    omega : float or ndarray, shape (...)
        Angular frequency per window, rad/s.

    Returns
    -------
    ndarray, shape (..., m, 7)
    """
    t_s = np.asarray(t_s, dtype=float)
    omega = np.asarray(omega, dtype=float)[..., None]
    wt = omega * t_s
    cols = [np.ones_like(wt)]
    for k in (1, 2, 3):
        cols += [np.cos(k * wt), np.sin(k * wt)]
    return np.stack(cols, axis=-1)


@dataclass(frozen=True)
class HarmonicFit:
    """First-order Fourier fit of a batch of windows.

    All arrays have a leading axis of windows, ``n``.

    Attributes
    ----------
    frequency_Hz : ndarray, (n,)
        Frequency of the fit.
    coefficients : ndarray, (n, 3)
        ``(c0, c1, s1)``: offset, cosine and sine coefficient (eq. 4.3's ``a0, a1, b1``).
    covariance : ndarray, (n, 3, 3)
        Covariance of ``coefficients``.
    residual_std : ndarray, (n,)
        ``s = sqrt(RSS/(m-3))``, the noise level seen by the fit.
    r2 : ndarray, (n,)
        Coefficient of determination.
    harmonic_amplitude : ndarray, (n, 2)
        Amplitude of the 2nd and 3rd harmonic left in the residual, in the units of ``y``.
    n_samples : ndarray of int, (n,)
        Samples per window, ``m``.
    max_abs_error : ndarray or None, (n,)
        Largest absolute residual (the paper's Fig. 6 "maximum error"), when computed.
    """

    frequency_Hz: np.ndarray
    coefficients: np.ndarray
    covariance: np.ndarray
    residual_std: np.ndarray
    r2: np.ndarray
    harmonic_amplitude: np.ndarray
    n_samples: np.ndarray
    max_abs_error: np.ndarray | None = None

    def __len__(self) -> int:
        return self.coefficients.shape[0]

    @property
    def offset(self) -> np.ndarray:
        """``c0``."""
        return self.coefficients[:, 0]

    @property
    def amplitude(self) -> np.ndarray:
        """First-harmonic amplitude ``sqrt(c1^2 + s1^2)``."""
        return np.hypot(self.coefficients[:, 1], self.coefficients[:, 2])

    @property
    def standard_errors(self) -> np.ndarray:
        """Standard errors of ``coefficients``, (n, 3)."""
        return np.sqrt(np.diagonal(self.covariance, axis1=1, axis2=2))

    @property
    def coincidence(self) -> np.ndarray:
        """The paper's "coefficient of coincidence" of measured and fitted curves.

        Taken as their Pearson correlation, which for a least-squares fit with an offset
        equals ``sqrt(R^2)``.
        """
        return np.sqrt(np.clip(self.r2, 0.0, 1.0))

    @property
    def harmonic_distortion(self) -> np.ndarray:
        """2nd and 3rd harmonic amplitude relative to the fundamental, (n, 2)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return self.harmonic_amplitude / self.amplitude[:, None]

    @property
    def signal_to_noise(self) -> np.ndarray:
        """Fundamental amplitude over the residual standard deviation."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return self.amplitude / self.residual_std

    def take(self, index) -> "HarmonicFit":
        """The fits of the windows selected by ``index`` (mask or integers)."""
        return HarmonicFit(
            self.frequency_Hz[index],
            self.coefficients[index],
            self.covariance[index],
            self.residual_std[index],
            self.r2[index],
            self.harmonic_amplitude[index],
            self.n_samples[index],
            None if self.max_abs_error is None else self.max_abs_error[index],
        )

    @classmethod
    def concat(cls, fits) -> "HarmonicFit":
        """One fit holding the windows of several, in order."""
        fits = list(fits)
        if not fits:
            return _empty_fit()
        with_error = all(f.max_abs_error is not None for f in fits)
        return cls(
            *(np.concatenate([getattr(f, name) for f in fits]) for name in _ARRAY_FIELDS),
            np.concatenate([f.max_abs_error for f in fits]) if with_error else None,
        )


_ARRAY_FIELDS = (
    "frequency_Hz", "coefficients", "covariance", "residual_std", "r2", "harmonic_amplitude", "n_samples",
)


def fit_from_statistics(projections, sum_squares, gram, n_samples: int, frequency_Hz) -> HarmonicFit:
    """Least-squares fit from sufficient statistics.

    Parameters
    ----------
    projections : ndarray, (n, 7)
        ``y @ X`` for each window.
    sum_squares : ndarray, (n,)
        ``y . y`` for each window.
    gram : ndarray, (7, 7) or (n, 7, 7)
        ``X' X``, shared or per window.
    n_samples : int or ndarray of int, (n,)
        Samples per window.
    frequency_Hz : float or ndarray, (n,)

    Returns
    -------
    HarmonicFit
    """
    P = np.atleast_2d(np.asarray(projections, dtype=float))
    yy = np.atleast_1d(np.asarray(sum_squares, dtype=float))
    G = np.asarray(gram, dtype=float)
    n = P.shape[0]
    m = np.broadcast_to(np.asarray(n_samples, dtype=np.int64), (n,)).copy()
    if np.any(m <= 3):
        raise InputDataError(f"a window needs more than 3 samples for a first-order fit, got {m.min()}")
    G3_inv = np.linalg.inv(G[..., :3, :3])
    coef = (G3_inv @ P[:, :3, None])[..., 0]
    rss = np.maximum(yy - np.einsum("ni,ni->n", coef, P[:, :3]), 0.0)
    s2 = rss / (m - 3)
    cov = s2[:, None, None] * np.broadcast_to(G3_inv, (n, 3, 3))
    tss = np.maximum(yy - P[:, 0] ** 2 / m, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        r2 = np.where(tss > 0, 1.0 - rss / tss, 0.0)
    # residual r = y - X3 c: its projection on the harmonic columns, then their LS amplitudes
    residual_proj = P[:, 3:] - (G[..., 3:, :3] @ coef[..., None])[..., 0]
    h = (np.linalg.inv(G[..., 3:, 3:]) @ residual_proj[..., None])[..., 0]
    harmonics = np.stack([np.hypot(h[:, 0], h[:, 1]), np.hypot(h[:, 2], h[:, 3])], axis=1)
    freq = np.broadcast_to(np.asarray(frequency_Hz, dtype=float), (n,)).copy()
    return HarmonicFit(freq, coef, cov, np.sqrt(s2), r2, harmonics, m)


@dataclass(frozen=True)
class HarmonicBasis:
    """The design of windows that share one uniform time grid and one frequency.

    Parameters
    ----------
    n_samples : int
        Samples per window.
    sample_rate_Hz : float
    frequency_Hz : float
    """

    n_samples: int
    sample_rate_Hz: float
    frequency_Hz: float

    def __post_init__(self) -> None:
        if self.n_samples <= 3:
            raise InputDataError(f"a window needs more than 3 samples, got {self.n_samples}")
        if not (self.sample_rate_Hz > 0 and self.frequency_Hz > 0):
            raise InputDataError("sample rate and frequency must be positive")
        t = np.arange(self.n_samples) / self.sample_rate_Hz
        design = harmonic_design(t, 2 * np.pi * self.frequency_Hz)
        object.__setattr__(self, "_design", design)
        object.__setattr__(self, "_gram", design.T @ design)

    @property
    def design(self) -> np.ndarray:
        """``X``, (m, 7)."""
        return self._design

    @property
    def gram(self) -> np.ndarray:
        """``X'X``, (7, 7)."""
        return self._gram

    def fit(self, windows, max_error: bool = False) -> HarmonicFit:
        """Fit every row of ``windows`` (n, m).

        Parameters
        ----------
        windows : ndarray, (n, m) or (m,)
        max_error : bool
            Also compute the largest absolute residual (one more pass over the data).
        """
        y = np.atleast_2d(np.asarray(windows, dtype=float))
        if y.shape[1] != self.n_samples:
            raise ValueError(f"windows have {y.shape[1]} samples, the basis {self.n_samples}")
        P = y @ self._design
        yy = np.einsum("ij,ij->i", y, y)
        fit = fit_from_statistics(P, yy, self._gram, self.n_samples, self.frequency_Hz)
        if max_error:
            fit = _with_max_error(fit, y, self._design[:, :3])
        return fit


def _with_max_error(fit: HarmonicFit, y: np.ndarray, design3: np.ndarray) -> HarmonicFit:
    if design3.ndim == 2:
        fitted = fit.coefficients @ design3.T
    else:
        fitted = np.einsum("nmk,nk->nm", design3, fit.coefficients)
    err = np.max(np.abs(y - fitted), axis=1)
    return HarmonicFit(
        fit.frequency_Hz, fit.coefficients, fit.covariance, fit.residual_std, fit.r2,
        fit.harmonic_amplitude, fit.n_samples, err,
    )


def fit_harmonic(t_s, y, frequency_Hz, max_error: bool = True) -> HarmonicFit:
    """Fit windows with their own time stamps and frequencies.

    The general path (each window its own design); use :class:`HarmonicBasis` or
    :func:`fit_rolling` when windows share a grid.

    Parameters
    ----------
    t_s : ndarray, (m,) or (n, m)
        Sample times; each window's first time is its origin.
    y : ndarray, (m,) or (n, m)
        Samples.
    frequency_Hz : float or ndarray, (n,)
    max_error : bool
        Also compute the largest absolute residual.

    Returns
    -------
    HarmonicFit
    """
    y = np.atleast_2d(np.asarray(y, dtype=float))
    t = np.atleast_2d(np.asarray(t_s, dtype=float))
    t = np.broadcast_to(t - t[:, :1], y.shape)
    n, m = y.shape
    omega = 2 * np.pi * np.broadcast_to(np.asarray(frequency_Hz, dtype=float), (n,))
    X = harmonic_design(t, omega)
    P = np.einsum("nm,nmk->nk", y, X)
    G = np.einsum("nmk,nml->nkl", X, X)
    yy = np.einsum("nm,nm->n", y, y)
    fit = fit_from_statistics(P, yy, G, m, omega / (2 * np.pi))
    if max_error:
        fit = _with_max_error(fit, y, X[..., :3])
    return fit


def _block_rotation(omega: float, shift_s: float) -> np.ndarray:
    """Matrix taking projections on a basis starting ``shift_s`` later to the window frame.

    ``cos k w (t + d) = cos(kwd) cos kwt - sin(kwd) sin kwt`` and
    ``sin k w (t + d) = sin(kwd) cos kwt + cos(kwd) sin kwt``.
    """
    R = np.zeros((N_DESIGN, N_DESIGN))
    R[0, 0] = 1.0
    for k in (1, 2, 3):
        c, s = np.cos(k * omega * shift_s), np.sin(k * omega * shift_s)
        i = 2 * k - 1
        R[i, i], R[i, i + 1] = c, -s
        R[i + 1, i], R[i + 1, i + 1] = s, c
    return R


@dataclass(frozen=True)
class BlockProjections:
    """Projections of consecutive blocks of one channel on a block-local harmonic basis.

    The sufficient statistics from which :func:`fit_blocks` fits rolling windows of any number
    of blocks (and ``K = 1``: each block alone); computed once per channel, they serve both.

    Attributes
    ----------
    projections : ndarray, (n_blocks, 7)
        ``y_b @ X_L`` of each block, ``X_L`` the first ``block_len`` rows of the window design.
    sum_squares : ndarray, (n_blocks,)
    basis : HarmonicBasis
        Of the windows (``block_len * blocks_per_window`` samples).
    block_len : int
    """

    projections: np.ndarray
    sum_squares: np.ndarray
    basis: HarmonicBasis
    block_len: int

    def __len__(self) -> int:
        return self.projections.shape[0]

    def head(self, n_blocks: int) -> "BlockProjections":
        """The first ``n_blocks`` blocks."""
        return BlockProjections(self.projections[:n_blocks], self.sum_squares[:n_blocks], self.basis, self.block_len)


def project_blocks(samples, basis: HarmonicBasis, block_len: int) -> BlockProjections:
    """Project consecutive blocks of ``block_len`` samples (a trailing partial block is dropped)."""
    y = np.asarray(samples, dtype=float)
    n_blocks = y.size // block_len
    blocks = y[: n_blocks * block_len].reshape(n_blocks, block_len)
    return BlockProjections(blocks @ basis.design[:block_len], np.einsum("ij,ij->i", blocks, blocks), basis, block_len)


def fit_blocks(blocks: BlockProjections, blocks_per_window: int) -> HarmonicFit:
    """Fit rolling windows of ``blocks_per_window`` blocks, stepping one block, from block projections.

    Block projections are rotated into each window's own time frame and summed: the result
    equals fitting each window separately. ``blocks_per_window = 1`` fits each block alone
    (the basis of the window is then not used beyond its first ``block_len`` rows).
    """
    L, K = blocks.block_len, blocks_per_window
    n_windows = len(blocks) - K + 1
    if n_windows <= 0:
        return _empty_fit()
    basis = blocks.basis
    if K == 1:
        design = basis.design[:L]
        return fit_from_statistics(blocks.projections, blocks.sum_squares, design.T @ design, L, basis.frequency_Hz)
    omega = 2 * np.pi * basis.frequency_Hz
    P = np.zeros((n_windows, N_DESIGN))
    yy = np.zeros(n_windows)
    for i in range(K):
        R = _block_rotation(omega, i * L / basis.sample_rate_Hz)
        P += blocks.projections[i : i + n_windows] @ R.T
        yy += blocks.sum_squares[i : i + n_windows]
    return fit_from_statistics(P, yy, basis.gram, basis.n_samples, basis.frequency_Hz)


def fit_rolling(
    samples, sample_rate_Hz: float, frequency_Hz: float, block_len: int, blocks_per_window: int
) -> HarmonicFit:
    """Fit rolling windows of ``blocks_per_window`` blocks, stepping one block.

    The series is cut into consecutive blocks of ``block_len`` samples (a trailing partial
    block is dropped); window ``j`` is blocks ``j .. j+K-1``. Each sample is projected once,
    on a block-local basis (:func:`project_blocks`), and block projections are rotated into each
    window's own time frame and summed (:func:`fit_blocks`). The result equals fitting each
    window separately.

    Parameters
    ----------
    samples : ndarray, (N,)
        One uniformly sampled channel.
    sample_rate_Hz, frequency_Hz : float
    block_len : int
        Samples per block (the window step), typically one period.
    blocks_per_window : int
        ``K``.

    Returns
    -------
    HarmonicFit
        One fit per window, ``N // block_len - K + 1`` of them (possibly zero).
    """
    basis = HarmonicBasis(block_len * blocks_per_window, sample_rate_Hz, frequency_Hz)
    if np.asarray(samples).size // block_len - blocks_per_window + 1 <= 0:
        return _empty_fit()
    return fit_blocks(project_blocks(samples, basis, block_len), blocks_per_window)


def _empty_fit() -> HarmonicFit:
    return HarmonicFit(
        np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros(0), np.zeros(0),
        np.zeros((0, 2)), np.zeros(0, dtype=np.int64), None,
    )


@dataclass(frozen=True)
class FrequencyEstimate:
    """Frequency of the dominant sinusoid in a record.

    Attributes
    ----------
    frequency_Hz : float
    standard_error_Hz : float
        From the four-parameter fit's covariance.
    amplitude : float
        Amplitude of the fitted sinusoid.
    residual_std : float
    iterations : int
    """

    frequency_Hz: float
    standard_error_Hz: float
    amplitude: float
    residual_std: float
    iterations: int


@lru_cache(maxsize=64)
def _hanning(n: int) -> np.ndarray:
    window = np.hanning(n)
    window.flags.writeable = False
    return window


def _peak_frequency(t: np.ndarray, x: np.ndarray) -> float:
    """Coarse frequency from the zero-padded spectrum, refined by a parabola on its peak."""
    dt = float(np.median(np.diff(t)))
    xc = x - x.mean()
    nfft = 1 << int(np.ceil(np.log2(len(xc) * 8)))
    spec = np.abs(np.fft.rfft(xc * _hanning(len(xc)), nfft))
    spec[0] = 0.0
    k = int(np.argmax(spec))
    if 0 < k < len(spec) - 1:
        lo, mid, hi = np.log(spec[k - 1 : k + 2] + 1e-300)
        denom = lo - 2 * mid + hi
        k = k + (0.5 * (lo - hi) / denom if denom != 0 else 0.0)
    return k / (nfft * dt)


def _sine4_linearisation(t: np.ndarray, x: np.ndarray, omega: float) -> tuple[np.ndarray, np.ndarray]:
    """Three-parameter fit at ``omega`` and the four-parameter design linearised there.

    Returns ``(c0, c1, s1)`` and the columns ``[1, cos wt, sin wt, d x/d w]``.
    """
    A4 = np.empty((t.size, 4))
    wt = omega * t
    A4[:, 0] = 1.0
    c, s = np.cos(wt), np.sin(wt)
    A4[:, 1], A4[:, 2] = c, s
    p, *_ = np.linalg.lstsq(A4[:, :3], x, rcond=None)
    A4[:, 3] = t * (-p[1] * s + p[2] * c)
    return p, A4


def estimate_frequency(t_s, x, initial_Hz: float | None = None, max_iter: int = 30) -> FrequencyEstimate:
    """Four-parameter sine fit (IEEE Std 1057) of ``x(t)``.

    Gauss-Newton on ``x = c0 + c1 cos wt + s1 sin wt``, ``w`` free, started from the peak of
    the zero-padded spectrum.

    Parameters
    ----------
    t_s, x : ndarray, (m,)
    initial_Hz : float, optional
        Start value; default from the spectrum.
    max_iter : int

    Returns
    -------
    FrequencyEstimate

    Raises
    ------
    InputDataError
        When the record holds no oscillation that the fit can lock on to.
    """
    t = np.asarray(t_s, dtype=float)
    x = np.asarray(x, dtype=float)
    if t.shape != x.shape or t.ndim != 1:
        raise ValueError("t_s and x must be 1-D arrays of one length")
    if x.size < 8:
        raise InputDataError(f"too few samples to estimate a frequency ({x.size})")
    if not np.all(np.isfinite(x)) or not np.all(np.isfinite(t)):
        raise InputDataError("samples contain NaN or infinite values")
    t = t - t[0]
    try:
        # samples of extreme (finite) magnitude overflow the sums of the fit: no oscillation is then found,
        # which is what the caller hears (the numbers of ordinary records are unaffected: nothing overflows)
        with np.errstate(over="ignore", invalid="ignore"):
            return _sine4_fit(t, x, initial_Hz, max_iter)
    except np.linalg.LinAlgError:
        raise InputDataError("no oscillation found: the sine fit does not converge (samples of extreme magnitude)") from None


def _sine4_fit(t: np.ndarray, x: np.ndarray, initial_Hz: float | None, max_iter: int) -> FrequencyEstimate:
    """:func:`estimate_frequency` on finite samples, time from the first."""
    duration = t[-1]
    f0 = initial_Hz if initial_Hz is not None else _peak_frequency(t, x)
    if not (f0 > 0 and np.isfinite(f0)) or f0 * duration < 0.5:
        raise InputDataError("no oscillation found: the record is shorter than half a period or flat")
    omega = 2 * np.pi * f0
    limit = 0.25 * 2 * np.pi / max(duration, 1e-12)  # keep Gauss-Newton within the spectral peak
    it = 0
    for it in range(1, max_iter + 1):
        p, A4 = _sine4_linearisation(t, x, omega)
        step = float(np.linalg.lstsq(A4, x, rcond=None)[0][3])
        omega += float(np.clip(step, -limit, limit))
        if abs(step) < 1e-13 * omega:
            break
    p, A4 = _sine4_linearisation(t, x, omega)
    resid = x - A4[:, :3] @ p
    s2 = float(resid @ resid) / max(x.size - 4, 1)
    cov = s2 * np.linalg.pinv(A4.T @ A4)
    amplitude = float(np.hypot(p[1], p[2]))
    if not (amplitude > 0 and np.isfinite(amplitude) and np.isfinite(s2)) or not np.isfinite(omega) or omega <= 0:
        raise InputDataError("no oscillation found in the displacement")
    se = float(np.sqrt(max(cov[3, 3], 0.0))) / (2 * np.pi)
    return FrequencyEstimate(omega / (2 * np.pi), se, amplitude, float(np.sqrt(s2)), it)
