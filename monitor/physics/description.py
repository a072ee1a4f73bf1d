"""Belt descriptions: what the monitor must know of a belt (identity, geometry, cords).

Keys (all strings in MCAP metadata, docs/contract.md): ``belt_id``, ``belt_type``,
``gauge_length_mm``, ``width_mm``, ``thickness_mm``, ``cord_count``, ``cord_diameter_mm``,
``cord_E_f_MPa``, ``cord_eta_f_MPa_s``. A missing key takes the ST1600 specimen default
(docs/physics.md §1). Reading them from TOML files is :mod:`monitor.iotools.config`'s job.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping

from monitor.errors import InputDataError
from monitor.physics.model import SECTION4_RUBBER, Belt, BeltGeometry, KelvinCords, StandardLinearSolid

__all__ = ["BeltDescription", "BELT_KEYS"]

_GEOMETRY_KEYS = {
    "gauge_length_mm": float,
    "width_mm": float,
    "thickness_mm": float,
    "cord_count": int,
    "cord_diameter_mm": float,
}
_CORD_KEYS = {"cord_E_f_MPa": "modulus_MPa", "cord_eta_f_MPa_s": "damping_MPa_s"}
BELT_KEYS = ("belt_id", "belt_type", *_GEOMETRY_KEYS, *_CORD_KEYS)


@dataclass(frozen=True)
class BeltDescription:
    """What the monitor must know of a belt to identify its rubber.

    Parameters
    ----------
    belt_id : str
    belt_type : str
    geometry : BeltGeometry
    cords : KelvinCords
    """

    belt_id: str = "specimen"
    belt_type: str = "ST1600"
    geometry: BeltGeometry = field(default_factory=BeltGeometry)
    cords: KelvinCords = field(default_factory=KelvinCords)

    @classmethod
    def from_mapping(cls, values: Mapping[str, object], error=InputDataError, base: "BeltDescription | None" = None) -> "BeltDescription":
        """Build from string or number values; unknown keys are an error, missing keys default.

        Parameters
        ----------
        values : mapping
        error : exception class
            Raised on a bad value (:class:`InputDataError` for recorded metadata,
            :class:`ConfigError` for configuration files).
        base : BeltDescription, optional
            Values taken where ``values`` has no key (default: the ST1600 specimen).
        """
        base = base or cls()
        unknown = set(values) - set(BELT_KEYS)
        if unknown:
            raise error(f"unknown belt key(s) {', '.join(sorted(unknown))}; known: {', '.join(BELT_KEYS)}")
        geo = {k: getattr(base.geometry, k) for k in _GEOMETRY_KEYS}
        cords = {attr: getattr(base.cords, attr) for attr in _CORD_KEYS.values()}
        for key, kind in _GEOMETRY_KEYS.items():
            if key in values:
                geo[key] = _number(values[key], kind, key, error)
        for key, attr in _CORD_KEYS.items():
            if key in values:
                cords[attr] = _number(values[key], float, key, error)
        try:
            geometry, kelvin = BeltGeometry(**geo), KelvinCords(**cords)
        except ValueError as exc:
            raise error(f"invalid belt description: {exc}") from None
        return cls(
            belt_id=str(values.get("belt_id", base.belt_id)),
            belt_type=str(values.get("belt_type", base.belt_type)),
            geometry=geometry,
            cords=kelvin,
        )

    def to_strings(self) -> dict[str, str]:
        """The MCAP ``belt`` metadata record of this belt (all values strings)."""
        out = {"belt_id": self.belt_id, "belt_type": self.belt_type}
        for key in _GEOMETRY_KEYS:
            out[key] = repr(getattr(self.geometry, key))
        for key, attr in _CORD_KEYS.items():
            out[key] = repr(getattr(self.cords, attr))
        return out

    def belt(self, rubber: StandardLinearSolid = SECTION4_RUBBER) -> Belt:
        """A model of this belt with the given rubber."""
        return Belt(rubber=rubber, cords=self.cords, geometry=self.geometry)


def _number(value, kind, key, error):
    try:
        number = kind(value) if kind is float else int(str(value).strip())
    except (TypeError, ValueError):
        raise error(f"belt key {key} must be a number, got {value!r}") from None
    if kind is float and not math.isfinite(number):
        raise error(f"belt key {key} must be finite, got {value!r}")
    return number




