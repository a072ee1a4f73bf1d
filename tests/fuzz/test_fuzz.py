"""The fast subset of the fuzz campaign (``make fuzz`` runs several hundred mutants): the real command line.

Each mutant (:mod:`tests.fuzz.mutants`) is replayed (or identified) by ``belt-monitor`` in a
subprocess, with a timeout and a memory limit, and held to the properties of
:mod:`tests.fuzz.oracle`: exit status 0, 2 or 3 only, one bounded line on an error, bounded time
and memory, no unreported loss, no impossible value accepted. First the reproducers of the
defects the hostile-input campaign found (each named by what it damages), then mutants drawn from
a fixed seed.
"""
import pytest

from tests.fuzz.campaign import Campaign
from tests.fuzz.mutants import FAMILIES, Spec, plan
from tests.fuzz.oracle import close_spawners

#: The defects of the hostile-input campaign, one mutant each (docs/robustness.md).
REPRODUCERS = [
    # 1. one damaged record header failed the whole replay (garbage times of the loss)
    Spec("chunk_length", "healthy", 1, (("chunk", 1), ("length", "+1"))),
    Spec("chunk_length", "healthy", 2, (("chunk", 2), ("length", "-1"))),
    Spec("chunk_opcode", "healthy", 3, (("chunk", 1), ("opcode", 0x05))),
    # 2. numeric edge cases
    Spec("sample_rate", "healthy", 4, (("value", 1e-300),)),
    Spec("extreme_value", "healthy", 5, (("channel", "displacement"), ("value", 1e305))),
    Spec("timestamp", "healthy", 6, (("value", 4_700_000_000),)),  # 2118
    Spec("metadata", "healthy", 7, (("kind", "extreme"), ("key", "cord_diameter_mm"), ("value", "1e200"))),
    Spec("toml_belt", "healthy", 8, (("kind", "value"), ("key", "cord_diameter_mm"), ("value", "1e200"))),
    # 3. unbounded resources: a 200 MB message in a small file, declared honestly or not
    Spec("huge_message", "healthy", 9, (("honest", True),)),
    Spec("huge_message", "healthy", 10, (("honest", False),)),
    # 4. silent loss: a chunk removed, a chunk's opcode turned into an extension's
    Spec("remove_chunk", "healthy", 11, (("chunk", 2),)),
    Spec("chunk_opcode", "healthy", 12, (("chunk", 3), ("opcode", 0x80))),
    Spec("chunk_opcode", "truncated", 13, (("chunk", 4), ("opcode", 0xFF))),
    Spec("drop_message", "healthy", 14),
    # 5. impossible temperatures
    Spec("extreme_value", "healthy", 15, (("channel", "temperature"), ("value", 1e308))),
    Spec("extreme_value", "healthy", 16, (("channel", "temperature"), ("value", -300.0))),
    # 6. the recording refused over its metadata
    Spec("metadata", "healthy", 17, (("kind", "unknown_key"),)),
    Spec("metadata", "healthy", 18, (("kind", "flipped_key"), ("key", "width_mm"))),
    Spec("metadata", "healthy", 19, (("kind", "extreme"), ("key", "gauge_length_mm"), ("value", "1e308"))),
    Spec("metadata", "healthy", 20, (("kind", "extreme"), ("key", "gauge_length_mm"), ("value", "0"))),
    # 7. belt channels in cdr
    Spec("cdr_channel", "healthy", 21, (("everything", True),)),
]
#: Mutants drawn from a fixed seed, one per family the reproducers leave out, on the two smallest recordings
#: (``make fuzz`` draws hundreds, discover's CSVs among them: slow).
QUICK = ("truncate", "bitflip", "zero_range", "record_damage", "chunk_header", "duplicate_chunk", "json_garble",
         "toml_windows", "toml_topic_map", "csv_identify")
DRAWN = plan(20240302, len(QUICK), {k: FAMILIES[k] for k in QUICK}, sources=("healthy", "truncated"))
SPECS = REPRODUCERS + DRAWN


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    campaign = Campaign(tmp_path_factory.mktemp("fuzz"))
    try:
        return {r.spec: r for r in campaign.run_all(SPECS, jobs=2)}
    finally:
        close_spawners()


@pytest.mark.parametrize("spec", SPECS, ids=lambda s: s.name)
def test_mutant_keeps_every_property(results, spec):
    result = results[spec]
    assert not result.violations, f"{result.mutant.what}: belt-monitor {' '.join(result.argv)}"


def test_the_reproducers_fail_as_they_should(results):
    """Where the damage certainly costs data, the replay says so; where it costs none, nothing is lost."""
    by_name = {s.params: results[s] for s in REPRODUCERS}
    lost = lambda *params: by_name[params].outcome.loss_reported
    assert lost(("chunk", 2),)  # the removed chunk
    assert lost(("honest", True),) and lost(("honest", False),)
    assert lost(("channel", "temperature"), ("value", 1e308))
    # read where the summary puts them: no data lost
    assert not lost(("chunk", 1), ("length", "+1")) and not lost(("chunk", 1), ("opcode", 0x05))
    assert not lost(("chunk", 3), ("opcode", 0x80))
    # the recording is not refused over its metadata (exit status 0), the user's file is (2)
    assert by_name[(("kind", "unknown_key"),)].outcome.status == 0
    assert by_name[(("kind", "value"), ("key", "cord_diameter_mm"), ("value", "1e200"))].outcome.status == 2
    # bounded: the 200 MB message does not make the replay grow past the intact one's size by much
    assert max(r.outcome.peak_rss for r in by_name.values()) < 400 * 2**20
