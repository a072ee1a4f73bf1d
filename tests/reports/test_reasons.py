"""Every reject reason the pipeline can write is explained in plain words, with what it means for the belt."""
from monitor.identification.gates import GATE_REASONS
from monitor.identification.windower import SEGMENT_REASONS
from monitor.physics.inversion import REASONS
from monitor.reports.reasons import PIPELINE_REASONS, REJECT_REASONS, explain, reason_rows


def test_the_catalogue_covers_exactly_the_reasons_of_every_stage():
    stages = set(GATE_REASONS) | set(SEGMENT_REASONS) | set(REASONS) | {"non_positive_stiffness"}
    assert set(PIPELINE_REASONS) == stages == set(REJECT_REASONS)
    for reason, entry in REJECT_REASONS.items():
        assert entry.kind in ("expected", "sensor", "data"), reason
        assert entry.meaning.endswith(".") and entry.for_the_belt.endswith("."), reason
        assert "_" not in entry.meaning.split("(")[0], reason  # plain words, not the code's names


def test_the_detector_writes_the_reason_the_catalogue_names():
    from pathlib import Path

    from monitor.detection import columns

    source = Path(columns.__file__).read_text(encoding="utf-8")
    assert '"non_positive_stiffness"' in source


def test_low_frequency_storage_rejects_are_called_expected_not_a_fault():
    entry = REJECT_REASONS["storage_not_above_relaxed"]
    assert entry.kind == "expected" and "not a fault" in entry.for_the_belt
    assert "lowest loading frequencies" in entry.meaning and "noise" in entry.meaning
    assert REJECT_REASONS["clipping"].kind == "sensor"
    assert explain("no_such_reason") == "a reason this version of the report does not know"


def test_rows_are_most_frequent_first_with_their_share_of_all_windows():
    rows = reason_rows({"clipping": 26, "new_reason": 24, "storage_not_above_relaxed": 55}, total=1000,
                       meanings={"new_reason": "given by the caller", "clipping": "E' <= q0 style code words"})
    assert [r[0] for r in rows] == ["storage_not_above_relaxed", "clipping", "new_reason"]
    assert rows[0][1:4] == ["55", "5.5 %", "expected, not a fault"]
    assert rows[2][4] == "given by the caller"  # a reason the catalogue does not know keeps the caller's words
    assert rows[1][3] == "points to the instrumentation" and "saturated" in rows[1][4]  # a known one keeps the plain words
