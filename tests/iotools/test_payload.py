"""The three message shapes: decoding, encoding, and every schema violation with its reason."""
import base64
import json
import math

import numpy as np
import pytest

from monitor.iotools.recording.payload import (
    PAYLOAD_REASONS,
    PayloadError,
    decode_payload,
    encode_block,
    encode_packed,
    encode_scalar,
)

T0 = 1_709_251_200_123_456_789  # 2024-03-01T00:00:00.123456789Z


def test_scalar_round_trip():
    t0, fs, value = decode_payload(encode_scalar(T0, 12.5))
    assert (t0, fs, value) == (T0, 0.0, 12.5)


def test_block_round_trip_keeps_doubles_exactly():
    values = np.array([1.0, -2.5, 1e-300, 3.141592653589793])
    t0, fs, out = decode_payload(encode_block(T0, 20.0, values))
    assert t0 == T0 and fs == 20.0
    np.testing.assert_array_equal(out, values)


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_packed_round_trip(dtype):
    values = np.linspace(-1000, 1000, 37)
    t0, fs, out = decode_payload(encode_packed(T0, 50.0, values, dtype))
    assert t0 == T0 and fs == 50.0
    np.testing.assert_array_equal(out, values.astype(dtype))


def test_non_finite_values_are_samples_not_violations():
    # NaN is written as null in JSON lists and kept as NaN; the quality gates reject windows with it
    _, _, out = decode_payload(encode_block(T0, 20.0, [1.0, np.nan, 2.0]))
    assert np.isnan(out[1]) and out[0] == 1.0
    _, _, value = decode_payload(encode_scalar(T0, math.inf))
    assert math.isnan(value)  # inf is not JSON either: written as null
    _, _, packed = decode_payload(encode_packed(T0, 20.0, [np.inf, -np.inf, np.nan]))
    assert np.isposinf(packed[0]) and np.isneginf(packed[1]) and np.isnan(packed[2])


def test_whitespace_and_key_order_do_not_matter():
    text = ' { "values" : [1, 2] , "sample_rate_hz": 10, "timestamp": {"nsec": 5, "sec": 2} } '
    t0, fs, out = decode_payload(text.encode())
    assert t0 == 2_000_000_005 and fs == 10.0
    np.testing.assert_array_equal(out, [1.0, 2.0])


def _stamp():
    return {"sec": 1_709_251_200, "nsec": 0}


BAD = [
    (b"not json", "not_json"),
    (b"\xff\xfe", "not_json"),
    (b"[" * 100000, "not_json"),
    (b"[1, 2]", "not_an_object"),
    (json.dumps({"value": 1.0}).encode(), "bad_timestamp"),
    (json.dumps({"timestamp": {"sec": "1", "nsec": 0}, "value": 1.0}).encode(), "bad_timestamp"),
    (json.dumps({"timestamp": {"sec": 1, "nsec": 2_000_000_000}, "value": 1.0}).encode(), "bad_timestamp"),
    (json.dumps({"timestamp": {"sec": -1, "nsec": 0}, "value": 1.0}).encode(), "bad_timestamp"),
    (json.dumps({"timestamp": {"sec": 1.5, "nsec": 0}, "value": 1.0}).encode(), "bad_timestamp"),
    (b'{"timestamp": {"sec": NaN, "nsec": 0}, "value": 1.0}', "bad_timestamp"),
    (json.dumps({"timestamp": _stamp()}).encode(), "no_values"),
    (json.dumps({"timestamp": _stamp(), "value": 1.0, "values": [1.0]}).encode(), "ambiguous_shape"),
    (json.dumps({"timestamp": _stamp(), "value": "12"}).encode(), "bad_value"),
    (json.dumps({"timestamp": _stamp(), "value": True}).encode(), "bad_value"),
    (json.dumps({"timestamp": _stamp(), "value": 10**400}).encode(), "bad_value"),
    (json.dumps({"timestamp": _stamp(), "values": [1.0]}).encode(), "bad_sample_rate"),
    (json.dumps({"timestamp": _stamp(), "sample_rate_hz": 0, "values": [1.0]}).encode(), "bad_sample_rate"),
    (json.dumps({"timestamp": _stamp(), "sample_rate_hz": -20.0, "values": [1.0]}).encode(), "bad_sample_rate"),
    (json.dumps({"timestamp": _stamp(), "sample_rate_hz": 1e9, "values": [1.0]}).encode(), "bad_sample_rate"),
    (b'{"timestamp": {"sec": 1, "nsec": 0}, "sample_rate_hz": Infinity, "values": [1.0]}', "bad_sample_rate"),
    (b'{"timestamp": {"sec": 1, "nsec": 0}, "sample_rate_hz": NaN, "values": [1.0]}', "bad_sample_rate"),
    (json.dumps({"timestamp": _stamp(), "sample_rate_hz": 20.0, "values": []}).encode(), "bad_values"),
    (json.dumps({"timestamp": _stamp(), "sample_rate_hz": 20.0, "values": [1.0, "2"]}).encode(), "bad_values"),
    (json.dumps({"timestamp": _stamp(), "sample_rate_hz": 20.0, "values": [[1.0]]}).encode(), "bad_values"),
    (json.dumps({"timestamp": _stamp(), "sample_rate_hz": 20.0, "values": "1,2"}).encode(), "bad_values"),
    (json.dumps({"timestamp": _stamp(), "sample_rate_hz": 20.0, "dtype": "int16", "values_b64": "AAAA"}).encode(), "bad_dtype"),
    (json.dumps({"timestamp": _stamp(), "sample_rate_hz": 20.0, "values_b64": "AAAA"}).encode(), "bad_dtype"),
    (json.dumps({"timestamp": _stamp(), "sample_rate_hz": 20.0, "dtype": "float32", "values_b64": "A$AA"}).encode(), "bad_base64"),
    (json.dumps({"timestamp": _stamp(), "sample_rate_hz": 20.0, "dtype": "float32", "values_b64": "AAA"}).encode(), "bad_base64"),
    (json.dumps({"timestamp": _stamp(), "sample_rate_hz": 20.0, "dtype": "float32", "values_b64": 12}).encode(), "bad_base64"),
    # 6 bytes: not a multiple of 4 (float32) - the wrong length for the dtype
    (json.dumps({"timestamp": _stamp(), "sample_rate_hz": 20.0, "dtype": "float32",
                 "values_b64": base64.b64encode(b"\0" * 6).decode()}).encode(), "bad_payload_length"),
    (json.dumps({"timestamp": _stamp(), "sample_rate_hz": 20.0, "dtype": "float64",
                 "values_b64": base64.b64encode(b"\0" * 12).decode()}).encode(), "bad_payload_length"),
    (json.dumps({"timestamp": _stamp(), "sample_rate_hz": 20.0, "dtype": "float64", "values_b64": ""}).encode(), "bad_payload_length"),
]


@pytest.mark.parametrize("payload, reason", BAD, ids=[f"{r}-{i}" for i, (_, r) in enumerate(BAD)])
def test_each_violation_has_its_reason(payload, reason):
    with pytest.raises(PayloadError) as info:
        decode_payload(payload)
    assert info.value.reason == reason
    assert reason in PAYLOAD_REASONS


def test_packed_rejects_unknown_dtype_on_encode():
    with pytest.raises(ValueError):
        encode_packed(T0, 20.0, [1.0], "int8")


# -- the ranges of limits.py: each bound, just inside and just outside ------------------------------
from monitor.iotools.recording.limits import (  # noqa: E402
    MAX_BLOCK_SAMPLES,
    MAX_MESSAGE_BYTES,
    MAX_SAMPLE_RATE_HZ,
    MAX_TIME_NS,
    MIN_SAMPLE_RATE_HZ,
    SAMPLE_RANGES,
)
from monitor.iotools.recording.payload import check_samples, out_of_range  # noqa: E402

LAST_SECOND = MAX_TIME_NS // 10**9 - 1


def _block(sec=1_709_251_200, fs=20.0, values=(1.0,)):
    return json.dumps({"timestamp": {"sec": sec, "nsec": 0}, "sample_rate_hz": fs, "values": list(values)}).encode()


@pytest.mark.parametrize("payload, reason", [
    (_block(fs=1e-300), "bad_sample_rate"),  # 1e9 / fs would overflow
    (_block(fs=MIN_SAMPLE_RATE_HZ / 2), "bad_sample_rate"),
    (_block(fs=MAX_SAMPLE_RATE_HZ * 2), "bad_sample_rate"),
    (b'{"timestamp": {"sec": 1, "nsec": 0}, "sample_rate_hz": ' + b"9" * 400 + b', "values": [1.0]}', "bad_sample_rate"),
    (_block(sec=LAST_SECOND + 1), "bad_timestamp"),  # 2100-01-01
    (_block(sec=4_700_000_000), "bad_timestamp"),  # 2118: a sum of two such times overflows int64
    (_block(sec=2**63), "bad_timestamp"),
    (encode_scalar(MAX_TIME_NS + 10**9, 1.0), "bad_timestamp"),
    # the first sample is in range, the last is not
    (_block(sec=LAST_SECOND, fs=MIN_SAMPLE_RATE_HZ, values=[1.0, 2.0]), "block_out_of_time_range"),
    (b'{"timestamp": {"sec": 1, "nsec": 0}, "sample_rate_hz": 20.0, "values": [' + b"0," * MAX_BLOCK_SAMPLES + b"0]}",
     "too_many_samples"),
    (encode_packed(T0, 20.0, np.zeros(MAX_BLOCK_SAMPLES + 1), "float32"), "too_many_samples"),
    (b" " * (MAX_MESSAGE_BYTES + 1), "too_large"),
], ids=lambda v: v if isinstance(v, str) else "")
def test_values_outside_the_ranges_are_violations(payload, reason):
    with pytest.raises(PayloadError) as info:
        decode_payload(payload)
    assert info.value.reason == reason and reason in PAYLOAD_REASONS
    assert len(str(info.value)) < 200


def test_the_bounds_themselves_are_accepted():
    assert decode_payload(_block(fs=MIN_SAMPLE_RATE_HZ))[1] == MIN_SAMPLE_RATE_HZ
    assert decode_payload(_block(fs=MAX_SAMPLE_RATE_HZ))[1] == MAX_SAMPLE_RATE_HZ
    assert decode_payload(_block(sec=LAST_SECOND))[0] == LAST_SECOND * 10**9
    assert decode_payload(_block(sec=0))[0] == 0  # a logger whose clock was never set: 1970 is kept
    assert decode_payload(encode_packed(T0, 20.0, np.zeros(MAX_BLOCK_SAMPLES), "float32"))[2].size == MAX_BLOCK_SAMPLES


@pytest.mark.parametrize("channel", ["tension", "displacement", "temperature"])
def test_samples_are_held_to_their_channels_range(channel):
    bounds = SAMPLE_RANGES[channel]
    assert out_of_range(channel, bounds.low) is None and out_of_range(channel, bounds.high) is None
    assert out_of_range(channel, np.array([bounds.low, 0.0, bounds.high])) is None
    # NaN is a sensor's "no value" (the gates reject its windows); inf and values outside are impossible
    assert out_of_range(channel, math.nan) is None and out_of_range(channel, np.full(3, np.nan)) is None
    for bad in (math.inf, -math.inf, bounds.high * 1.01 + 1, bounds.low * 1.01 - 1, 1e305, -1e308):
        assert out_of_range(channel, bad) is not None
        why = out_of_range(channel, np.array([1.0, np.nan, bad], dtype=np.float64))
        assert why is not None and channel in why
        with pytest.raises(PayloadError) as info:
            check_samples(channel, np.array([bad]))
        assert info.value.reason == "value_out_of_range"


def test_temperatures_below_absolute_zero_or_hotter_than_rubber_survives_are_impossible():
    assert out_of_range("temperature", -300.0) and out_of_range("temperature", 1e308)
    assert out_of_range("temperature", -89.2) is None and out_of_range("temperature", 250.0) is None
    assert SAMPLE_RANGES["temperature"].low > -273.15
