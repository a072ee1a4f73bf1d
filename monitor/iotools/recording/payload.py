"""The three JSON message shapes of a belt recording (docs/contract.md), decoded and encoded.

* scalar: ``{"timestamp": {"sec": S, "nsec": NS}, "value": V}``
* block: ``{"timestamp": {...}, "sample_rate_hz": FS, "values": [V0, V1, ...]}``, sample ``i``
  at ``timestamp + i/FS``
* packed block: ``{"timestamp": {...}, "sample_rate_hz": FS, "dtype": "float32" | "float64",
  "values_b64": "<base64 of little-endian values>"}``

Decoding validates the shape and the ranges of :mod:`~monitor.iotools.recording.limits` and
raises :class:`PayloadError` with a short reason key (:data:`PAYLOAD_REASONS`) for a message
that breaks them: a payload above :data:`~monitor.iotools.recording.limits.MAX_MESSAGE_BYTES`,
a time outside 1970-2100 (the last sample of a block included), a sample rate outside
[1e-4, 1e6] Hz, more than :data:`~monitor.iotools.recording.limits.MAX_BLOCK_SAMPLES` samples.
A non-finite *value* is not a schema violation: ``NaN`` and ``Infinity`` (which Python's JSON
reader accepts) decode as ``NaN`` and ``inf``, ``null`` as ``NaN``, packed blocks keep their
IEEE values. :func:`check_samples` then holds the samples of a channel to its physical range
(:data:`~monitor.iotools.recording.limits.SAMPLE_RANGES`): ``NaN`` passes (a sensor's "no
value": the quality gates reject the windows it falls in), ``+-inf`` and values outside the
range reject the message (``value_out_of_range``).

Encoding is used by the simulator (and the tests). Every non-finite value - ``NaN`` and
``+-inf`` alike, none of which is JSON - is written as ``null`` in scalar and block messages,
so it decodes as ``NaN``; packed blocks keep IEEE ``NaN`` and ``+-inf``. (``results.mcap``
packs its messages itself, with :func:`json_number`; see :mod:`monitor.iotools.results_mcap`.)
"""
from __future__ import annotations

import base64
import binascii
import json
import math

import numpy as np

from monitor.iotools.recording.limits import (
    MAX_BLOCK_SAMPLES,
    MAX_MESSAGE_BYTES,
    MAX_SAMPLE_RATE_HZ,
    MAX_TIME_NS,
    MIN_SAMPLE_RATE_HZ,
    SAMPLE_RANGES,
)

__all__ = [
    "PayloadError",
    "PAYLOAD_REASONS",
    "decode_payload",
    "check_samples",
    "out_of_range",
    "encode_scalar",
    "encode_block",
    "encode_packed",
    "json_number",
    "SCHEMAS",
    "MAX_SAMPLE_RATE_HZ",
]

#: Latest timestamp second accepted (a whole second before MAX_TIME_NS: 2100-01-01).
_MAX_SECONDS = MAX_TIME_NS // 1_000_000_000

#: Why a message can be rejected by :func:`decode_payload`.
PAYLOAD_REASONS: dict[str, str] = {
    "not_json": "the payload is not UTF-8 JSON",
    "not_an_object": "the payload is not a JSON object",
    "too_large": f"the payload is larger than {MAX_MESSAGE_BYTES} bytes",
    "bad_timestamp": "timestamp missing, not {sec, nsec} integers, or outside 1970-01-01..2100-01-01",
    "no_values": "none of value, values, values_b64 is present",
    "ambiguous_shape": "more than one of value, values, values_b64 is present",
    "bad_value": "value is not a number",
    "bad_sample_rate": f"sample_rate_hz missing, not finite or outside [{MIN_SAMPLE_RATE_HZ:g}, {MAX_SAMPLE_RATE_HZ:g}] Hz",
    "bad_values": "values is not a non-empty list of numbers",
    "too_many_samples": f"a block of more than {MAX_BLOCK_SAMPLES} samples",
    "block_out_of_time_range": "the block's last sample lies after 2100-01-01",
    "bad_dtype": "dtype is not float32 or float64",
    "bad_base64": "values_b64 is not valid base64",
    "bad_payload_length": "decoded values_b64 length is not a positive multiple of the dtype size",
    "value_out_of_range": "a sample is infinite or outside the physical range of its channel (limits.SAMPLE_RANGES)",
}

_DTYPES = {"float32": np.dtype("<f4"), "float64": np.dtype("<f8")}


class PayloadError(ValueError):
    """A message that breaks the contract's shapes.

    Attributes
    ----------
    reason : str
        A key of :data:`PAYLOAD_REASONS`.
    detail : str
        What was found.
    """

    def __init__(self, reason: str, detail: str = ""):
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason
        self.detail = detail


def _is_number(value) -> bool:
    return (isinstance(value, (int, float)) and not isinstance(value, bool)) or value is None


def _timestamp_ns(obj) -> int:
    stamp = obj.get("timestamp")
    if not isinstance(stamp, dict):
        raise PayloadError("bad_timestamp", "no timestamp object")
    sec, nsec = stamp.get("sec"), stamp.get("nsec")
    for name, part in (("sec", sec), ("nsec", nsec)):
        if isinstance(part, bool) or not isinstance(part, (int, float)):
            raise PayloadError("bad_timestamp", f"{name} is {part!r}")
        if isinstance(part, float) and not (math.isfinite(part) and part == int(part)):
            raise PayloadError("bad_timestamp", f"{name} is {part!r}, not an integer")
    sec, nsec = int(sec), int(nsec)
    if not (0 <= sec < _MAX_SECONDS and 0 <= nsec < 1_000_000_000):
        raise PayloadError("bad_timestamp", f"sec={sec}, nsec={nsec} out of range")
    return sec * 1_000_000_000 + nsec


def _sample_rate(obj) -> float:
    fs = obj.get("sample_rate_hz")
    if isinstance(fs, bool) or not isinstance(fs, (int, float)):
        raise PayloadError("bad_sample_rate", f"sample_rate_hz is {fs!r}")
    try:
        fs = float(fs)
    except OverflowError:  # an integer beyond any float
        raise PayloadError("bad_sample_rate", "sample_rate_hz does not fit a float") from None
    if not (math.isfinite(fs) and MIN_SAMPLE_RATE_HZ <= fs <= MAX_SAMPLE_RATE_HZ):
        raise PayloadError("bad_sample_rate", f"sample_rate_hz is {fs!r}")
    return fs


def _block(t0: int, fs: float, values: np.ndarray):
    """A decoded block, its size and time span checked."""
    n = values.size
    if n > MAX_BLOCK_SAMPLES:
        raise PayloadError("too_many_samples", f"{n} samples")
    if t0 + (n - 1) * (1e9 / fs) > MAX_TIME_NS:
        raise PayloadError("block_out_of_time_range", f"{n} samples at {fs!r} Hz from t = {t0} ns")
    return t0, fs, values


_DECODER = json.JSONDecoder()
_scan_json = _DECODER.scan_once  # the C scanner: one value from a position, no whitespace handling
_NS = 1_000_000_000


def _load(data: bytes):
    """The JSON value of a payload (fast path for a payload that is exactly one value)."""
    text = data.decode("utf-8")
    try:
        obj, end = _scan_json(text, 0)
        if end == len(text):
            return obj
    except StopIteration:
        pass
    return _DECODER.decode(text)  # surrounding whitespace, or the error message


def decode_payload(data: bytes) -> tuple[int, float, np.ndarray]:
    """Decode one message of any of the three shapes.

    Parameters
    ----------
    data : bytes
        The message payload (JSON).

    Returns
    -------
    t0_ns : int
        Time of the first sample, ns since the Unix epoch.
    sample_rate_Hz : float
        ``0.0`` for a scalar message.
    values : float or ndarray
        The value of a scalar message (a Python float); the samples of a block (float64,
        or float32 for a packed ``float32`` block).

    Raises
    ------
    PayloadError
        When the payload breaks the contract.
    """
    if len(data) > MAX_MESSAGE_BYTES:
        raise PayloadError("too_large", f"{len(data)} bytes")
    try:
        obj = _load(data)
    except (ValueError, RecursionError) as exc:  # UnicodeDecodeError is a ValueError
        raise PayloadError("not_json", str(exc)[:80]) from None
    if type(obj) is not dict:
        raise PayloadError("not_an_object", type(obj).__name__)
    # fast paths for well-formed messages; the checks below give the reasons otherwise
    stamp = obj.get("timestamp")
    if type(stamp) is dict and type(sec := stamp.get("sec")) is int and type(nsec := stamp.get("nsec")) is int \
            and 0 <= sec < _MAX_SECONDS and 0 <= nsec < _NS:
        t0 = sec * _NS + nsec
    else:
        t0 = _timestamp_ns(obj)
    has_packed, has_list, has_scalar = "values_b64" in obj, "values" in obj, "value" in obj
    if has_packed + has_list + has_scalar != 1:
        if not (has_packed or has_list or has_scalar):
            raise PayloadError("no_values")
        names = [k for k, present in (("value", has_scalar), ("values", has_list), ("values_b64", has_packed)) if present]
        raise PayloadError("ambiguous_shape", ", ".join(names))
    if has_scalar:
        value = obj["value"]
        if not _is_number(value):
            raise PayloadError("bad_value", f"value is {value!r}"[:80])
        try:
            return t0, 0.0, math.nan if value is None else float(value)
        except OverflowError:
            raise PayloadError("bad_value", "value does not fit a float") from None
    fs = obj.get("sample_rate_hz")
    if not (type(fs) is float and MIN_SAMPLE_RATE_HZ <= fs <= MAX_SAMPLE_RATE_HZ):
        fs = _sample_rate(obj)
    if has_list:
        values = obj["values"]
        if not isinstance(values, list) or not values or not all(map(_is_number, values)):
            raise PayloadError("bad_values", "values must be a non-empty list of numbers")
        if len(values) > MAX_BLOCK_SAMPLES:
            raise PayloadError("too_many_samples", f"{len(values)} samples")
        try:
            return _block(t0, fs, np.array(values, dtype=np.float64))
        except OverflowError:
            raise PayloadError("bad_values", "a value does not fit a float") from None
    dtype = _DTYPES.get(obj.get("dtype"))
    if dtype is None:
        raise PayloadError("bad_dtype", f"dtype is {obj.get('dtype')!r}"[:80])
    text = obj["values_b64"]
    if type(text) is not str:
        raise PayloadError("bad_base64", "values_b64 is not a string")
    try:
        raw = binascii.a2b_base64(text, strict_mode=True)
    except (binascii.Error, ValueError) as exc:
        raise PayloadError("bad_base64", str(exc)[:80]) from None
    if not raw or len(raw) % dtype.itemsize:
        raise PayloadError("bad_payload_length", f"{len(raw)} bytes for {obj['dtype']}")
    return _block(t0, fs, np.frombuffer(raw, dtype=dtype))


def out_of_range(channel: str, values) -> str | None:
    """Why samples of ``channel`` are impossible (an infinite value, a value outside its range), or None.

    ``values``: a float or an array. ``NaN`` is not out of range (module docstring).
    """
    bounds = SAMPLE_RANGES[channel]
    if isinstance(values, float):
        if values < bounds.low or values > bounds.high:
            return f"{channel} sample {values!r} outside {bounds.text()}"
        return None
    values = np.asarray(values)
    if values.size == 0:
        return None
    low, high = float(np.fmin.reduce(values, axis=None)), float(np.fmax.reduce(values, axis=None))
    if low < bounds.low or high > bounds.high:  # NaN compares False: a block of NaN passes
        bad = low if low < bounds.low else high
        return f"{channel} sample {bad!r} outside {bounds.text()}"
    return None


def check_samples(channel: str, values) -> None:
    """Raise :class:`PayloadError` (``value_out_of_range``) when :func:`out_of_range` finds a reason."""
    why = out_of_range(channel, values)
    if why is not None:
        raise PayloadError("value_out_of_range", why)


def _stamp(t_ns: int) -> str:
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return f'{{"sec":{sec},"nsec":{nsec}}}'


def json_number(value: float) -> str:
    """A float as JSON text: its shortest round-trip repr, ``null`` when not finite."""
    return repr(float(value)) if math.isfinite(value) else "null"


def encode_scalar(t_ns: int, value: float) -> bytes:
    """A scalar message (a non-finite value as ``null``)."""
    return f'{{"timestamp":{_stamp(t_ns)},"value":{json_number(value)}}}'.encode()


def encode_block(t_ns: int, sample_rate_Hz: float, values) -> bytes:
    """A block message (values as a JSON list, ``NaN`` as ``null``)."""
    values = np.asarray(values, dtype=np.float64)
    if np.all(np.isfinite(values)):
        body = ",".join(map(repr, values.tolist()))
    else:
        body = ",".join(json_number(v) for v in values.tolist())
    return f'{{"timestamp":{_stamp(t_ns)},"sample_rate_hz":{float(sample_rate_Hz)!r},"values":[{body}]}}'.encode()


def encode_packed(t_ns: int, sample_rate_Hz: float, values, dtype: str = "float32") -> bytes:
    """A packed block message (base64 of little-endian ``dtype`` values)."""
    if dtype not in _DTYPES:
        raise ValueError(f"dtype must be float32 or float64, got {dtype!r}")
    raw = np.asarray(values, dtype=_DTYPES[dtype]).tobytes()
    text = base64.b64encode(raw).decode("ascii")
    return (
        f'{{"timestamp":{_stamp(t_ns)},"sample_rate_hz":{float(sample_rate_Hz)!r},'
        f'"dtype":"{dtype}","values_b64":"{text}"}}'
    ).encode()


_TIMESTAMP_SCHEMA = {
    "type": "object",
    "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0}},
    "required": ["sec", "nsec"],
}

#: JSON schemas (``jsonschema`` encoding) of the three shapes, by schema name.
SCHEMAS: dict[str, bytes] = {
    "belt.Scalar": json.dumps(
        {
            "type": "object",
            "properties": {"timestamp": _TIMESTAMP_SCHEMA, "value": {"type": ["number", "null"]}},
            "required": ["timestamp", "value"],
        }
    ).encode(),
    "belt.Block": json.dumps(
        {
            "type": "object",
            "properties": {
                "timestamp": _TIMESTAMP_SCHEMA,
                "sample_rate_hz": {"type": "number", "exclusiveMinimum": 0},
                "values": {"type": "array", "items": {"type": ["number", "null"]}, "minItems": 1},
            },
            "required": ["timestamp", "sample_rate_hz", "values"],
        }
    ).encode(),
    "belt.PackedBlock": json.dumps(
        {
            "type": "object",
            "properties": {
                "timestamp": _TIMESTAMP_SCHEMA,
                "sample_rate_hz": {"type": "number", "exclusiveMinimum": 0},
                "dtype": {"enum": ["float32", "float64"]},
                "values_b64": {"type": "string", "contentEncoding": "base64"},
            },
            "required": ["timestamp", "sample_rate_hz", "dtype", "values_b64"],
        }
    ).encode(),
}
