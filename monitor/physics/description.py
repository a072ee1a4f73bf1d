"""Belt descriptions: MCAP ``belt`` metadata, TOML files and command-line overrides.

Keys (all strings in MCAP metadata, CONTRACT.md): ``belt_id``, ``belt_type``,
``gauge_length_mm``, ``width_mm``, ``thickness_mm``, ``cord_count``, ``cord_diameter_mm``,
``cord_E_f_MPa``, ``cord_eta_f_MPa_s``. A missing key takes the ST1600 specimen default.

A TOML file may hold one ``[belt]`` table, and per-belt overrides in ``[belts.<belt_id>]``.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

from monitor.errors import ConfigError, InputDataError
from monitor.physics.model import Belt, BeltGeometry, KelvinCords, StandardLinearSolid, SECTION4_RUBBER

__all__ = ["BeltDescription", "load_belt_file", "read_toml", "BELT_KEYS"]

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


def read_toml(path: str | Path, what: str) -> dict:
    """The tables of a TOML file; a missing or malformed file is one :class:`ConfigError` line.

    Parameters
    ----------
    path : path
    what : str
        What the file is, for the message (``"belt file"``, ``"job spec"``...).
    """
    path = Path(path)
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{what} not found: {path}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read {what} {path}: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None


def load_belt_file(path: str | Path) -> tuple[BeltDescription | None, dict[str, dict]]:
    """Read a belt TOML file.

    Returns
    -------
    default : BeltDescription or None
        From the ``[belt]`` table, if any.
    overrides : dict
        ``{belt_id: raw values}`` from ``[belts.<id>]`` tables, to apply over what a
        recording says.
    """
    path = Path(path)
    data = read_toml(path, "belt file")
    default = None
    if "belt" in data:
        default = BeltDescription.from_mapping(data["belt"], error=ConfigError)
    overrides = {}
    for belt_id, values in data.get("belts", {}).items():
        if not isinstance(values, dict):
            raise ConfigError(f"{path}: [belts.{belt_id}] must be a table")
        BeltDescription.from_mapping(values, error=ConfigError)  # validate now
        overrides[str(belt_id)] = dict(values)
    unknown = set(data) - {"belt", "belts"}
    if unknown:
        raise ConfigError(f"{path}: unknown table(s) {', '.join(sorted(unknown))}; expected [belt] and [belts.<id>]")
    return default, overrides
