"""Degumming detection: each evidence bin committed in steps, and the :class:`Detector` that runs them.

Per belt, in time order, the windows and rejects of each time bin are summed as they arrive
(:mod:`monitor.detection.bins`); once a later bin's data arrives the bin is committed in six
steps:

1. **data quality** (:mod:`monitor.detection.quality`): reject fraction, force noise and gaps
   over the recent bins, as a score;
2. **drift** (:mod:`monitor.detection.drift`): the bin's pooled deviation
   (:mod:`monitor.detection.deviations`) updates the CUSUM, the change evidence and the EWMA;
3. **risk** (:mod:`monitor.detection.risk`): the CUSUM's drift risk fused with the mean
   isolation risk of the bin's windows (:mod:`monitor.detection.isolation`);
4. **levels** (:mod:`monitor.detection.hysteresis`): three channels with their own hysteresis,
   the condition (the risk; up to ``alarm``), data quality (its score; up to ``warning``) and
   domain (the fraction of windows outside the baseline's domain; up to ``watch``);
5. **cause** (:mod:`monitor.detection.cause`): the condition channel's cause from the change's
   signature; the alert's level is the highest of the three channels and its cause that
   channel's (``data_quality`` or ``out_of_domain`` for the other two);
6. **episodes** (:mod:`monitor.detection.alerts`): an alert episode opens, extends or closes,
   with the evidence of :mod:`monitor.detection.evidence`.

The bins a batch completes are summed at once (:meth:`monitor.detection.bins.BinBatch.accumulators`)
and committed as one run, each step over all of them where a bin does not depend on the one
before (pooling, signature contrasts, drift risks, each channel's levels) and bin after bin in
plain floats where it does: to the last bit what committing them one by one gives.

:class:`Detector` runs it all over windows and rejects frames, one belt at a time, adds
:data:`monitor.detection.columns.DETECTION_COLUMNS` to the windows and keeps a
:class:`monitor.detection.state.DetectorState` (small frozen values, JSON via
``to_dict``/``from_dict``) so that a run can be resumed. Resumption is exact when runs are split
at bin boundaries (e.g. daily runs at 00:00 UTC with hourly bins); each run closes its last bin.
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc

from monitor.detection.alerts import Alert, EpisodeTracker
from monitor.detection.baseline import Baseline
from monitor.detection.bins import BinAccumulator, BinBatch
from monitor.detection.cause import CauseRule, Diagnosis, diagnose, systematic_covariance
from monitor.detection.columns import (
    detected_windows_schema,
    detection_columns,
    dropped_rows,
    with_detection_columns,
    with_outcome,
)
from monitor.detection.deviations import Deviations, compute_deviations, many_signature_contrasts, pooled_sums
from monitor.detection.drift import DriftParameters, advance_drift
from monitor.detection.evidence import BinAssessment, bin_record, bins_frame, evidence
from monitor.detection.hysteresis import LEVELS, Hysteresis, step_levels
from monitor.detection.isolation import IsolationScorer
from monitor.detection.observables import degumming_loss_factor_ratio
from monitor.detection.paper_baseline import PAPER_CAUTION, PaperBaseline, baseline_for
from monitor.detection.quality import DataQualityParameters, assess_data_quality, recent_counts
from monitor.detection.risk import ThresholdDetector, fuse_risk
from monitor.detection.state import BeltState, DetectorState
from monitor.errors import ConfigError, InputDataError
from monitor.identification.frames import (
    as_table,
    column,
    column_names,
    concat_tables,
    empty_rejects_frame,
    empty_table,
    rejects_schema,
    to_pandas,
)
from monitor.physics.description import BeltDescription
from monitor.times import iso_utc

__all__ = ["DetectionParameters", "DetectionResult", "Detector"]

#: Operating variables of a window, in the order of :attr:`monitor.detection.bins.BinBatch.operating`.
_OPERATING = ("amplitude_mm", "frequency_Hz", "temperature_C")


@dataclass(frozen=True)
class DetectionParameters:
    """Every setting of the detector (recorded in its state, so a resumed run uses the same)."""

    drift: DriftParameters = field(default_factory=DriftParameters)
    threshold: ThresholdDetector = field(default_factory=ThresholdDetector)
    condition: Hysteresis = field(default_factory=Hysteresis)
    # data quality and domain describe conditions that last (a noisy sensor, a hot spell): their
    # levels are left only after half a day / a day of bins with data below the exit threshold,
    # so that a condition that comes back every afternoon is one episode
    data_quality: Hysteresis = field(default_factory=lambda: Hysteresis((0.4, 0.7), (0.25, 0.55), 3, 12, 3))
    domain: Hysteresis = field(default_factory=lambda: Hysteresis((0.5,), (0.3,), 2, 24))
    isolation_weight: float = 0.3
    isolation_estimators: int = 200
    isolation_random_state: int = 0
    cause: CauseRule = field(default_factory=CauseRule)
    quality: DataQualityParameters = field(default_factory=DataQualityParameters)
    #: Highest level of the condition channel against the paper's laws (a fallback baseline):
    #: the paper's specimen is not the belt, so its deviations cannot establish damage.
    fallback_max_level: str = "watch"

    def __post_init__(self) -> None:
        if self.fallback_max_level not in LEVELS:
            raise ConfigError(f"fallback_max_level must be one of {', '.join(LEVELS)}, not {self.fallback_max_level!r}")

    def to_dict(self) -> dict:
        """Plain data (JSON-normalised, so that it compares equal after a round trip)."""
        return json.loads(json.dumps(asdict(self)))


@dataclass(frozen=True)
class DetectionResult:
    """What detection produced.

    Attributes
    ----------
    windows : DataFrame or None
        The input windows with ``risk``, ``alert_level``, ``cause``, the deviation of each
        observable (``dev_<observable>`` and ``_se``, log units), ``stiffness_change``,
        ``loss_factor_change`` (with ``_se``), ``in_baseline_domain`` and ``isolation_risk``
        (from :meth:`Detector.process`; None from :meth:`Detector.finish`, since
        :meth:`Detector.update` and :meth:`Detector.flush` handed them out).
    rejects : DataFrame
        Windows the detector could not use (``reason`` ``non_positive_stiffness``: a stiffness
        or the damping is not positive), removed from the windows; add them to the rejects.
    bins : DataFrame
        One row per evidence bin (what the report plots); ``complete`` is False for a bin
        still open at the end (evaluated with the data so far).
    alerts : tuple of Alert
        Episodes that ended, and those still open at the end (``open``).
    state : DetectorState
        To resume from (open bins stay open in it).
    notes : tuple of str
        Cautions (e.g. belts without a commissioning baseline).
    """

    windows: pd.DataFrame | None
    rejects: pd.DataFrame
    bins: pd.DataFrame
    alerts: tuple
    state: DetectorState
    notes: tuple


@dataclass(frozen=True)
class _Context:
    """What committing a belt's bins needs besides its state."""

    belt_id: str
    baseline: Baseline
    parameters: DetectionParameters
    reject_reference: float
    noise_reference: float | None


def _commit(state: BeltState, acc: BinAccumulator, ctx: _Context) -> tuple[BeltState, BinAssessment, list[Alert]]:
    """Complete bin ``acc``: data quality, drift, risk, levels, cause, alert episodes."""
    state, assessments, closed = _commit_bins(state, [acc], ctx)
    return state, assessments[0], closed


def _commit_bins(state: BeltState, accs: list[BinAccumulator],
                 ctx: _Context) -> tuple[BeltState, list[BinAssessment], list[Alert]]:
    """Complete bins ``accs`` (in time order), one after the other, as :func:`_commit` of each would.

    What a bin's own sums decide (its pooled deviation and signature contrasts) is computed for
    all bins at once; then, bin after bin, data quality and drift; the drift risks at once; each
    channel's levels over the run; and, bin after bin, cause and alert episodes (whose evidence
    is made only for the bins an alert keeps, :class:`monitor.detection.alerts.EpisodeTracker`).
    """
    p = ctx.parameters
    if not accs:
        return state, [], []
    pooled = pooled_sums([acc.deviations for acc in accs])
    kept = [i for i, x in enumerate(pooled) if x is not None]
    inputs = {}  # bin -> its contrasts, their covariance, its deviation and its covariance (lists of floats)
    if kept:
        residual = np.array([pooled[i].residual for i in kept])
        covariance = np.array([pooled[i].covariance for i in kept])
        contrasts, contrast_cov = many_signature_contrasts(residual, covariance)
        inputs = dict(zip(kept, zip(contrasts.tolist(), contrast_cov.tolist(), residual.tolist(), covariance.tolist())))
    recent, drift = state.recent, state.drift
    times, qualities, drifts, steps = [], [], [], []
    for i, acc in enumerate(accs):
        bin_start_ns = int(acc.bin * p.drift.bin_s * 1e9)
        t_first = acc.t_first if acc.t_first is not None else bin_start_ns
        times.append((bin_start_ns, t_first, acc.t_last if acc.t_last is not None else t_first))
        recent = recent_counts(recent, acc.counts(), p.quality.history_bins)
        quality = assess_data_quality(recent, ctx.reject_reference, p.quality)
        step = None
        if i in inputs:
            drift, step = advance_drift(drift, *inputs[i], quality.score, t_first, p.drift,
                                        degumming_ratio=acc.degumming_ratio)
        qualities.append(quality)
        drifts.append(drift)
        steps.append(step)
    drift_risks = p.threshold.risks([d.cusum for d in drifts])
    risks = [fuse_risk(r, acc.isolation_risk, p.isolation_weight) for r, acc in zip(drift_risks, accs)]
    highest = LEVELS.index(p.fallback_max_level) if ctx.baseline.is_fallback else None
    condition_levels, condition = step_levels(state.condition, risks, p.condition, highest)
    quality_levels, data_quality = step_levels(state.data_quality, [q.score for q in qualities], p.data_quality)
    domain_levels, domain = step_levels(state.domain, [acc.out_of_domain_fraction for acc in accs], p.domain)

    episodes = EpisodeTracker(ctx.belt_id, state.episode, lambda a: evidence(a, ctx.baseline.kind))
    cause, systematic, assessments, closed = state.cause, None, [], []
    for i, acc in enumerate(accs):
        drift, step, quality, condition_level = drifts[i], steps[i], qualities[i], condition_levels[i]
        diagnosis = None
        if condition_level > 0 and (drift.cusum > 0 or cause is None):
            # a change under way is judged on its evidence; an alert held by hysteresis after the
            # CUSUM fell back to zero keeps its cause; an alert raised without a CUSUM change (by
            # the isolation forest) is judged on the bin itself
            if systematic is None:
                systematic = systematic_covariance(ctx.baseline, p.cause)
            diagnosis = diagnose(drift, pooled[i], step, quality.score, acc.degumming_ratio, ctx.baseline, p.cause,
                                 systematic=systematic)
        cause = _condition_cause(condition_level, diagnosis, cause)
        level, alert_cause = _alert_level(condition_level, quality_levels[i], domain_levels[i], cause)
        bin_start_ns, t_first, t_last = times[i]
        assessment = BinAssessment(
            belt_id=ctx.belt_id, sums=acc, bin_start_ns=bin_start_ns, t_first=t_first, t_last=t_last,
            pooled=pooled[i], step=step, drift=drift, diagnosis=diagnosis, drift_risk=drift_risks[i],
            isolation_risk=acc.isolation_risk, risk=risks[i], quality=quality,
            out_of_domain_fraction=acc.out_of_domain_fraction, share=acc.share, condition_level=condition_level,
            level=level, cause=alert_cause)
        closed.extend(episodes.step(level, alert_cause, t_first, t_last, risks[i], assessment))
        assessments.append(assessment)
    new = BeltState(drift=drifts[-1], condition=condition, data_quality=data_quality, domain=domain, cause=cause,
                    episode=episodes.episode, first_bin=state.first_bin if state.first_bin is not None else accs[0].bin,
                    last_bin=accs[-1].bin, recent=recent, open_bin=None)
    return new, assessments, closed


def _condition_cause(condition_level: int, diagnosis: Diagnosis | None, previous: str | None) -> str | None:
    """The condition channel's cause: none at ``ok``; else the diagnosis, or the cause held, or ``unexplained``."""
    if condition_level == 0:
        return None
    if diagnosis is not None:
        return diagnosis.cause
    return previous or "unexplained"


def _alert_level(condition: int, data_quality: int, domain: int, cause: str | None) -> tuple[int, str | None]:
    """The alert's level, the highest of the three channels' levels, and its cause: that channel's.

    The condition channel's cause comes first when it shares the highest level.
    """
    level = max(condition, data_quality, domain)
    if level == 0:
        return 0, None
    if condition == level:
        return level, cause
    return level, "data_quality" if data_quality == level else "out_of_domain"


def _log_noise(windows: pa.Table, noise_reference: float | None) -> np.ndarray:
    """``log(force residual / commissioning noise)`` of each window; NaN where either is unknown."""
    out = np.full(len(windows), np.nan)
    if noise_reference and "force_residual_N" in windows.column_names:
        residual = column(windows, "force_residual_N", float)
        known = np.isfinite(residual) & (residual > 0)
        out[known] = np.log(residual[known] / noise_reference)
    return out


class Detector:
    """Runs detection over windows and rejects, belt by belt, in time order.

    Feed batches with :meth:`update` (each returns its windows with the detection columns),
    then call :meth:`finish` for the alerts, the bins and the state; or do both at once with
    :meth:`process`. Batches of one belt must come in time order; belts may interleave. With
    :meth:`describe` and :meth:`take_rejects` it is the replay's detection stage
    (:class:`monitor.identification.stream.WindowStage`).

    A bin is completed when data of a later bin of the same belt arrives. Windows of completed
    bins get that bin's result; windows of the bin still open at the end of a batch get its
    result with the data so far (so the columns of a bin split across batches reflect what
    had arrived). :meth:`finish` evaluates the open bins the same way but keeps them open in
    the state: resuming from the state merges later data of the same bin into it, so the state
    never depends on how the data was split, and the alerts do not either when runs end at bin
    boundaries (e.g. daily runs at 00:00 UTC with hourly bins).

    Parameters
    ----------
    baselines : mapping, optional
        ``{belt_id: baseline}`` (learned, or a :class:`PaperBaseline` for that belt's cords and
        geometry); belts without one use ``default_baseline``
        (:func:`monitor.detection.paper_baseline.baseline_for`). Only learned baselines carry
        the commissioning deviations of the isolation forest.
    parameters : DetectionParameters, optional
    state : DetectorState, optional
        From an earlier run, to resume.
    default_baseline : Baseline, optional
        Default: the paper's refit laws for the ST1600 specimen (noted with :data:`PAPER_CAUTION`).

    Raises
    ------
    ConfigError
        When ``state`` was made with other parameters, or a learned baseline with bins of
        another width than ``parameters.drift.bin_s`` (its spread is that of its bins).
    """

    def __init__(self, baselines=None, parameters: DetectionParameters | None = None,
                 state: DetectorState | None = None, default_baseline: Baseline | None = None):
        self.baselines = dict(baselines or {})
        self.parameters = parameters or DetectionParameters()
        self.default_baseline = default_baseline or PaperBaseline.from_paper()
        self._parameters_dict = self.parameters.to_dict()
        self.state = state or DetectorState(parameters=self._parameters_dict)
        if self.state.parameters and self.state.parameters != self._parameters_dict:
            raise ConfigError("the detector state was made with other detection parameters; resume with the same")
        bin_s = self.parameters.drift.bin_s
        for belt_id, baseline in sorted(self.baselines.items()):
            commissioning = baseline.commissioning
            if commissioning is not None and commissioning.bin_s != bin_s:
                raise ConfigError(
                    f"the baseline of belt {belt_id} was learned with {commissioning.bin_s:g} s bins, detection uses "
                    f"{bin_s:g} s bins: its spread would not fit the detector's bins; refit it with --bin-s {bin_s:g}")
        self._scorers: dict = {}
        self._reset_run()

    def _reset_run(self) -> None:
        self._pandas = False  # the kind of the last batch (tables or pandas frames): what take_rejects hands out
        self._held: dict = {}  # belt_id -> (bin, windows of that open bin not yet handed out)
        self._alerts: list = []
        self._bins: list = []
        self._rejects: list = []
        self._rejects_taken = 0
        self._notes: dict = {}

    def describe(self, belt_id: str, description: BeltDescription) -> None:
        """Tell the detector a belt's description (cords and geometry), before the belt's first batch.

        A belt without a baseline of its own then gets the paper's laws for its own cords and
        geometry (:func:`monitor.detection.paper_baseline.baseline_for`) instead of the default's;
        a belt with one keeps it. The replay calls this once per belt
        (:class:`monitor.identification.stream.WindowStage`).
        """
        self.baselines[belt_id] = baseline_for(belt_id, self.baselines, description)

    def baseline_for(self, belt_id: str) -> Baseline:
        """The baseline used for a belt (its own, or the default); the paper's laws are noted with a caution."""
        baseline = baseline_for(belt_id, self.baselines, default=self.default_baseline)
        if baseline.is_fallback:
            self._notes[belt_id] = f"belt {belt_id}: {PAPER_CAUTION}"
        return baseline

    def _scorer(self, belt_id: str, baseline: Baseline) -> IsolationScorer | None:
        """The belt's isolation forest, fitted once (None when its baseline has no training data)."""
        if baseline.isolation_training is None:
            return None
        if belt_id not in self._scorers:
            p = self.parameters
            self._scorers[belt_id] = IsolationScorer(p.isolation_estimators, p.isolation_random_state).fit(
                baseline.isolation_training)
        return self._scorers[belt_id]

    def _context(self, belt_id: str) -> _Context:
        baseline = self.baseline_for(belt_id)
        commissioning = baseline.commissioning
        reject_ref = commissioning.reject_fraction if commissioning is not None else None
        noise_ref = commissioning.noise_reference_N if commissioning is not None else None
        if reject_ref is None:
            reject_ref = self.parameters.quality.default_reject_fraction
        return _Context(belt_id, baseline, self.parameters, reject_ref, noise_ref)

    def update(self, windows, rejects=None):
        """Process one batch; return its windows with the detection columns.

        Parameters
        ----------
        windows : pyarrow.Table or DataFrame
            Accepted windows (``windows.parquet`` columns), of one or several belts.
        rejects : pyarrow.Table or DataFrame, optional
            ``belt_id, t_start, t_end, reason``.

        Returns
        -------
        pyarrow.Table or DataFrame
            The usable windows, in time order per belt, with the detection columns; a table for
            tables (the replay's columnar path), a pandas frame for a pandas frame.

        Raises
        ------
        InputDataError
            Missing columns, or data older than what the state has already seen.
        """
        given = windows if windows is not None else rejects
        self._pandas = given is not None and not isinstance(given, pa.Table)
        tables = []
        for frame, name in ((windows, "windows"), (rejects, "rejects")):
            if frame is None or not len(frame):
                tables.append(None)
                continue
            missing = [c for c in ("belt_id", "t_start", "t_end") if c not in column_names(frame)]
            if missing:
                raise InputDataError(f"{name} lack column(s) {', '.join(missing)}")
            # one chunk per column: filtering a column of many chunks (a frame concatenated from
            # many, a replay's merged batches) by a mask costs far more than the copy
            tables.append(as_table(frame).combine_chunks())
        w_all, r_all = tables
        ids = {belt for table in tables if table is not None for belt in pc.unique(table.column("belt_id")).to_pylist()}
        out = []
        belts = dict(self.state.belts)
        for belt_id in sorted(map(str, ids)):
            w, r = (_of_belt(table, belt_id, len(ids)) for table in (w_all, r_all))
            state, w_out = self._update_belt(belt_id, w, r, belts.get(belt_id, BeltState()))
            belts[belt_id] = state
            if w_out is not None:
                out.append(w_out)
        self.state = DetectorState(belts, self._parameters_dict)
        if not out:
            if windows is None:
                return pd.DataFrame() if self._pandas else empty_table(detected_windows_schema())
            return windows.iloc[0:0].copy() if self._pandas else windows.slice(0, 0)
        table = pa.concat_tables(out) if len(out) > 1 else out[0]
        return to_pandas(table) if self._pandas else table

    def take_rejects(self):
        """The windows :meth:`update` dropped since the last call (or the start of the run), as rejects.

        :meth:`update` leaves out of what it returns the windows it cannot use (reason
        ``non_positive_stiffness``: a whole-belt stiffness or the damping is not positive); a
        caller that writes rejects as it goes (the replay) takes them after each batch. They
        carry ``belt_id, t_start, t_end, reason, detail``, and ``segment`` and ``frequency_Hz``
        when the windows had them (the columns of ``rejects.parquet``), as a table after a batch
        of tables and a pandas frame after one of frames. :meth:`finish` still returns every one
        of the run.
        """
        new = self._rejects[self._rejects_taken:]
        self._rejects_taken = len(self._rejects)
        table = concat_tables(new, rejects_schema()) if new else empty_table(rejects_schema())
        return to_pandas(table) if self._pandas else table

    def finish(self) -> DetectionResult:
        """Alerts, bins and state of the run so far; open bins are evaluated, and stay open.

        Returns
        -------
        DetectionResult
            With ``windows`` None.
        """
        alerts, bins = list(self._alerts), list(self._bins)
        for belt_id, state in sorted(self.state.belts.items()):
            if state.open_bin is not None:
                provisional, assessment, closed = _commit(state, state.open_bin, self._context(belt_id))
                alerts.extend(closed)
                bins.append(bin_record(assessment, as_ns=True) | {"complete": False})
                state = provisional
            if state.episode is not None:
                alerts.append(state.episode)
        rejects = to_pandas(concat_tables(self._rejects, rejects_schema())) if self._rejects else empty_rejects_frame()
        result = DetectionResult(None, rejects, bins_frame(bins), tuple(alerts), self.state,
                                 tuple(self._notes[k] for k in sorted(self._notes)))
        self._reset_run()
        return result

    def process(self, windows, rejects=None) -> DetectionResult:
        """:meth:`update` with one batch, :meth:`flush`, then :meth:`finish`; ``windows`` of the result set."""
        w = self.update(windows, rejects)
        rest = self.flush()
        if len(rest):
            w = pd.concat([w, rest], ignore_index=True) if self._pandas else pa.concat_tables([w, rest])
        return replace(self.finish(), windows=w)

    def _update_belt(self, belt_id: str, w: pa.Table | None, r: pa.Table | None, state: BeltState):
        """One belt's batch: its bins in time order, each a contiguous slice of the sorted windows and rejects."""
        ctx = self._context(belt_id)
        bin_ns = self.parameters.drift.bin_s * 1e9
        tw0 = column(w, "t_start") if w is not None else np.zeros(0, np.int64)
        if tw0.size > 1 and np.any(np.diff(tw0) < 0):
            order = np.argsort(tw0, kind="stable")
            w, tw0 = w.take(pa.array(order)), tw0[order]
        tr0 = column(r, "t_start") if r is not None else np.zeros(0, np.int64)
        tr1 = column(r, "t_end") if r is not None else np.zeros(0, np.int64)
        order = np.argsort(tr0, kind="stable")
        tr0, tr1 = tr0[order], tr1[order]
        bw = np.floor(tw0 / bin_ns).astype(np.int64)  # non-decreasing: the windows are sorted
        br = np.floor(tr0 / bin_ns).astype(np.int64)
        bins = np.unique(np.concatenate([bw, br]))
        current = (state.open_bin.bin if state.open_bin is not None
                   else state.last_bin + 1 if state.last_bin is not None else None)
        if current is not None and bins.size and bins[0] < current:
            raise InputDataError(
                f"belt {belt_id}: data from {iso_utc(bins[0] * bin_ns)} is older than what the detector state has "
                f"already processed (its bin of {iso_utc(current * bin_ns)})")
        dev = None
        batch = BinBatch.empty()
        if w is not None:
            dev, iso, batch = self._window_batch(w, tw0, ctx)
        w_edges = np.searchsorted(bw, bins, side="left"), np.searchsorted(bw, bins, side="right")
        r_edges = np.searchsorted(br, bins, side="left"), np.searchsorted(br, bins, side="right")
        accs = batch.accumulators(bins, w_edges[1] - w_edges[0], tr0, tr1, r_edges[1] - r_edges[0])
        if state.open_bin is not None and accs and state.open_bin.bin == accs[0].bin:
            # the bin left open by the previous batch: its sums go on
            part = batch.part(slice(w_edges[0][0], w_edges[1][0]), tr0[r_edges[0][0]:r_edges[1][0]],
                              tr1[r_edges[0][0]:r_edges[1][0]])
            accs[0] = state.open_bin.added(part)
        elif state.open_bin is not None:
            accs.insert(0, state.open_bin)
        state, completed, closed = _commit_bins(state, accs[:-1], ctx)
        if accs:
            state = replace(state, open_bin=accs[-1])
        self._alerts.extend(closed)
        self._bins.extend(bin_record(a, as_ns=True) | {"complete": True} for a in completed)
        assessments: dict[int, BinAssessment] = {a.sums.bin: a for a in completed}
        held = self._held.pop(belt_id, None)
        if held is not None and held[0] in assessments and held[0] != state.open_bin.bin:
            ready, held = [with_outcome(held[1], assessments[held[0]])], None  # its bin is complete now
        else:
            ready = []
        if dev is None:
            if held is not None:
                self._held[belt_id] = held
            return state, (concat_tables(ready, ready[0].schema) if ready else None)
        open_bin = state.open_bin.bin
        if bw[-1] == open_bin:  # the bin still open: its result with the data so far, until it completes
            assessments[open_bin] = _commit(state, state.open_bin, ctx)[1]
        window_bins, index = np.unique(bw, return_inverse=True)
        w_out = with_detection_columns(w, detection_columns(dev, iso, [assessments[b] for b in window_bins.tolist()],
                                                            index))
        unusable = ~dev.valid
        if np.any(unusable):
            self._rejects.append(dropped_rows(w_out.filter(pa.array(unusable))))
        in_open = pa.array(dev.valid & (bw == open_bin))
        ready.append(w_out.filter(pa.array(dev.valid & (bw != open_bin))))
        waiting = w_out.filter(in_open)
        if held is not None:
            waiting = pa.concat_tables([held[1], waiting])
        if waiting.num_rows:
            self._held[belt_id] = (open_bin, waiting)
        return state, concat_tables(ready, w_out.schema)

    def flush(self):
        """The windows held back in the bins still open, with those bins' result with the data so far.

        :meth:`update` hands out a window once its bin is complete (so that its risk, level and
        cause are its bin's, however the data was cut into batches); the windows of each belt's
        last, still open bin wait for data of a later bin, or for this call at the end of the
        input. A table after batches of tables, a pandas frame after frames.
        """
        out = []
        for belt_id, (b, waiting) in sorted(self._held.items()):
            state = self.state.belts[belt_id]
            out.append(with_outcome(waiting, _commit(state, state.open_bin, self._context(belt_id))[1]))
        self._held = {}
        table = concat_tables(out, out[0].schema) if out else empty_table(detected_windows_schema())
        return to_pandas(table) if self._pandas else table

    def _window_batch(self, w: pa.Table, t_start_ns: np.ndarray,
                      ctx: _Context) -> tuple[Deviations, np.ndarray, BinBatch]:
        """The deviations and isolation risks of a belt's windows (sorted by start), and the batch they make."""
        dev = compute_deviations(w, ctx.baseline)
        iso = np.zeros(len(w))
        scorer = self._scorer(ctx.belt_id, ctx.baseline)
        if scorer is not None and np.any(dev.usable):
            iso[dev.usable] = scorer.risk(dev.standardized[dev.usable])
        frequency = column(w, "frequency_Hz", float)
        ratio = degumming_loss_factor_ratio(dev.baseline_log_values, frequency, ctx.baseline.belt)
        operating = np.stack([column(w, c, float) for c in _OPERATING], axis=1)
        batch = BinBatch.of_windows(dev, t_start_ns, column(w, "t_end"), iso, _log_noise(w, ctx.noise_reference),
                                    operating, ratio)
        return dev, iso, batch


def _of_belt(table: pa.Table | None, belt_id: str, n_belts: int) -> pa.Table | None:
    """The rows of one belt (all of them when the table holds only that belt)."""
    if table is None or n_belts == 1:
        return table
    rows = table.filter(pc.equal(pc.cast(table.column("belt_id"), pa.large_string()), belt_id))
    return rows if rows.num_rows else None
