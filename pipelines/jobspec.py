"""Job specifications for scheduled monitoring (``belt-monitor job run JOB.toml``).

A job spec is a TOML file (examples in ``pipelines/examples/``)::

    [job]
    name = "mine-a-conveyors"
    inputs = ["/data/loggers/*.mcap"]   # globs, or folders (every *.mcap below them)
    store = "/data/belt-monitor/store"  # results store (partitioned Parquet)
    settle_s = 300                      # leave files modified less than this long ago
    engine = "local"                    # or "dask"
    scheduler = ""                      # dask scheduler address; empty: a local cluster
    workers = 2                         # workers of that local cluster

    [belts.B1]                          # per belt, all optional
    baseline = "baselines/B1.json"      # the belt's own baseline (else the paper's laws)
    gauge_length_mm = 1000              # belt description overrides (docs/contract.md keys)

    [alerts]
    file = "alerts.jsonl"               # new alerts appended here (every alert's latest record
                                        # is also in the store: ResultsStore.alerts())
    command = "notify-planner"          # run once per new alert (a shell command, in the spec's
                                        # directory): the alert's JSON on stdin, BELT_ID,
                                        # ALERT_LEVEL, ALERT_CAUSE in the environment

    [compaction]                        # after each run, in the same lock (belt-monitor store compact)
    parts = 24                          # merge a partition the run wrote (a belt's month of windows,
                                        # rejects or bins; a belt's alerts) once it holds this many
                                        # files; 0: never (default 24)
    max_file_mb = 512                   # rows per compacted file, in MiB in memory (default 512)

Relative paths are resolved against the directory of the spec file.
"""
from __future__ import annotations

import contextlib
import glob
import os
import stat
from dataclasses import dataclass, field
from pathlib import Path

from monitor.errors import ConfigError
from monitor.iotools.config import read_toml
from monitor.physics.description import BELT_KEYS, BeltDescription
from monitor.store.layout import belt_id_problem
from pipelines.engines import ENGINES

__all__ = ["JobSpec", "BeltJobConfig", "load_job_spec", "COMPACT_PARTS"]

_JOB_KEYS = {"name", "inputs", "store", "settle_s", "engine", "scheduler", "workers"}
_ALERT_KEYS = {"file", "command"}
_COMPACTION_KEYS = {"parts", "max_file_mb"}
#: Default of ``[compaction] parts``: a store's current month stays at most this many files per belt and kind.
COMPACT_PARTS = 24


@dataclass(frozen=True)
class BeltJobConfig:
    """What a job knows of one belt beyond its recordings.

    Attributes
    ----------
    baseline : Path or None
    overrides : dict
        Belt description keys to apply over the recording's ``belt`` metadata.
    """

    baseline: Path | None = None
    overrides: dict = field(default_factory=dict)


@dataclass(frozen=True)
class JobSpec:
    """A parsed, validated job spec (see the module docstring for the format)."""

    name: str
    inputs: tuple[str, ...]
    store: Path
    settle_s: float = 0.0
    engine: str = "local"
    scheduler: str = ""
    workers: int = 2
    belts: dict = field(default_factory=dict)
    alerts_file: Path | None = None
    alert_command: str | None = None
    source: Path | None = None
    compact_parts: int = COMPACT_PARTS
    compact_max_file_mb: float = 512.0

    def input_files(self) -> list[Path]:
        """Every ``*.mcap`` matched by the inputs, sorted by path."""
        return [Path(path) for path, _, _ in self.input_listing()]

    def input_listing(self) -> list[tuple[str, os.stat_result, bool]]:
        """``(path, stat, is_symlink)`` of every ``*.mcap`` matched by the inputs, sorted by path.

        Folders are walked with ``os.scandir``: one ``stat`` per file, and plain strings, however
        many files there are.
        """
        found: dict[str, tuple] = {}
        for pattern in self.inputs:
            if os.path.isdir(pattern):
                found.update((path, (st, link)) for path, st, link in _walk(pattern))
                continue
            for q in glob.glob(pattern, recursive=True):
                with contextlib.suppress(OSError):
                    st = os.stat(q)
                    if stat.S_ISREG(st.st_mode):
                        found[os.path.normpath(q)] = (st, os.path.islink(q))
        return [(path, st, link) for path, (st, link) in sorted(found.items())]

    def belt(self, belt_id: str) -> BeltJobConfig:
        """The job's configuration of one belt (empty when it has none)."""
        return self.belts.get(belt_id, BeltJobConfig())


def load_job_spec(path: str | Path) -> JobSpec:
    """Read and validate a job spec.

    Raises
    ------
    ConfigError
        Missing file, bad TOML, unknown keys, wrong types.
    """
    path = Path(path)
    data = read_toml(path, "job spec")
    base = path.resolve().parent
    unknown = set(data) - {"job", "belts", "alerts", "compaction"}
    if unknown:
        raise ConfigError(f"{path}: unknown table(s) {', '.join(sorted(unknown))}; "
                          "expected [job], [belts.<id>], [alerts], [compaction]")
    job = data.get("job")
    if not isinstance(job, dict):
        raise ConfigError(f"{path}: a [job] table is required")
    _no_unknown(job, _JOB_KEYS, f"{path} [job]")
    for key in ("name", "inputs", "store"):
        if key not in job:
            raise ConfigError(f"{path} [job]: '{key}' is required")
    for key in ("name", "store", "scheduler"):
        if key in job and not (isinstance(job[key], str) and (job[key] or key == "scheduler")):
            raise ConfigError(f"{path} [job]: '{key}' must be a non-empty string, got {job[key]!r}"[:300])
    store = _resolve(base, job["store"])
    if store.exists() and not store.is_dir():
        raise ConfigError(f"{path} [job]: store {store} exists and is not a directory; give a directory for the "
                          "results store")
    inputs = job["inputs"]
    if isinstance(inputs, str):
        inputs = [inputs]
    if not (isinstance(inputs, list) and inputs and all(isinstance(i, str) for i in inputs)):
        raise ConfigError(f"{path} [job]: 'inputs' must be a glob/folder or a list of them")
    engine = job.get("engine", "local")
    if engine not in ENGINES:
        raise ConfigError(f"{path} [job]: engine must be one of {', '.join(ENGINES)}, got {engine!r}")
    settle, workers = job.get("settle_s", 0.0), job.get("workers", 2)
    if not isinstance(settle, (int, float)) or settle < 0:
        raise ConfigError(f"{path} [job]: settle_s must be a number >= 0")
    if not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"{path} [job]: workers must be an integer >= 1")

    belts = {}
    if not isinstance(data.get("belts", {}), dict):
        raise ConfigError(f"{path}: [belts.<id>] tables are expected under 'belts'")
    for belt_id, values in data.get("belts", {}).items():
        if belt_id_problem(belt_id) is not None:
            raise ConfigError(f"{path} [belts]: {belt_id_problem(belt_id)}")
        if not isinstance(values, dict):
            raise ConfigError(f"{path}: [belts.{belt_id}] must be a table")
        values = dict(values)
        baseline = values.pop("baseline", None)
        if baseline is not None and not (isinstance(baseline, str) and baseline):
            raise ConfigError(f"{path} [belts.{belt_id}]: baseline must be a path (a string), got {baseline!r}"[:300])
        _no_unknown(values, set(BELT_KEYS) - {"belt_id"}, f"{path} [belts.{belt_id}]")
        BeltDescription.from_mapping(values, error=ConfigError)  # validate now, apply per recording
        belts[str(belt_id)] = BeltJobConfig(_resolve(base, baseline) if baseline else None, values)

    alerts = data.get("alerts", {})
    if not isinstance(alerts, dict):
        raise ConfigError(f"{path}: [alerts] must be a table")
    _no_unknown(alerts, _ALERT_KEYS, f"{path} [alerts]")
    command = alerts.get("command")
    if command is not None and not (isinstance(command, str) and command.strip()):
        raise ConfigError(f"{path} [alerts]: command must be a non-empty string (a shell command), got {command!r}"[:300])
    if "file" in alerts and not (isinstance(alerts["file"], str) and alerts["file"]):
        raise ConfigError(f"{path} [alerts]: file must be a path (a string), got {alerts['file']!r}"[:300])
    compaction = data.get("compaction", {})
    if not isinstance(compaction, dict):
        raise ConfigError(f"{path}: [compaction] must be a table")
    _no_unknown(compaction, _COMPACTION_KEYS, f"{path} [compaction]")
    parts, max_mb = compaction.get("parts", COMPACT_PARTS), compaction.get("max_file_mb", 512.0)
    if not isinstance(parts, int) or isinstance(parts, bool) or parts < 0 or parts == 1:
        raise ConfigError(f"{path} [compaction]: parts must be 0 (never) or an integer >= 2")
    if not isinstance(max_mb, (int, float)) or isinstance(max_mb, bool) or max_mb <= 0:
        raise ConfigError(f"{path} [compaction]: max_file_mb must be a number > 0")
    return JobSpec(
        name=str(job["name"]),
        inputs=tuple(str(_resolve(base, i)) for i in inputs),
        store=store,
        settle_s=float(settle),
        engine=engine,
        scheduler=str(job.get("scheduler", "")),
        workers=workers,
        belts=belts,
        alerts_file=_resolve(base, alerts["file"]) if "file" in alerts else None,
        alert_command=command,
        source=path,
        compact_parts=parts,
        compact_max_file_mb=float(max_mb),
    )


def _walk(folder: str):
    """``(path, stat, is_symlink)`` of every regular ``*.mcap`` file below ``folder`` (symlinked folders not followed)."""
    stack = [os.path.normpath(folder)]
    while stack:
        try:
            entries = list(os.scandir(stack.pop()))
        except OSError:  # gone or unreadable since it was listed
            continue
        for entry in entries:
            try:
                if entry.is_dir(follow_symlinks=False):
                    stack.append(entry.path)
                elif entry.name.endswith(".mcap"):
                    st = entry.stat()
                    if stat.S_ISREG(st.st_mode):
                        yield entry.path, st, entry.is_symlink()
            except OSError:
                continue


def _resolve(base: Path, value: str) -> Path:
    p = Path(str(value)).expanduser()
    return p if p.is_absolute() else base / p


def _no_unknown(table: dict, known: set, where: str) -> None:
    unknown = set(table) - known
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}; known: {', '.join(sorted(known))}")
