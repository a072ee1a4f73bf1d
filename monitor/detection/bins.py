"""Evidence bins: the windows and rejects of one time bin of one belt, summed as they arrive.

The unit of evidence is one time bin (``floor(t / bin_s)``, aligned to the Unix epoch). The
detector feeds each batch of a belt's windows and rejects to the bins they fall in as
:class:`BinBatch` parts; the bin being filled keeps only additive sums
(:class:`BinAccumulator`), so a bin split across batches, or across resumed runs, gives the same
sums as one batch (to rounding) and the detector's state stays small.

:meth:`BinBatch.accumulators` sums every bin of a batch at once; its sums are those of
:meth:`BinAccumulator.added` bin by bin to the last bit (each in numpy's own order of summation,
:func:`segment_sums` and :func:`sequential_sums`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from monitor.detection.codec import PlainData
from monitor.detection.deviations import Deviations, DeviationSums
from monitor.detection.quality import BinCounts

__all__ = ["BinBatch", "BinAccumulator", "segment_sums", "sequential_sums"]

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

    def accumulators(self, bins, window_counts, reject_start_ns, reject_end_ns,
                     reject_counts) -> list["BinAccumulator"]:
        """A new accumulator for each bin, with its windows and rejects: ``BinAccumulator(b).added(part)``.

        Parameters
        ----------
        bins : ndarray of int, (m,)
            The bins, increasing.
        window_counts : ndarray of int, (m,)
            Windows of each bin: the windows of this batch are its bins' windows, in order.
        reject_start_ns, reject_end_ns : ndarray of int
            The rejects, in the order of their start (their bins in order).
        reject_counts : ndarray of int, (m,)
            Rejects of each bin.

        Returns
        -------
        list of BinAccumulator
            Equal, to the last bit, to adding each bin's part of the batch to an empty accumulator.
        """
        m = len(bins)
        window_counts, reject_counts = np.asarray(window_counts, np.int64), np.asarray(reject_counts, np.int64)
        segment = np.repeat(np.arange(m), window_counts)
        valid, u = self.valid, self.usable
        accepted = np.bincount(segment[valid], minlength=m)
        rejected = reject_counts + np.bincount(segment[~valid], minlength=m)
        out_of_domain = np.bincount(segment[valid & ~self.in_domain], minlength=m)
        n_u = np.bincount(segment[u], minlength=m)
        deviations = _deviation_sums(self, u, n_u)
        isolation = segment_sums(self.isolation[u], n_u)
        ratio = segment_sums(self.degumming_ratio[u], n_u)
        baseline_log = sequential_sums(self.baseline_log[u], n_u)
        share_kept = u & np.isfinite(self.rubber_share)
        share_count = np.bincount(segment[share_kept], minlength=m)
        share = segment_sums(self.rubber_share[share_kept], share_count)
        noise_kept = valid & np.isfinite(self.log_noise)
        noise_count = np.bincount(segment[noise_kept], minlength=m)
        log_noise = segment_sums(self.log_noise[noise_kept], noise_count)
        ranges = np.tile(np.array(_NO_RANGE), (m, 1))
        for j in range(3):
            v = self.operating[:, j]
            kept = valid & np.isfinite(v)
            has = np.bincount(segment[kept], minlength=m) > 0
            ranges[has, 2 * j] = _segment_extreme(np.minimum, np.where(kept, v, np.inf), window_counts)[has]
            ranges[has, 2 * j + 1] = _segment_extreme(np.maximum, np.where(kept, v, -np.inf), window_counts)[has]
        t_first = _first_last(self.t_start_ns, window_counts, reject_start_ns, reject_counts, np.minimum)
        t_last = _first_last(self.t_end_ns, window_counts, reject_end_ns, reject_counts, np.maximum)
        columns = zip(bins.tolist(), deviations, accepted.tolist(), rejected.tolist(), out_of_domain.tolist(),
                      isolation.tolist(), share.tolist(), share_count.tolist(), log_noise.tolist(),
                      noise_count.tolist(), t_first, t_last, map(tuple, ranges.tolist()),
                      map(tuple, baseline_log.tolist()), ratio.tolist())
        return [BinAccumulator(*values) for values in columns]


def _deviation_sums(batch: BinBatch, usable: np.ndarray, counts: np.ndarray) -> list[DeviationSums]:
    """:class:`DeviationSums` of the usable windows of each bin, as :meth:`DeviationSums.added` sums them."""
    residual = batch.residual[usable]
    if not residual.shape[0]:
        return [DeviationSums()] * len(counts)
    info = np.linalg.inv(batch.window_covariance[usable])
    information = sequential_sums(info.reshape(-1, 9), counts)
    baseline = sequential_sums(batch.baseline_covariance[usable].reshape(-1, 9), counts)
    ts, te = batch.t_start_ns[usable] / 1e9, batch.t_end_ns[usable] / 1e9
    starts = np.cumsum(counts) - counts
    reach_before = np.full(len(te), -np.inf)  # latest end of the bin's earlier windows
    for k in range(1, int(counts.max())):
        at = starts[counts > k] + k
        reach_before[at] = np.maximum(reach_before[at - 1], te[at - 1])
    union = segment_sums(np.maximum(0.0, te - np.maximum(ts, reach_before)), counts)
    duration = segment_sums(te - ts, counts)
    reach = _segment_extreme(np.maximum, te, counts)
    weighted = np.zeros((len(counts), 3))
    for n in np.unique(counts[counts > 0]).tolist():
        # bins of equal counts at once: einsum sums each as it sums one alone
        rows = np.flatnonzero(counts == n)
        at = starts[rows, None] + np.arange(n)
        weighted[rows] = 0.0 + np.einsum("bnij,bnj->bi", info[at], residual[at])
    columns = zip(counts.tolist(), information.tolist(), weighted.tolist(), baseline.tolist(), duration.tolist(),
                  union.tolist(), reach.tolist())
    return [DeviationSums(tuple(i), tuple(w), tuple(b), n, 0.0 + d, 0.0 + u, r) if n else DeviationSums()
            for n, i, w, b, d, u, r in columns]


def sequential_sums(values: np.ndarray, counts) -> np.ndarray:
    """Sums over axis 0 of consecutive segments of ``values``, each as ``values[lo:hi].sum(axis=0)`` sums it.

    numpy sums an axis that is not the last one element after element, from zero: so is each
    segment here (rows ``counts[0]`` first, then ``counts[1]``, ...).

    Parameters
    ----------
    values : ndarray, (n, ...)
    counts : ndarray of int, (m,)
        Rows of each segment (summing to ``n``; zero gives a zero sum).

    Returns
    -------
    ndarray, (m, ...)
    """
    counts = np.asarray(counts, np.int64)
    starts = np.cumsum(counts) - counts
    out = np.zeros((len(counts),) + values.shape[1:])
    for k in range(int(counts.max(initial=0))):
        rows = np.flatnonzero(counts > k)
        out[rows] = out[rows] + values[starts[rows] + k]
    return out


#: Elements numpy's pairwise summation adds in one block with eight partial sums.
_PAIRWISE_BLOCK = 128


def segment_sums(values: np.ndarray, counts) -> np.ndarray:
    """Sums of consecutive segments of a 1-d array, each equal to ``np.sum(values[lo:hi])`` to the last bit.

    ``np.sum`` of a float array adds fewer than 8 elements one by one; up to 128 into eight
    partial sums (element ``i`` into sum ``i % 8``, the elements past the last multiple of 8
    one by one after the partial sums are combined pairwise); more, by halves. This repeats it
    for all segments at once (segments over 128 elements are summed by ``np.sum`` itself).

    Parameters
    ----------
    values : ndarray, (n,)
    counts : ndarray of int, (m,)
        Elements of each segment (summing to ``n``).

    Returns
    -------
    ndarray, (m,)
    """
    values = np.asarray(values, float)
    counts = np.asarray(counts, np.int64)
    starts = np.cumsum(counts) - counts
    out = np.zeros(len(counts))
    short = np.flatnonzero(counts < 8)
    if short.size:
        n = counts[short]
        for k in range(int(n.max())):
            rows = short[n > k]
            out[rows] = out[rows] + values[starts[rows] + k]
    blocked = np.flatnonzero((counts >= 8) & (counts <= _PAIRWISE_BLOCK))
    if blocked.size:
        n, lo = counts[blocked], starts[blocked]
        whole, rest = n - n % 8, n % 8
        partial = values[lo[:, None] + np.arange(8)]
        for k in range(8, int(whole.max()), 8):
            rows = np.flatnonzero(whole > k)
            partial[rows] = partial[rows] + values[lo[rows, None] + k + np.arange(8)]
        p = partial.T
        res = ((p[0] + p[1]) + (p[2] + p[3])) + ((p[4] + p[5]) + (p[6] + p[7]))
        for k in range(int(rest.max())):
            rows = np.flatnonzero(rest > k)
            res[rows] = res[rows] + values[lo[rows] + whole[rows] + k]
        out[blocked] = 0.0 + res
    for i in np.flatnonzero(counts > _PAIRWISE_BLOCK).tolist():
        out[i] = np.sum(values[starts[i] : starts[i] + counts[i]])
    return out


def _segment_extreme(ufunc, values: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """``ufunc.reduce`` (minimum or maximum) of consecutive segments (the identity's sign of infinity where empty)."""
    out = np.full(len(counts), np.inf if ufunc is np.minimum else -np.inf)
    full = np.flatnonzero(counts > 0)
    if full.size:
        starts = np.cumsum(counts) - counts
        out[full] = ufunc.reduceat(values, starts[full])
    return out


def _first_last(window_ns, window_counts, reject_ns, reject_counts, ufunc) -> list:
    """Earliest start (``np.minimum``) or latest end (``np.maximum``) of each bin's windows and rejects.

    None for a bin without either.
    """
    out = []
    ends = []
    for values, counts in ((np.asarray(window_ns), window_counts), (np.asarray(reject_ns), reject_counts)):
        full = counts > 0
        starts = np.cumsum(counts) - counts
        extreme = np.zeros(len(counts), np.int64)
        if np.any(full):
            extreme[full] = ufunc.reduceat(values, starts[full])
        ends.append((full, extreme))
    (wf, we), (rf, re) = ends
    both = ufunc(we, re)
    for has_w, has_r, w, r, b in zip(wf.tolist(), rf.tolist(), we.tolist(), re.tolist(), both.tolist()):
        out.append(b if has_w and has_r else w if has_w else r if has_r else None)
    return out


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
