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
    file = "alerts.jsonl"               # new alerts appended here (every alert, latest record,
                                        # is also in <store>/alerts.jsonl)
    command = "notify-planner"          # run once per new alert (a shell command, in the spec's
                                        # directory): the alert's JSON on stdin, BELT_ID,
                                        # ALERT_LEVEL, ALERT_CAUSE in the environment

Relative paths are resolved against the directory of the spec file.
"""
from __future__ import annotations

import glob
from dataclasses import dataclass, field
from pathlib import Path

from monitor.errors import ConfigError
from monitor.iotools.config import read_toml
from monitor.physics.description import BELT_KEYS, BeltDescription
from pipelines.engines import ENGINES

__all__ = ["JobSpec", "BeltJobConfig", "load_job_spec"]

_JOB_KEYS = {"name", "inputs", "store", "settle_s", "engine", "scheduler", "workers"}
_ALERT_KEYS = {"file", "command"}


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

    def input_files(self) -> list[Path]:
        """Every ``*.mcap`` matched by the inputs, sorted by path."""
        found: set[Path] = set()
        for pattern in self.inputs:
            p = Path(pattern)
            if p.is_dir():
                found.update(q for q in p.rglob("*.mcap") if q.is_file())
            else:
                found.update(Path(q) for q in glob.glob(pattern, recursive=True) if Path(q).is_file())
        return sorted(found)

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
    unknown = set(data) - {"job", "belts", "alerts"}
    if unknown:
        raise ConfigError(f"{path}: unknown table(s) {', '.join(sorted(unknown))}; expected [job], [belts.<id>], [alerts]")
    job = data.get("job")
    if not isinstance(job, dict):
        raise ConfigError(f"{path}: a [job] table is required")
    _no_unknown(job, _JOB_KEYS, f"{path} [job]")
    for key in ("name", "inputs", "store"):
        if key not in job:
            raise ConfigError(f"{path} [job]: '{key}' is required")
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
    for belt_id, values in data.get("belts", {}).items():
        if not isinstance(values, dict):
            raise ConfigError(f"{path}: [belts.{belt_id}] must be a table")
        values = dict(values)
        baseline = values.pop("baseline", None)
        _no_unknown(values, set(BELT_KEYS) - {"belt_id"}, f"{path} [belts.{belt_id}]")
        BeltDescription.from_mapping(values, error=ConfigError)  # validate now, apply per recording
        belts[str(belt_id)] = BeltJobConfig(_resolve(base, baseline) if baseline else None, values)

    alerts = data.get("alerts", {})
    _no_unknown(alerts, _ALERT_KEYS, f"{path} [alerts]")
    return JobSpec(
        name=str(job["name"]),
        inputs=tuple(str(_resolve(base, i)) for i in inputs),
        store=_resolve(base, job["store"]),
        settle_s=float(settle),
        engine=engine,
        scheduler=str(job.get("scheduler", "")),
        workers=workers,
        belts=belts,
        alerts_file=_resolve(base, alerts["file"]) if "file" in alerts else None,
        alert_command=alerts.get("command"),
        source=path,
    )


def _resolve(base: Path, value: str) -> Path:
    p = Path(str(value)).expanduser()
    return p if p.is_absolute() else base / p


def _no_unknown(table: dict, known: set, where: str) -> None:
    unknown = set(table) - known
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}; known: {', '.join(sorted(known))}")
