"""Learning belts' own baselines from commissioning data (``belt-monitor baseline fit``).

:func:`fit_baselines_from_recordings` identifies healthy commissioning recordings (the replay's
core, without detection: :func:`monitor.identification.stream.identify_frames`) and learns each
belt's baseline from its windows, rejects and the description they were identified with;
:func:`fit_baselines` does the same from frames already at hand (e.g. a replay's
``windows.parquet``). Storing them is :func:`monitor.iotools.detection_files.write_baselines`.
"""
from __future__ import annotations

import pandas as pd

from monitor.detection import DetectionParameters, fit_baseline
from monitor.errors import InputDataError
from monitor.identification.stream import identify_frames
from monitor.iotools.recording import read_recordings
from monitor.physics.description import BeltDescription

__all__ = ["fit_baselines", "fit_baselines_from_recordings"]


def fit_baselines(windows: pd.DataFrame, rejects: pd.DataFrame | None = None, descriptions=None, belt_ids=None,
                  bin_s: float | None = None, created_utc: str | None = None) -> dict:
    """Learn the baseline of every belt in healthy commissioning windows.

    Parameters
    ----------
    windows : DataFrame
        Accepted windows (``windows.parquet``) of one or several belts.
    rejects : DataFrame, optional
        Their rejects (for each belt's reference reject fraction).
    descriptions : mapping, optional
        ``{belt_id: BeltDescription}``; a belt without one is taken for the ST1600 specimen.
    belt_ids : sequence of str, optional
        Only these belts (default every belt in ``windows``).
    bin_s : float, optional
        Width of the time bins, s; default the detector's (:class:`monitor.detection.DriftParameters`).
    created_utc : str, optional
        Creation time to record (default now).

    Returns
    -------
    dict
        ``{belt_id: LearnedBaseline}``, in the order of ``belt_ids`` (default sorted).

    Raises
    ------
    InputDataError
        No windows, a requested belt missing, or a belt's data not enough for a baseline.
    """
    if windows is None or windows.empty or "belt_id" not in windows:
        raise InputDataError("no accepted windows in the input: nothing to learn a baseline from")
    bin_s = DetectionParameters().drift.bin_s if bin_s is None else bin_s
    found = sorted(pd.unique(windows["belt_id"].astype(str)))
    wanted = list(belt_ids) if belt_ids else found
    missing = sorted(set(wanted) - set(found))
    if missing:
        raise InputDataError(f"belt(s) {', '.join(missing)} not in the input; found {', '.join(found)}")
    descriptions = descriptions or {}
    baselines = {}
    for belt_id in wanted:
        w = windows[windows["belt_id"].astype(str) == belt_id]
        r = rejects[rejects["belt_id"].astype(str) == belt_id] if rejects is not None and len(rejects) else None
        belt = descriptions.get(belt_id) or BeltDescription(belt_id=belt_id)
        baselines[belt_id] = fit_baseline(w, belt=belt, rejects=r, bin_s=bin_s, created_utc=created_utc)
    return baselines


def fit_baselines_from_recordings(paths, belt_file=None, created_utc: str | None = None, *, belt_ids=None,
                                  bin_s: float | None = None) -> dict:
    """Identify healthy commissioning recordings and learn each belt's baseline (:func:`fit_baselines`).

    Each belt's description is the one its windows were identified with (the recording's
    ``belt`` metadata with ``belt_file`` over it, as in a replay).

    Parameters
    ----------
    paths : sequence of path
        MCAP recordings of healthy operation covering the belts' operating range.
    belt_file : path, optional
        Belt descriptions overriding the recordings' (``[belt]``, ``[belts.<id>]``).
    created_utc : str, optional
        Creation time to record (default now).
    belt_ids : sequence of str, optional
        Only these belts.
    bin_s : float, optional
        Width of the time bins, s; default the detector's.

    Returns
    -------
    dict
        ``{belt_id: LearnedBaseline}``.
    """
    frames = identify_frames(read_recordings(paths, belt_file=belt_file))
    return fit_baselines(frames.windows, frames.rejects, frames.descriptions, belt_ids, bin_s, created_utc)
