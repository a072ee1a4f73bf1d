"""A belt without a baseline of its own, judged against its own first days.

The paper's laws describe the paper's specimen, not the belt on the conveyor: a real belt
differs from it by more than the early stage of degumming changes it (docs/physics.md §7), so
against them no damage can be stated. When a replay is given no baseline,
:class:`SelfCommissioningStage` holds each belt's windows of its first ``days`` (from its first
accepted window), learns a baseline from them (:func:`monitor.detection.commissioning.fit_baseline`,
marked ``origin="self-commissioning"``) when they hold at least ``min_bins`` bins with accepted
windows, and runs detection over every window against it - the first days included, which read
as the belt's normal by construction. Damage already present in those days is part of that
normal and cannot be seen; the verdict says so.

When the first days do not suffice (the recording is shorter, too few bins hold data, or the fit
refuses them), the belt keeps the paper's laws, with its alerts capped
(:attr:`monitor.detection.detector.DetectionParameters.fallback_max_level`). Each belt's outcome
is a :class:`SelfCommissioningOutcome`.

The stage is a :class:`monitor.identification.stream.WindowStage` around a
:class:`~monitor.detection.detector.Detector`; memory grows with the windows of ``days`` of a
belt (a few MB per day of a continuous 20 Hz recording), not with the recording.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from monitor.detection.columns import detected_windows_schema
from monitor.detection.commissioning import fit_baseline
from monitor.detection.detector import DetectionResult, Detector
from monitor.errors import InputDataError
from monitor.identification.frames import as_table, column, concat_tables, empty_table, rejects_schema, to_pandas
from monitor.physics.description import BeltDescription
from monitor.times import iso_utc

__all__ = ["SelfCommissioning", "SelfCommissioningOutcome", "SelfCommissioningStage"]

_DAY_NS = 86_400 * 1_000_000_000


@dataclass(frozen=True)
class SelfCommissioning:
    """How a belt's first days become its baseline.

    Parameters
    ----------
    days : float
        Length of the commissioning period from the belt's first accepted window. Three days
        cover three daily temperature cycles and, on a logger that records every hour, 72
        operating periods; a degumming that starts later is judged against them.
    min_bins : int
        Detection bins (an hour by default) holding accepted windows that the period must
        have: twelve is the fewest on which commissioning fits its lowest law, linear in
        (M, f, T), under five-fold cross-validation with three bins per term
        (:func:`monitor.detection.commissioning.fit_baseline`).
    """

    days: float = 3.0
    min_bins: int = 12

    def __post_init__(self) -> None:
        if not self.days > 0:
            raise ValueError(f"days must be positive, got {self.days}")
        if self.min_bins < 1:
            raise ValueError(f"min_bins must be at least 1, got {self.min_bins}")


@dataclass(frozen=True)
class SelfCommissioningOutcome:
    """What became of one belt's first days.

    Attributes
    ----------
    belt_id : str
    commissioned : bool
        True when a baseline was learned from them.
    t_first, t_last : str or None
        ISO-8601 UTC span of the windows used (or held) for commissioning.
    n_windows, n_bins : int
        Accepted windows, and bins holding them, in that span.
    reason : str
        Why the belt was not commissioned (empty when it was).
    """

    belt_id: str
    commissioned: bool
    t_first: str | None
    t_last: str | None
    n_windows: int
    n_bins: int
    reason: str = ""

    def note(self, days: float) -> str:
        """The caution a report and the terminal show for this belt."""
        if self.commissioned:
            return (f"belt {self.belt_id}: no baseline was given, so it is judged against its own first {days:g} days "
                    f"({_minutes(self.t_first)} to {_minutes(self.t_last)} UTC, {self.n_windows} windows in "
                    f"{self.n_bins} bins); damage already present then is part of that normal and cannot be seen.")
        return (f"belt {self.belt_id}: not commissioned on its own first days ({self.reason}), so it is judged "
                "against the paper's specimen, whose laws differ from any real belt by more than early degumming "
                "changes it: its alerts go no higher than watch. Commission it (belt-monitor baseline fit) to "
                "monitor it.")


class SelfCommissioningStage:
    """Detection of belts without a baseline against their own first days (module docstring).

    Parameters
    ----------
    detector : Detector
        Belts with a baseline in ``detector.baselines`` before their first window keep it.
    policy : SelfCommissioning, optional

    Attributes
    ----------
    outcomes : dict
        ``{belt_id: SelfCommissioningOutcome}`` of the belts decided so far.
    """

    def __init__(self, detector: Detector, policy: SelfCommissioning | None = None):
        self.detector = detector
        self.policy = policy or SelfCommissioning()
        self.outcomes: dict[str, SelfCommissioningOutcome] = {}
        self._own = {belt_id for belt_id, b in detector.baselines.items() if not b.is_fallback}
        self._descriptions: dict[str, BeltDescription] = {}
        self._held: dict[str, tuple[list, list]] = {}

    @property
    def baselines(self) -> dict:
        """The baselines learned from first days, ``{belt_id: LearnedBaseline}``."""
        return {b: self.detector.baselines[b] for b, o in sorted(self.outcomes.items()) if o.commissioned}

    def baseline_for(self, belt_id: str):
        """The baseline a belt is judged against (as :meth:`Detector.baseline_for`)."""
        return self.detector.baseline_for(belt_id)

    # -- WindowStage ---------------------------------------------------------------------------
    def describe(self, belt_id: str, description: BeltDescription) -> None:
        self._descriptions[belt_id] = description
        self.detector.describe(belt_id, description)

    def update(self, windows: pa.Table, rejects: pa.Table | None = None) -> pa.Table:
        """Detection of the windows of decided belts; the first days of the others are held until decided."""
        windows = as_table(windows) if windows is not None else None
        rejects = as_table(rejects, rejects_schema()) if rejects is not None else None
        out = []
        for belt_id in _belts(windows, rejects):
            w, r = _of_belt(windows, belt_id), _of_belt(rejects, belt_id)
            if belt_id in self._own or belt_id in self.outcomes:
                out.append(self.detector.update(w, r))
                continue
            held_w, held_r = self._held.setdefault(belt_id, ([], []))
            if w is not None:
                held_w.append(w)
            if r is not None:
                held_r.append(r)
            if held_w and self._period_over(held_w):
                out.append(self._decide(belt_id))
        return _joined(out)

    def take_rejects(self):
        return self.detector.take_rejects()

    def flush(self):
        """Decide the belts still held (the input has ended), then the detector's held windows."""
        decided = [self._decide(belt_id) for belt_id in sorted(self._held)]
        rest = self.detector.flush()
        return _joined([*decided, rest])

    def finish(self) -> DetectionResult:
        result = self.detector.finish()
        decided = tuple(f"belt {b}: " for b in self.outcomes)
        kept = tuple(n for n in result.notes if not n.startswith(decided))  # the outcome's note replaces the paper's
        notes = tuple(o.note(self.policy.days) for _, o in sorted(self.outcomes.items()))
        return replace(result, notes=kept + notes)

    # -- the decision --------------------------------------------------------------------------
    def _period_over(self, held: list) -> bool:
        """Whether the held windows reach past the end of the commissioning period."""
        first = int(column(held[0], "t_start")[0])
        return int(column(held[-1], "t_start")[-1]) >= first + self.policy.days * _DAY_NS

    def _decide(self, belt_id: str) -> pa.Table:
        """Commission the belt on its first days if they suffice; run detection over what was held."""
        held_w, held_r = self._held.pop(belt_id)
        windows = pa.concat_tables(held_w) if held_w else None
        rejects = concat_tables(held_r, rejects_schema()) if held_r else None
        self.outcomes[belt_id] = outcome = self._commission(belt_id, windows, rejects)
        if outcome.commissioned:
            self._own.add(belt_id)
        return self.detector.update(windows, rejects)

    def _commission(self, belt_id: str, windows: pa.Table | None, rejects: pa.Table | None) -> SelfCommissioningOutcome:
        """The belt's baseline from the held windows of its first days, or why there is none."""
        if windows is None or windows.num_rows == 0:
            return SelfCommissioningOutcome(belt_id, False, None, None, 0, 0, "no accepted window")
        days = self.policy.days
        t_start = column(windows, "t_start")
        end = int(t_start[0]) + days * _DAY_NS
        inside = t_start < end
        period = windows.filter(pa.array(inside))
        bin_ns = self.detector.parameters.drift.bin_s * 1e9
        n_bins = int(np.unique(np.floor(column(period, "t_start") / bin_ns)).size)
        known = (iso_utc(int(t_start[0])), iso_utc(int(column(period, "t_end")[-1])), period.num_rows, n_bins)
        if inside.all():  # the input ended within the period
            held_days = (int(column(windows, "t_end")[-1]) - int(t_start[0])) / _DAY_NS
            held = f"{held_days:.1f} days" if held_days >= 1 else f"{held_days * 24:.1f} hours"
            return SelfCommissioningOutcome(belt_id, False, *known, f"the recording holds {held} of it, "
                                                                    f"fewer than the {days:g} days of a commissioning")
        if n_bins < self.policy.min_bins:
            return SelfCommissioningOutcome(belt_id, False, *known,
                                            f"its first {days:g} days hold accepted windows in {n_bins} bins, fewer "
                                            f"than the {self.policy.min_bins} a commissioning needs")
        period_rejects = None
        if rejects is not None and rejects.num_rows:
            period_rejects = to_pandas(rejects.filter(pa.array(column(rejects, "t_start") < end)))
        description = self._descriptions.get(belt_id) or BeltDescription(belt_id=belt_id)
        try:
            baseline = fit_baseline(to_pandas(period), description, period_rejects,
                                    bin_s=self.detector.parameters.drift.bin_s, created_utc=known[1])
        except InputDataError as exc:
            return SelfCommissioningOutcome(belt_id, False, *known, f"its first days cannot be fitted: {exc}")
        self.detector.baselines[belt_id] = replace(baseline, origin="self-commissioning")
        return SelfCommissioningOutcome(belt_id, True, *known)


def _minutes(iso: str | None) -> str:
    return "?" if not iso else iso[:16].replace("T", " ")


def _belts(windows: pa.Table | None, rejects: pa.Table | None) -> list[str]:
    ids = set()
    for table in (windows, rejects):
        if table is not None and table.num_rows:
            ids.update(map(str, pc.unique(table.column("belt_id")).to_pylist()))
    return sorted(ids)


def _of_belt(table: pa.Table | None, belt_id: str) -> pa.Table | None:
    if table is None or table.num_rows == 0:
        return None
    rows = table.filter(pc.equal(pc.cast(table.column("belt_id"), pa.large_string()), belt_id))
    return rows if rows.num_rows else None


def _joined(tables: list) -> pa.Table:
    """The non-empty tables, one after the other (an empty detected-windows table when none)."""
    tables = [t for t in tables if t is not None and t.num_rows]
    if not tables:
        return empty_table(detected_windows_schema())
    return pa.concat_tables(tables) if len(tables) > 1 else tables[0]
