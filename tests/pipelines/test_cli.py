"""The command line itself: every command listed and registered, and only the command run imported."""
import subprocess
import sys

import pytest

from pipelines.cli import build_parser, main
from pipelines.commands import COMMANDS


@pytest.mark.parametrize("name", COMMANDS)
def test_each_listed_command_registers_itself_with_its_options(name, capsys):
    parser = build_parser(name)
    sub = next(a for a in parser._actions if a.dest == "command")
    assert set(sub.choices) == set(COMMANDS)
    assert len(sub.choices[name]._actions) > 1  # its options, beyond --help
    with pytest.raises(SystemExit) as stop:
        main([name, "--help"])
    assert stop.value.code == 0 and name in capsys.readouterr().out


def test_the_top_level_help_imports_no_command():
    """``belt-monitor --help`` lists every command without importing their modules (nor pandas)."""
    code = ("import sys; from pipelines.cli import build_parser; build_parser().format_help(); "
            "loaded = [m for m in sys.modules if m.startswith('pipelines.commands.') or m in ('pandas', 'numpy')]; "
            "print(','.join(loaded))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == ""


def test_an_unknown_command_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["nonsense"])
    assert stop.value.code == 2 and "invalid choice" in capsys.readouterr().err


def _usage_error(argv, capsys) -> str:
    """Run ``argv``; assert exit status 2 and one line on stderr; return it."""
    with pytest.raises(SystemExit) as stop:
        main(argv)
    err = capsys.readouterr().err
    assert stop.value.code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


def test_version_is_printed(capsys):
    from monitor import __version__

    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0 and capsys.readouterr().out.strip() == f"belt-monitor {__version__}"


def test_options_are_never_abbreviated_and_the_subcommand_names_itself(tmp_path, capsys):
    recording = tmp_path / "x.mcap"
    recording.write_bytes(b"")
    line = _usage_error(["replay", str(recording), "--out", str(tmp_path), "--baselin", "b.json"], capsys)
    assert line.startswith("belt-monitor replay: error: unrecognized arguments: --baselin")
    assert line.endswith("(see belt-monitor replay --help)")


def test_an_output_directory_that_is_a_file_is_a_usage_error(tmp_path, capsys):
    recording = tmp_path / "r.mcap"
    recording.write_bytes(b"")
    taken = tmp_path / "taken"
    taken.write_text("")
    line = _usage_error(["replay", str(recording), "--out", str(taken)], capsys)
    assert f"argument --out: {taken} exists and is not a directory" in line


@pytest.mark.parametrize("argv, expected", [
    (["replay", "{rec}", "--out", "{tmp}/o", "--periods", "0"], "argument --periods: expected a whole number of at least 1"),
    (["replay", "{rec}", "--out", "{tmp}/o", "--commission-days", "-1"], "argument --commission-days: expected a number of at least 0"),
    (["identify", "{csv}", "--periods", "-1"], "argument --periods: expected a number above 0, got -1"),
])
def test_bad_option_values_are_usage_errors_everywhere(argv, expected, tmp_path, capsys):
    rec, csv = tmp_path / "r.mcap", tmp_path / "t.csv"
    rec.write_bytes(b"")
    csv.write_text("time_s,displacement_mm,tension_N\n")
    fill = {"rec": rec, "csv": csv, "tmp": tmp_path}
    line = _usage_error([a.format(**fill) for a in argv], capsys)
    assert expected.format(**fill) in line


def test_a_directory_given_to_identify_is_named_as_one(tmp_path, capsys):
    assert main(["identify", str(tmp_path)]) == 3
    assert capsys.readouterr().err.strip().splitlines() == [f"belt-monitor: {tmp_path} is a directory, not a CSV file"]


def test_an_mcap_given_to_identify_points_to_replay(capsys):
    from tests.helpers import RECORDINGS

    path = RECORDINGS / "healthy.mcap"
    assert main(["identify", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"belt-monitor: {path} is an MCAP recording, not a lab CSV: replay it with "
                   f"belt-monitor replay {path} --out DIR"]


def test_a_summary_given_as_state_says_which_file_to_give(tmp_path, capsys):
    from tests.helpers import RECORDINGS

    summary = tmp_path / "summary.json"
    summary.write_text('{"schema_version": 1, "generator": "belt-monitor 0.1.0 replay", "inputs": []}')
    status = main(["replay", str(RECORDINGS / "healthy.mcap"), "--out", str(tmp_path / "o"), "--state", str(summary)])
    assert status == 3
    assert capsys.readouterr().err.strip().splitlines() == [
        f"belt-monitor: {summary}: not a detector state: a replay's summary; give the detection_state.json beside it"]


def test_long_error_messages_are_cut_to_one_bounded_line():
    from pipelines.cli import MAX_MESSAGE_CHARS, _one_line

    text = _one_line(ValueError("field " + "x" * 50_000 + "\nsecond line"))
    assert len(text) <= MAX_MESSAGE_CHARS and "\n" not in text and text.endswith("chars)")


def test_an_option_converter_that_fails_unexpectedly_is_one_line_and_exit_2(monkeypatch, capsys, tmp_path):
    """argparse turns only ValueError, TypeError and ArgumentTypeError into usage errors."""
    import pipelines.commands.identify as identify

    def overflowing(text):
        raise OverflowError("result would overflow")

    monkeypatch.setattr(identify, "_utc", overflowing)
    assert main(["identify", str(tmp_path / "lab.csv"), "--start-time", "2024-01-01"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "OverflowError: result would overflow" in err and "Traceback" not in err
