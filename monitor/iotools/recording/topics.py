"""Which MCAP topic carries which channel of which belt.

By default the contract's names are recognised: ``/belt/<belt_id>/tension`` (N),
``/belt/<belt_id>/displacement`` (mm) and ``/belt/<belt_id>/temperature`` (degC). Other
names are reached through a mapping ``{topic: (belt_id, channel)}``, given in Python or in a
TOML file::

    [topics]
    "/plc/line7/loadcell" = "line7/tension"
    "/plc/line7/lvdt" = "line7/displacement"

Every other topic is ignored and listed in the report.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

from monitor.errors import ConfigError
from monitor.iotools.config import read_toml

__all__ = ["CHANNELS", "TopicMap", "load_topic_map"]

#: The channels of a belt, in the units of the contract.
CHANNELS = ("tension", "displacement", "temperature")

_DEFAULT = re.compile(r"^/belt/([^/]+)/(tension|displacement|temperature)$")


@dataclass(frozen=True)
class TopicMap:
    """Topic names to ``(belt_id, channel)``.

    Parameters
    ----------
    mapping : dict
        Explicit ``{topic: (belt_id, channel)}``; consulted before the default names.
    use_defaults : bool
        Also recognise ``/belt/<belt_id>/<channel>``.
    """

    mapping: Mapping[str, tuple[str, str]] = field(default_factory=dict)
    use_defaults: bool = True

    def __post_init__(self) -> None:
        clean = {}
        for topic, target in dict(self.mapping).items():
            if isinstance(target, str):
                target = _split_target(target, topic)
            belt_id, channel = target
            if channel not in CHANNELS:
                raise ConfigError(f"topic {topic!r}: channel must be one of {', '.join(CHANNELS)}, got {channel!r}")
            if not belt_id:
                raise ConfigError(f"topic {topic!r}: empty belt id")
            clean[str(topic)] = (str(belt_id), channel)
        object.__setattr__(self, "mapping", clean)

    def lookup(self, topic: str) -> tuple[str, str] | None:
        """``(belt_id, channel)`` of a topic, or ``None`` when it is not a belt channel."""
        target = self.mapping.get(topic)
        if target is not None:
            return target
        if self.use_defaults:
            match = _DEFAULT.match(topic)
            if match:
                return match.group(1), match.group(2)
        return None


def _split_target(target: str, topic: str) -> tuple[str, str]:
    belt_id, sep, channel = target.rpartition("/")
    if not sep:
        raise ConfigError(f"topic {topic!r}: target must be 'belt_id/channel', got {target!r}")
    return belt_id, channel


def load_topic_map(path: str | Path) -> TopicMap:
    """Read a ``[topics]`` table from a TOML file (see the module docstring)."""
    path = Path(path)
    data = read_toml(path, "topic map")
    unknown = set(data) - {"topics", "use_defaults"}
    if unknown:
        raise ConfigError(f"{path}: unknown key(s) {', '.join(sorted(unknown))}; expected [topics]")
    topics = data.get("topics", {})
    if not isinstance(topics, dict) or not all(isinstance(v, str) for v in topics.values()):
        raise ConfigError(f"{path}: [topics] must map topic names to 'belt_id/channel' strings")
    return TopicMap(topics, bool(data.get("use_defaults", True)))
