"""Isolation forest on the standardised deviations of windows, scored as a risk in [0, 1].

Trained (scikit-learn, ``random_state`` fixed) on the standardised out-of-fold deviations of the
commissioning windows, stored in the baseline
(:attr:`monitor.detection.baseline.Baseline.isolation_training`): a window's isolation risk is
0 while its anomaly score stays below the 99th percentile of the commissioning scores and rises
to 1 at their maximum (:class:`IsolationScorer`); a bin's isolation risk is the mean over its
usable windows. It reacts to anything unlike commissioning, in any direction.
"""
from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from monitor.errors import InputDataError, NotFittedError

__all__ = ["IsolationScorer"]

#: Fewest rows per thread worth a thread of their own.
_ROWS_PER_THREAD = 4096


def _cores() -> int:
    """Cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


class IsolationScorer:
    """Isolation forest on standardised deviations, scored as a risk in [0, 1].

    The risk of a point is where its anomaly score ``a = -score_samples`` falls among the
    training scores: ``(F(a) - q) / (1 - q)`` clipped to [0, 1], with ``F`` the empirical
    distribution of the training scores (interpolated, 1 beyond their maximum) and ``q`` the
    quantile below which nothing counts. So a window as isolated as the most isolated
    ``1 - q`` of commissioning windows starts to count, and one more isolated than any
    commissioning window counts fully. (With three features, a deviation along a single one
    is isolated slowly; the forest sees joint changes, such as both stiffnesses falling,
    far better.)

    Parameters
    ----------
    n_estimators : int
    random_state : int
        Fixed, so that refitting on the stored commissioning deviations gives the same forest.
    quantile : float
        ``q``.

    Attributes
    ----------
    forest_ : sklearn.ensemble.IsolationForest
    training_scores_ : ndarray
        Sorted anomaly scores of the training data.
    """

    def __init__(self, n_estimators: int = 200, random_state: int = 0, quantile: float = 0.99):
        self.n_estimators = n_estimators
        self.random_state = random_state
        self.quantile = quantile

    def fit(self, features) -> "IsolationScorer":
        """Fit on training features, (m, 3)."""
        from sklearn.ensemble import IsolationForest

        X = np.asarray(features, dtype=float)
        if X.ndim != 2 or X.shape[0] < 8:
            raise InputDataError("the isolation forest needs at least 8 commissioning deviations")
        self.forest_ = IsolationForest(n_estimators=self.n_estimators, random_state=self.random_state).fit(X)
        self.training_scores_ = np.sort(-self.forest_.score_samples(X))
        return self

    def _score_samples(self, X: np.ndarray) -> np.ndarray:
        """The forest's ``score_samples``, its rows shared between threads when there are many.

        Each row's score is summed over the trees in their order whichever thread computes it
        (the same numbers as one call); the trees' traversal releases the GIL, so the threads
        run on the machine's cores.
        """
        threads = min(_cores(), X.shape[0] // _ROWS_PER_THREAD)
        if threads <= 1:
            return self.forest_.score_samples(X)
        parts = np.array_split(X, threads)
        with ThreadPoolExecutor(threads) as pool:
            return np.concatenate(list(pool.map(self.forest_.score_samples, parts)))

    def risk(self, features) -> np.ndarray:
        """Risk of each row of ``features`` (see the class docstring)."""
        if not hasattr(self, "forest_"):
            raise NotFittedError("IsolationScorer is not fitted")
        X = np.asarray(features, dtype=float)
        if X.shape[0] == 0:
            return np.zeros(0)
        a = -self._score_samples(X)
        ref = self.training_scores_
        cdf = np.interp(a, ref, np.arange(1, ref.size + 1) / ref.size, left=0.0, right=1.0)
        return np.clip((cdf - self.quantile) / (1.0 - self.quantile), 0.0, 1.0)
