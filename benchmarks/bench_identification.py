"""Identification speed: this project's batched fits against ``scipy.optimize.curve_fit``.

The same windows are identified twice:

* by the project: rolling windows of K = 3 periods stepping one period over one stream, each
  sample projected once (``fit_rolling``), then the vectorised inversion with covariance;
* by ``curve_fit`` per window, as the paper did with Matlab's cftool: the first-order Fourier
  model at the known frequency fitted to displacement and to force, then the same closed-form
  inversion, window by window.

It prints the largest relative difference of the fitted coefficients (relative to each
window's coefficient vector; target 1e-9) and the speed ratio (target: at least 300x on 10,000
windows of 3,000 samples). It also prints the batched path for independent (non-overlapping)
windows, which reads 3x more samples.

Run: ``python -m benchmarks.bench_identification [--quick]``.
"""
from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.optimize import curve_fit

from monitor.physics.fourier import HarmonicBasis, fit_rolling
from monitor.physics.inversion import identify, rubber_from_observables
from monitor.physics.model import TABLE_RUBBER, Belt

FS, F, PERIOD, K = 20.0, 0.02, 1000, 3  # 1000 samples per period, windows of 3000 samples


def make_stream(n_windows: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    belt = Belt(rubber=TABLE_RUBBER)
    n = (n_windows + K - 1) * PERIOD
    t = np.arange(n) / FS
    w = 2 * np.pi * F
    x = 1.25 * np.sin(w * t + 0.3) + 1.75
    c = belt.steady_state(1.25, F, 1.75)
    force = c.a0_N + c.a1_N * np.cos(w * t + 0.3) + c.b1_N * np.sin(w * t + 0.3)
    return belt, x + rng.normal(0, 1e-3, n), force + rng.normal(0, 15.0, n)


def project(belt, x, force):
    disp = fit_rolling(x, FS, F, PERIOD, K)
    frc = fit_rolling(force, FS, F, PERIOD, K)
    ident = identify(disp, frc, belt.geometry, belt.cords)
    return disp.coefficients, frc.coefficients, ident


def _model(t, c0, c1, s1):
    w = 2 * np.pi * F
    return c0 + c1 * np.cos(w * t) + s1 * np.sin(w * t)


def per_window_curve_fit(belt, x, force, n_windows):
    t = np.arange(K * PERIOD) / FS
    g, cords = belt.geometry, belt.cords
    w = 2 * np.pi * F
    out_x, out_f, params = np.empty((n_windows, 3)), np.empty((n_windows, 3)), np.empty((n_windows, 3))
    for j in range(n_windows):
        sl = slice(j * PERIOD, j * PERIOD + K * PERIOD)
        px, _ = curve_fit(_model, t, x[sl], p0=[x[sl].mean(), 0.0, 0.0], ftol=1e-15, xtol=1e-15, gtol=1e-15)
        pf, _ = curve_fit(_model, t, force[sl], p0=[force[sl].mean(), 0.0, 0.0], ftol=1e-15, xtol=1e-15, gtol=1e-15)
        amp = np.hypot(px[1], px[2])
        b1 = (pf[1] * px[1] + pf[2] * px[2]) / amp
        a1 = (pf[1] * px[2] - pf[2] * px[1]) / amp
        L, Sm, Sc = g.gauge_length_mm, g.matrix_area_mm2, g.total_cord_area_mm2
        q0 = (pf[0] - px[0] / L * Sc * cords.modulus_MPa) * L / (px[0] * Sm)
        storage = (b1 - amp / L * Sc * cords.modulus_MPa) * L / (amp * Sm)
        loss = (a1 - amp / L * Sc * w * cords.damping_MPa_s) * L / (amp * Sm)
        params[j] = rubber_from_observables(q0, storage, loss, w)
        out_x[j], out_f[j] = px, pf
    return out_x, out_f, params


def rel_diff(a, b):
    return float(np.max(np.linalg.norm(a - b, axis=1) / np.linalg.norm(b, axis=1)))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="1,000 windows instead of 10,000")
    args = ap.parse_args(argv)
    n_windows = 1000 if args.quick else 10_000
    belt, x, force = make_stream(n_windows)
    print(f"{n_windows} windows of {K * PERIOD} samples ({K} periods of {PERIOD}), fs {FS:g} Hz, f {F:g} Hz")

    project(belt, x[: 10 * PERIOD], force[: 10 * PERIOD])  # warm up BLAS and caches
    best = np.inf
    for _ in range(5):
        start = time.perf_counter()
        cx, cf, ident = project(belt, x, force)
        best = min(best, time.perf_counter() - start)
    print(f"project, rolling windows:   {best * 1e3:9.1f} ms  ({best / n_windows * 1e6:.2f} us per window)")

    start = time.perf_counter()
    rx, rf, rparams = per_window_curve_fit(belt, x, force, n_windows)
    slow = time.perf_counter() - start
    print(f"curve_fit, per window:      {slow * 1e3:9.1f} ms  ({slow / n_windows * 1e6:.0f} us per window)")
    print(f"speed ratio:                {slow / best:9.0f} x   (target >= 300)")

    print(f"max relative difference, displacement coefficients: {rel_diff(cx, rx):.2e}")
    print(f"max relative difference, force coefficients:        {rel_diff(cf, rf):.2e}   (target <= 1e-9)")
    ours = np.column_stack([ident["E_m1_MPa"], ident["E_m2_MPa"], ident["eta_m_MPa_s"]])
    ok = ident.accepted & np.all(np.isfinite(rparams), axis=1)
    print(f"max relative difference, E_m1/E_m2/eta_m (admissible windows): {rel_diff(ours[ok], rparams[ok]):.2e}"
          "  (the coefficients' 1e-11, amplified by the inversion's conditioning at w tau ~ 0.03)")

    # independent windows on one grid: the general batched path reads every sample of every window
    windows = np.lib.stride_tricks.sliding_window_view(force, K * PERIOD)[::PERIOD][:n_windows]
    windows = np.ascontiguousarray(windows)
    xwin = np.ascontiguousarray(np.lib.stride_tricks.sliding_window_view(x, K * PERIOD)[::PERIOD][:n_windows])
    basis = HarmonicBasis(K * PERIOD, FS, F)
    best_b = np.inf
    for _ in range(3):
        start = time.perf_counter()
        identify(basis.fit(xwin), basis.fit(windows), belt.geometry, belt.cords)
        best_b = min(best_b, time.perf_counter() - start)
    print(f"project, independent windows (each window read whole): {best_b * 1e3:.1f} ms, ratio {slow / best_b:.0f} x")


if __name__ == "__main__":
    main()
