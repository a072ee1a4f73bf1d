"""One exception hierarchy for the project.

Every class also derives from a builtin, so callers may catch either the precise
type or the general one (``except ValueError`` still works).

The command line maps :class:`InputDataError` to exit status 3 and prints its
message as one line; anything else that escapes is exit status 1.
"""
from __future__ import annotations


class MonitorError(Exception):
    """Root of every error raised on purpose by ``monitor``."""


class InputDataError(MonitorError, ValueError):
    """Input data cannot be used (missing columns, too short, not MCAP, ...).

    The message is a single line meant for the person who supplied the data.
    """


class ConfigError(MonitorError, ValueError):
    """A configuration (TOML, scenario, job spec, option) is invalid."""


class NotFittedError(MonitorError, ValueError, AttributeError):
    """An estimator was used before ``fit``."""


class JobLockedError(MonitorError, RuntimeError):
    """Another run already holds the job's lock."""
