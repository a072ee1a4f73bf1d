"""Belt descriptions: the physical range of every number, strict for files the user writes, lenient for metadata."""
import math

import pytest

from monitor.errors import ConfigError, InputDataError
from monitor.physics.description import BELT_KEYS, BELT_LIMITS, BeltDescription
from monitor.physics.model import BeltGeometry, KelvinCords

DEFAULT = BeltDescription()


def _default(key):
    return getattr(DEFAULT.geometry, key) if hasattr(DEFAULT.geometry, key) else \
        {"cord_E_f_MPa": DEFAULT.cords.modulus_MPa, "cord_eta_f_MPa_s": DEFAULT.cords.damping_MPa_s}[key]


def test_every_number_has_a_range_with_a_reason_and_the_defaults_lie_inside():
    assert set(BELT_LIMITS) == set(BELT_KEYS) - {"belt_id", "belt_type"}
    for key, (low, high, _, reason) in BELT_LIMITS.items():
        assert low < _default(key) < high and reason


@pytest.mark.parametrize("key", sorted(BELT_LIMITS))
def test_the_bounds_are_accepted_and_beyond_them_is_an_error(key):
    low, high, _, _ = BELT_LIMITS[key]
    # the cords must fit in the section, whatever the bound tried
    fit = {"cord_count": {"cord_diameter_mm": "0.1"}, "width_mm": {"cord_count": "0"}, "thickness_mm": {"cord_count": "0"},
           "cord_diameter_mm": {"cord_count": "0"}}.get(key, {})
    for value in (low, high):
        description = BeltDescription.from_mapping({key: str(value), **fit}, error=ConfigError)
        assert description.to_strings()[key] == repr(type(_default(key))(value))
    if key == "cord_count":
        outside = [-1, high + 1, "1" + "0" * 300]
    else:
        outside = [low - max(abs(low), 1) * 0.01, high * 1.01, 1e200, 1e308, -1.0]
    for value in outside:
        with pytest.raises(ConfigError) as info:
            BeltDescription.from_mapping({key: value, **fit}, error=ConfigError)
        assert key in str(info.value) and len(str(info.value)) < 300


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "1e400", "wide", "", None, True, [1.0]])
def test_values_that_are_no_numbers_are_errors(value):
    with pytest.raises(InputDataError, match="cord_diameter_mm"):
        BeltDescription.from_mapping({"cord_diameter_mm": value})


def test_a_cord_diameter_of_1e200_is_an_error_not_an_overflow():
    # regression: pi d^2 / 4 overflowed (OverflowError, exit status 1)
    with pytest.raises(ConfigError, match=r"outside \[0.1, 100\] mm"):
        BeltDescription.from_mapping({"cord_diameter_mm": "1e200"}, error=ConfigError)


def test_unknown_keys_are_an_error_for_files_shown_briefly():
    with pytest.raises(ConfigError) as info:
        BeltDescription.from_mapping({"x" * 1000: 1, "colour": "red", "a": 1, "b": 2}, error=ConfigError)
    message = str(info.value)
    assert "unknown belt key(s)" in message and "and 1 more" in message and len(message) < 400


def test_metadata_is_read_leniently_each_fallback_with_a_warning():
    values = {"belt_id": "line-7", "width_mm": "1e308", "cord_count": "6 cords", "gauge_length_mm": "900",
              "thickness_mm": "0", "cord_E_f_MPa": "nan", "colour": "black"}
    description, warnings = BeltDescription.from_metadata(values)
    assert description.belt_id == "line-7"
    assert description.geometry == BeltGeometry(gauge_length_mm=900.0)  # the one good value, defaults elsewhere
    assert description.cords == KelvinCords()
    assert len(warnings) == 5
    for key, default in (("width_mm", "75.0"), ("cord_count", "6"), ("thickness_mm", "17.0"), ("cord_E_f_MPa", "9735.3")):
        assert any(key in w and f"the default {default} is used" in w for w in warnings), key
    assert any("unknown key 'colour' ignored" in w for w in warnings)


def test_metadata_whose_values_do_not_fit_together_falls_back_to_the_defaults():
    # every value in its range, but 300 cords of 15 mm do not fit in a 75 mm section
    description, warnings = BeltDescription.from_metadata({"belt_id": "b1", "cord_count": "300", "cord_diameter_mm": "15"})
    assert description == BeltDescription("b1")
    assert len(warnings) == 1 and "no rubber matrix" in warnings[0]


def test_intact_metadata_gives_no_warning_and_round_trips():
    strings = BeltDescription("b9", "ST2500", BeltGeometry(1200.0, 80.0, 18.0, 7, 5.5), KelvinCords(9000.0, 600.0)).to_strings()
    description, warnings = BeltDescription.from_metadata(strings)
    assert warnings == [] and description.to_strings() == strings
    assert BeltDescription.from_mapping(strings) == description
    assert math.isfinite(description.geometry.cord_area_mm2)
