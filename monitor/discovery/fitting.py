"""Separable least squares: nonlinear parameters outside, linear coefficients solved exactly.

Every model of the workflow is linear in most of its coefficients (moduli, slopes, offsets)
once a few nonlinear parameters are fixed (relaxation times, a time skew, a shift factor).
For given nonlinear parameters the linear coefficients are the (bounded) least-squares
solution; the nonlinear ones minimise the projected residual (variable projection), started
from a small grid for any parameter new to the model and polished by trust-region least
squares (``scipy.optimize.least_squares``).
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

import numpy as np
from scipy.optimize import least_squares, lsq_linear, nnls

__all__ = ["Nonlinear", "solve_linear", "minimise", "polish_points", "LinearSolution", "standard_error_rows",
           "parameter_covariance", "ParameterEstimates"]

#: Evaluations of the brief polish from each grid start.
_GRID_POLISH = 4


@dataclass(frozen=True)
class Nonlinear:
    """A nonlinear parameter of a model extension.

    Parameters
    ----------
    name : str
        Unique within a model, with its unit (``second_relaxation_time_s``).
    initial : float
        Start value when no grid point is better.
    lower, upper : float
        Bounds (for a ``log`` parameter both positive).
    log : bool
        Optimise ``log(value)`` (positive, scale-free quantities such as times).
    grid : tuple of float
        Values tried when the parameter is first added.
    """

    name: str
    initial: float
    lower: float
    upper: float
    log: bool = False
    grid: tuple[float, ...] = ()

    def to_internal(self, value: float) -> float:
        value = float(np.clip(value, self.lower, self.upper))
        return float(np.log(value)) if self.log else value

    def to_value(self, internal: float) -> float:
        return float(np.exp(internal)) if self.log else float(internal)

    @property
    def internal_bounds(self) -> tuple[float, float]:
        if self.log:
            return float(np.log(self.lower)), float(np.log(self.upper))
        return float(self.lower), float(self.upper)


@dataclass(frozen=True)
class LinearSolution:
    """Least-squares coefficients and the residual they leave."""

    coefficients: np.ndarray
    residual: np.ndarray


def solve_linear(design: np.ndarray, target: np.ndarray, lower: np.ndarray | None = None) -> LinearSolution:
    """``min |target - design c|`` subject to ``c >= lower`` (``-inf`` where unbounded).

    Columns are scaled to unit norm first; an unconstrained solution that already meets the
    bounds is returned as is, otherwise the bounded problem is solved (non-negative least
    squares when every bound is zero, bounded-variable least squares otherwise).
    """
    if design.shape[1] == 0:
        return LinearSolution(np.zeros(0), target.copy())
    norms = np.linalg.norm(design, axis=0)
    norms[norms == 0] = 1.0
    scaled = design / norms
    coef, *_ = np.linalg.lstsq(scaled, target, rcond=None)
    if lower is not None:
        lo = np.asarray(lower, dtype=float) * norms
        if np.any(coef < lo - 1e-12 * np.abs(lo)):
            if np.all(lo == 0):
                coef = nnls(scaled, target, maxiter=50 * scaled.shape[1])[0]
            else:
                coef = lsq_linear(scaled, target, bounds=(lo, np.full_like(lo, np.inf)), method="bvls").x
    coef = coef / norms
    return LinearSolution(coef, target - design @ coef)


def minimise(
    residual: Callable[[dict], np.ndarray],
    parameters: tuple[Nonlinear, ...],
    start: Mapping[str, float] | None = None,
    max_nfev: int | None = None,
) -> dict:
    """Nonlinear parameters minimising ``|residual(theta)|^2``.

    Parameters
    ----------
    residual : callable
        ``theta -> residual vector`` (the linear coefficients already solved inside).
    parameters : tuple of Nonlinear
    start : mapping, optional
        Known good values (from a previous fit). Parameters without one start from every point
        of their grid (all combinations of the grids of the new parameters), each start briefly
        polished together with the known ones; the best is then polished fully.
    max_nfev : int, optional
        Budget of the polish (a warm start needs few evaluations).

    Returns
    -------
    dict
        ``{name: value}``.
    """
    if not parameters:
        return {}
    start = dict(start or {})
    names = [p.name for p in parameters]
    lo, hi = _internal_bounds(parameters)
    steps = _steps(parameters)

    def polish(theta, budget):
        x0 = _internal_start(parameters, theta)
        memo = _Memo(lambda u: residual({n: p.to_value(v) for n, p, v in zip(names, parameters, u)}))
        calls = [0]

        def fun(u):
            calls[0] += 1
            return memo(u)

        def jac(u):
            if budget is not None and calls[0] >= budget:
                # the budget is spent: no further step can be taken, so the Jacobian at the last
                # point (which least squares asks for all the same) cannot move the result
                return np.zeros((memo(u).size, u.size))
            return _forward_jacobian(memo, u, steps, hi)

        result = least_squares(fun, x0, bounds=(lo, hi), method="trf", x_scale="jac", max_nfev=budget, jac=jac)
        return {n: p.to_value(v) for n, p, v in zip(names, parameters, result.x)}, 2 * float(result.cost)

    fresh = [p for p in parameters if p.name not in start]
    base = {p.name: start.get(p.name, p.initial) for p in parameters}
    if fresh:
        # every start of the new parameters' grid, each briefly polished with all the others
        # (an old parameter may have to move far once the new one is free)
        best, best_cost = None, np.inf
        for combo in itertools.product(*(p.grid or (p.initial,) for p in fresh)):
            theta, cost = polish(dict(base, **{p.name: v for p, v in zip(fresh, combo)}), _GRID_POLISH)
            if cost < best_cost:
                best, best_cost = theta, cost
        base = best
    return polish(base, max_nfev)[0]


def _internal_bounds(parameters) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = map(np.array, zip(*(p.internal_bounds for p in parameters)))
    return lo, hi


def _steps(parameters) -> np.ndarray:
    """Absolute steps of the forward differences, in the internal parameterisation."""
    return np.array([1e-4 if p.log else 1e-4 * max(abs(p.upper - p.lower), 1e-9) for p in parameters])


def _internal_start(parameters, theta) -> np.ndarray:
    """Where a polish from ``theta`` starts: its internal values, just inside the bounds."""
    lo, hi = _internal_bounds(parameters)
    x0 = np.array([p.to_internal(theta[p.name]) for p in parameters])
    return np.clip(x0, lo + 1e-9 * (hi - lo), hi - 1e-9 * (hi - lo))


def polish_points(parameters: tuple[Nonlinear, ...], theta: Mapping[str, float]) -> list[dict]:
    """The parameters a polish from ``theta`` (all of them known) evaluates first: its start and
    the forward-difference neighbours of its first Jacobian, exactly as :func:`minimise` computes
    them. Refits of several subsets of the data from one start (held-out folds) share them."""
    if not parameters:
        return [{}]
    _, hi = _internal_bounds(parameters)
    steps = _steps(parameters)
    u = _internal_start(parameters, theta)
    points = [u]
    for j in range(u.size):
        du = np.zeros_like(u)
        du[j] = steps[j] if u[j] + steps[j] <= hi[j] else -steps[j]
        points.append(u + du)
    return [{p.name: p.to_value(v) for p, v in zip(parameters, point)} for point in points]


class _Memo:
    """The residual function, remembering its last evaluation (the Jacobian's base point)."""

    def __init__(self, fun):
        self.fun, self.last_u, self.last_f = fun, None, None

    def __call__(self, u):
        if self.last_u is None or not np.array_equal(u, self.last_u):
            self.last_u, self.last_f = np.array(u, dtype=float), self.fun(u)
        return self.last_f


def _forward_jacobian(fun, u, steps, upper):
    """Forward differences with absolute steps in the internal parameterisation (backward at the upper bound)."""
    f0 = fun(u)
    out = np.empty((f0.size, u.size))
    for j in range(u.size):
        step = steps[j] if u[j] + steps[j] <= upper[j] else -steps[j]
        du = np.zeros_like(u)
        du[j] = step
        out[:, j] = (fun(u + du) - f0) / step
    return out


def parameter_covariance(jacobian: np.ndarray, scale: float) -> np.ndarray:
    """``scale (J'J)^-1``; NaN where it cannot be computed or is not finite.

    The columns are scaled to unit norm first, ``(J'J)^-1 = D ((J D)'(J D))^+ D`` with
    ``D = diag(1/|J_k|)``: parameters in very different units (a modulus of ``strain^3``, whose
    column is some 1e-7 of a modulus of the strain) would otherwise fall below the
    pseudo-inverse's cut-off and get a far too small variance.
    """
    p = jacobian.shape[1]
    try:
        norms = np.linalg.norm(jacobian, axis=0)
        norms[~(norms > 0)] = 1.0
        scaled = jacobian / norms
        cov = scale * np.linalg.pinv(scaled.T @ scaled) / np.outer(norms, norms)
    except np.linalg.LinAlgError:
        return np.full((p, p), np.nan)
    bad = ~np.isfinite(np.diag(cov))
    if bad.any():
        cov[bad, :] = np.nan
        cov[:, bad] = np.nan
    return cov


@dataclass(frozen=True)
class ParameterEstimates:
    """Fitted parameters, their covariance and the rows a report prints.

    Attributes
    ----------
    names : tuple of str
        Parameters in the order of ``covariance``.
    values : ndarray
    covariance : ndarray, (p, p)
        NaN where a parameter has no standard error.
    rows : tuple of dict
        ``{"name", "value", "standard_error"}`` of each (:func:`standard_error_rows`), then
        values derived from them (with no standard error).
    """

    names: tuple[str, ...]
    values: np.ndarray
    covariance: np.ndarray
    rows: tuple[dict, ...]


def standard_error_rows(names: Sequence[str], values: Sequence[float], jacobian: np.ndarray, scale: float,
                        covariance: np.ndarray | None = None) -> list[dict]:
    """``{"name", "value", "standard_error"}`` rows from ``scale (J'J)^-1``
    (:func:`parameter_covariance`, or ``covariance`` when it is already known).

    Where the covariance cannot be computed or is not finite, the standard error is ``None``
    and the row says why (``"reason"``).
    """
    cov = parameter_covariance(jacobian, scale) if covariance is None else covariance
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    se[~np.isfinite(np.diag(cov))] = np.nan
    rows = []
    for name, value, error in zip(names, values, se):
        row = {"name": name, "value": float(value), "standard_error": float(error) if np.isfinite(error) else None}
        if row["standard_error"] is None:
            row["reason"] = "the Jacobian is singular or not finite: no covariance"
        rows.append(row)
    return rows
