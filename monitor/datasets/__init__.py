"""Synthetic data with its truth: scenarios and recordings, window-level belts, discovery cases.

- :mod:`~monitor.datasets.scenario` - the scenario format (:class:`Scenario`);
- :mod:`~monitor.datasets.schedule` - operating variables over time, the random streams;
- :mod:`~monitor.datasets.degumming` - the degumming model (docs/physics.md §7);
- :mod:`~monitor.datasets.faults` - the fault vocabulary (:class:`Fault`) and its effect on samples;
- :mod:`~monitor.datasets.simulation` - recordings and their truth (:func:`write_scenario`);
- :mod:`~monitor.datasets.evaluation` - window-level belts for detection (:func:`generate`);
- :mod:`~monitor.datasets.discovery` - discovery cases.
"""
from monitor.datasets.degumming import Degumming
from monitor.datasets.discovery import (
    SWEEP_TYPICAL_MAGNITUDES,
    TYPICAL_MAGNITUDES,
    RunPlan,
    simulate_recording,
    simulate_sweep,
)
from monitor.datasets.evaluation import EvaluationData, EvaluationScenario, generate
from monitor.datasets.faults import FAULT_KINDS, Fault
from monitor.datasets.parsing import DAY_S, deep_merge, parse_duration
from monitor.datasets.scenario import BeltScenario, Logging, Noise, RecordingFormat, Scenario
from monitor.datasets.schedule import Schedule
from monitor.datasets.simulation import truth_path_for, write_scenario

__all__ = [
    "SWEEP_TYPICAL_MAGNITUDES", "TYPICAL_MAGNITUDES", "RunPlan", "simulate_recording", "simulate_sweep",
    "DAY_S", "EvaluationData", "EvaluationScenario", "generate",
    "Degumming", "Fault", "FAULT_KINDS", "Schedule",
    "Scenario", "RecordingFormat", "Logging", "BeltScenario", "Noise",
    "deep_merge", "parse_duration", "truth_path_for", "write_scenario",
]
