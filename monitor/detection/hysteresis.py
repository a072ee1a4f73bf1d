"""Alert levels with hysteresis: a channel's score becomes a level that neither flaps nor jumps.

Each of the detector's three channels (the condition risk, data quality and domain) moves
through :data:`LEVELS` by :func:`step_level`, one bin at a time. With the condition channel's
defaults (:class:`Hysteresis`): an alert is raised when the risk reaches the watch threshold
(0.25) after ``persist_enter`` consecutive bins (2) at or above the watch's exit threshold
(0.15), at the level the risk then reaches (entry thresholds 0.25, 0.5, 0.75); a raised alert
escalates when the risk reaches a higher threshold (``persist_escalate``, 1 bin). A level is
left only after ``persist_leave`` consecutive bins (3) below a lower exit threshold (0.15, 0.4,
0.65). A single bad bin cannot raise an alert, and a noisy risk near a threshold does not flap.
"""
from __future__ import annotations

from dataclasses import dataclass

from monitor.detection.codec import PlainData

__all__ = ["LEVELS", "Hysteresis", "LevelState", "step_level", "step_levels"]

#: Alert levels, in increasing severity.
LEVELS = ("ok", "watch", "warning", "alarm")


@dataclass(frozen=True)
class Hysteresis:
    """Entry and exit thresholds of alert levels 1..n, with persistence.

    Parameters
    ----------
    enter : tuple of float
        Score at or above which level ``i + 1`` may be entered (increasing).
    leave : tuple of float
        Score below which level ``i + 1`` may be left (each below its entry threshold).
    persist_enter : int
        An alert is raised from ``ok`` only after this many consecutive bins at or above the
        lowest *exit* threshold (the evidence has been building), the last of them at or
        above the lowest entry threshold; it is raised at the level the score then reaches
        (held for ``persist_escalate`` bins).
    persist_leave : int
        Consecutive bins below the exit threshold before the level is left.
    persist_escalate : int
        Consecutive bins at or above a higher entry threshold before a raised alert
        escalates to it.
    """

    enter: tuple[float, ...] = (0.25, 0.5, 0.75)
    leave: tuple[float, ...] = (0.15, 0.4, 0.65)
    persist_enter: int = 2
    persist_leave: int = 3
    persist_escalate: int = 1

    def __post_init__(self) -> None:
        if len(self.enter) != len(self.leave) or not 1 <= len(self.enter) <= 3:
            raise ValueError("enter and leave need one threshold per level (1 to 3 levels)")
        if any(b <= a for a, b in zip(self.enter, self.enter[1:])):
            raise ValueError("entry thresholds must increase")
        if any(lv >= en for lv, en in zip(self.leave, self.enter)):
            raise ValueError("each exit threshold must lie below its entry threshold")
        if min(self.persist_enter, self.persist_leave, self.persist_escalate) < 1:
            raise ValueError("persistence must be at least one bin")

    @property
    def max_level(self) -> int:
        """Highest level this channel can reach."""
        return len(self.enter)


@dataclass(frozen=True)
class LevelState(PlainData):
    """Current level of one channel and its persistence counters.

    Attributes
    ----------
    level : int
        Index into :data:`LEVELS`.
    enter_counts : tuple of int
        Consecutive bins at or above each entry threshold.
    leave_count : int
        Consecutive bins below the exit threshold of the current level.
    armed_count : int
        Consecutive bins at or above the lowest exit threshold.
    """

    level: int = 0
    enter_counts: tuple[int, ...] = ()
    leave_count: int = 0
    armed_count: int = 0


def step_level(state: LevelState, score: float, hysteresis: Hysteresis) -> LevelState:
    """Advance one channel by one bin.

    Parameters
    ----------
    state : LevelState
    score : float
        The bin's risk (or data-quality or domain score).
    hysteresis : Hysteresis

    Returns
    -------
    LevelState
    """
    return step_levels(state, [score], hysteresis)[1]


def step_levels(state: LevelState, scores, hysteresis: Hysteresis,
                highest: int | None = None) -> tuple[list[int], LevelState]:
    """Advance one channel by a run of bins, bin after bin, in plain Python.

    Parameters
    ----------
    state : LevelState
    scores : iterable of float
        The bins' scores, in time order.
    hysteresis : Hysteresis
    highest : int, optional
        A cap on the level after every step (the state carries the capped level on).

    Returns
    -------
    levels : list of int
        The level after each bin.
    state : LevelState
        After the last bin (``state`` itself without any).
    """
    n = hysteresis.max_level
    enter, leave_at = hysteresis.enter, hysteresis.leave
    persist_enter, persist_leave, persist_escalate = (hysteresis.persist_enter, hysteresis.persist_leave,
                                                      hysteresis.persist_escalate)
    counts = list(state.enter_counts or (0,) * n)
    level, leave, armed = state.level, state.leave_count, state.armed_count
    levels = []
    for score in scores:
        counts = [c + 1 if score >= enter[i] else 0 for i, c in enumerate(counts)]
        armed = armed + 1 if score >= leave_at[0] else 0
        previous_leave, leave = leave, 0
        risen = 0
        if level > 0 or armed >= persist_enter:
            for i in range(n):
                if counts[i] >= persist_escalate:
                    risen = i + 1
        if risen > level:
            level = risen
        elif level > 0 and score < leave_at[level - 1]:
            leave = previous_leave + 1
            if leave >= persist_leave:
                level = max([i + 1 for i in range(level - 1) if score >= leave_at[i]], default=0)
                leave = 0
        if highest is not None:
            level = min(level, highest)
        levels.append(level)
    if not levels:
        return levels, state
    return levels, LevelState(level, tuple(counts), leave, armed)
