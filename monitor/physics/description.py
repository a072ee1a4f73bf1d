"""Belt descriptions: what the monitor must know of a belt (identity, geometry, cords).

Keys (all strings in MCAP metadata, docs/contract.md): ``belt_id``, ``belt_type``,
``gauge_length_mm``, ``width_mm``, ``thickness_mm``, ``cord_count``, ``cord_diameter_mm``,
``cord_E_f_MPa``, ``cord_eta_f_MPa_s``. A missing key takes the ST1600 specimen default
(docs/physics.md §1). Reading them from TOML files is :mod:`monitor.iotools.config`'s job.

Every number must lie in its physical range (:data:`BELT_LIMITS`, with the reason for each
bound). :meth:`BeltDescription.from_mapping` is strict (a configuration file the user wrote: an
error to fix); :meth:`BeltDescription.from_metadata` is lenient (the ``belt`` metadata record of
a recording, which no CRC protects: an unknown key is ignored, a damaged or impossible value
takes the default, each with a warning).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping

from monitor.errors import InputDataError
from monitor.physics.model import SECTION4_RUBBER, Belt, BeltGeometry, KelvinCords, StandardLinearSolid

__all__ = ["BeltDescription", "BELT_KEYS", "BELT_LIMITS"]

_GEOMETRY_KEYS = {
    "gauge_length_mm": float,
    "width_mm": float,
    "thickness_mm": float,
    "cord_count": int,
    "cord_diameter_mm": float,
}
_CORD_KEYS = {"cord_E_f_MPa": "modulus_MPa", "cord_eta_f_MPa_s": "damping_MPa_s"}
BELT_KEYS = ("belt_id", "belt_type", *_GEOMETRY_KEYS, *_CORD_KEYS)

#: ``{key: (low, high, unit, reason)}``: the range of each number of a description (closed).
#: Wide on purpose: they tell a belt from damage or a typo of orders of magnitude, and keep the
#: model's arithmetic (areas, strains, forces) far from overflow.
BELT_LIMITS: dict[str, tuple[float, float, str, str]] = {
    "gauge_length_mm": (1.0, 1.0e8, "mm", "a lab specimen is 100 mm or more; 100 km is longer than any conveyor"),
    "width_mm": (1.0, 1.0e4, "mm", "the widest belts are 3.2 m"),
    "thickness_mm": (0.5, 500.0, "mm", "belts are 5-60 mm thick"),
    "cord_count": (0, 10_000, "", "belts have up to about 300 cords; 0 is a rubber-only specimen"),
    "cord_diameter_mm": (0.1, 100.0, "mm", "steel cords are 2.5-15 mm across"),
    "cord_E_f_MPa": (0.0, 1.0e7, "MPa", "steel is 2.1e5 MPa and diamond 1.2e6 MPa"),
    "cord_eta_f_MPa_s": (0.0, 1.0e8, "MPa s", "the paper's cords are 684 MPa s; 1e8 is five orders above"),
}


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
        unknown = sorted(map(str, set(values) - set(BELT_KEYS)))
        if unknown:
            shown = ", ".join(repr(k[:40]) for k in unknown[:3]) + (f" and {len(unknown) - 3} more" if len(unknown) > 3 else "")
            raise error(f"unknown belt key(s) {shown}; known: {', '.join(BELT_KEYS)}")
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

    @classmethod
    def from_metadata(cls, values: Mapping[str, object], base: "BeltDescription | None" = None
                      ) -> "tuple[BeltDescription, list[str]]":
        """Build from a recording's ``belt`` metadata record, leniently (module docstring).

        Returns
        -------
        description : BeltDescription
        warnings : list of str
            One line per key ignored or value replaced by the default.
        """
        base = base or cls()
        warnings, clean = [], {}
        for key, value in values.items():
            if key not in BELT_KEYS:
                warnings.append(f"unknown key {str(key)[:40]!r} ignored")
            elif key in ("belt_id", "belt_type"):
                clean[key] = value
            else:
                try:
                    _number(value, _KINDS[key], key, InputDataError)
                except InputDataError as exc:
                    warnings.append(f"{exc}; the default {_default(base, key)!r} is used")
                else:
                    clean[key] = value
        try:
            return cls.from_mapping(clean, base=base), warnings
        except InputDataError as exc:
            names = {k: v for k, v in clean.items() if k in ("belt_id", "belt_type")}
            warnings.append(f"{exc}; the default geometry and cords are used")
            return cls.from_mapping(names, base=base), warnings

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


_KINDS = {**_GEOMETRY_KEYS, **{key: float for key in _CORD_KEYS}}


def _default(base: BeltDescription, key: str):
    return getattr(base.geometry, key) if key in _GEOMETRY_KEYS else getattr(base.cords, _CORD_KEYS[key])


def _number(value, kind, key, error):
    shown = repr(value) if len(repr(value)) <= 40 else repr(value)[:37] + "..."
    if isinstance(value, bool):
        raise error(f"belt key {key} must be a number, got {shown}")
    try:
        number = kind(value) if kind is float else int(str(value).strip())
    except (TypeError, ValueError, OverflowError):
        raise error(f"belt key {key} must be a number, got {shown}") from None
    if kind is float and not math.isfinite(number):
        raise error(f"belt key {key} must be finite, got {shown}")
    low, high, unit, reason = BELT_LIMITS[key]
    if not low <= number <= high:
        raise error(f"belt key {key} = {shown} is outside [{low:g}, {high:g}]{' ' + unit if unit else ''} ({reason})")
    return number




