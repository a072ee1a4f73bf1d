"""Detection: from identified windows to risks, alert levels, causes and alerts, per belt and time bin.

Modules, in the order of the flow:

* :mod:`~monitor.detection.observables` - whole-belt stiffnesses and damping of each window;
* :mod:`~monitor.detection.deviations` - deviations from a baseline, pooled per bin, and the
  stiffness and loss-factor contrasts;
* baselines - the interface :mod:`~monitor.detection.baseline`, the paper's laws and the fallback
  to them :mod:`~monitor.detection.paper_baseline`, a belt's own
  :mod:`~monitor.detection.learned_baseline` learned by :mod:`~monitor.detection.commissioning`;
* :mod:`~monitor.detection.drift` - CUSUM, change evidence and EWMA of the bins;
* :mod:`~monitor.detection.isolation` - the isolation forest's risk;
* :mod:`~monitor.detection.risk` and :mod:`~monitor.detection.hysteresis` - drift and fused
  risk; alert levels with hysteresis;
* :mod:`~monitor.detection.cause` and :mod:`~monitor.detection.quality` - the cause of a change;
  data quality;
* :mod:`~monitor.detection.bins`, :mod:`~monitor.detection.state` (with
  :mod:`~monitor.detection.codec`) - the sums of a bin; the resumable state;
* :mod:`~monitor.detection.detector` (with :mod:`~monitor.detection.evidence` and
  :mod:`~monitor.detection.columns`) - the commit of a bin and the :class:`Detector`;
* :mod:`~monitor.detection.alerts` - alert episodes and ``alerts.jsonl``;
* :mod:`~monitor.detection.self_commissioning` - belts without a baseline judged against their
  own first days;
* :mod:`~monitor.detection.verdict` - what a run allows one to say about a belt, in words.
"""
from monitor.detection.alerts import Alert, alert_key, alerts_from_jsonl, alerts_to_jsonl, merge_alert_records
from monitor.detection.baseline import Baseline, BaselinePrediction, CommissioningSummary, OperatingDomain
from monitor.detection.cause import CAUSES, CauseRule, Diagnosis, classify_cause
from monitor.detection.columns import DETECTION_COLUMNS
from monitor.detection.commissioning import fit_baseline
from monitor.detection.detector import DetectionParameters, DetectionResult, Detector
from monitor.detection.deviations import compute_deviations, pool_bins, signature_contrasts
from monitor.detection.drift import ChangeEvidence, DriftParameters, DriftState, update_drift
from monitor.detection.hysteresis import LEVELS, Hysteresis, LevelState, step_level
from monitor.detection.isolation import IsolationScorer
from monitor.detection.learned_baseline import LearnedBaseline, baselines_from_json, baselines_to_json
from monitor.detection.observables import OBSERVABLES, degumming_loss_factor_ratio, observe, whole_belt_log
from monitor.detection.paper_baseline import PAPER_CAUTION, PaperBaseline, baseline_for
from monitor.detection.quality import DataQualityParameters
from monitor.detection.risk import ThresholdDetector, fuse_risk
from monitor.detection.self_commissioning import SelfCommissioning, SelfCommissioningOutcome, SelfCommissioningStage
from monitor.detection.state import STATE_SCHEMA_VERSION, BeltState, DetectorState
from monitor.detection.verdict import Projection, Verdict, VerdictPolicy, belt_verdict

__all__ = [
    "OBSERVABLES", "whole_belt_log", "degumming_loss_factor_ratio", "observe",
    "compute_deviations", "pool_bins", "signature_contrasts",
    "Baseline", "BaselinePrediction", "OperatingDomain", "CommissioningSummary",
    "PAPER_CAUTION", "PaperBaseline", "baseline_for", "LearnedBaseline", "baselines_from_json", "baselines_to_json",
    "fit_baseline",
    "ChangeEvidence", "DriftParameters", "DriftState", "update_drift",
    "IsolationScorer",
    "ThresholdDetector", "fuse_risk", "LEVELS", "Hysteresis", "LevelState", "step_level",
    "CAUSES", "CauseRule", "Diagnosis", "classify_cause", "DataQualityParameters",
    "STATE_SCHEMA_VERSION", "BeltState", "DetectorState",
    "DETECTION_COLUMNS", "DetectionParameters", "DetectionResult", "Detector",
    "Alert", "alert_key", "alerts_from_jsonl", "alerts_to_jsonl", "merge_alert_records",
    "SelfCommissioning", "SelfCommissioningOutcome", "SelfCommissioningStage",
    "Projection", "Verdict", "VerdictPolicy", "belt_verdict",
]
