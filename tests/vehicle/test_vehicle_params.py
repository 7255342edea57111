"""Presets, setups and the packed parameter layout."""

import re

import numpy as np
import pytest
from pydantic import ValidationError

from promod.errors import ConfigError
from promod.vehicle import (
    N_STATE,
    PARAM_FIELDS,
    STATE_FIELDS,
    Setup,
    VehicleParams,
    load_preset,
    params_to_array,
    preset_names,
)
from promod.vehicle import layout as L


def test_presets_are_listed_and_load():
    names = preset_names()
    assert {"av21", "lmp_like"} <= set(names)
    for name in names:
        p = load_preset(name)
        assert isinstance(p, VehicleParams) and p.name == name


def test_av21_carries_the_design_figures(av21):
    c, a, t, pt = av21.chassis, av21.aero, av21.tire, av21.powertrain
    assert (c.mass, c.yaw_inertia, c.wheelbase, c.cg_to_front) == (790.0, 1000.0, 2.9718, 1.7238)
    assert (c.cg_height, c.track_front, c.track_rear) == (0.275, 1.638, 1.523)
    assert (t.radius, a.cda, a.cla_front, a.cla_rear) == (0.3118, 0.8581, 0.65, 1.18)
    assert a.air_density == 1.225
    assert pt.gear_ratios == (2.9167, 1.875, 1.3809, 1.1154, 0.96, 0.8889) and pt.final_drive == 3.0
    assert max(pt.torque_curve_nm) == 567.0
    curve = zip(pt.torque_curve_rpm, pt.torque_curve_nm, strict=True)
    peak_kw = max(rpm * np.pi / 30 * nm for rpm, nm in curve) / 1e3
    assert peak_kw == pytest.approx(353.0, rel=0.01)
    assert (av21.steering.ratio, av21.steering.max_road_wheel_angle) == (15.0, 0.279)
    assert av21.brakes.bias_front == 0.54
    assert (t.b_lat, t.c_lat, t.d_lat, t.e_lat) == (10.0, 1.603, 1.654, 1.0)
    assert (t.b_long, t.c_long, t.d_long, t.e_long) == (18.0, 2.0, 1.7168, 1.0)
    assert (t.fz0, t.eps_lat, t.eps_long) == (3114.0, -0.178, -0.289)


def test_preset_file_cites_every_figure():
    from importlib import resources

    text = (resources.files("promod.vehicle") / "presets" / "av21.toml").read_text()
    for line in text.splitlines():
        code = line.split("#")[0].strip()
        if "=" in code and not code.startswith(("name", "description", "enabled")):
            key = code.split("=")[0].strip()
            if key.startswith("lambda_mu"):
                continue  # explained in the block comment above them
            assert "#" in line or key.startswith("torque_curve"), f"uncited figure: {line}"


def test_unknown_preset_names_the_known_ones():
    with pytest.raises(ConfigError, match=r"unknown vehicle preset 'nope'; known: .*av21"):
        load_preset("nope")


def test_bad_setup_field_is_one_line_naming_the_field():
    with pytest.raises(ConfigError, match=r"^setup: mass: Input should be greater than 0") as err:
        load_preset("av21", {"mass": -5.0})
    assert "\n" not in str(err.value)
    with pytest.raises(ConfigError, match=r"setup: downforce_scal: Extra inputs are not permitted"):
        load_preset("av21", {"downforce_scal": 1.2})


def test_bad_preset_file_names_file_and_field(tmp_path, av21):
    data = av21.model_dump()
    text = (
        'name = "x"\n[chassis]\nmass = -1.0\nyaw_inertia = 1.0\nwheelbase = 3.0\n'
        "cg_to_front = 1.5\ncg_height = 0.3\ntrack_front = 1.6\ntrack_rear = 1.6\n"
    )
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_preset(str(path))
    msg = str(err.value)
    assert msg.startswith(str(path)) and "chassis.mass" in msg and "aero: Field required" in msg
    assert "\n" not in msg
    path.write_text("name = [")
    with pytest.raises(ConfigError, match="invalid TOML"):
        load_preset(str(path))
    assert data["chassis"]["mass"] == 790.0


def test_cross_field_validation(av21):
    d = av21.model_dump()
    d["chassis"]["cg_to_front"] = 5.0
    with pytest.raises(ValidationError, match=r"cg_to_front \(5.0 m\) must be below the wheelbase"):
        VehicleParams.model_validate(d)
    d = av21.model_dump()
    d["powertrain"]["gear_ratios"] = (1.0, 2.0)
    with pytest.raises(ValidationError, match="strictly descending"):
        VehicleParams.model_validate(d)
    d = av21.model_dump()
    d["powertrain"]["torque_curve_nm"] = (1.0, 2.0)
    with pytest.raises(ValidationError, match="has 7 points but torque_curve_nm has 2"):
        VehicleParams.model_validate(d)


def test_models_are_frozen(av21):
    with pytest.raises(ValidationError):
        av21.chassis.mass = 800.0


def test_setup_applies_and_revalidates(av21):
    s = Setup(brake_bias=0.6, aero_balance=0.4, downforce_scale=1.5, grip_scale=1.1, power_scale=0.9, mass=850.0)
    p = load_preset("av21", s)
    total = av21.aero.cla_front + av21.aero.cla_rear
    assert p.brakes.bias_front == 0.6
    assert p.aero.cla_front == pytest.approx(0.4 * 1.5 * total)
    assert p.aero.cla_rear == pytest.approx(0.6 * 1.5 * total)
    assert p.tire.lambda_mu_lat == pytest.approx(1.1 * av21.tire.lambda_mu_lat)
    assert p.tire.lambda_mu_long == pytest.approx(1.1 * av21.tire.lambda_mu_long)
    assert p.powertrain.power_scale == pytest.approx(0.9)
    assert p.chassis.mass == 850.0 and p.chassis.yaw_inertia == av21.chassis.yaw_inertia
    # dict form and default setup
    assert load_preset("av21", {"brake_bias": 0.6}).brakes.bias_front == 0.6
    assert load_preset("av21", Setup()) == av21
    # the balance alone keeps the total downforce
    q = load_preset("av21", {"aero_balance": 0.5})
    assert q.aero.cla_front + q.aero.cla_rear == pytest.approx(total)
    # power scale reaches the kernel's torque curve
    arr, base = params_to_array(p), params_to_array(av21)
    t0 = L.P_CURVE_T0
    assert_ratio = arr[t0 : t0 + 7] / base[t0 : t0 + 7]
    np.testing.assert_allclose(assert_ratio, 0.9)


def test_layout_is_written_once():
    assert STATE_FIELDS[:6] == ("x", "y", "yaw", "vx", "vy", "r")
    for name in ("ax", "ay", "gear", "steer"):
        assert name in STATE_FIELDS
    assert (L.X, L.Y, L.YAW, L.VX, L.VY, L.R) == tuple(range(6))
    assert STATE_FIELDS[L.AX] == "ax" and STATE_FIELDS[L.AY] == "ay"
    assert STATE_FIELDS[L.GEAR] == "gear" and STATE_FIELDS[L.STEER_ANGLE] == "steer"
    assert N_STATE == len(STATE_FIELDS) and len(set(STATE_FIELDS)) == N_STATE
    assert (L.STEER, L.THROTTLE, L.BRAKE) == (0, 1, 2)
    assert len(set(PARAM_FIELDS)) == len(PARAM_FIELDS) == L.N_PARAM
    # every P_* constant points at the field of its own name
    for const, value in vars(L).items():
        if re.fullmatch(r"P_[A-Z0-9_]+", const) and const not in ("P_CURVE_W0", "P_CURVE_T0"):
            field = PARAM_FIELDS[value]
            assert field.replace("_", "") == const[2:].lower().replace("_", ""), (const, field)


def test_params_to_array_packs_si_values(av21):
    p = params_to_array(av21)
    assert p.dtype == np.float64 and p.shape == (L.N_PARAM,)
    assert p[L.P_LR] == pytest.approx(2.9718 - 1.7238)
    assert p[L.P_N_GEARS] == 6 and p[L.P_GEAR_1 + 5] == 0.8889
    assert p[L.P_REV_LIMIT] == pytest.approx(7500 * np.pi / 30)
    assert p[L.P_D_LAT] == pytest.approx(1.654 * av21.tire.lambda_mu_lat)
    np.testing.assert_array_equal(av21.to_array(), p)
