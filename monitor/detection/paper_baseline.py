"""The paper's laws as a baseline, and the one fallback to them for a belt without its own.

:class:`PaperBaseline` evaluates the paper's ST1600 laws (eqs. 5.1-5.3 as printed, or as refit
from Tables 1, 3, 4; :mod:`monitor.physics.laws`), combined by the stated rule of
:class:`monitor.physics.laws.CombinedLaw` (each one-variable law a factor relative to the
reference point M 1.25 mm, f 0.1 Hz, T 20 degC). The predicted rubber parameters are turned
into the whole-belt observables of :mod:`monitor.detection.observables` with the belt's cords
and geometry (docs/physics.md §1, §6). Its spread is the laws' misfit on the paper's own tables.
A real belt differs from the paper's specimen, so this baseline is a rough reference only: use
it with caution (:data:`PAPER_CAUTION`).

:func:`baseline_for` is the one place where a belt without a learned baseline falls back to
these laws.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from monitor.detection.baseline import (
    SPREAD_FLOOR,
    Baseline,
    BaselinePrediction,
    CommissioningSummary,
    OperatingDomain,
    temperature_averaged,
)
from monitor.detection.observables import whole_belt_log
from monitor.physics import paper
from monitor.physics.description import BeltDescription
from monitor.physics.laws import VARIABLES, CombinedLaw
from monitor.physics.model import BeltGeometry, StandardLinearSolid, StandardLinearSolidArray

__all__ = ["PAPER_CAUTION", "PaperBaseline", "baseline_for"]

#: Printed when detection falls back to the paper's laws.
PAPER_CAUTION = (
    "no commissioning baseline for this belt: the paper's ST1600 laws are used. A real belt differs "
    "from the paper's specimen by more than the early stage of degumming changes it, so its "
    "deviations reflect the belt, not damage, and its alerts go no higher than watch. Commission "
    "the belt (belt-monitor baseline fit, or a replay of its first days without --baseline) to "
    "monitor it."
)


@dataclass(frozen=True)
class PaperBaseline:
    """The paper's laws as a baseline (see the module docstring).

    Parameters
    ----------
    law : CombinedLaw
    belt : BeltDescription
        Cords and geometry used to turn rubber parameters into whole-belt observables.
    source : str
        ``"refit"`` (Tables 1, 3, 4 refit) or ``"printed"`` (eqs. 5.1-5.3 as printed).
    spread : ndarray, (3, 3)
        Mean outer product of the laws' log residuals on the paper's tables.

    Notes
    -----
    As a :class:`monitor.detection.baseline.Baseline` it is the fallback (``is_fallback``), has no
    ``commissioning`` and no ``isolation_training`` (so no isolation forest).
    """

    law: CombinedLaw
    belt: BeltDescription
    source: str
    spread: np.ndarray

    kind: ClassVar[str] = "paper"
    is_fallback: ClassVar[bool] = True
    commissioning: ClassVar[CommissioningSummary | None] = None
    isolation_training: ClassVar[np.ndarray | None] = None

    @classmethod
    def from_paper(cls, source: str = "refit", belt: BeltDescription | None = None) -> "PaperBaseline":
        """The ST1600 laws, ``source`` ``"refit"`` or ``"printed"``, for ``belt`` (default the specimen)."""
        belt = belt or BeltDescription()
        law = CombinedLaw.from_paper(source)
        residuals = []
        for table in paper.LAW_TABLES.values():
            for row in table.itertuples(index=False):
                T = getattr(row, "temperature_C", paper.REFERENCE_POINT["temperature_C"])
                truth = StandardLinearSolid(row.E_m1_MPa, row.E_m2_MPa, row.eta_m_MPa_s)
                predicted = law.predict(row.amplitude_mm, row.frequency_Hz, T).rubber()
                residuals.append(
                    whole_belt_log(belt, truth, row.amplitude_mm, row.frequency_Hz)
                    - whole_belt_log(belt, predicted, row.amplitude_mm, row.frequency_Hz)
                )
        res = np.array(residuals)
        spread = res.T @ res / len(res) + SPREAD_FLOOR * np.eye(3)
        return cls(law, belt, source, spread)

    @property
    def geometry(self) -> BeltGeometry:
        """The belt's section."""
        return self.belt.geometry

    @property
    def level_covariance(self) -> np.ndarray:
        """Uncertainty of the baseline's level, common to every window: the whole spread.

        A real belt differs from the paper's specimen as a whole, so the laws' misfit does
        not average out over many windows.
        """
        return self.spread

    @property
    def domain(self) -> OperatingDomain:
        """The laws' domain (M 0.75-1.5 mm, f 0.02-0.12 Hz, T 0-40 degC)."""
        d = self.law.domain()
        return OperatingDomain(*(d[v] for v in VARIABLES))

    def _predict_log(self, M, f, T) -> np.ndarray:
        values = self.law.predict(M, f, T).values
        rubber = StandardLinearSolidArray(values["E_m1_MPa"], values["E_m2_MPa"], values["eta_m_MPa_s"])
        return whole_belt_log(self.belt, rubber, M, f).reshape(-1, 3)

    def predict(self, amplitude_mm, frequency_Hz, temperature_C) -> BaselinePrediction:
        """Baseline at operating points (1-D arrays of one length)."""
        domain = self.domain
        values, extra = temperature_averaged(self._predict_log, amplitude_mm, frequency_Hz, temperature_C, domain)
        extrapolated = ~domain.contains(amplitude_mm, frequency_Hz, temperature_C)
        return BaselinePrediction(values, self.spread + extra, extrapolated)

    def describe(self) -> dict:
        """What a report shows about this baseline."""
        return {"kind": self.kind, "source": self.source, "belt_id": self.belt.belt_id,
                "spread_percent": (100 * np.sqrt(np.diag(self.spread))).round(4).tolist(),
                "domain": self.domain.to_dict(), "caution": PAPER_CAUTION}


def baseline_for(belt_id: str, baselines: Mapping[str, Baseline] | None, description: BeltDescription | None = None,
                 *, default: Baseline | None = None) -> Baseline:
    """The baseline detection uses for a belt: its own, or else the paper's laws for its cords and geometry.

    Parameters
    ----------
    belt_id : str
    baselines : mapping or None
        ``{belt_id: baseline}`` of the belts that have one.
    description : BeltDescription, optional
        The belt's cords and geometry for the paper's laws (default the ST1600 specimen).
    default : Baseline, optional
        A fallback made once by the caller (e.g. :attr:`monitor.detection.detector.Detector.default_baseline`),
        used instead of making the paper's laws anew; ``description`` is then ignored.

    Returns
    -------
    Baseline
        ``baselines[belt_id]`` when there, else ``default``, else
        ``PaperBaseline.from_paper(belt=description)`` (:attr:`Baseline.is_fallback` true).
    """
    own = (baselines or {}).get(belt_id)
    if own is not None:
        return own
    return default if default is not None else PaperBaseline.from_paper(belt=description)
