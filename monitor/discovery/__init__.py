"""Discovery of missing effects: where simulation and measurement disagree, and why.

``Discovery().fit(data)`` takes a recording (:class:`TimeSeriesRecord`) or a sweep
(:class:`SweepRecord`), fits the base model (Kelvin cords and one standard linear solid),
measures the disagreement on held-out data, and adds effects from the library
(:data:`LIBRARY`, the effects of docs/contract.md) one at a time while they reduce the
held-out gap significantly. See :mod:`monitor.discovery.workflow` for the method and
:mod:`monitor.discovery.evidence` for the metric and the test.

Modules: ``data`` (input values), ``viscoelastic`` (relaxation branches), ``fitting``
(separable least squares), ``runs`` (a recording's runs prepared for the time-domain model),
``timedomain`` and ``sweep`` (the models), ``effects`` (the library), ``evidence`` (gap and
significance), ``diagnostics`` (residual signatures), ``workflow`` (forward selection). The
readers are :mod:`monitor.iotools.discovery`, data with hidden effects and their truth
:mod:`monitor.datasets.discovery`, and the report (JSON and HTML with plots)
:mod:`monitor.reports.discovery`.
"""
from monitor.discovery.data import Run, SweepRecord, TimeSeriesRecord
from monitor.discovery.effects import EFFECT_NAMES, LIBRARY, Effect, effect_by_name
from monitor.discovery.workflow import CandidateScore, Discovery, DiscoveryResult, Step

__all__ = [
    "Run", "TimeSeriesRecord", "SweepRecord", "Effect", "LIBRARY", "EFFECT_NAMES", "effect_by_name",
    "Discovery", "DiscoveryResult", "Step", "CandidateScore",
]
