"""Configuration files (TOML): one reader with one-line errors, and belt description files.

A belt file holds one ``[belt]`` table (the description of belts a recording does not
describe) and per-belt overrides in ``[belts.<belt_id>]``, with the keys of
:class:`monitor.physics.description.BeltDescription`.
"""
from __future__ import annotations

import tomllib
from pathlib import Path

from monitor.errors import ConfigError
from monitor.physics.description import BeltDescription

__all__ = ["read_toml", "load_belt_file"]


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
        raise ConfigError(f"{path}: not valid TOML ({str(exc)[:200]})") from None
    except RecursionError:
        raise ConfigError(f"{path}: not valid TOML (nested too deeply)") from None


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
    unknown = sorted(set(data) - {"belt", "belts"})
    if unknown:
        shown = ", ".join(repr(k[:40]) for k in unknown[:3]) + (", ..." if len(unknown) > 3 else "")
        raise ConfigError(f"{path}: unknown table(s) {shown}; expected [belt] and [belts.<id>]")
    default = None
    if "belt" in data:
        if not isinstance(data["belt"], dict):
            raise ConfigError(f"{path}: [belt] must be a table")
        default = _description(path, "[belt]", data["belt"])
    belts = data.get("belts", {})
    if not isinstance(belts, dict):
        raise ConfigError(f"{path}: [belts] must be a table of [belts.<id>] tables")
    overrides = {}
    for belt_id, values in belts.items():
        if not isinstance(values, dict):
            raise ConfigError(f"{path}: [belts.{belt_id[:40]}] must be a table")
        _description(path, f"[belts.{belt_id[:40]}]", values)  # validate now
        overrides[str(belt_id)] = dict(values)
    return default, overrides


def _description(path: Path, table: str, values: dict) -> BeltDescription:
    try:
        return BeltDescription.from_mapping(values, error=ConfigError)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {table}: {exc}") from None
