"""What the held-out residual looks like: the evidence a person reads next to the numbers.

Recordings: per run, the residual's first harmonic in phase with the displacement and in
quadrature (with the velocity), its 2nd and 3rd harmonics, its mean, the step it makes
between rising and falling displacement (velocity sign), the ratio of its first to its last
cycle; correlations of these with temperature, amplitude, frequency and start time; the
residual's spectrum against the harmonic order; the phase error against frequency.

Sweeps: per temperature and per frequency, the RMS relative error of storage and loss and the
phase (loss-angle) error.

Both: the **signature score** of each candidate effect, a score (Lagrange-multiplier) test of
the residual against the columns the effect would add, linearised at its start values (best
over its start grid): ``F = (reduction of the residual sum of squares / p) / s^2`` with the
noise ``s^2`` (recordings) or the remaining mean square (sweeps). It says how strongly the
residual carries the effect's signature without fitting anything; the decision itself is
taken on held-out fits (:mod:`monitor.discovery.workflow`).
"""
from __future__ import annotations

import itertools

import numpy as np

from monitor.discovery.sweep import linear_system
from monitor.physics.fourier import fit_harmonic

__all__ = ["time_diagnostics", "sweep_diagnostics", "time_signature", "sweep_signature"]

#: Harmonic orders at which the residual spectrum is reported.
HARMONIC_GRID = np.round(np.arange(0.0, 10.01, 0.05), 2)


def _correlation(x, y) -> float | None:
    x, y = np.asarray(x, float), np.asarray(y, float)
    if x.size < 3 or np.std(x) == 0 or np.std(y) == 0:
        return None
    return float(np.corrcoef(x, y)[0, 1])


def time_diagnostics(problem, residuals: dict, noise: dict) -> dict:
    """Residual diagnostics of a recording (see the module notes)."""
    rows, spectra = [], []
    for i, r in sorted(residuals.items()):
        run = problem.runs[i]
        t = run.t_s - run.t_s[0]
        disp = fit_harmonic(t, run.displacement_mm, run.frequency_Hz, max_error=False)
        res = fit_harmonic(t, r, run.frequency_Hz, max_error=False)
        pred = fit_harmonic(t, run.force_N - r, run.frequency_Hz, max_error=False)
        _, xc, xs = disp.coefficients[0]
        amp = np.hypot(xc, xs)
        _, rc, rs = res.coefficients[0]
        _, pc, ps = pred.coefficients[0]
        in_phase = (rc * xc + rs * xs) / amp
        quadrature = (rc * xs - rs * xc) / amp
        predicted_in_phase = (pc * xc + ps * xs) / amp
        rising = run.velocity_mm_s > 0
        period = max(int(round(run.sample_rate_Hz / run.frequency_Hz)), 1)
        first, last = r[:period], r[-period:]
        rows.append({
            "run_id": run.run_id,
            "start_s": float(run.t_s[0]),
            "frequency_Hz": run.frequency_Hz,
            "amplitude_mm": run.amplitude_mm,
            "temperature_C": run.mean_temperature_C if run.temperature_C is not None else None,
            "rms_N": float(np.sqrt(np.mean(r**2))),
            "noise_N": float(noise[i]),
            "in_phase_N": float(in_phase),
            "quadrature_N": float(quadrature),
            "phase_error_rad": float(quadrature / predicted_in_phase) if predicted_in_phase else None,
            "harmonic2_N": float(res.harmonic_amplitude[0, 0]),
            "harmonic3_N": float(res.harmonic_amplitude[0, 1]),
            "mean_N": float(np.mean(r)),
            "velocity_sign_step_N": float(np.mean(r[rising]) - np.mean(r[~rising])) if rising.any() and (~rising).any() else None,
            "first_over_last_cycle": float(np.sqrt(np.mean(first**2) / np.mean(last**2))) if np.mean(last**2) > 0 else None,
        })
        window = np.hanning(r.size)
        amplitude = 2 * np.abs(np.fft.rfft(r * window)) / window.sum()
        order = np.fft.rfftfreq(r.size, 1.0 / run.sample_rate_Hz) / run.frequency_Hz
        spectra.append(np.interp(HARMONIC_GRID, order, amplitude, right=np.nan))
    correlations = {}
    for var in ("temperature_C", "amplitude_mm", "frequency_Hz", "start_s"):
        values = [row[var] for row in rows]
        if any(v is None for v in values):
            continue
        correlations[var] = {
            key: _correlation(values, [row[key] for row in rows]) for key in ("in_phase_N", "quadrature_N", "mean_N")
        }
    return {
        "runs": rows,
        "correlations": correlations,
        "spectrum": {"harmonic_order": HARMONIC_GRID.tolist(),
                     "amplitude_N": np.nanmean(np.vstack(spectra), axis=0).tolist()},
    }


def sweep_diagnostics(problem, residuals: dict) -> dict:
    """Residual diagnostics of a sweep: per held-out group and per frequency."""
    rec = problem.record
    groups = []
    by_point_storage = np.full(len(rec), np.nan)
    by_point_loss = np.full(len(rec), np.nan)
    for group, index in problem.folds:
        r = residuals[group]
        n = index.size
        by_point_storage[index], by_point_loss[index] = r[:n], r[n:]
        groups.append({
            "group": problem.group_labels[group],
            "temperature_C": float(np.mean(rec.temperature_C[index])),
            "storage_rms": float(np.sqrt(np.mean(r[:n] ** 2))),
            "loss_rms": float(np.sqrt(np.mean(r[n:] ** 2))),
        })
    # loss-angle error: atan(E''_p/E'_p) - atan(E''_m/E'_m), from the relative errors
    phase = np.arctan(rec.loss_MPa * (1 + by_point_loss) / (rec.storage_MPa * (1 + by_point_storage))) - np.arctan(
        rec.loss_MPa / rec.storage_MPa)
    freqs = np.unique(rec.frequency_Hz)
    per_frequency = [{
        "frequency_Hz": float(f),
        "storage_rms": float(np.sqrt(np.mean(by_point_storage[rec.frequency_Hz == f] ** 2))),
        "loss_rms": float(np.sqrt(np.mean(by_point_loss[rec.frequency_Hz == f] ** 2))),
        "phase_error_rad": float(np.mean(phase[rec.frequency_Hz == f])),
    } for f in freqs]
    return {
        "groups": groups,
        "frequencies": per_frequency,
        "correlations": {
            "temperature_C": {"storage": _correlation(rec.temperature_C, by_point_storage),
                              "loss": _correlation(rec.temperature_C, by_point_loss)},
            "log_frequency": {"storage": _correlation(np.log(rec.frequency_Hz), by_point_storage),
                              "loss": _correlation(np.log(rec.frequency_Hz), by_point_loss),
                              "phase": _correlation(rec.frequency_Hz, phase)},
        },
        "points": {"storage_relative": by_point_storage.tolist(), "loss_relative": by_point_loss.tolist(),
                   "phase_error_rad": phase.tolist()},
    }


def _grid_points(parameters):
    grids = [p.grid or (p.initial,) for p in parameters]
    for combo in itertools.product(*grids):
        yield {p.name: v for p, v in zip(parameters, combo)}


def _score(residual: np.ndarray, columns: np.ndarray, scale2: float, dof_rest: int | None) -> float:
    if columns.shape[1] == 0:
        return 0.0
    coef, *_ = np.linalg.lstsq(columns, residual, rcond=None)
    explained = float(residual @ residual - np.sum((residual - columns @ coef) ** 2))
    p = columns.shape[1]
    if dof_rest is not None:
        rest = float(np.sum((residual - columns @ coef) ** 2)) / max(dof_rest - p, 1)
        return explained / p / rest if rest > 0 else float("inf")
    return explained / p / scale2


def time_signature(problem, fit, effect, residuals: dict, noise: dict) -> float:
    """Signature score ``F`` of ``effect`` in the held-out residuals of ``fit`` (module notes)."""
    extended = fit.model.with_effect(effect)
    new_params = effect.time_parameters(problem)
    best = 0.0
    for start in _grid_points(new_params):
        theta = dict(fit.theta, **start)
        triangles, total = [], 0.0
        for i, r in residuals.items():
            run = problem.runs[i]
            d = extended.design(problem, run, theta)
            old = [k for k, label in enumerate(d.labels) if label in fit.coefficients]
            new = [k for k, label in enumerate(d.labels) if label not in fit.coefficients]
            beta = np.array([fit.coefficients[d.labels[k]] for k in old])
            base_prediction = d.known + d.columns[:, old] @ beta
            cols = [d.columns[:, new]]
            for p in new_params:
                h = 1e-4 * (abs(theta[p.name]) if p.log else max(p.upper - p.lower, 1e-9))
                d2 = extended.design(problem, run, dict(theta, **{p.name: theta[p.name] + h}))
                moved = d2.known + d2.columns[:, old] @ beta
                cols.append(((moved - base_prediction) / h)[:, None])
            both = np.hstack(cols + [r[:, None]]) / noise[i]
            triangles.append(np.linalg.qr(both, mode="r"))
            total += float(both[:, -1] @ both[:, -1])
        # every run has the same columns, in the same order (a column may be zero in some runs);
        # the runs' stacked triangles hold the least-squares problem of all their samples
        # (|X b - y|^2 = |R [b; -1]|^2), so no matrix of all the samples is formed
        R = np.vstack(triangles)
        X, y = R[:, :-1], R[:, -1]
        keep = np.linalg.norm(X, axis=0) > 0
        if keep.any():
            coef, *_ = np.linalg.lstsq(X[:, keep], y, rcond=None)
            explained = total - float(np.sum((y - X[:, keep] @ coef) ** 2))
            best = max(best, explained / int(keep.sum()))
    return float(best)


def sweep_signature(problem, fit, effect, residuals: dict) -> float:
    """Signature score ``F`` of ``effect`` in the held-out relative residuals of a sweep fit."""
    extended = fit.model.with_effect(effect)
    new_params = effect.sweep_parameters(problem)
    index = np.concatenate([idx for _, idx in problem.folds])
    stor = np.concatenate([residuals[g][: idx.size] for g, idx in problem.folds])
    loss = np.concatenate([residuals[g][idx.size:] for g, idx in problem.folds])
    r = np.concatenate([stor, loss])
    best = 0.0
    for start in _grid_points(new_params):
        theta = dict(fit.theta, **start)
        spectrum = extended.spectrum_for(problem, theta)
        labels, A, b = linear_system(problem, extended, index, theta, spectrum)
        old = [k for k, label in enumerate(labels) if label in fit.coefficients]
        beta = np.array([fit.coefficients[labels[k]] for k in old])
        base = A[:, old] @ beta - b
        cols = [A[:, [k for k, label in enumerate(labels) if label not in fit.coefficients]]]
        for p in new_params:
            h = 1e-4 * (abs(theta[p.name]) if p.log else max(1e-4 * (p.upper - p.lower), 1e-9))
            _, A2, b2 = linear_system(problem, extended, index, dict(theta, **{p.name: theta[p.name] + h}), spectrum)
            cols.append(((A2[:, old] @ beta - b2 - base) / h)[:, None])
        X = np.hstack(cols)
        X = X[:, np.linalg.norm(X, axis=0) > 0]
        best = max(best, _score(r, X, 1.0, r.size))
    return float(best)
