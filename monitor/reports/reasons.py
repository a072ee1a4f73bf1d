"""Why windows are rejected, in plain words: every reason the pipeline can write, and what it means for the belt.

A replay writes a row of ``rejects.parquet`` for every window it could not use, with one of the
reasons of segmentation (:data:`monitor.identification.windower.SEGMENT_REASONS`), the quality
gates (:data:`monitor.identification.gates.GATE_REASONS`), the inversion
(:data:`monitor.physics.inversion.REASONS`) or detection (``non_positive_stiffness``). Those
dictionaries say what was tested; :data:`REJECT_REASONS` says it for a maintenance planner,
with what the reason says about the belt: ``expected`` (normal operation or physics, not a
fault), ``sensor`` (the instrumentation or logger needs a look when the reason is frequent) or
``data`` (the recording itself). :func:`reason_rows` gives the table of a report.
"""
from __future__ import annotations

from dataclasses import dataclass

from monitor.detection.verdict import REJECT_MEANINGS

__all__ = ["RejectReason", "REJECT_REASONS", "PIPELINE_REASONS", "explain", "reason_rows"]

#: Every reason the pipeline can write, with the stage's own wording of the test.
PIPELINE_REASONS: dict[str, str] = REJECT_MEANINGS


@dataclass(frozen=True)
class RejectReason:
    """A reject reason for people: the stage, what happened, what it means for the belt, and its kind."""

    stage: str
    meaning: str
    for_the_belt: str
    kind: str  # "expected", "sensor" or "data"


_S, _G, _I, _D = "segmentation", "quality gate", "inversion", "detection"
_INSTRUMENT = "Not a sign of damage; if it is frequent, have the sensors and the logger checked."

#: Plain-word catalogue of every reason in :data:`PIPELINE_REASONS`.
REJECT_REASONS: dict[str, RejectReason] = {
    "segment_too_short": RejectReason(
        _S, "The stretch of continuous loading was shorter than one analysis window once the start-up was skipped.",
        "Expected with short bursts of logging or frequent stops; not a fault.", "expected"),
    "frequency_not_found": RejectReason(
        _S, "The displacement showed no steady oscillation to measure a loading frequency from.",
        "Expected while the belt is stopped or loaded irregularly; if the belt was running, check the displacement "
        "sensor.", "expected"),
    "undersampled": RejectReason(
        _S, "Too few samples per loading cycle to fit it.",
        "A logger setting (sampling rate too low for the loading frequency); not about the belt.", "sensor"),
    "frequency_change": RejectReason(
        _S, "The window would have straddled a change of loading frequency; the stretch was split there.",
        "Expected when the operating speed changes; not a fault.", "expected"),
    "non_finite_samples": RejectReason(
        _G, "A tension or displacement sample was missing (NaN) or infinite.",
        "Dropouts of the sensor or the logger. " + _INSTRUMENT, "sensor"),
    "flat_line": RejectReason(
        _G, "A channel repeated one value for a long run: the sensor looked stuck.",
        "A stuck or disconnected sensor. " + _INSTRUMENT, "sensor"),
    "clipping": RejectReason(
        _G, "A channel sat at its extreme value for several samples: the sensor or its amplifier saturated.",
        "The measuring range is too small for the load. " + _INSTRUMENT, "sensor"),
    "spike": RejectReason(
        _G, "An isolated sample far from its neighbours (electrical interference or a transmission error).",
        "Noise on the measurement chain. " + _INSTRUMENT, "sensor"),
    "timing_jitter": RejectReason(
        _G, "Sample times strayed from the regular sampling grid.",
        "A logger or clock problem, not the belt. " + _INSTRUMENT, "sensor"),
    "operating_point_change": RejectReason(
        _G, "Load amplitude, offset or phase changed between the cycles of the window.",
        "Expected while the operation changes (loading, speed); not a fault.", "expected"),
    "harmonic_distortion": RejectReason(
        _G, "The signal was not close enough to a sine wave (strong 2nd or 3rd harmonic).",
        "Irregular loading, or a sensor out of its linear range. Frequent distortion with steady operation may "
        "deserve a look at the sensors.", "sensor"),
    "low_r2": RejectReason(
        _G, "A sine fit explained too little of a channel's signal: too much noise or irregular motion.",
        "Noisy measurement or irregular loading. " + _INSTRUMENT, "sensor"),
    "low_snr": RejectReason(
        _G, "The loading signal was too weak against the noise to measure.",
        "Very small loads, or a noisy sensor. " + _INSTRUMENT, "sensor"),
    "non_finite": RejectReason(
        _I, "The fit produced a number that is not finite, so no parameters could be computed.",
        "Usually a degenerate recording (e.g. a constant channel); not about the belt.", "data"),
    "no_oscillation": RejectReason(
        _I, "The displacement amplitude was not clearly above zero: the belt was hardly being stretched.",
        "Expected while the belt is idle; not a fault.", "expected"),
    "offset_not_positive": RejectReason(
        _I, "The mean stretch of the belt was not clearly positive, so its relaxed (long-time) stiffness cannot be "
            "measured.",
        "Expected with little or no pre-tension; check the displacement zero if it is frequent.", "expected"),
    "loss_not_positive": RejectReason(
        _I, "The window showed no energy loss (loss modulus E'' not above zero), which no real rubber does.",
        "Usually noise or a time offset between the tension and displacement channels; have the channel timing "
        "checked if it is frequent. Not a sign of degumming.", "sensor"),
    "storage_not_above_relaxed": RejectReason(
        _I, "The storage modulus E' was not above the relaxed modulus q0, so no standard linear solid fits the window. "
            "At the lowest loading frequencies (ω·τ much below 1) the rubber has almost fully relaxed within each "
            "cycle and E' exceeds q0 by less than the measurement noise (at 0.02 Hz by about 0.2 MPa of some "
            "1600 MPa).",
        "Expected at low loading frequency on a healthy belt (docs/physics.md §5); not a fault. The whole-belt "
        "stiffnesses used for detection are still well determined.", "expected"),
    "non_positive_stiffness": RejectReason(
        _D, "A whole-belt stiffness or the damping came out zero or negative, so the window cannot be compared with "
            "the baseline.",
        "Almost always a measurement problem (sign or zero of a channel); check the sensors if it is frequent.",
        "sensor"),
}

_KIND_WORDS = {"expected": "expected, not a fault", "sensor": "points to the instrumentation",
               "data": "points to the recording"}


def explain(reason: str) -> str:
    """What a reject reason means and what it says about the belt, in one or two sentences."""
    entry = REJECT_REASONS.get(reason)
    if entry is None:
        return PIPELINE_REASONS.get(reason, "a reason this version of the report does not know")
    return f"{entry.meaning} {entry.for_the_belt}"


def reason_rows(counts: dict, total: int | None = None, meanings: dict | None = None) -> list[list[str]]:
    """Rows ``[reason, windows, share, kind, meaning]`` of the reasons that occurred, most frequent first.

    Parameters
    ----------
    counts : dict
        ``{reason: number of windows}``.
    total : int, optional
        Windows analysed (accepted + rejected); the share is of those. Default the rejects.
    meanings : dict, optional
        ``{reason: text}`` for reasons the catalogue does not know (its own wording is kept for
        the others: it is written for people).
    """
    total = total if total else sum(counts.values())
    rows = []
    for reason, n in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])):
        entry = REJECT_REASONS.get(reason)
        kind = _KIND_WORDS.get(entry.kind, "") if entry else ""
        text = explain(reason) if entry else (meanings or {}).get(reason) or explain(reason)
        rows.append([reason, f"{int(n)}", f"{100 * n / max(total, 1):.1f} %", kind, text])
    return rows
