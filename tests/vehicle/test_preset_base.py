"""Presets that inherit from a base preset (`base = "av21"` plus the figures that differ)."""

import pytest

from promod.errors import ConfigError
from promod.vehicle import load_preset


def test_changed_cars_differ_from_av21_only_where_they_say():
    base = load_preset("av21").model_dump()
    changed = {
        "av21_low_grip": {("tire", "lambda_mu_lat"): 1.28 * 0.90},
        "av21_low_downforce": {("aero", "cla_front"): 0.65 * 0.75, ("aero", "cla_rear"): 1.18 * 0.75},
        "av21_more_power": {("powertrain", "power_scale"): 1.15},
    }
    for name, diff in changed.items():
        p = load_preset(name).model_dump()
        assert p["name"] == name
        for (table, key), value in diff.items():
            assert p[table][key] == pytest.approx(value, rel=1e-12)
        for table, fields in base.items():
            if not isinstance(fields, dict):
                continue
            for key, value in fields.items():
                if (table, key) not in diff:
                    assert p[table][key] == value, f"{name}: {table}.{key} changed"


def test_base_of_a_file_preset_and_unknown_base(tmp_path):
    f = tmp_path / "car.toml"
    f.write_text('base = "av21"\nname = "car"\n[chassis]\nmass = 865.0\n')
    p = load_preset(str(f))
    assert p.chassis.mass == 865.0 and p.chassis.wheelbase == load_preset("av21").chassis.wheelbase
    f.write_text('base = "nope"\nname = "car"\n')
    with pytest.raises(ConfigError, match="unknown base preset 'nope'"):
        load_preset(str(f))
