"""Run a mutant through the real command line and judge the outcome.

:func:`run` starts ``belt-monitor`` in a subprocess with a timeout and an address-space limit
(``resource.setrlimit`` in ``preexec_fn``) and measures its peak resident memory (``os.wait4``:
the process and the children it waited for, e.g. the replay's reading process), through a small
process of its own (:mod:`tests.fuzz.spawner`) so that the measurement does not start at the size
of the process holding the mutants.
:func:`judge` holds the outcome to the properties every mutant must have, and to those of its
``expect`` rule (:class:`tests.fuzz.mutants.Mutant`):

every mutant
    exit status 0, 2 or 3 (never 1, never a traceback); on an error, stderr is one line of at
    most :data:`MAX_ERROR_CHARS` characters; within :data:`TIMEOUT_S` and :data:`MAX_RSS_BYTES`;
    with exit status 0, a replay wrote ``summary.json`` and its windows are plausible (finite
    moduli, times within the recording's, temperatures within their physical range).

``framing`` (bytes of the file damaged)
    **no unreported loss**: either the windows and rejects are exactly those of the intact
    recording, or the summary says ``data_lost: true`` or ``complete: false`` (or the replay
    refused the file, exit status 3). Nothing else is needed to know which bytes carry data:
    damage to bytes that carry none (a message index, the summary section) changes no output.
``reported``
    data certainly went (a chunk removed, a message dropped, a 200 MB message): the summary
    must say so (or the replay refuse the file).
``rejected``
    a message was made impossible (a sample at 1e305, a rate of 1e-300 Hz, a time after 2100,
    a payload that is not JSON): it must be counted (``invalid_messages`` of its topic, so
    ``data_lost: true``) and no accepted window may cover its time span.
``same``
    the ``belt`` metadata record was given unknown keys or impossible values: exit status 0, a
    warning about it, and the description (the defaults, which the fixtures record) used as
    before: the windows are those of the intact recording.
``unsupported``
    every belt channel in an encoding other than json: exit status 3, saying so.
``any``, ``config``
    only the properties of every mutant (the damage can leave a value that could be true, or
    a configuration file that is an error to report).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from monitor.times import times_ns
from tests.helpers import REPO

#: Seconds a mutant may run.
TIMEOUT_S = 60.0
#: Address space of the command (a hard guard: a runaway mutant cannot take the machine).
ADDRESS_SPACE_BYTES = 2 * 2**30
#: Peak resident memory a mutant may use (an intact replay of the fixtures takes about 150 MB).
MAX_RSS_BYTES = 600 * 2**20
#: Longest error line.
MAX_ERROR_CHARS = 500
#: Columns compared with the intact recording's (identification; detection follows from them).
KEY_COLUMNS = ["belt_id", "t_start", "t_end"]
VALUE_COLUMNS = ["frequency_Hz", "amplitude_mm", "offset_mm", "temperature_C", "a0_N", "a1_N", "b1_N",
                 "relaxed_MPa", "storage_MPa", "loss_MPa"]
#: Physical range of a temperature (as the decoder holds it).
TEMPERATURE_RANGE = (-100.0, 400.0)
_BELT_MONITOR = [sys.executable, "-c", "import sys; from pipelines.cli import main; sys.exit(main())"]


@dataclass
class Outcome:
    """What a run of a mutant did."""

    status: int | None  # None: timed out
    stderr: str
    seconds: float
    peak_rss: int
    summary: dict | None = None
    windows: pd.DataFrame | None = None
    rejects: pd.DataFrame | None = None
    violations: list = field(default_factory=list)

    @property
    def loss_reported(self) -> bool:
        if self.status == 3:
            return True
        s = self.summary or {}
        return bool(s.get("data_lost")) or s.get("complete") is False


_local = threading.local()
_spawners: list = []


def _spawner() -> subprocess.Popen:
    """This thread's spawner (:mod:`tests.fuzz.spawner`), started on first use."""
    spawner = getattr(_local, "spawner", None)
    if spawner is None or spawner.poll() is not None:
        spawner = subprocess.Popen([sys.executable, str(Path(__file__).with_name("spawner.py"))], stdin=subprocess.PIPE,
                                   stdout=subprocess.PIPE, text=True)
        _local.spawner = spawner
        _spawners.append(spawner)
    return spawner


def close_spawners() -> None:
    """End the spawners this process started."""
    while _spawners:
        spawner = _spawners.pop()
        if spawner.poll() is None:
            spawner.stdin.close()
            spawner.wait(timeout=30)


def run(argv: list[str], out: Path | None, cwd: Path) -> Outcome:
    """Run ``belt-monitor argv`` (in ``cwd``) and read what it wrote to ``out``."""
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1",
               PYTHONPATH=str(REPO), PYTHONDONTWRITEBYTECODE="1")
    env.pop("COLUMNS", None)
    request = {"argv": [*_BELT_MONITOR, *argv], "cwd": str(cwd), "env": env, "timeout_s": TIMEOUT_S,
               "address_space": ADDRESS_SPACE_BYTES}
    spawner = _spawner()
    spawner.stdin.write(json.dumps(request) + "\n")
    spawner.stdin.flush()
    answer = json.loads(spawner.stdout.readline())
    outcome = Outcome(answer["status"], (cwd / "stderr.txt").read_text(errors="replace"), answer["seconds"],
                      answer["rss"])
    if out is not None and outcome.status == 0 and (out / "summary.json").exists():
        outcome.summary = json.loads((out / "summary.json").read_text())
        if (out / "windows.parquet").exists():
            outcome.windows = pd.read_parquet(out / "windows.parquet")
            outcome.rejects = pd.read_parquet(out / "rejects.parquet")
    return outcome


@dataclass
class Reference:
    """The replay of an intact recording: what a mutant that lost nothing must give."""

    windows: pd.DataFrame
    rejects: pd.DataFrame
    t_first: pd.Timestamp
    t_last: pd.Timestamp

    @classmethod
    def of(cls, outcome: Outcome) -> "Reference":
        if outcome.status != 0 or outcome.windows is None:
            raise RuntimeError(f"the intact recording does not replay: {outcome.stderr}")
        w = outcome.windows
        return cls(_signature(w, VALUE_COLUMNS), _signature(outcome.rejects, ["reason"]), w["t_start"].min(),
                   w["t_end"].max())


def _signature(frame: pd.DataFrame, columns: list[str]) -> pd.DataFrame:
    return frame[KEY_COLUMNS + columns].sort_values(KEY_COLUMNS, kind="stable").reset_index(drop=True)


def same_output(outcome: Outcome, reference: Reference) -> bool:
    """The windows and rejects are exactly those of the intact recording."""
    if outcome.windows is None:
        return False
    return _signature(outcome.windows, VALUE_COLUMNS).equals(reference.windows) and \
        _signature(outcome.rejects, ["reason"]).equals(reference.rejects)


def judge(mutant, outcome: Outcome, reference: Reference | None) -> list[str]:
    """Every property the outcome breaks (empty: the mutant passed)."""
    bad = []
    if outcome.status is None or outcome.status < 0:
        return [f"killed after {outcome.seconds:.0f} s (timeout {TIMEOUT_S:.0f} s or a signal)"]
    if outcome.status not in (0, 2, 3):
        bad.append(f"exit status {outcome.status}: {_last_line(outcome.stderr)}")
    if "Traceback" in outcome.stderr:
        bad.append(f"a traceback on stderr: {_last_line(outcome.stderr)}")
    if outcome.status in (2, 3):
        lines = outcome.stderr.rstrip("\n").split("\n")
        if len(lines) != 1 or len(lines[0]) > MAX_ERROR_CHARS:
            bad.append(f"the error is {len(lines)} line(s), {len(outcome.stderr)} chars: {outcome.stderr[:300]!r}")
    if outcome.peak_rss > MAX_RSS_BYTES:
        bad.append(f"peak memory {outcome.peak_rss / 2**20:.0f} MB > {MAX_RSS_BYTES / 2**20:.0f} MB")
    if outcome.seconds > TIMEOUT_S:
        bad.append(f"took {outcome.seconds:.0f} s")
    if mutant.command != "replay":
        return bad
    if outcome.status == 0 and outcome.summary is None:
        bad.append("exit status 0 without summary.json")
        return bad
    if outcome.windows is not None and reference is not None:
        bad += _implausible(outcome.windows, reference)
    expect = mutant.expect
    if expect == "framing" and outcome.status == 0 and not outcome.loss_reported and not same_output(outcome, reference):
        bad.append(_unreported(outcome, reference))
    elif expect == "reported" and not outcome.loss_reported:
        bad.append("data certainly lost, but summary.json says complete and no data lost")
    elif expect == "rejected":
        bad += _rejected(mutant, outcome)
    elif expect == "same":
        if outcome.status != 0:
            bad.append(f"metadata damage refused the recording: {_last_line(outcome.stderr)}")
        elif not same_output(outcome, reference):
            bad.append("metadata damage changed the windows (the default was not used)")
        elif not any("metadata" in w for w in outcome.summary.get("warnings", [])):
            bad.append("metadata damage without a warning")
    elif expect == "unsupported":
        if outcome.status != 3 or "not supported" not in outcome.stderr:
            bad.append(f"belt channels in cdr: status {outcome.status}, {_last_line(outcome.stderr)!r}")
    return bad


def _unreported(outcome: Outcome, reference: Reference) -> str:
    w = _signature(outcome.windows, VALUE_COLUMNS)
    keys = set(map(tuple, w[KEY_COLUMNS].astype(str).values))
    ref = set(map(tuple, reference.windows[KEY_COLUMNS].astype(str).values))
    return (f"unreported loss: complete and no data lost, but {len(ref - keys)} window(s) missing and "
            f"{len(keys - ref)} new or changed ({len(w)} against {len(reference.windows)})")


def _implausible(windows: pd.DataFrame, reference: Reference) -> list[str]:
    """Accepted windows that cannot come from the recording: beyond its time span, impossible values."""
    bad = []
    if windows.empty:
        return bad
    day = pd.Timedelta(days=1)
    if windows["t_start"].min() < reference.t_first - day or windows["t_end"].max() > reference.t_last + day:
        bad.append(f"windows outside the recording's time span: {windows['t_start'].min()} .. {windows['t_end'].max()}")
    for column in ("storage_MPa", "relaxed_MPa", "loss_MPa", "amplitude_mm", "a0_N"):
        values = windows[column].to_numpy(dtype=float)
        if not np.all(np.isfinite(values)) or np.max(np.abs(values)) > 1e7:
            bad.append(f"accepted window with {column} = {values[np.argmax(np.abs(np.nan_to_num(values, nan=np.inf)))]!r}")
    temperature = windows["temperature_C"].to_numpy(dtype=float)
    finite = temperature[np.isfinite(temperature)]
    if finite.size and (finite.min() < TEMPERATURE_RANGE[0] or finite.max() > TEMPERATURE_RANGE[1]):
        bad.append(f"accepted window with temperature {finite.min()!r} .. {finite.max()!r} degC")
    return bad


def _rejected(mutant, outcome: Outcome) -> list[str]:
    if outcome.status == 3:
        return []
    if outcome.status != 0:
        return []  # already a violation
    bad = []
    s = outcome.summary
    if not s.get("data_lost"):
        bad.append("an impossible message was not counted (data_lost is false)")
    invalid = s.get("invalid_messages", {})
    if not invalid and not s.get("losses"):
        bad.append("an impossible message is in neither invalid_messages nor losses")
    if mutant.span is not None and outcome.windows is not None and mutant.span[0] in ("tension", "displacement"):
        _, t0, t1 = mutant.span
        w = outcome.windows
        start, end = times_ns(w["t_start"]), times_ns(w["t_end"])
        covering = np.flatnonzero((start <= t1) & (end > t0))  # t_end is the instant after the last sample
        if covering.size:
            bad.append(f"{covering.size} accepted window(s) cover the impossible message ({mutant.what})")
    return bad


def _last_line(text: str) -> str:
    lines = [line for line in text.strip().splitlines() if line.strip()]
    return lines[-1][:300] if lines else ""
