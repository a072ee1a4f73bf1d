"""TOML files: one-line configuration errors, never an unexpected one."""
import pytest

from monitor.errors import ConfigError
from monitor.iotools.config import load_belt_file, read_toml
from monitor.physics.description import BeltDescription


def belt_file(tmp_path, text):
    path = tmp_path / "belt.toml"
    path.write_text(text)
    return path


def test_a_belt_file_gives_a_default_and_overrides(tmp_path):
    default, overrides = load_belt_file(belt_file(tmp_path, "[belt]\ncord_count = 5\n\n[belts.b2]\nwidth_mm = 80.0\n"))
    assert default == BeltDescription.from_mapping({"cord_count": 5})
    assert overrides == {"b2": {"width_mm": 80.0}}


@pytest.mark.parametrize("text, words", [
    ("[belt]\ncord_diameter_mm = 1e200\n", ["[belt]", "cord_diameter_mm", "outside"]),
    ("[belt]\ngauge_length_mm = 0\n", ["[belt]", "gauge_length_mm", "outside"]),
    ("[belts.b1]\ngauge_length_mm = 1e308\n", ["[belts.b1]", "gauge_length_mm"]),
    ("[belts.b1]\ncord_E_f_MPa = 'stiff'\n", ["[belts.b1]", "must be a number"]),
    ("belt = 5\n", ["[belt] must be a table"]),
    ("belts = [1, 2]\n", ["[belts] must be a table"]),
    ("[belts]\nb1 = 3\n", ["[belts.b1] must be a table"]),
    ("[[belt]]\nwidth_mm = 1.0\n", ["[belt] must be a table"]),
    ("[belt]\ncolour = 'red'\n", ["unknown belt key"]),
    ("[extra]\n[other]\n", ["unknown table(s)", "'extra'"]),
    ("[belt\n", ["not valid TOML"]),
    ("x = " + "[" * 3000 + "]" * 3000 + "\n", ["not valid TOML"]),
])
def test_every_bad_belt_file_is_one_config_error_line(tmp_path, text, words):
    with pytest.raises(ConfigError) as info:
        load_belt_file(belt_file(tmp_path, text))
    message = str(info.value)
    assert all(w in message for w in words), message
    assert "\n" not in message and len(message) < 500


def test_unreadable_files_are_config_errors(tmp_path):
    (tmp_path / "bin.toml").write_bytes(b"\xff\xfe\x00[belt]")
    with pytest.raises(ConfigError, match="cannot read"):
        read_toml(tmp_path / "bin.toml", "belt file")
    with pytest.raises(ConfigError, match="not found"):
        read_toml(tmp_path / "missing.toml", "belt file")
    with pytest.raises(ConfigError, match="cannot read"):
        read_toml(tmp_path, "belt file")
