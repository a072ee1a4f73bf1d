"""Discovery of missing effects: where simulation and measurement disagree, and why.

``Discovery().fit(data)`` takes a recording (:class:`TimeSeriesRecord`) or a sweep
(:class:`SweepRecord`), fits the base model (Kelvin cords and one standard linear solid),
measures the disagreement on held-out data, and adds effects from the library
(:data:`LIBRARY`, the effects of docs/contract.md) one at a time while they reduce the
held-out gap significantly. See :mod:`monitor.discovery.workflow` for the method and
:mod:`monitor.discovery.evidence` for the metric and the test.

The result holds the discovered model (:class:`DiscoveredModel`: the base, every effect added
and the fitted parameters with their covariance), which predicts (``predict_force``,
``predict_moduli``) and starts a further discovery (``Discovery(start=model)``).

Modules: ``data`` (input values), ``viscoelastic`` (relaxation branches), ``fitting``
(separable least squares), ``runs`` (a recording's runs prepared for the time-domain model),
``timedomain`` and ``sweep`` (the models), ``effects`` (the library), ``pinned`` (an effect
with the structure it was fitted with), ``evidence`` (gap and significance), ``diagnostics``
(residual signatures), ``workflow`` (forward selection), ``model`` (the discovered model as a
value), ``capture`` (the model of a fit), ``prediction`` (what a model predicts). The readers
and the model file are :mod:`monitor.iotools.discovery`, data with hidden effects and their
truth :mod:`monitor.datasets.discovery`, and the report (JSON and HTML with plots)
:mod:`monitor.reports.discovery`.
"""
from monitor.discovery.data import Run, SweepRecord, TimeSeriesRecord
from monitor.discovery.effects import EFFECT_NAMES, LIBRARY, Effect, effect_by_name
from monitor.discovery.model import DiscoveredModel, ModelParameter
from monitor.discovery.prediction import ForcePrediction, ModulusPrediction, predict_force, predict_moduli
from monitor.discovery.workflow import CandidateScore, Discovery, DiscoveryResult, Step

__all__ = [
    "Run", "TimeSeriesRecord", "SweepRecord", "Effect", "LIBRARY", "EFFECT_NAMES", "effect_by_name",
    "Discovery", "DiscoveryResult", "Step", "CandidateScore",
    "DiscoveredModel", "ModelParameter", "ForcePrediction", "ModulusPrediction", "predict_force", "predict_moduli",
]
