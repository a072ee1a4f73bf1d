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
