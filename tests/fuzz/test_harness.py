"""The fuzz harness itself: deterministic mutants that damage what they say, and an oracle that can fail."""
import io
import json

import pandas as pd
import pytest
from mcap.reader import make_reader

from tests.fuzz import mutants as mut
from tests.fuzz.mcapfile import McapFile, regions_of
from tests.fuzz.oracle import MAX_ERROR_CHARS, MAX_RSS_BYTES, Outcome, Reference, judge


def test_the_plan_and_the_mutants_are_deterministic():
    assert mut.plan(11, 40) == mut.plan(11, 40) != mut.plan(12, 40)
    assert {s.family for s in mut.plan(11, len(mut.FAMILIES))} == set(mut.FAMILIES)  # each family once
    for spec in mut.plan(5, 12, {k: v for k, v in mut.FAMILIES.items() if k != "huge_message"}):
        assert mut.build(spec).files == mut.build(spec).files


@pytest.mark.parametrize("name", mut.WHOLE)
def test_a_fixture_parses_and_is_written_back_byte_for_byte(name):
    blob = mut.recording(name)
    assert McapFile.parse(blob).to_bytes() == blob
    regions = regions_of(blob)
    assert regions[0].start == 0 and regions[-1].end == len(blob)
    assert all(a.end == b.start for a, b in zip(regions, regions[1:]))  # every byte named once


def test_content_damage_gets_past_every_crc_to_the_decoder():
    spec = mut.Spec("extreme_value", "healthy", 3, (("channel", "displacement"), ("value", 1e305)))
    mutant = mut.build(spec)
    blob = mutant.files["mutant.mcap"]
    # the mcap library, checking every CRC and reading through the summary, finds the impossible sample
    reader = make_reader(io.BytesIO(blob), validate_crcs=True)
    found = [json.loads(m.data) for _, c, m in reader.iter_messages() if c.topic.endswith("displacement")]
    assert len(found) == sum(1 for _, c, _ in make_reader(io.BytesIO(mut.recording("healthy"))).iter_messages()
                             if c.topic.endswith("displacement"))
    packed = [m for m in found if m.get("dtype") == "float64"]
    assert len(packed) == 1 and mutant.span[0] == "displacement" and mutant.expect == "rejected"
    assert packed[0]["timestamp"]["sec"] * 10**9 == mutant.span[1]


def test_a_byte_mutant_says_what_it_hit():
    spec = mut.Spec("chunk_opcode", "healthy", 1, (("chunk", 2), ("opcode", 0x80)))
    mutant = mut.build(spec)
    chunk = [r for r in regions_of(mut.recording("healthy")) if r.kind == "chunk"][2]
    assert mutant.files["mutant.mcap"][chunk.start] == 0x80 and "0x80" in mutant.what
    diff = [i for i, (a, b) in enumerate(zip(mutant.files["mutant.mcap"], mut.recording("healthy"))) if a != b]
    assert diff == [chunk.start]


def test_the_huge_message_is_small_on_disk():
    mutant = mut.build(mut.Spec("huge_message", "healthy", 1, (("honest", True),)))
    assert len(mutant.files["mutant.mcap"]) < 2 * len(mut.recording("healthy"))
    assert f"{mut.HUGE_BYTES >> 20} MB" in mutant.what


# -- the oracle ---------------------------------------------------------------------------------
def _frames(n=3, reason="low_r2"):
    t = pd.date_range("2024-03-01", periods=n, freq="10s", tz="UTC")
    windows = pd.DataFrame({"belt_id": "b1", "t_start": t, "t_end": t + pd.Timedelta("30s"), "frequency_Hz": 0.1,
                            "amplitude_mm": 1.4, "offset_mm": 1.9, "temperature_C": 20.0, "a0_N": 3000.0, "a1_N": 10.0,
                            "b1_N": 3000.0, "relaxed_MPa": 500.0, "storage_MPa": 600.0, "loss_MPa": 80.0})
    rejects = pd.DataFrame({"belt_id": ["b1"], "t_start": t[:1], "t_end": t[:1], "reason": [reason]})
    return windows, rejects


def _outcome(status=0, stderr="", windows=None, rejects=None, lost=False, rss=100 * 2**20):
    w, r = _frames()
    summary = {"complete": not lost, "data_lost": lost, "warnings": [], "invalid_messages": {}, "losses": []}
    return Outcome(status, stderr, 1.0, rss, summary, w if windows is None else windows, r if rejects is None else rejects)


REFERENCE = Reference.of(_outcome())


def _mutant(expect="framing", command="replay", span=None):
    return mut.Mutant(mut.Spec("bitflip", "healthy", 1), command, {}, [], expect, "test", span)


def test_the_oracle_passes_an_intact_outcome_and_flags_each_broken_property():
    assert judge(_mutant(), _outcome(), REFERENCE) == []
    assert any("exit status 1" in v for v in judge(_mutant(), _outcome(1, "belt-monitor: unexpected error: X\n"), REFERENCE))
    assert judge(_mutant(), _outcome(3, "belt-monitor: no usable data\n"), REFERENCE) == []
    assert judge(_mutant(), _outcome(3, "line one\nline two\n"), REFERENCE)
    assert judge(_mutant(), _outcome(2, "x" * (MAX_ERROR_CHARS + 1) + "\n"), REFERENCE)
    assert judge(_mutant(), _outcome(0, "Traceback (most recent call last):\n"), REFERENCE)
    assert judge(_mutant(), _outcome(rss=MAX_RSS_BYTES + 1), REFERENCE)
    assert judge(_mutant(), Outcome(None, "", 61.0, 0), REFERENCE)


def test_the_oracle_flags_an_unreported_loss_and_an_impossible_window():
    w, r = _frames()
    fewer = w.iloc[:2]
    assert any("unreported loss" in v for v in judge(_mutant(), _outcome(windows=fewer), REFERENCE))
    assert judge(_mutant(), _outcome(windows=fewer, lost=True), REFERENCE) == []  # reported: fine
    changed = w.assign(storage_MPa=[600.0, 600.0, 600.5])
    assert judge(_mutant(), _outcome(windows=changed), REFERENCE)
    assert judge(_mutant(), _outcome(rejects=r.assign(reason="spike")), REFERENCE)
    assert any("storage_MPa" in v for v in judge(_mutant(), _outcome(windows=w.assign(storage_MPa=1e305), lost=True), REFERENCE))
    hot = w.assign(temperature_C=[20.0, 1e308, 20.0])
    assert any("temperature" in v for v in judge(_mutant(), _outcome(windows=hot, lost=True), REFERENCE))
    late = w.assign(t_start=w.t_start + pd.Timedelta(days=365 * 100), t_end=w.t_end + pd.Timedelta(days=365 * 100))
    assert any("time span" in v for v in judge(_mutant(), _outcome(windows=late, lost=True), REFERENCE))


def test_the_oracle_holds_rejected_messages_to_their_time_span():
    w, _ = _frames()
    t0 = int(w.t_start.iloc[1].value) + 5 * 10**9
    span = ("displacement", t0, t0 + 10**9)
    counted = _outcome(lost=True)
    counted.summary["invalid_messages"] = {"/belt/b1/displacement": {"value_out_of_range": 1}}
    assert any("cover the impossible message" in v for v in judge(_mutant("rejected", span=span), counted, REFERENCE))
    counted.windows = w.iloc[[0]]  # ends at t_start + 30 s = t0 + 25 s: still covers
    assert judge(_mutant("rejected", span=span), counted, REFERENCE)
    counted.windows = w.iloc[[2]].assign(t_start=pd.Timestamp(t0 + 2 * 10**9, tz="UTC"))
    assert judge(_mutant("rejected", span=span), counted, REFERENCE) == []
    assert any("not counted" in v for v in judge(_mutant("rejected", span=span), _outcome(windows=w.iloc[[2]]), REFERENCE))
