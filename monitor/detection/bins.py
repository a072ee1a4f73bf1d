"""Evidence bins: the windows and rejects of one time bin of one belt, summed as they arrive.

The unit of evidence is one time bin (``floor(t / bin_s)``, aligned to the Unix epoch). The
detector feeds each batch of a belt's windows and rejects to the bins they fall in as
:class:`BinBatch` parts; the bin being filled keeps only additive sums
(:class:`BinAccumulator`), so a bin split across batches, or across resumed runs, gives the same
sums as one batch (to rounding) and the detector's state stays small.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from monitor.detection.codec import PlainData
from monitor.detection.deviations import Deviations, DeviationSums
from monitor.detection.quality import BinCounts

__all__ = ["BinBatch", "BinAccumulator"]

#: ``ranges`` of a bin without windows: every minimum +inf, every maximum -inf.
_NO_RANGE = (math.inf, -math.inf) * 3
#: Fields of :class:`BinBatch` that are over rejects rather than windows.
_REJECT_FIELDS = ("reject_start_ns", "reject_end_ns")


@dataclass(frozen=True)
class BinBatch:
    """Windows (arrays over ``n`` windows, in time order) and rejects (times) of a batch of one belt.

    :meth:`of_windows` makes one over a whole batch; :meth:`part` cuts out what falls in one bin.

    Attributes
    ----------
    residual : ndarray, (n, 3)
    window_covariance, baseline_covariance : ndarray, (n, 3, 3)
        See :class:`monitor.detection.deviations.Deviations`.
    t_start_ns, t_end_ns : ndarray of int, (n,)
    valid, in_domain : ndarray of bool, (n,)
    isolation : ndarray, (n,)
        The windows' isolation risk.
    rubber_share : ndarray, (n,)
    log_noise : ndarray, (n,)
        ``log(force residual / commissioning noise)``; NaN where either is unknown.
    operating : ndarray, (n, 3)
        ``M, f, T``.
    baseline_log : ndarray, (n, 3)
        The baseline's prediction.
    degumming_ratio : ndarray, (n,)
        :func:`monitor.detection.observables.degumming_loss_factor_ratio` at each window.
    reject_start_ns, reject_end_ns : ndarray of int, (m,)
        Times of the rejects.
    """

    residual: np.ndarray
    window_covariance: np.ndarray
    baseline_covariance: np.ndarray
    t_start_ns: np.ndarray
    t_end_ns: np.ndarray
    valid: np.ndarray
    in_domain: np.ndarray
    isolation: np.ndarray
    rubber_share: np.ndarray
    log_noise: np.ndarray
    operating: np.ndarray
    baseline_log: np.ndarray
    degumming_ratio: np.ndarray
    reject_start_ns: np.ndarray
    reject_end_ns: np.ndarray

    @classmethod
    def of_windows(cls, deviations: Deviations, t_start_ns, t_end_ns, isolation, log_noise, operating,
                   degumming_ratio) -> "BinBatch":
        """A batch of windows (no rejects) from their deviations and the other per-window arrays."""
        none = np.zeros(0, np.int64)
        return cls(deviations.residual, deviations.window_covariance, deviations.baseline_covariance,
                   np.asarray(t_start_ns), np.asarray(t_end_ns), deviations.valid, deviations.in_domain,
                   np.asarray(isolation), deviations.rubber_share, np.asarray(log_noise), np.asarray(operating),
                   deviations.baseline_log_values, np.asarray(degumming_ratio), none, none)

    @classmethod
    def empty(cls) -> "BinBatch":
        """A batch without windows or rejects."""
        n, t = np.zeros(0), np.zeros(0, np.int64)
        return cls(np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros((0, 3, 3)), t, t, np.zeros(0, bool),
                   np.zeros(0, bool), n, n, n, np.zeros((0, 3)), np.zeros((0, 3)), n, t, t)

    def part(self, windows: slice, reject_start_ns: np.ndarray, reject_end_ns: np.ndarray) -> "BinBatch":
        """The windows ``windows`` (a slice) of this batch, with the given rejects."""
        arrays = {f.name: getattr(self, f.name)[windows] for f in fields(self) if f.name not in _REJECT_FIELDS}
        return BinBatch(**arrays, reject_start_ns=reject_start_ns, reject_end_ns=reject_end_ns)

    @property
    def usable(self) -> np.ndarray:
        """Windows that feed the drift tracker: valid and inside the baseline's domain."""
        return self.valid & self.in_domain


@dataclass(frozen=True)
class BinAccumulator(PlainData):
    """Additive sums of the bin being filled (windows and rejects may arrive in several batches).

    Attributes
    ----------
    bin : int
        ``floor(t / bin_s)``.
    deviations : DeviationSums
        Of the usable windows (valid, inside the baseline's domain).
    accepted, rejected, out_of_domain : int
        Valid windows; rejects (including windows the detector could not use); valid windows
        outside the domain.
    isolation_sum : float
        Sum of the usable windows' isolation risk.
    share_sum : float
    share_count : int
        Sum and count of the usable windows' rubber share of the static stiffness.
    log_noise_sum : float
    noise_count : int
        Sum and count of ``log(force residual / commissioning noise)`` over valid windows.
    t_first, t_last : int or None
        Earliest window or reject start and latest end, ns.
    ranges : tuple of 6 float
        Min and max of ``M``, ``f``, ``T`` over valid windows (``+inf, -inf`` without any).
    baseline_log_sum : tuple of 3 float
        Sum of the usable windows' baseline predictions (logs), for the report.
    degumming_ratio_sum : float
        Sum over the usable windows of the loss-factor rise per unit stiffness loss a degumming
        with unchanged damping causes at their operating points.
    """

    bin: int
    deviations: DeviationSums = field(default_factory=DeviationSums)
    accepted: int = 0
    rejected: int = 0
    out_of_domain: int = 0
    isolation_sum: float = 0.0
    share_sum: float = 0.0
    share_count: int = 0
    log_noise_sum: float = 0.0
    noise_count: int = 0
    t_first: int | None = None
    t_last: int | None = None
    ranges: tuple[float, ...] = _NO_RANGE
    baseline_log_sum: tuple[float, ...] = (0.0, 0.0, 0.0)
    degumming_ratio_sum: float = 0.0

    @property
    def degumming_ratio(self) -> float:
        """Mean degumming ratio of the usable windows (NaN without any)."""
        n = self.deviations.n_windows
        return self.degumming_ratio_sum / n if n else float("nan")

    @property
    def share(self) -> float:
        """Mean rubber share of the usable windows' static stiffness (NaN without any)."""
        return self.share_sum / self.share_count if self.share_count else float("nan")

    @property
    def isolation_risk(self) -> float:
        """Mean isolation risk of the usable windows (0 without any)."""
        n = self.deviations.n_windows
        return self.isolation_sum / n if n else 0.0

    @property
    def out_of_domain_fraction(self) -> float:
        """Share of the valid windows outside the baseline's domain (0 without any)."""
        return self.out_of_domain / self.accepted if self.accepted else 0.0

    def counts(self) -> BinCounts:
        """What data quality remembers of this bin."""
        return BinCounts(self.bin, self.accepted, self.rejected, self.log_noise_sum, self.noise_count)

    def added(self, batch: BinBatch) -> "BinAccumulator":
        """With one batch's windows and rejects of this bin."""
        u, valid = batch.usable, batch.valid
        deviations = self.deviations.added(batch.residual[u], batch.window_covariance[u], batch.baseline_covariance[u],
                                           batch.t_start_ns[u] / 1e9, batch.t_end_ns[u] / 1e9)
        ranges = list(self.ranges)
        for j in range(3):
            values = batch.operating[valid, j]
            v = values[np.isfinite(values)]
            if v.size:
                ranges[2 * j] = min(ranges[2 * j], float(v.min()))
                ranges[2 * j + 1] = max(ranges[2 * j + 1], float(v.max()))
        starts = np.concatenate([batch.t_start_ns, batch.reject_start_ns])
        ends = np.concatenate([batch.t_end_ns, batch.reject_end_ns])
        share = batch.rubber_share[u]
        share = share[np.isfinite(share)]
        log_noise = batch.log_noise[valid]
        log_noise = log_noise[np.isfinite(log_noise)]
        return BinAccumulator(
            bin=self.bin,
            deviations=deviations,
            accepted=self.accepted + int(valid.sum()),
            rejected=self.rejected + int(batch.reject_start_ns.size) + int((~valid).sum()),
            out_of_domain=self.out_of_domain + int((valid & ~batch.in_domain).sum()),
            isolation_sum=self.isolation_sum + float(batch.isolation[u].sum()),
            share_sum=self.share_sum + float(share.sum()),
            share_count=self.share_count + int(share.size),
            log_noise_sum=self.log_noise_sum + float(log_noise.sum()),
            noise_count=self.noise_count + int(log_noise.size),
            t_first=_min_opt(self.t_first, int(starts.min()) if starts.size else None),
            t_last=_max_opt(self.t_last, int(ends.max()) if ends.size else None),
            ranges=tuple(ranges),
            baseline_log_sum=tuple((np.asarray(self.baseline_log_sum) + batch.baseline_log[u].sum(axis=0)).tolist()),
            degumming_ratio_sum=self.degumming_ratio_sum + float(batch.degumming_ratio[u].sum()),
        )


def _min_opt(a, b):
    return b if a is None else a if b is None else min(a, b)


def _max_opt(a, b):
    return b if a is None else a if b is None else max(a, b)
