"""Evidence bins: sums that do not depend on how the windows and rejects were split into batches."""
import numpy as np

from monitor.detection.bins import BinAccumulator, BinBatch, segment_sums, sequential_sums


def test_a_bin_of_rejects_alone_keeps_their_times_to_the_nanosecond():
    # 1709485239050000000 ns is not a float64 (its neighbours are 128 ns apart): the times of a
    # bin that so far holds only rejects must stay integers
    start, end = np.array([1709485239050000000]), np.array([1709485419050000000])
    acc = BinAccumulator(474857).added(BinBatch.empty().part(slice(0, 0), start, end))
    assert (acc.t_first, acc.t_last) == (1709485239050000000, 1709485419050000000)
    assert (acc.accepted, acc.rejected) == (0, 1)


def test_a_bin_split_into_parts_sums_as_one():
    rng = np.random.default_rng(1)
    n = 12
    cov = np.tile(np.diag([1e-6, 1e-6, 1e-4]), (n, 1, 1))
    batch = BinBatch(rng.normal(0, 1e-3, (n, 3)), cov, cov / 10, np.arange(n) * 10**9, np.arange(n) * 10**9 + 5 * 10**8,
                     np.r_[[True] * 10, [False] * 2], np.r_[[True] * 8, [False] * 4], rng.uniform(0, 1, n),
                     np.full(n, 0.6), np.r_[rng.normal(0, 0.1, 6), [np.nan] * 6], rng.uniform(0.8, 1.2, (n, 3)),
                     np.full((n, 3), 8.0), np.full(n, 0.9), np.zeros(0, np.int64), np.zeros(0, np.int64))
    rejects = np.array([3 * 10**9]), np.array([4 * 10**9])
    whole = BinAccumulator(0).added(batch.part(slice(0, n), *rejects))
    none = np.zeros(0, np.int64)
    split = BinAccumulator(0).added(batch.part(slice(0, 5), *rejects)).added(batch.part(slice(5, n), none, none))
    assert (split.accepted, split.rejected, split.out_of_domain) == (whole.accepted, whole.rejected, whole.out_of_domain)
    assert (whole.accepted, whole.rejected, whole.out_of_domain, whole.noise_count) == (10, 3, 2, 6)
    assert split.ranges == whole.ranges and (split.t_first, split.t_last) == (whole.t_first, whole.t_last)
    np.testing.assert_allclose(split.deviations.pooled().residual, whole.deviations.pooled().residual, rtol=1e-12)
    np.testing.assert_allclose([split.isolation_sum, split.log_noise_sum, split.degumming_ratio_sum],
                               [whole.isolation_sum, whole.log_noise_sum, whole.degumming_ratio_sum], rtol=1e-12)


def _random_batch(rng, n):
    """A batch of ``n`` windows in time order, some invalid, some outside the domain, some NaN."""
    a = rng.normal(size=(n, 3, 3))
    cov = (a @ np.swapaxes(a, 1, 2) + 0.1 * np.eye(3)) * 1e-6
    t0 = np.sort(rng.integers(0, 40 * 10**9, n))
    log_noise = rng.normal(0, 0.1, n)
    log_noise[rng.uniform(size=n) < 0.2] = np.nan
    operating = rng.uniform(0.5, 2, (n, 3))
    operating[rng.uniform(size=n) < 0.1, 2] = np.nan
    return BinBatch(rng.normal(0, 1e-3, (n, 3)), cov, cov / 7, t0, t0 + rng.integers(1, 5 * 10**9, n),
                    rng.uniform(size=n) < 0.9, rng.uniform(size=n) < 0.8, rng.uniform(0, 1, n), rng.uniform(0.3, 0.7, n),
                    log_noise, operating, rng.normal(8, 1, (n, 3)), rng.uniform(0.7, 1.2, n), np.zeros(0, np.int64),
                    np.zeros(0, np.int64))


def test_all_bins_of_a_batch_at_once_sum_as_bin_by_bin_to_the_last_bit():
    rng = np.random.default_rng(7)
    n = 400
    batch = _random_batch(rng, n)
    bins = np.array([0, 1, 3, 4, 6, 9, 10, 11])
    # a bin of rejects alone, a single window, over 128, equal counts
    window_counts = np.array([0, 9, 1, 150, 150, 40, 9, 41])
    reject_start = np.sort(rng.integers(0, 40 * 10**9, 5))
    reject_counts = np.array([2, 0, 0, 1, 0, 2, 0, 0])
    reject_end = reject_start + 10**9
    fast = batch.accumulators(bins, window_counts, reject_start, reject_end, reject_counts)
    w_hi, r_hi = np.cumsum(window_counts), np.cumsum(reject_counts)
    for acc, b, w_lo, w_end, r_lo, r_end in zip(fast, bins, w_hi - window_counts, w_hi, r_hi - reject_counts, r_hi):
        part = batch.part(slice(w_lo, w_end), reject_start[r_lo:r_end], reject_end[r_lo:r_end])
        assert acc == BinAccumulator(int(b)).added(part)  # dataclass equality: every sum exactly equal
    assert fast[0].deviations.n_windows == 0 and fast[0].rejected == 2 and fast[0].accepted == 0


def test_segment_sums_are_those_of_np_sum_to_the_last_bit():
    rng = np.random.default_rng(3)
    counts = np.array([0, 1, 5, 7, 8, 9, 15, 16, 17, 64, 127, 128, 129, 300])
    values = rng.normal(size=counts.sum()) * 10.0 ** rng.integers(-8, 8, counts.sum())
    sums = segment_sums(values, counts)
    ends = np.cumsum(counts)
    expected = [np.sum(values[e - c:e]) for c, e in zip(counts, ends)]
    assert sums.tolist() == expected
    # the order matters: a plain left-to-right sum differs in the last bits somewhere
    assert any(sum(values[e - c:e].tolist(), 0.0) != x for c, e, x in zip(counts, ends, expected))


def test_sequential_sums_are_those_of_a_sum_over_the_first_axis():
    rng = np.random.default_rng(4)
    counts = np.array([3, 0, 20, 1])
    values = rng.normal(size=(counts.sum(), 3, 3)) * 10.0 ** rng.integers(-8, 8, (counts.sum(), 1, 1))
    sums = sequential_sums(values, counts)
    ends = np.cumsum(counts)
    for s, c, e in zip(sums, counts, ends):
        assert np.array_equal(s, values[e - c:e].sum(axis=0))
    assert not sums[1].any()
