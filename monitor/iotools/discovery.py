"""Readers for the discovery workflow: lab CSV, sweep CSV, MCAP recordings, model files.

Lab CSV (docs/contract.md)
    Header ``time_s, displacement_mm, tension_N``, optional ``temperature_C`` and ``run``, read
    with the helpers of :mod:`monitor.iotools.lab_csv` (the ``identify`` reader). Rows of one ``run``
    value form one run (in time order); without a ``run`` column the file is one run. A gap
    longer than two sample intervals ends a run (the segment rule of docs/contract.md), so each part
    becomes a run of its own. Times may jitter about a uniform grid by half the resolution
    they are printed with and :data:`~monitor.discovery.data.TIME_JITTER_FRACTION` of the step
    (:class:`~monitor.discovery.data.Run`).

Sweep CSV (docs/contract.md)
    Header ``frequency_Hz, temperature_C, storage_MPa, loss_MPa``, optional ``amplitude_mm``;
    a second header row of units is tolerated, and converted when it names another unit
    (``Pa, kPa, MPa, GPa``; ``C, degC, K``; ``Hz, rad/s``; ``mm, m, um``). Other exports are
    read through a column mapping (``{"frequency_Hz": "f", ...}``) or recognised
    automatically (:data:`KNOWN_EXPORTS`: the Netzsch EPLEXOR export ``f, E_stor, E_loss, T,
    Set`` with its units row ``Hz, MPa, MPa, C, -``). Unmapped columns (``Set``) are ignored.

MCAP
    Through :func:`monitor.iotools.recording.load_time_series` (imported when needed): each gap-free
    segment becomes a run. The belt is described as in ``replay``: by the recording's ``belt``
    metadata; for a recording without one, by the default of ``belt_config``; the overrides of
    ``belt_config`` (``[belts.<id>]`` of a belt file) win over both.

Model file (``--model``)
    A discovered model (``model.json`` of ``discover``, :class:`monitor.discovery.model.DiscoveredModel`:
    ``kind`` ``"belt-monitor discovered model"``, ``schema_version`` 1); or JSON holding a
    :class:`monitor.physics.laws.CombinedLaw` (its ``to_dict()``), at the top level or under
    ``"law"``; or the words ``paper`` / ``paper-printed`` for the paper's ST1600 law (refit from
    the tables, or as printed). :func:`write_model` and :func:`read_model` write and read a
    discovered model (plain JSON, written atomically); a model file of another schema version,
    naming an unknown effect or inconsistent in itself is refused with one line
    (``InputDataError``).
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Mapping

import numpy as np
import pandas as pd

from monitor.discovery.data import Run, SweepRecord, TimeSeriesRecord
from monitor.discovery.model import MODEL_KIND, DiscoveredModel
from monitor.errors import ConfigError, InputDataError
from monitor.iotools.files import atomic_write_text
from monitor.iotools.lab_csv import (
    LAB_RANGES,
    REQUIRED,
    check_ranges,
    numeric_column,
    read_csv_strings,
    require_columns,
    split_units_row,
)
from monitor.iotools.recording.limits import SAMPLE_RANGES, Range
from monitor.physics.description import BeltDescription
from monitor.physics.laws import CombinedLaw

__all__ = [
    "load_input",
    "load_lab_csv",
    "load_sweep_csv",
    "load_mcap",
    "load_model",
    "read_model",
    "write_model",
    "parse_column_mapping",
    "KNOWN_EXPORTS",
    "SWEEP_COLUMNS",
    "VALUE_RANGES",
]

SWEEP_COLUMNS = ("frequency_Hz", "temperature_C", "storage_MPa", "loss_MPa")
_SWEEP_OPTIONAL = ("amplitude_mm",)

#: Exports recognised without a mapping: ``{name: {contract column: export column}}``.
KNOWN_EXPORTS: dict[str, dict[str, str]] = {
    "Netzsch EPLEXOR frequency/temperature sweep (f, E_stor, E_loss, T, Set)": {
        "frequency_Hz": "f", "storage_MPa": "E_stor", "loss_MPa": "E_loss", "temperature_C": "T",
    },
}

#: Factors to the contract's unit, by the unit each column may be given in.
_UNITS = {
    "frequency_Hz": {"hz": 1.0, "1/s": 1.0, "rad/s": 1.0 / (2 * np.pi)},
    "storage_MPa": {"pa": 1e-6, "kpa": 1e-3, "mpa": 1.0, "gpa": 1e3, "n/mm2": 1.0, "n/mm^2": 1.0},
    "loss_MPa": {"pa": 1e-6, "kpa": 1e-3, "mpa": 1.0, "gpa": 1e3, "n/mm2": 1.0, "n/mm^2": 1.0},
    "amplitude_mm": {"mm": 1.0, "m": 1e3, "um": 1e-3, "µm": 1e-3},
    "time_s": {"s": 1.0},
    "displacement_mm": {"mm": 1.0},
    "tension_N": {"n": 1.0},
}
#: Offsets to degC, by the temperature unit (spaces removed, lower case).
_TEMPERATURE_UNITS = {"c": 0.0, "°c": 0.0, "degc": 0.0, "k": -273.15}
#: Where a recording's belt description came from (:meth:`RecordingReader.description`).
_BELT_ORIGINS = {
    "recording": "the recording's belt metadata",
    "config": "the belt given on the command line",
    "default": "the ST1600 specimen (default)",
    "recording+config": "the recording's belt metadata with the belt file's overrides",
}


#: Ranges of the values read from a CSV, by the contract's column (after unit conversion): a lab
#: CSV's (:data:`monitor.iotools.lab_csv.LAB_RANGES`: the recording decoder's sample ranges, and
#: times up to 2100), and wide physical bounds for a sweep's columns. A value outside is refused
#: with the count of such values and the first line, as a non-finite one is.
VALUE_RANGES: dict[str, Range] = {
    **LAB_RANGES,
    "amplitude_mm": SAMPLE_RANGES["displacement"],
    "frequency_Hz": Range(0.0, 1.0e8, "Hz", "100 MHz: above the 1-10 MHz of ultrasonic modulus tests, far above the "
                                            "kHz reach of dynamic mechanical analysers"),
    "storage_MPa": Range(-1.0e7, 1.0e7, "MPa", "10 TPa, eight times diamond's Young's modulus (1.2 TPa)"),
    "loss_MPa": Range(-1.0e7, 1.0e7, "MPa", "10 TPa, eight times diamond's Young's modulus (1.2 TPa)"),
}
#: Rows read as text to learn a CSV's columns, its units row and how its times are printed;
#: the values themselves are read as float64 (a million rows of five columns: 40 MB).
_PROBE_ROWS = 10_000


def _probe(path: Path) -> pd.DataFrame:
    """The first :data:`_PROBE_ROWS` rows as strings, header names stripped (as :func:`read_csv_strings`)."""
    try:
        frame = pd.read_csv(path, dtype=str, nrows=_PROBE_ROWS, skipinitialspace=True, encoding="utf-8-sig")
    except (OSError, ValueError, pd.errors.ParserError, pd.errors.EmptyDataError):
        read_csv_strings(path)  # raises the reader's one-line error: missing, a directory, empty, unreadable
        raise InputDataError(f"{path}: not a readable CSV") from None
    frame.columns = [str(c).strip().lstrip("\ufeff") for c in frame.columns]
    return frame


def _read_values(path: Path, columns: list[str], header_rows: int, text: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    """``columns`` of the file as float64 (``text`` ones as categories): never a column of Python strings.

    A value that is not a number is reported by :func:`numeric_column` (its line), from that
    column read again as text; every value must be finite.
    """
    dtype = {**{c: "float64" for c in columns}, **{c: "category" for c in text}}
    skip = list(range(1, header_rows))
    try:
        frame = pd.read_csv(path, usecols=list(dtype), dtype=dtype, skiprows=skip, skipinitialspace=True,
                            encoding="utf-8-sig")
    except (ValueError, OSError) as exc:  # also a file damaged past the rows probed (bytes, quoting)
        try:
            for name in columns:
                strings = pd.read_csv(path, usecols=[name], dtype=str, skiprows=skip, skipinitialspace=True,
                                      encoding="utf-8-sig")[name]
                numeric_column(strings, name, path, header_rows)
        except InputDataError:
            raise
        except (ValueError, OSError):
            pass
        raise InputDataError(f"{path}: not a readable CSV of numbers ({' '.join(str(exc).split())[:200]})") from None
    values = {name: frame[name].to_numpy(dtype=np.float64) for name in columns}
    for name, arr in values.items():
        bad = ~np.isfinite(arr)
        if bad.any():
            raise InputDataError(f"{path}: {int(bad.sum())} empty or non-finite value(s) in {name}, first at line "
                                 f"{int(np.argmax(bad)) + 1 + header_rows}")
    values.update({name: frame[name] for name in text})
    return values


def _run_rows(run: pd.Series | None, n_rows: int) -> dict[str, np.ndarray]:
    """``{run id: rows}`` in order of first appearance (ids stripped; an empty cell is the id
    ``""``); one run ``"run"`` without a run column. ``run`` is a categorical column."""
    if run is None:
        return {"run": np.arange(n_rows)}
    codes = run.cat.codes.to_numpy()
    labels = np.append(run.cat.categories.astype(str).str.strip().to_numpy(), "")  # code -1 (empty) -> ""
    _, first = np.unique(codes, return_index=True)
    by_label: dict[str, list[int]] = {}
    for code in codes[np.sort(first)]:
        by_label.setdefault(str(labels[code]), []).append(int(code))
    return {label: np.flatnonzero(np.isin(codes, group)) for label, group in by_label.items()}


def _convert(values: np.ndarray, name: str, unit: str, path: Path, source: str) -> np.ndarray:
    unit = unit.strip().lower().replace(" ", "") if unit else ""
    if unit in ("", "-"):
        return values
    if name == "temperature_C":
        if unit not in _TEMPERATURE_UNITS:
            raise InputDataError(f"{path}: unknown unit {unit!r} for {source} (temperature: C or K)")
        return values + _TEMPERATURE_UNITS[unit]
    table = _UNITS.get(name, {})
    if unit not in table:
        raise InputDataError(f"{path}: unknown unit {unit!r} for {source} (known: {', '.join(table)})")
    return values * table[unit]


def _printed_resolution(column: pd.Series) -> float:
    """The finest step the numbers of a column are written with (``12.3456`` -> 1e-4, ``1.5e-3`` -> 1e-4)."""
    text = column.str.strip().str.lower().str.split("e")
    exponent = pd.to_numeric(text.str[1], errors="coerce").fillna(0.0)
    decimals = text.str[0].str.split(".").str[1].str.len().fillna(0.0)
    return float(np.min(10.0 ** (exponent - decimals).to_numpy(dtype=float)))


def parse_column_mapping(text: str | None) -> dict[str, str] | None:
    """``"frequency_Hz=f,storage_MPa=E_stor,..."`` to a mapping (``ConfigError`` if malformed)."""
    if not text:
        return None
    mapping = {}
    for item in text.split(","):
        if "=" not in item:
            raise ConfigError(f"column mapping item {item!r} is not NAME=COLUMN")
        key, value = (part.strip() for part in item.split("=", 1))
        if key not in SWEEP_COLUMNS + _SWEEP_OPTIONAL:
            raise ConfigError(f"column mapping names {key!r}; known: {', '.join(SWEEP_COLUMNS + _SWEEP_OPTIONAL)}")
        mapping[key] = value
    return mapping


def _sweep_mapping(columns, mapping: Mapping[str, str] | None) -> tuple[dict[str, str], str]:
    if mapping:
        full = {c: c for c in SWEEP_COLUMNS + _SWEEP_OPTIONAL if c in columns}
        full.update(mapping)
        return full, "column mapping"
    if all(c in columns for c in SWEEP_COLUMNS):
        return {c: c for c in SWEEP_COLUMNS + _SWEEP_OPTIONAL if c in columns}, "contract columns"
    for name, known in KNOWN_EXPORTS.items():
        if all(v in columns for v in known.values()):
            return dict(known), name
    return {}, ""


def load_sweep_csv(path: str | Path, mapping: Mapping[str, str] | None = None) -> SweepRecord:
    """Read a sweep CSV (module notes).

    Parameters
    ----------
    path : path
    mapping : mapping, optional
        ``{contract column: column in the file}`` for other exports.

    Raises
    ------
    InputDataError
        Missing file or columns, non-numeric values, unknown units, unusable moduli.
    """
    path = Path(path)
    return _sweep_record(_probe(path), path, mapping)


def _sweep_record(probe: pd.DataFrame, path: Path, mapping: Mapping[str, str] | None) -> SweepRecord:
    columns, how = _sweep_mapping(probe.columns, mapping)
    missing = [c for c in SWEEP_COLUMNS if c not in columns or columns[c] not in probe.columns]
    if missing:
        raise InputDataError(
            f"{path}: missing sweep column(s) {', '.join(missing)} (found {', '.join(probe.columns)}); "
            "give a column mapping, e.g. --columns frequency_Hz=f,storage_MPa=E_stor,loss_MPa=E_loss,temperature_C=T"
        )
    probe, units = split_units_row(probe, [columns[c] for c in SWEEP_COLUMNS])
    if probe.empty:
        raise InputDataError(f"{path}: no data rows below the header")
    header_rows = 1 if units is None else 2
    raw = _read_values(path, list(dict.fromkeys(columns.values())), header_rows)
    values = {name: _convert(raw[source], name, units.get(source, "") if units else "", path, source)
              for name, source in columns.items()}
    check_ranges(values, path, header_rows, columns, VALUE_RANGES)
    ignored = [c for c in probe.columns if c not in columns.values()]
    note = f"{path.name} ({how}" + (f"; ignored {', '.join(ignored)})" if ignored else ")")
    try:
        return SweepRecord(values["frequency_Hz"], values["temperature_C"], values["storage_MPa"], values["loss_MPa"],
                           values.get("amplitude_mm"), source=note)
    except InputDataError as exc:
        raise InputDataError(f"{path}: {exc}") from None


def load_lab_csv(path: str | Path, belt: BeltDescription | None = None) -> TimeSeriesRecord:
    """Read a lab CSV into runs (module notes).

    Raises
    ------
    InputDataError
        Missing file or columns, non-numeric values, runs that are too short or not uniform.
    """
    path = Path(path)
    return _lab_record(_probe(path), path, belt)


def _lab_record(probe: pd.DataFrame, path: Path, belt: BeltDescription | None) -> TimeSeriesRecord:
    require_columns(probe, path)
    probe, units = split_units_row(probe)
    if probe.empty:
        raise InputDataError(f"{path}: no data rows below the header")
    header_rows = 1 if units is None else 2
    names = list(REQUIRED) + (["temperature_C"] if "temperature_C" in probe.columns else [])
    text = ("run",) if "run" in probe.columns else ()
    raw = _read_values(path, names, header_rows, text)
    values = {n: _convert(raw[n], n, units.get(n, "") if units else "", path, n) for n in names}
    check_ranges(values, path, header_rows, {n: n for n in names}, VALUE_RANGES)
    resolution = _printed_resolution(probe["time_s"].dropna())  # in s, the only time unit read
    runs = []
    for run_id, rows in _run_rows(raw.get("run"), values["time_s"].size).items():
        rows = rows[np.argsort(values["time_s"][rows], kind="stable")]
        t = values["time_s"][rows]
        if t.size < 2 or np.any(np.diff(t) <= 0):
            raise InputDataError(f"{path}: run {run_id!r}: time_s must increase strictly within a run")
        h = float(np.median(np.diff(t)))
        cuts = np.flatnonzero(np.diff(t) > 2 * h) + 1
        pieces = np.split(np.arange(rows.size), cuts)
        for k, piece in enumerate(pieces):
            label = run_id if len(pieces) == 1 else f"{run_id}/{k + 1}"
            sel = rows[piece]
            temp = values["temperature_C"][sel] if "temperature_C" in values else None
            try:
                runs.append(Run(label, values["time_s"][sel], values["displacement_mm"][sel], values["tension_N"][sel],
                                temp, time_resolution_s=resolution))
            except InputDataError as exc:
                raise InputDataError(f"{path}: {exc}") from None
    return TimeSeriesRecord(tuple(runs), belt or BeltDescription(), source=path.name)


def load_mcap(path: str | Path, belt_id: str | None = None,
              belt_config: tuple[BeltDescription | None, dict] | None = None) -> TimeSeriesRecord:
    """A recording's gap-free segments of one belt as runs (via :mod:`monitor.iotools.recording`).

    Temperature gaps inside a segment are filled from the nearest measured value; a segment
    with no temperature at all has none.

    Parameters
    ----------
    path : path
    belt_id : str, optional
        Needed when the recording holds several belts.
    belt_config : (BeltDescription or None, dict), optional
        ``(default, {belt_id: values})`` as for :func:`monitor.iotools.recording.read_recordings`
        (module notes); the record's ``source`` says which description was used.
    """
    from monitor.iotools.recording import load_time_series  # the MCAP reader is optional for sweeps and CSV

    path = Path(path)
    segments = load_time_series(path, belt_id=belt_id, belt_config=belt_config)
    if not segments:
        raise InputDataError(f"{path}: no belt segment in the recording")
    description, origin = segments[0].description, segments[0].description_source
    t0 = min(s.start_ns for s in segments)
    runs = []
    for seg in segments:
        t = (seg.start_ns - t0) / 1e9 + np.asarray(seg.t_s, dtype=float)
        temp = np.asarray(seg.temperature_C, dtype=float)
        known = np.isfinite(temp)
        if not known.any():
            temp = None
        elif not known.all():
            temp = np.interp(t, t[known], temp[known])
        try:
            runs.append(Run(f"{seg.belt_id}:segment{seg.segment}", t, seg.displacement_mm, seg.tension_N, temp))
        except InputDataError as exc:
            raise InputDataError(f"{path}: {exc}") from None
    source = f"{path.name} (belt {description.belt_id} described by {_BELT_ORIGINS.get(origin, origin)})"
    return TimeSeriesRecord(tuple(runs), description, source=source)


def load_input(path: str | Path, mapping: Mapping[str, str] | None = None, belt: BeltDescription | None = None,
               belt_id: str | None = None, belt_overrides: Mapping[str, dict] | None = None
               ) -> TimeSeriesRecord | SweepRecord:
    """A recording (``.mcap``), a lab CSV (``time_s`` column) or a sweep CSV.

    Parameters
    ----------
    path : path
    mapping : mapping, optional
        Column mapping of a sweep export.
    belt : BeltDescription, optional
        The belt of a lab CSV; of a recording, only if the recording does not describe it.
    belt_id : str, optional
        The belt of a recording that holds several.
    belt_overrides : mapping, optional
        ``{belt_id: values}`` overriding what a recording says (``[belts.<id>]`` of a belt file).
    """
    path = Path(path)
    if path.suffix.lower() == ".mcap":
        return load_mcap(path, belt_id, (belt, dict(belt_overrides or {})))
    probe = _probe(path)
    if "time_s" in probe.columns and mapping is None:
        return _lab_record(probe, path, belt)
    return _sweep_record(probe, path, mapping)


def _read_json(path: Path):
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"model file not found: {path}") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the model file ({exc.strerror or exc})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not valid JSON ({exc})") from None


def _discovered(data, path: Path) -> DiscoveredModel:
    try:
        return DiscoveredModel.from_dict(data)
    except InputDataError as exc:
        raise InputDataError(f"{path}: {exc}") from None


def load_model(spec: str) -> CombinedLaw | DiscoveredModel:
    """The model to start from: ``paper``, ``paper-printed``, a discovered model or a law (module notes).

    Raises
    ------
    ConfigError
        Unreadable file, or JSON that holds neither a discovered model nor a combined law.
    InputDataError
        A discovered model that cannot be used (another schema version, an unknown effect).
    """
    if spec in ("paper", "paper-refit"):
        return CombinedLaw.from_paper("refit")
    if spec == "paper-printed":
        return CombinedLaw.from_paper("printed")
    path = Path(spec)
    data = _read_json(path)
    if isinstance(data, dict) and data.get("kind") == "belt-monitor baseline":
        raise ConfigError(
            f"{path}: a learned baseline predicts whole-belt observables, not rubber parameters; "
            "give a discovered model (model.json of discover), a combined law (CombinedLaw.to_dict()) or 'paper'"
        )
    if isinstance(data, dict) and data.get("kind") == MODEL_KIND:
        return _discovered(data, path)
    law = data.get("law", data) if isinstance(data, dict) else None
    try:
        return CombinedLaw.from_dict(law)
    except (KeyError, TypeError, ValueError, AttributeError):
        raise ConfigError(f"{path}: holds no combined law (keys rule, reference_point, reference_values, laws) "
                          "and is no discovered model") from None


def read_model(path: str | Path) -> DiscoveredModel:
    """A discovered model from its file (``model.json`` of ``discover``).

    Raises
    ------
    ConfigError
        Missing or unreadable file, not JSON.
    InputDataError
        Not a discovered model, another schema version, an unknown effect, inconsistent content.
    """
    path = Path(path)
    return _discovered(_read_json(path), path)


def write_model(model: DiscoveredModel, path: str | Path) -> Path:
    """Write ``model`` as plain JSON (:meth:`DiscoveredModel.to_dict`), atomically; return the path."""
    return atomic_write_text(path, json.dumps(model.to_dict(), indent=1, allow_nan=False) + "\n")
