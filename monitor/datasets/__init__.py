"""Synthetic data with its truth: scenarios and recordings, window-level belts, discovery cases."""
from monitor.datasets.discovery import (
    SWEEP_TYPICAL_MAGNITUDES,
    TYPICAL_MAGNITUDES,
    RunPlan,
    simulate_recording,
    simulate_sweep,
)
from monitor.datasets.evaluation import DAY_S, DataFault, EvaluationScenario, GainError, generate
from monitor.datasets.scenario import Degumming, Scenario, deep_merge, parse_duration, truth_path_for, write_scenario

__all__ = [
    "SWEEP_TYPICAL_MAGNITUDES", "TYPICAL_MAGNITUDES", "RunPlan", "simulate_recording", "simulate_sweep",
    "DAY_S", "DataFault", "EvaluationScenario", "GainError", "generate",
    "Degumming", "Scenario", "deep_merge", "parse_duration", "truth_path_for", "write_scenario",
]
