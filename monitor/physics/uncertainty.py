"""Propagation of covariance through smooth functions (the delta method).

Jacobians are taken by the complex-step method, ``df/dx_k = Im f(x + i h e_k) / h``, which
has no subtractive cancellation and is exact to machine precision for any function built
from analytic operations (``+ - * /``, ``sqrt``, ``exp``, ``log``...). Functions passed here
must therefore avoid ``abs``, comparisons and ``np.real`` on their inputs.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

__all__ = ["complex_step_jacobian", "propagate_covariance"]

_STEP = 1e-30


def complex_step_jacobian(func: Callable[[np.ndarray], np.ndarray], x: np.ndarray,
                          active: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Value and Jacobian of a batched function.

    Parameters
    ----------
    func : callable
        Maps inputs of shape ``(..., n, k)`` to outputs ``(..., n, p)``, row by row, and accepts
        complex arrays.
    x : ndarray, (n, k)
    active : int, optional
        Differentiate with respect to the first ``active`` inputs only (the others are taken as
        exact); default all ``k``.

    Returns
    -------
    value : ndarray, (n, p)
    jacobian : ndarray, (n, p, active)
    """
    x = np.asarray(x, dtype=float)
    k = x.shape[-1] if active is None else int(active)
    perturbed = np.broadcast_to(x, (k,) + x.shape).astype(complex)
    perturbed = perturbed + 1j * _STEP * np.eye(k, x.shape[-1])[:, None, :]
    out = func(perturbed)  # (k, n, p)
    value = np.real(out[0])
    jac = np.moveaxis(np.imag(out) / _STEP, 0, -1)  # (n, p, k)
    return value, jac


def propagate_covariance(func, x, covariance, active: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Value and first-order covariance ``J C J'`` of ``func(x)``.

    Parameters
    ----------
    func : callable
        As for :func:`complex_step_jacobian`.
    x : ndarray, (n, k)
    covariance : ndarray, (n, k, k)
    active : int, optional
        Only the first ``active`` inputs are uncertain (their block of ``covariance`` is used).

    Returns
    -------
    value : ndarray, (n, p)
    covariance : ndarray, (n, p, p)
    """
    value, jac = complex_step_jacobian(func, x, active)
    k = jac.shape[-1]
    cov = jac @ covariance[..., :k, :k] @ np.swapaxes(jac, -1, -2)
    return value, cov
