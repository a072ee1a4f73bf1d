"""Files of detection: baselines (``belt-monitor baseline fit``) and the detector's state.

Both are versioned JSON (no pickle); every problem reading one is one
:class:`~monitor.errors.InputDataError` line naming the file.
"""
from __future__ import annotations

import json
from pathlib import Path

from monitor.detection import DetectorState, baselines_from_json, baselines_to_json
from monitor.errors import InputDataError
from monitor.iotools.files import atomic_write_text

__all__ = ["read_baselines", "write_baselines", "read_state", "write_state"]


def _read_text(path: Path, what: str) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputDataError(f"{what} not found: {path}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputDataError(f"cannot read {what} {path}: {exc}") from None


def read_baselines(path: str | Path) -> dict:
    """``{belt_id: LearnedBaseline}`` from a baseline JSON file.

    Raises
    ------
    InputDataError
        When the file is missing or not a baseline.
    """
    path = Path(path)
    text = _read_text(path, "baseline file")
    try:
        return baselines_from_json(text)
    except InputDataError as exc:
        raise InputDataError(f"{path}: {exc}") from None


def write_baselines(path: str | Path, baselines) -> Path:
    """Write learned baselines as one JSON file (atomically); return its path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return atomic_write_text(path, baselines_to_json(baselines) + "\n")


def read_state(path: str | Path) -> DetectorState:
    """A detector state written by :func:`write_state` (``detection_state.json``).

    Raises
    ------
    InputDataError
        When the file is missing, unreadable, not JSON or not a detector state (one line).
    """
    path = Path(path)
    text = _read_text(path, "detector state")
    try:
        return DetectorState.from_dict(json.loads(text))
    except json.JSONDecodeError as exc:
        raise InputDataError(f"{path}: detector state is not valid JSON ({exc.msg})") from None
    except InputDataError as exc:
        raise InputDataError(f"{path}: {exc}") from None


def write_state(path: str | Path, state: DetectorState) -> Path:
    """Write a detector state (atomically); return its path."""
    return atomic_write_text(Path(path), json.dumps(state.to_dict(), indent=1) + "\n")
