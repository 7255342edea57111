"""Setups files: named setups, grids, re-validation of every setup before anything is driven."""

import pytest

from promod.errors import ConfigError
from promod.sweep import SetupSpec, load_setups, setup_params
from promod.vehicle import load_preset


def _file(tmp_path, text):
    p = tmp_path / "setups.toml"
    p.write_text(text)
    return p


def test_named_and_grid_setups(tmp_path):
    spec = load_setups(
        _file(
            tmp_path,
            """
base = "av21"
[[setups]]
name = "baseline"
[[setups]]
name = "low-drag"
parameters = { downforce_scale = 0.8, "aero.cda" = 0.8 }
[grid]
downforce_scale = [0.9, 1.1]
brake_bias = [0.5, 0.56]
""",
        )
    )
    names = [s.name for s in spec.setups]
    assert names[:2] == ["baseline", "low-drag"] and len(names) == 6
    assert "downforce_scale=0.9,brake_bias=0.56" in names
    assert spec.swept == ("downforce_scale", "aero.cda", "brake_bias")


def test_setup_params_apply_overrides_and_setup_fields():
    base = load_preset("av21")
    p = setup_params(SetupSpec("x", "av21", {"downforce_scale": 0.5, "aero.cda": 0.7, "brake_bias": 0.6}))
    assert p.aero.cda == 0.7 and p.brakes.bias_front == 0.6
    assert p.aero.cla_front == pytest.approx(0.5 * base.aero.cla_front)


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ('[[setups]]\nname = "a"\nparameters = { "aero.nope" = 1.0 }', "setup 'a': unknown parameter 'aero.nope'"),
        ('[[setups]]\nname = "b"\nparameters = { brake_bias = 1.5 }', "setup 'b'"),
        ('[[setups]]\nname = "c"\nparameters = { "aero.cda" = -1.0 }', "setup 'c': aero.cda"),
        ('[[setups]]\nname = "d"\n[[setups]]\nname = "d"', "setup names repeat: ['d']"),
        ('base = "av21"', "nothing to sweep"),
        ("[grid]\nmass = []", "grid.mass has no values"),
        ("[[setups]]\nname = 'e'\ncolour = 'red'", "setups.0.colour"),
    ],
)
def test_bad_setups_are_one_config_error(tmp_path, text, needle):
    with pytest.raises(ConfigError, match=None) as exc:
        load_setups(_file(tmp_path, text))
    assert needle in str(exc.value) and len(str(exc.value).splitlines()) == 1


def test_effective_value_of_a_parameter_a_setup_leaves_alone():
    from promod.sweep import effective_value

    base, p = SetupSpec("base", "av21", {}), load_preset("av21")
    assert effective_value(base, "downforce_scale") == 1.0  # a scale's default
    assert effective_value(base, "brake_bias") == p.brakes.bias_front  # the preset's own figure
    assert effective_value(base, "aero.cda") == p.aero.cda
    assert effective_value(SetupSpec("x", "av21", {"brake_bias": 0.6}), "brake_bias") == 0.6
