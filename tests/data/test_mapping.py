"""The mapping file: validated once, every problem one DataError line naming file and field."""

from pathlib import Path

import pytest
from data_helpers import mapping_text, one_line_error

from promod.data import load_mapping


@pytest.fixture
def path(tmp_path):
    return tmp_path / "map.toml"


def test_the_example_mapping_loads(path):
    path.write_text(mapping_text())
    m = load_mapping(path)
    assert m.position.is_gps and m.channels["vx"].unit == "km/h" and m.sampling.max_gap_s == 0.5
    assert set(m.sources()) == {"vx", "steer", "throttle", "brake", "ay", "r", "gear", "lat", "lon", "lap"}


def test_documented_example_is_valid(path):
    doc = (Path(__file__).resolve().parents[2] / "docs" / "mapping.md").read_text(encoding="utf-8")
    path.write_text(doc.split("```toml\n", 1)[1].split("```", 1)[0])
    assert load_mapping(path).channels["steer"].angle == "road_wheel"


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (
            ('unit = "km/h"', 'unit = "furlong"'),
            r"map\.toml: channels\.vx\.unit: unknown unit 'furlong' for vx \(speed\); known: 'm/s', 'km/h'",
        ),
        (("steering_ratio = 15.0\n", ""), r"map\.toml: channels\.steer logs the road-wheel angle: set steering_ratio"),
        (("brake_max_pressure_bar = 100.0\n", ""), r"map\.toml: channels\.brake is in bar: set brake_max_pressure_bar"),
        (("[meta]", '[meta]\ndrivr = "x"'), r"map\.toml: meta\.drivr: Extra inputs are not permitted"),
        (("rate_hz = 50.0", "rate_hz = -5"), r"map\.toml: sampling\.rate_hz: Input should be greater than 0"),
        (("[channels]", '[channels]\nspeed = { name = "S", unit = "m/s" }'), r"channels\.speed: not a mappable field"),
        (('column = "Lap"', ""), r"laps: method 'column' needs column = NAME"),
        (
            ("[position]", '[position]\nx = { name = "X", unit = "m" }'),
            r"position: give either both lat and lon or both x and y",
        ),
        (("[laps]", "[laps"), r"map\.toml: invalid TOML"),
    ],
)
def test_bad_mappings(path, edit, match):
    text = mapping_text()
    assert edit[0] in text
    path.write_text(text.replace(edit[0], edit[1], 1))
    with one_line_error(match):
        load_mapping(path)


def test_missing_mapping_file(tmp_path):
    with one_line_error(r"nope\.toml: cannot read mapping"):
        load_mapping(tmp_path / "nope.toml")
