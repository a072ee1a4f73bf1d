"""Detection: whole-belt observables, baselines, drift, isolation, causes, alerts."""
from monitor.detection.alerts import Alert, alerts_from_jsonl, alerts_to_jsonl, merge_alert_records
from monitor.detection.baseline import (
    PAPER_CAUTION,
    LearnedBaseline,
    PaperBaseline,
    baselines_from_json,
    baselines_to_json,
    fit_baseline,
)
from monitor.detection.detector import (
    CAUSES,
    DETECTION_COLUMNS,
    LEVELS,
    BeltState,
    DetectionParameters,
    Detector,
    DetectorState,
    IsolationScorer,
)
from monitor.detection.deviations import (
    OBSERVABLES,
    compute_deviations,
    degumming_loss_factor_ratio,
    observe,
    pool_bins,
    signature_contrasts,
    whole_belt_log,
)
from monitor.detection.drift import ChangeEvidence, DriftParameters, DriftState, update_drift

__all__ = [
    "Alert", "alerts_from_jsonl", "alerts_to_jsonl", "merge_alert_records",
    "PAPER_CAUTION", "LearnedBaseline", "PaperBaseline", "baselines_from_json", "baselines_to_json", "fit_baseline",
    "CAUSES", "DETECTION_COLUMNS", "LEVELS", "BeltState", "DetectionParameters", "Detector", "DetectorState",
    "IsolationScorer",
    "OBSERVABLES", "compute_deviations", "degumming_loss_factor_ratio", "observe", "pool_bins", "signature_contrasts",
    "whole_belt_log",
    "ChangeEvidence", "DriftParameters", "DriftState", "update_drift",
]
