"""Decoded values held to their physical ranges at the reader: impossible messages rejected and counted."""
import json

import numpy as np
import pytest
from mcap.writer import Writer

from monitor.datasets import write_scenario
from monitor.errors import InputDataError
from monitor.iotools.recording import read_recordings
from monitor.iotools.recording.limits import MAX_MESSAGE_BYTES
from monitor.iotools.recording.payload import SCHEMAS, encode_packed, encode_scalar
from tests.helpers import read_messages, read_metadata, scenario, write_messages


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    """A 4-minute recording (one 3-minute burst of 1 s packed blocks at 20 Hz) and its messages."""
    path, _ = write_scenario(scenario({"duration": "4min"}), tmp_path_factory.mktemp("validation") / "rec.mcap")
    return path, read_messages(path), read_metadata(path)


def read(path):
    reader = read_recordings(path)
    samples = {}
    for chunk in reader:
        for t, f, x in zip(chunk.times_ns().tolist(), chunk.tension_N.tolist(), chunk.displacement_mm.tolist()):
            samples[t] = (f, x)
    return samples, reader.report


def replaced(source, tmp_path, index_of, payload_of, name="bad.mcap"):
    """The recording with the message ``index_of(messages)`` given the payload ``payload_of(t0, values)``."""
    _, messages, metadata = source
    messages = list(messages)
    i = index_of(messages)
    topic, log_time, raw = messages[i]
    obj = json.loads(raw)
    t0 = obj["timestamp"]["sec"] * 10**9 + obj["timestamp"]["nsec"]
    values = np.frombuffer(__import__("base64").b64decode(obj["values_b64"]), "<f4").astype(float) \
        if "values_b64" in obj else np.array([obj["value"]])
    messages[i] = (topic, log_time, payload_of(t0, values))
    return write_messages(tmp_path / name, messages, metadata=metadata), topic, t0


def nth(topic, n):
    return lambda messages: [i for i, m in enumerate(messages) if m[0] == topic][n]


@pytest.mark.parametrize("channel, bad", [("displacement", 1e305), ("displacement", -1e10), ("tension", 1e12),
                                          ("tension", np.inf), ("displacement", -np.inf)])
def test_an_impossible_sample_rejects_its_message_and_is_counted(source, tmp_path, channel, bad):
    intact, _ = read(source[0])

    def payload(t0, values):
        values = values.copy()
        values[7] = bad
        return encode_packed(t0, 20.0, values, "float64")

    path, topic, t0 = replaced(source, tmp_path, nth(f"/belt/b1/{channel}", 60), payload)
    samples, report = read(path)
    assert report.invalid_messages == {topic: {"value_out_of_range": 1}} and report.data_lost
    assert "outside" in report.invalid_examples[topic]
    # the block's 20 samples (1 s) are missing, everything else is as in the intact recording
    missing = sorted(set(intact) - set(samples))
    assert len(missing) == 20 and missing[0] == t0 and missing[-1] == t0 + 19 * 50_000_000
    assert all(samples[t] == intact[t] for t in samples)
    assert report.belts["b1"].segments == 2  # the hole splits the burst: no window spans it


@pytest.mark.parametrize("bad", [1e308, -300.0, np.inf])
def test_an_impossible_temperature_is_rejected_and_counted(source, tmp_path, bad):
    path, topic, t0 = replaced(source, tmp_path, nth("/belt/b1/temperature", 2), lambda t0, v: encode_scalar(t0, bad)
                               if np.isfinite(bad) else f'{{"timestamp":{{"sec":{t0 // 10**9},"nsec":0}},"value":Infinity}}'.encode())
    _, report = read(path)
    assert report.invalid_messages == {topic: {"value_out_of_range": 1}} and report.data_lost
    temperature = report.belts["b1"].temperature.values
    assert temperature.size and np.all((temperature > -100) & (temperature < 400))


def test_a_message_above_the_size_cap_is_refused_before_it_is_decoded(source, tmp_path):
    huge = b'{"timestamp":{"sec":1709251260,"nsec":0},"value":' + b" " * MAX_MESSAGE_BYTES + b"1.0}"
    path, topic, _ = replaced(source, tmp_path, nth("/belt/b1/tension", 5), lambda t0, v: huge)
    _, report = read(path)
    assert report.invalid_messages == {topic: {"too_large": 1}}


def _write_encoded(path, encodings: dict, source):
    """The recording's messages with the channels' message encodings of ``encodings`` (default json)."""
    _, messages, metadata = source
    with open(path, "wb") as handle:
        writer = Writer(handle)
        writer.start()
        schema = writer.register_schema("belt.Any", "jsonschema", SCHEMAS["belt.Scalar"])
        for name, values in metadata:
            writer.add_metadata(name, values)
        channels = {}
        for topic, log_time, payload in messages:
            if topic not in channels:
                channels[topic] = writer.register_channel(topic, encodings.get(topic.rsplit("/", 1)[-1], "json"), schema)
            writer.add_message(channels[topic], log_time, payload, log_time)
        writer.finish()
    return path


def test_belt_channels_in_an_unsupported_encoding_say_so(source, tmp_path):
    path = _write_encoded(tmp_path / "cdr.mcap", {"tension": "cdr", "displacement": "cdr", "temperature": "cdr"}, source)
    with pytest.raises(InputDataError) as info:
        read_recordings(path)
    message = str(info.value)
    assert "not supported" in message and "cdr" in message and "no belt channels" not in message
    assert "/belt/b1/tension" in message and "\n" not in message and len(message) < 500


def test_one_channel_in_an_unsupported_encoding_is_ignored_with_its_reason(source, tmp_path):
    path = _write_encoded(tmp_path / "mixed.mcap", {"temperature": "cdr"}, source)
    samples, report = read(path)
    n = sum(topic == "/belt/b1/temperature" for topic, _, _ in source[1])
    assert samples and report.ignored_topics == {"/belt/b1/temperature": n}
    assert "not supported" in report.ignored_reasons["/belt/b1/temperature"]
    assert report.to_dict()["ignored_reasons"] == report.ignored_reasons
    assert any("cdr" in w and "/belt/b1/temperature" in w for w in report.warnings)


@pytest.mark.parametrize("option, value", [("temperature_lookahead_s", 1e308), ("temperature_lookahead_s", float("nan")),
                                           ("temperature_lookahead_s", -1.0), ("temperature_resolution_s", 0.0),
                                           ("chunk_samples", 4), ("chunk_samples", 2**40), ("chunk_samples", "many")])
def test_reading_parameters_out_of_range_are_one_config_error(source, option, value):
    # regression: a lookahead of 1e308 s overflowed its conversion to ns (exit status 1)
    from monitor.errors import ConfigError

    with pytest.raises(ConfigError) as info:
        read_recordings(source[0], **{option: value})
    assert option in str(info.value) and "\n" not in str(info.value)
    read_recordings(source[0], **{option: {"temperature_lookahead_s": 86_400.0, "temperature_resolution_s": 1.0,
                                           "chunk_samples": 16}[option]})
