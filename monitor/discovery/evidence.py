"""How big the disagreement is on held-out data, and whether an extension reduces it.

Time domain (recordings)
    The gap is the **systematic held-out force residual**, in N: each held-out run's residual
    is split by an orthonormal discrete cosine transform into the band up to ``f_c`` (ten times
    the run's load frequency, at least 0.5 Hz, at most a quarter of the sample rate; the load
    cycle and its harmonics lie there) and the band above (noise only). The noise power per
    coefficient is estimated from the high bands of all runs by a trimmed mean, the largest
    2 % of the squared coefficients left out (robust to the few lines a step-like residual puts
    there; for white noise the rest average ``0.8735 s^2``, :data:`_TRIMMED_MEAN`), and
    subtracted from the low band:

        gap^2 = (sum_runs [sum_low c^2 - n_low s^2]) / n_samples.

    It is the RMS of what the model gets wrong, with the measurement noise removed, and tends
    to zero when the model is right, whatever the noise level.

Frequency domain (sweeps)
    The gap is the RMS relative error of storage and loss modulus on held-out points,
    ``sqrt(mean((E'_p/E'_m - 1)^2 and (E''_p/E''_m - 1)^2))``, as a fraction (noise included).
    The noise of the test below is taken, as in an F test, from the extended model's own
    residual on the data it was fitted to, ``s^2 = RSS / (2 n - p)`` (``p`` its free
    parameters): unbiased when the current model is right, larger (so the test is
    conservative) when the extension is not enough. Too few frequencies per curve (often 10)
    leave no model-free estimate: a smooth curve through them absorbs or inflates the noise.

Significance of an extension (both domains)
    An extension is added only when **all three** hold:

    1. a test that its held-out improvement is not chance: with held-out residuals ``r0``
       (current model) and ``r1`` (extended) and ``e = r0 - r1``,
       ``z = (|r0|^2 - |r1|^2) / (2 s |e|)`` (each held-out group weighted by its noise ``s``).
       If the current model is right, ``r0`` is white noise independent of ``e`` (fitted on
       other groups), so ``z`` has mean ``-|e|/(2s)`` and unit variance: at most standard
       normal. The evidence must not rest on one held-out group (a run where an extension
       extrapolates badly, say): the statistic used is the smallest ``z`` with any one group
       left out, and it must exceed :data:`Z_CRITICAL`;
    2. a material reduction: the held-out gap (its square) falls by at least
       :data:`MIN_RELATIVE_REDUCTION` of its value before, so that a candidate is never named
       for a sliver of misfit a better extension would explain;
    3. a reduction that matters against the noise: the systematic RMS it removes,
       ``sqrt(gap_before^2 - gap_after^2)``, is at least :data:`MIN_EXPLAINED_TO_NOISE` of the
       noise RMS (a smaller effect changes the prediction error by less than 1 % of the noise
       variance, and what an extension explains at that level is more likely the misfit of
       another extension than an effect of its own).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np
from scipy import stats
from scipy.fft import dct

__all__ = [
    "Z_CRITICAL",
    "MIN_RELATIVE_REDUCTION",
    "MIN_EXPLAINED_TO_NOISE",
    "GapEstimate",
    "Comparison",
    "band_limit_Hz",
    "noise_level",
    "time_gap",
    "compare",
    "gap_difference",
    "sweep_gap",
    "time_gap_metric",
    "sweep_gap_metric",
    "skew_phase_evidence",
]

#: One-sided threshold of the held-out z statistic (p about 3e-5 under the current model).
Z_CRITICAL = 4.0
#: Smallest fraction of the squared held-out gap an extension must remove.
MIN_RELATIVE_REDUCTION = 0.2
#: Smallest systematic RMS an extension must remove, relative to the noise RMS.
MIN_EXPLAINED_TO_NOISE = 0.1
#: Fraction of the largest high-band coefficients left out of the noise estimate ...
_TRIM = 0.02
#: ... and the mean of the others for unit white noise: E[X | X < q] = F_3(q) / F_1(q).
_TRIMMED_MEAN = float(stats.chi2.cdf(stats.chi2.ppf(1 - _TRIM, 1), 3) / (1 - _TRIM))


def time_gap_metric(held_out: str) -> dict:
    """Name, unit and definition of the gap of a recording whose ``held_out`` groups are named
    (``"runs (leave one run out)"``)."""
    return {
        "name": "systematic held-out force residual",
        "unit": "N",
        "definition": (
            f"RMS over held-out {held_out} of measured minus predicted force, restricted by a discrete cosine "
            "transform to frequencies up to ten times the load frequency (at least 0.5 Hz), with the noise power "
            "estimated from the higher frequencies subtracted"
        ),
    }


def sweep_gap_metric(held_out: str, rule: str) -> dict:
    """Name, unit and definition of the gap of a sweep held out by ``held_out`` groups
    (``"temperatures"``) chosen by ``rule`` (``"leave one temperature level out"``)."""
    return {
        "name": f"RMS relative modulus error on held-out {held_out}",
        "unit": "fraction",
        "definition": (
            f"square root of the mean over held-out points ({rule}) of (E'_pred/E'_meas - 1)^2 "
            "and (E''_pred/E''_meas - 1)^2"
        ),
    }


def band_limit_Hz(frequency_Hz: float, sample_rate_Hz: float) -> float:
    """``f_c``: ten load harmonics, at least 0.5 Hz, at most a quarter of the sample rate."""
    return float(min(max(0.5, 10.0 * frequency_Hz), 0.25 * sample_rate_Hz))


def _split(residual: np.ndarray, frequency_Hz: float, sample_rate_Hz: float):
    c = dct(residual, norm="ortho")
    n = residual.size
    k_limit = int(np.floor(2 * n * band_limit_Hz(frequency_Hz, sample_rate_Hz) / sample_rate_Hz)) + 1
    return c[:k_limit], c[k_limit:]


def noise_level(residuals, frequencies_Hz, sample_rates_Hz) -> float:
    """Standard deviation of white noise in residuals of one channel, from their high bands.

    The high-band coefficients of all the residuals are pooled (one sensor, one noise level)
    and their trimmed mean used (module notes). Its relative standard error is close to that
    of the plain mean, ``1/sqrt(2 m)`` for ``m`` coefficients (1 % for 5000).

    Parameters
    ----------
    residuals : sequence of ndarray
    frequencies_Hz, sample_rates_Hz : sequences of float
        Load frequency and sample rate of each residual.
    """
    high = np.concatenate([_split(np.asarray(r, dtype=float), f, fs)[1]
                           for r, f, fs in zip(residuals, frequencies_Hz, sample_rates_Hz)])
    if high.size < 50:
        raise ValueError("too few samples above the load band to estimate the noise")
    power = np.sort(high**2)
    kept = power[: int(np.ceil((1 - _TRIM) * power.size))]
    return float(np.sqrt(np.mean(kept) / _TRIMMED_MEAN))


@dataclass(frozen=True)
class GapEstimate:
    """Held-out disagreement of one model.

    Attributes
    ----------
    gap : float
        The metric (N for recordings, a fraction for sweeps).
    mean_square : float
        ``gap^2`` before clipping at zero (may be slightly negative when the model is right).
    """

    gap: float
    mean_square: float


def time_gap(residuals: Mapping[int, np.ndarray], frequency_Hz: Mapping[int, float], sample_rate_Hz: Mapping[int, float],
             noise_N: Mapping[int, float]) -> GapEstimate:
    """Systematic held-out force residual of a set of runs (see the module notes)."""
    total, n_total = 0.0, 0
    for i, r in residuals.items():
        low, _ = _split(r, frequency_Hz[i], sample_rate_Hz[i])
        total += float(low @ low) - low.size * noise_N[i] ** 2
        n_total += r.size
    ms = total / n_total
    return GapEstimate(float(np.sqrt(max(ms, 0.0))), float(ms))


@dataclass(frozen=True)
class Comparison:
    """Held-out evidence that an extended model beats the current one.

    Attributes
    ----------
    statistic : float
        The held-out ``z``, the smallest with any one held-out group left out.
    p_value : float
        One-sided, of that ``z`` under the hypothesis that the extension adds nothing.
    relative_reduction : float
        ``1 - gap_after^2 / gap_before^2`` (of the mean squares; ``-inf`` when nothing is left).
    explained_to_noise : float
        ``sqrt(gap_before^2 - gap_after^2) / noise`` (gaps clipped at zero).
    significant : bool
        The three criteria of the module notes hold.
    test : str
    """

    statistic: float
    p_value: float
    relative_reduction: float
    explained_to_noise: float
    significant: bool
    test: str

    def as_dict(self) -> dict:
        return {
            "test": self.test,
            "statistic": _finite(self.statistic),
            "p_value": _finite(self.p_value),
            "relative_reduction": _finite(self.relative_reduction),
            "explained_to_noise": _finite(self.explained_to_noise),
            "significant": bool(self.significant),
        }


def _finite(value: float):
    return float(value) if np.isfinite(value) else None


def _relative_reduction(before: GapEstimate, after: GapEstimate) -> float:
    if before.mean_square <= 0:
        return float("-inf")
    return float(1.0 - after.mean_square / before.mean_square)


def compare(
    before: Mapping[int, np.ndarray], after: Mapping[int, np.ndarray], noise: Mapping[int, float],
    gap_before: GapEstimate, gap_after: GapEstimate,
) -> Comparison:
    """Held-out z test of an extension, with the material-reduction criterion (module notes)."""
    gain, spread, size, power = {}, {}, {}, {}
    for i, r0 in before.items():
        r1 = after[i]
        s2 = noise[i] ** 2
        e = r0 - r1
        gain[i] = (float(r0 @ r0) - float(r1 @ r1)) / s2
        spread[i] = float(e @ e) / s2
        size[i] = r0.size
        power[i] = r0.size * s2

    def z_of(groups):
        g, v = sum(gain[i] for i in groups), sum(spread[i] for i in groups)
        return g / (2.0 * np.sqrt(v)) if v > 0 else 0.0

    groups = list(before)
    z = z_of(groups)
    if len(groups) > 2:
        z = min(z_of([j for j in groups if j != i]) for i in groups)
    n, noise_power = sum(size.values()), sum(power.values())
    p = float(stats.norm.sf(z))
    reduction = _relative_reduction(gap_before, gap_after)
    explained = np.sqrt(max(max(gap_before.mean_square, 0.0) - max(gap_after.mean_square, 0.0), 0.0) / (noise_power / n))
    significant = z > Z_CRITICAL and reduction >= MIN_RELATIVE_REDUCTION and explained >= MIN_EXPLAINED_TO_NOISE
    return Comparison(float(z), p, reduction, float(explained), bool(significant), "held-out z, leave-one-group-out minimum")


def gap_difference(rival: Mapping[int, np.ndarray], effect: Mapping[int, np.ndarray], noise: Mapping[int, float],
                   gap_rival: GapEstimate, gap_effect: GapEstimate) -> dict:
    """How much better an effect does than its rival fitted in its place, on the same held-out data.

    ``difference`` is ``gap_rival^2 - gap_effect^2`` (the mean squares); its standard error is
    that of the held-out sum of squares' difference when the two fit alike, ``2 sqrt(sum s^2
    |r_rival - r_effect|^2) / n`` (the variance of the z test of the module notes), and ``z``
    their ratio. Positive: the effect explains more than its rival.
    """
    spread = sum(noise[i] ** 2 * float((rival[i] - effect[i]) @ (rival[i] - effect[i])) for i in effect)
    n = sum(r.size for r in effect.values())
    difference = gap_rival.mean_square - gap_effect.mean_square
    se = 2.0 * np.sqrt(spread) / n
    return {"gap_effect": float(gap_effect.gap), "gap_rival": float(gap_rival.gap), "difference": float(difference),
            "standard_error": float(se), "z": _finite(difference / se) if se > 0 else None}


def sweep_gap(relative_residuals: Mapping[int, np.ndarray]) -> GapEstimate:
    """RMS relative modulus error of held-out groups (``{group: residuals}``, storage and loss)."""
    all_r = np.concatenate(list(relative_residuals.values()))
    ms = float(np.mean(all_r**2))
    return GapEstimate(float(np.sqrt(ms)), ms)


def skew_phase_evidence(domain, before: dict, after: dict, rival: dict, skew_s: float) -> dict:
    """A channel skew against its rival in the residual's phase: per frequency, the phase error
    before the skew is added, the phase the fitted skew gives (``2 pi f tau``, in the domain's
    sign), and the phase error left with the skew and with the rival in its place; the delay of
    the line through the phase before. The other parameters of a model without the skew take up
    part of its phase (a dashpot's is linear in f too), so the phase before is less than the
    skew's own."""
    def by_frequency(residuals) -> dict[float, float]:
        groups: dict[float, list[float]] = {}
        for f, phase in domain.phase_rows(domain.diagnostics(residuals)):
            groups.setdefault(float(f"{f:.3g}"), []).append(phase)  # runs' estimated frequencies differ slightly
        return {f: float(np.mean(v)) for f, v in sorted(groups.items())}

    was, kept, left = by_frequency(before), by_frequency(after), by_frequency(rival)
    f = np.array(list(was))
    phase = np.array([was[k] for k in f])
    unit = domain.skew_phase_sign * 2 * np.pi * f  # phase per second of delay
    from_phase = float(phase @ unit / (unit @ unit))
    after_phase = np.array([kept.get(k, np.nan) for k in f])
    rival_phase = np.array([left.get(k, np.nan) for k in f])

    def rms(values) -> float:
        return float(np.sqrt(np.nanmean(np.asarray(values) ** 2)))

    return {
        "frequency_Hz": f.tolist(), "before_rad": phase.tolist(), "skew_rad": (unit * skew_s).tolist(),
        "after_rad": after_phase.tolist(), "rival_rad": rival_phase.tolist(), "skew_s": float(skew_s),
        "skew_from_phase_s": from_phase, "rms_before_rad": rms(phase),
        "rms_before_about_line_rad": rms(phase - unit * from_phase), "rms_after_rad": rms(after_phase),
        "rms_rival_rad": rms(rival_phase),
    }
