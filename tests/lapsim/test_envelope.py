"""The envelope: the tabulated GGV, and the one computed from the race-car model.

The vehicle envelope is checked against the time-stepping model driven in closed loop (steer
ramp, braking with the best pedal, top-speed run): an independent route through the same car.
"""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from promod.lapsim.envelope import Envelope, envelope_from_vehicle, vehicle_summary
from promod.vehicle import SingleTrack, load_preset
from promod.vehicle.layout import G0
from promod.vehicle.maneuvers import braking_test, steer_ramp, top_speed_run

SPEEDS = np.array([30.0, 50.0, 70.0])


@pytest.fixture(scope="module")
def av21():
    return load_preset("av21")


@pytest.fixture(scope="module")
def env(av21):
    return envelope_from_vehicle(av21)


# --- the tabulated envelope ------------------------------------------------------------------


def simple_envelope(p=2.0):
    v = np.array([0.0, 50.0, 100.0])
    return Envelope(v=v, ay_max=np.array([10.0, 20.0, 30.0]), ax_max=np.array([10.0, 2.0, -4.0]),
                    ax_min=np.array([12.0, 20.0, 30.0]), exponent=p)


def test_envelope_interpolates_and_combines_on_a_superellipse():
    e = simple_envelope(p=3.0)
    assert e.lateral(25.0) == pytest.approx(15.0)
    assert e.decel(50.0) == pytest.approx(20.0)
    ay = 0.5 * 20.0
    assert e.decel(50.0, ay) == pytest.approx(20.0 * (1 - 0.5**3) ** (1 / 3))
    assert e.accel(50.0, 25.0) == pytest.approx(0.0)  # beyond the lateral limit: none left
    assert e.top_speed == pytest.approx(50.0 + 50.0 * 2.0 / 6.0)


def test_scaled_envelope_keeps_negative_forward_acceleration():
    e = simple_envelope().scaled(0.8)
    assert_allclose(e.ay_max, [8.0, 16.0, 24.0])
    assert_allclose(e.ax_max, [8.0, 1.6, -4.0])
    with pytest.raises(ValueError, match="envelope scale"):
        simple_envelope().scaled(0.0)


# --- the envelope of the race car ------------------------------------------------------------


def test_vehicle_envelope_shape_and_cache(av21, env):
    assert env.v[0] == 0.0 and np.all(np.diff(env.v) > 0) and env.v[-1] > env.top_speed
    for arr in (env.ay_max, env.ax_max, env.ax_min):
        assert arr.shape == env.v.shape and np.all(np.isfinite(arr))
    assert np.all(env.ay_max > 0) and np.all(env.ax_min > 0)
    assert env.exponent == 2.0
    assert envelope_from_vehicle(av21) is env  # cached per params
    grid = np.linspace(0.0, 90.0, 10)
    e2 = envelope_from_vehicle(av21, v_grid=grid)
    assert_allclose(e2.v, grid)
    assert_allclose(e2.lateral(50.0), env.lateral(50.0), rtol=1e-6)
    with pytest.raises(ValueError, match="ascending"):
        envelope_from_vehicle(av21, v_grid=np.array([0.0, 10.0, 5.0]))


def test_vehicle_envelope_physics(env):
    fast = env.v <= 90.0
    assert np.all(np.diff(env.ay_max[fast]) > 0)  # downforce: grip rises with speed
    assert np.all(np.diff(env.ax_min[env.v >= 20]) > 0)  # drag and downforce: braking too
    assert env.ax_max[0] > 0.8 * G0  # traction-limited launch
    assert env.ax_max[-1] < 0  # beyond top speed
    assert 80.0 < env.top_speed < 95.0


@pytest.fixture(scope="module")
def closed_loop(av21):
    model = SingleTrack(av21)
    return {
        "lat": steer_ramp(model, SPEEDS),
        "decel80": braking_test(model, 80.0).best,
        "top": top_speed_run(model),
    }


def test_vehicle_envelope_agrees_with_closed_loop_driving(env, closed_loop):
    """Within 10 % (the envelope is quasi-steady; the manoeuvres are slow but finite)."""
    assert_allclose(env.lateral(SPEEDS), closed_loop["lat"], rtol=0.10)
    assert env.decel(80.0) == pytest.approx(closed_loop["decel80"], rel=0.10)
    assert env.top_speed == pytest.approx(closed_loop["top"], rel=0.10)
    # in fact much closer than that: the same tire, load and powertrain functions
    assert_allclose(env.lateral(SPEEDS), closed_loop["lat"], rtol=0.05)
    assert env.decel(80.0) == pytest.approx(closed_loop["decel80"], rel=0.03)
    assert env.top_speed == pytest.approx(closed_loop["top"], rel=0.01)


def test_second_preset_agrees_with_its_closed_loop():
    params = load_preset("lmp_like")
    env, model = envelope_from_vehicle(params), SingleTrack(params)
    assert_allclose(env.lateral(SPEEDS), steer_ramp(model, SPEEDS), rtol=0.10)
    assert env.top_speed == pytest.approx(top_speed_run(model), rel=0.05)
    assert env.lateral(70.0) > envelope_from_vehicle(load_preset("av21")).lateral(70.0)


def test_setup_changes_move_the_envelope_the_right_way(av21, env):
    more_df = envelope_from_vehicle(load_preset("av21", {"downforce_scale": 1.5}))
    assert more_df.lateral(70.0) > 1.1 * env.lateral(70.0)
    assert more_df.lateral(0.0) == pytest.approx(env.lateral(0.0), rel=0.02)
    # same drag; only the rolling resistance of the extra downforce costs a little top speed
    assert 0.99 * env.top_speed < more_df.top_speed < env.top_speed
    grip = envelope_from_vehicle(load_preset("av21", {"grip_scale": 1.1}))
    assert 1.05 < grip.lateral(50.0) / env.lateral(50.0) < 1.12
    power = envelope_from_vehicle(load_preset("av21", {"power_scale": 1.2}))
    assert power.top_speed > env.top_speed * 1.04
    heavy = envelope_from_vehicle(load_preset("av21", {"mass": 900.0}))
    assert heavy.lateral(50.0) < env.lateral(50.0) and heavy.accel(40.0) < env.accel(40.0)
    rear_bias = envelope_from_vehicle(load_preset("av21", {"brake_bias": 0.35}))
    assert rear_bias.decel(80.0) < 0.9 * env.decel(80.0)  # the rear locks early


def test_vehicle_summary(av21, env):
    s = vehicle_summary(av21)
    assert set(s) == {"top_speed_mps", "decel_g_at_80mps", "lat_g"}
    assert set(s["lat_g"]) == {"30", "50", "70"}
    assert s["top_speed_mps"] == pytest.approx(env.top_speed)
    assert s["decel_g_at_80mps"] == pytest.approx(env.decel(80.0) / G0)
    assert s["lat_g"]["70"] == pytest.approx(env.lateral(70.0) / G0)
    assert all(isinstance(v, float) for v in (s["top_speed_mps"], *s["lat_g"].values()))
