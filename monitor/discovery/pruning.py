"""Candidates that cannot win: bounds on the held-out gap an extension can reach.

A candidate costs a fit to all data and a refit in every held-out fold, and the folds are most
of the work of a discovery. The significance test (:mod:`monitor.discovery.evidence`) asks of
an extension a material reduction of the squared held-out gap (at least
:data:`~monitor.discovery.evidence.MIN_RELATIVE_REDUCTION`) and a removed systematic RMS
``sqrt(gap_before^2 - gap_after^2)`` of at least
:data:`~monitor.discovery.evidence.MIN_EXPLAINED_TO_NOISE` of the noise. Two bounds on the
gap an extension can reach tell, before its folds are refitted, that it cannot pass:

1. **The gap is at least zero** (exact, before any fit). The removed RMS is at most the current
   gap; when the current gap is below the noise criterion, or its square is not positive, no
   extension can be significant, and no candidate is fitted.

2. **The held-out gap is at least the in-sample gap** (after the candidate's fit to all data).
   For least squares, the residual of a group predicted from the others is the group's
   residual of the fit to all data amplified, ``(I - H_gg)^-1 r_g`` with the group's block of
   the hat matrix, ``0 <= H_gg < I``: never smaller, group by group. It holds for the band
   the gap is measured in when the model's columns lie in it (the load cycle and its
   harmonics), and to first order in the nonlinear parameters (the held-out refits move them a
   little from the fit to all data, along a path on which the group's residual grows). So the
   candidate's squared held-out gap is at least its squared in-sample gap, computed with the
   same formula on the residuals of its fit to all data. With a safety margin of
   :data:`MARGIN` (the bound is first order), a candidate cannot win when its in-sample gap

   * leaves less than the material reduction, or removes less than the noise criterion; or
   * is above the held-out gap of a significant candidate already held out that has no more
     parameters (it cannot be the best, and not the simpler one of a near tie either); or
   * is above the held-out gap of a significant candidate with more parameters, which also
     beats it beyond a tie: the parsimony test's ``z = (|r_c|^2 - |r_b|^2) / (2 |r_c - r_b|)``
     (whitened held-out residuals of the candidate and of the better one) is at least
     ``(|r_c| - |r_b|) / 2`` (triangle inequality), so at least ``(|r_c,in| - |r_b|) / 2`` with
     the candidate's in-sample residual; when that exceeds :data:`TIE_FACTOR` times the tie
     threshold with any one group left out, the candidate cannot be preferred for its simplicity.

Candidates set aside carry the reason (:attr:`~monitor.discovery.workflow.CandidateScore.note`).
"""
from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from monitor.discovery.evidence import MIN_EXPLAINED_TO_NOISE, MIN_RELATIVE_REDUCTION, GapEstimate

__all__ = ["MARGIN", "TIE_FACTOR", "nothing_to_explain", "cannot_win"]

#: Safety margin of the in-sample bound, as a fraction of the squared gap at stake.
MARGIN = 0.05
#: A simpler candidate is set aside only when a better one beats it by this many times the tie threshold.
TIE_FACTOR = 2.0


def nothing_to_explain(gap: GapEstimate, noise_rms: float | None) -> str | None:
    """Why no extension of a model with held-out ``gap`` can be significant, or ``None`` (bound 1)."""
    if noise_rms is None:
        return None
    if gap.mean_square <= 0:
        return "the held-out gap is zero: nothing is left to explain"
    if np.sqrt(gap.mean_square) < MIN_EXPLAINED_TO_NOISE * noise_rms:
        return (f"the held-out gap ({np.sqrt(gap.mean_square):.3g}) is under {MIN_EXPLAINED_TO_NOISE:g} of the noise "
                f"({noise_rms:.3g}): no extension can remove that much")
    return None


def _tie_bound(power: Mapping, other: Mapping) -> float:
    """Smallest ``(sqrt(sum power) - sqrt(sum other)) / 2`` with any one group left out (all groups
    when there are two or fewer): a lower bound of the parsimony test's z."""
    groups = list(power)
    subsets = [groups] if len(groups) <= 2 else [[g for g in groups if g != left] for left in groups]
    return min((np.sqrt(sum(power[g] for g in sub)) - np.sqrt(sum(other[g] for g in sub))) / 2.0 for sub in subsets)


def cannot_win(in_sample: GapEstimate, gap: GapEstimate, noise_rms: float, size: int,
               held_out: Sequence[tuple[float, int, Mapping]], power: Mapping, tie_z: float) -> str | None:
    """Why a candidate whose fit to all data leaves ``in_sample`` cannot be added (bound 2), or ``None``.

    Parameters
    ----------
    in_sample : GapEstimate
        The candidate's gap on the residuals of its fit to all data.
    gap : GapEstimate
        The current model's held-out gap.
    noise_rms : float
    size : int
        The candidate's number of fitted parameters.
    held_out : sequence of (float, int, mapping)
        ``(squared held-out gap, size, {group: whitened held-out power})`` of the significant
        candidates already held out.
    power : mapping
        ``{group: |r|^2 / s^2}`` of the candidate's in-sample residuals.
    tie_z : float
        The parsimony test's threshold (:data:`monitor.discovery.workflow.Z_TIE`).
    """
    current, bound = gap.mean_square, in_sample.mean_square
    if bound > (1.0 - MIN_RELATIVE_REDUCTION + MARGIN) * current:
        return (f"its gap on the data it was fitted to leaves {100 * bound / current:.0f} % of the squared gap: "
                f"a held-out gap is no smaller, and {100 * MIN_RELATIVE_REDUCTION:.0f} % must go")
    removable = np.sqrt(max(current - max(bound, 0.0), 0.0))
    if removable < (1.0 - MARGIN) * MIN_EXPLAINED_TO_NOISE * noise_rms:
        return (f"it removes at most {removable:.3g} of systematic RMS on the data it was fitted to, under "
                f"{MIN_EXPLAINED_TO_NOISE:g} of the noise ({noise_rms:.3g})")
    for mean_square, other_size, other_power in held_out:
        if bound <= mean_square + MARGIN * (current - mean_square):
            continue
        if other_size <= size:
            return ("its gap on the data it was fitted to is above the held-out gap of a significant candidate "
                    "with no more parameters")
        z = _tie_bound(power, other_power)
        if z > TIE_FACTOR * tie_z:
            return (f"its gap on the data it was fitted to is above the held-out gap of a significant candidate, "
                    f"which beats it by a held-out z of at least {z:.3g}")
    return None
