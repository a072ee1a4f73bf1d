"""Batched first-order Fourier fits: exactness, agreement of the three paths, diagnostics."""
import numpy as np
import pytest

from monitor.errors import InputDataError
from monitor.physics.fourier import HarmonicBasis, estimate_frequency, fit_harmonic, fit_rolling


def _lstsq_reference(t, y, f):
    w = 2 * np.pi * f
    X = np.column_stack([np.ones_like(t), np.cos(w * t), np.sin(w * t)])
    coef, rss, *_ = np.linalg.lstsq(X, y, rcond=None)
    return coef, X


def test_noiseless_fit_recovers_coefficients():
    fs, f, m = 20.0, 0.0837, 700  # not a whole number of periods
    t = np.arange(m) / fs
    w = 2 * np.pi * f
    y = 3300.0 + 205.7 * np.cos(w * t) + 2607.5 * np.sin(w * t)
    fit = HarmonicBasis(m, fs, f).fit(y)
    np.testing.assert_allclose(fit.coefficients[0], [3300.0, 205.7, 2607.5], rtol=1e-10)
    assert fit.r2[0] == pytest.approx(1.0, abs=1e-12)


def test_three_paths_agree_with_lstsq():
    rng = np.random.default_rng(11)
    fs, f, block = 20.0, 0.1, 200
    y = 1000 + 50 * np.sin(2 * np.pi * f * np.arange(5000) / fs + 0.4) + rng.normal(0, 3, 5000)
    rolling = fit_rolling(y, fs, f, block, 3)
    windows = np.stack([y[j * block : j * block + 3 * block] for j in range(len(rolling))])
    t = np.arange(3 * block) / fs
    batch = HarmonicBasis(3 * block, fs, f).fit(windows)
    general = fit_harmonic(t, windows, f)
    for j in (0, 7, len(rolling) - 1):
        ref, X = _lstsq_reference(t, windows[j], f)
        for fit in (rolling, batch, general):
            np.testing.assert_allclose(fit.coefficients[j], ref, rtol=1e-9)
        resid = windows[j] - X @ ref
        s = np.sqrt(resid @ resid / (3 * block - 3))
        for fit in (rolling, batch, general):
            assert fit.residual_std[j] == pytest.approx(s, rel=1e-7)
        assert general.max_abs_error[j] == pytest.approx(np.max(np.abs(resid)), rel=1e-9)
    np.testing.assert_allclose(rolling.covariance, batch.covariance, rtol=1e-6)


def test_harmonic_content_of_residual_is_measured():
    rng = np.random.default_rng(3)
    fs, f, m = 50.0, 0.5, 600
    t = np.arange(m) / fs
    w = 2 * np.pi * f
    sigma = 0.5
    y = 10 + 100 * np.sin(w * t) + 4.0 * np.cos(2 * w * t) + 1.5 * np.sin(3 * w * t) + rng.normal(0, sigma, (50, m))
    fit = HarmonicBasis(m, fs, f).fit(y)
    # each LS coefficient of a harmonic has se sigma sqrt(2/m); the amplitude's noise bias,
    # se^2/(2A) < 1e-3 of the tolerance here, is negligible: 5 se of the mean of 50 windows
    tol = 5 * sigma * np.sqrt(2 / m) / np.sqrt(50)
    assert fit.harmonic_amplitude[:, 0].mean() == pytest.approx(4.0, abs=tol)
    assert fit.harmonic_amplitude[:, 1].mean() == pytest.approx(1.5, abs=tol)
    np.testing.assert_allclose(fit.harmonic_distortion[:, 0], fit.harmonic_amplitude[:, 0] / fit.amplitude)


def test_rolling_with_too_short_series_gives_no_windows():
    assert len(fit_rolling(np.ones(500), 20.0, 0.1, 200, 3)) == 0


def test_frequency_estimate_is_unbiased_and_its_error_honest():
    rng = np.random.default_rng(21)
    fs, m, f_true, sigma = 20.0, 1200, 0.0931, 0.02
    t = np.arange(m) / fs
    est, se = [], []
    for _ in range(300):
        phase = rng.uniform(0, 2 * np.pi)
        x = 1.75 + 1.25 * np.sin(2 * np.pi * f_true * t + phase) + rng.normal(0, sigma, m)
        e = estimate_frequency(t, x)
        est.append(e.frequency_Hz)
        se.append(e.standard_error_Hz)
    est, se = np.array(est), np.array(se)
    # 300 trials: the sample sd is known to ~4 %, its mean to sd/sqrt(300)
    assert abs(est.mean() - f_true) < 4 * est.std() / np.sqrt(300)
    assert np.median(se) / est.std() == pytest.approx(1.0, abs=0.15)


def test_flat_record_has_no_frequency():
    t = np.arange(400) / 20.0
    with pytest.raises(InputDataError, match="no oscillation"):
        estimate_frequency(t, np.full(400, 1.9))


def test_nan_record_is_refused():
    t = np.arange(400) / 20.0
    x = np.sin(t)
    x[10] = np.nan
    with pytest.raises(InputDataError, match="NaN"):
        estimate_frequency(t, x)
