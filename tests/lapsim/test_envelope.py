"""The envelope: the tabulated GGV, and the one computed from the race-car model.

The vehicle envelope is checked against the time-stepping model driven in closed loop (a path
follower on a tightening spiral at held speed, full-power circles, braking in a turn, straight
braking with the best pedal, top-speed run): an independent route through the same car.
"""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from promod.lapsim.envelope import (
    EXPONENT_RANGE,
    Envelope,
    combined_limits,
    envelope_from_vehicle,
    vehicle_summary,
)
from promod.vehicle import SingleTrack, load_preset
from promod.vehicle.layout import G0
from promod.vehicle.maneuvers import (
    braking_in_turn,
    braking_test,
    cornering_limit,
    full_throttle_circle,
    top_speed_run,
)

SPEEDS = np.array([30.0, 50.0, 70.0])
CORNER_SPEEDS = np.array([12.0, 16.0, 20.0, 30.0, 50.0, 70.0, 80.0])


@pytest.fixture(scope="module")
def av21():
    return load_preset("av21")


@pytest.fixture(scope="module")
def env(av21):
    return envelope_from_vehicle(av21)


# --- the tabulated envelope ------------------------------------------------------------------


def simple_envelope(p=2.0, p_accel=None):
    v = np.array([0.0, 50.0, 100.0])
    return Envelope(
        v=v,
        ay_max=np.array([10.0, 20.0, 30.0]),
        ax_max=np.array([10.0, 2.0, -4.0]),
        ax_min=np.array([12.0, 20.0, 30.0]),
        exponent=p,
        exponent_accel=p_accel,
    )


def test_envelope_interpolates_and_combines_on_a_superellipse():
    e = simple_envelope(p=3.0)
    assert e.lateral(25.0) == pytest.approx(15.0)
    assert e.decel(50.0) == pytest.approx(20.0)
    ay = 0.5 * 20.0
    assert e.decel(50.0, ay) == pytest.approx(20.0 * (1 - 0.5**3) ** (1 / 3))
    assert e.accel(50.0, ay) == pytest.approx(2.0 * (1 - 0.5**3) ** (1 / 3))  # same p by default
    assert e.accel(50.0, 25.0) == pytest.approx(0.0)  # beyond the lateral limit: none left
    assert e.top_speed == pytest.approx(50.0 + 50.0 * 2.0 / 6.0)


def test_braking_and_accelerating_have_their_own_exponents():
    e = simple_envelope(p=1.5, p_accel=2.5)
    assert e.accel_exponent == 2.5
    assert e.decel(50.0, 10.0) == pytest.approx(20.0 * (1 - 0.5**1.5) ** (1 / 1.5))
    assert e.accel(50.0, 10.0) == pytest.approx(2.0 * (1 - 0.5**2.5) ** (1 / 2.5))
    assert e.scaled(0.9).exponent == 1.5 and e.scaled(0.9).accel_exponent == 2.5
    assert simple_envelope(p=1.5).accel_exponent == 1.5


def test_zero_lateral_limit_leaves_straight_line_limits():
    e = Envelope(v=np.array([0.0, 10.0]), ay_max=np.zeros(2), ax_max=np.ones(2), ax_min=np.ones(2))
    assert e.accel(5.0) == pytest.approx(1.0) and e.decel(5.0, 1.0) == pytest.approx(0.0)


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
    # fixed brake bias: braking in a turn is far inside the tire's friction ellipse (p = 2)
    assert EXPONENT_RANGE[0] <= env.exponent < env.accel_exponent < 2.0
    assert envelope_from_vehicle(av21) is env  # cached per params
    grid = np.linspace(0.0, 90.0, 10)
    e2 = envelope_from_vehicle(av21, v_grid=grid)
    assert_allclose(e2.v, grid)
    assert_allclose(e2.lateral(50.0), env.lateral(50.0), rtol=1e-6)
    assert (e2.exponent, e2.accel_exponent) == (env.exponent, env.accel_exponent)
    with pytest.raises(ValueError, match="ascending"):
        envelope_from_vehicle(av21, v_grid=np.array([0.0, 10.0, 5.0]))


def test_vehicle_envelope_physics(av21, env):
    mid = (env.v >= 20.0) & (env.v <= 65.0)
    assert np.all(np.diff(env.ay_max[mid]) > 0)  # downforce: grip rises with speed
    # low speed: the steering lock, not the grip (kinematic bound v²·tan δ_max / L)
    lock = np.tan(av21.steering.max_road_wheel_angle) / av21.chassis.wheelbase
    slow = (env.v > 0.0) & (env.v <= 12.5)
    assert np.all(env.ay_max[slow] < env.v[slow] ** 2 * lock)
    assert env.lateral(12.0) < 0.8 * env.lateral(20.0)
    # high speed: the power (drag plus cornering drag); no corner is holdable at top speed
    assert env.lateral(80.0) < 0.8 * env.lateral(70.0)
    assert env.lateral(env.top_speed - 0.5) < 0.4 * env.lateral(70.0)
    assert np.all(np.diff(env.ax_min[env.v >= 20]) > 0)  # drag and downforce: braking too
    assert env.ax_max[0] > 0.8 * G0  # traction-limited launch
    assert env.ax_max[-1] < 0  # beyond top speed
    assert 80.0 < env.top_speed < 95.0


def test_combined_limits_and_their_fit(av21, env):
    lim = combined_limits(av21)
    f = lim["fraction"][None, :]
    dec = lim["decel"] / lim["decel_straight"][:, None]
    acc = lim["accel"] / lim["accel_straight"][:, None]
    assert np.all(np.isfinite(dec)) and np.all((dec > 0) & (dec < 1))
    assert np.all(np.diff(dec, axis=1) < 0)  # more lateral, less braking
    assert_allclose(lim["lateral"], env.lateral(lim["v"]), rtol=1e-6)
    # the fitted superellipses follow the model's points (median fits: about half inside); one
    # exponent per side cannot follow every speed: braking stays within 8 % of the straight-line
    # decel above the model's points, the traction side (traction-limited at low speed, power-
    # limited above) within 25 %
    for share, p, over in ((dec, env.exponent, 0.08), (acc, env.accel_exponent, 0.25)):
        curve = (1.0 - f**p) ** (1.0 / p)
        assert np.all(curve - share < over) and np.all(share - curve < 0.25)
        assert 0.25 < np.mean(curve <= share) < 0.75


@pytest.fixture(scope="module")
def closed_loop(av21, env):
    model = SingleTrack(av21)
    lat = env.lateral(CORNER_SPEEDS)
    return {
        "lat": cornering_limit(model, CORNER_SPEEDS, 0.85 * lat, 1.15 * lat, speed_tol=0.003),
        "decel80": braking_test(model, 80.0).best,
        "top": top_speed_run(model),
    }


def test_vehicle_envelope_agrees_with_closed_loop_driving(env, closed_loop):
    """Steady cornering at held speed, straight braking and top speed: within a few %."""
    assert_allclose(env.lateral(CORNER_SPEEDS), closed_loop["lat"], rtol=0.05)
    assert env.decel(80.0) == pytest.approx(closed_loop["decel80"], rel=0.03)
    assert env.top_speed == pytest.approx(closed_loop["top"], rel=0.01)


def test_power_limited_cornering_agrees_with_full_throttle_circles(av21, env):
    """On a circle at full power the car settles where the envelope says it can hold v²/R."""
    radius = np.array([250.0, 350.0])
    v = np.linspace(60.0, env.top_speed, 4001)
    predicted = np.array([v[np.argmin(np.abs(env.lateral(v) - v**2 / r))] for r in radius])
    speed, ay = full_throttle_circle(SingleTrack(av21), radius, predicted)
    assert_allclose(speed, predicted, rtol=0.01)
    assert_allclose(ay, speed**2 / radius, rtol=0.01)


def _turn_braking(model, env, scale, fractions, v0):
    ay = np.array([scale * f * env.ay_max for f in fractions])
    decel = np.array([scale * np.maximum(env.decel(env.v, f * env.ay_max), 0.5) for f in fractions])
    return braking_in_turn(model, v0, 0.7 * v0, env.v, ay, decel)


@pytest.mark.parametrize("v0", [50.0, 70.0])
def test_braking_in_a_turn_at_the_combined_limit(av21, env, v0):
    """At 95 % of the envelope's combined limit the car holds the path; at 115 % it does not."""
    model = SingleTrack(av21)
    fractions = [0.25, 0.5, 0.7, 0.85]
    inside = _turn_braking(model, env, 0.95, fractions, v0)
    assert np.all(inside.controllable()), (inside.max_error, inside.max_sideslip)
    assert np.all(inside.max_sideslip < 0.1)
    beyond = _turn_braking(model, env, 1.15, fractions[1:3], v0)
    assert not np.any(beyond.controllable()), (beyond.max_error, beyond.max_sideslip)


def test_second_preset_agrees_with_its_closed_loop():
    params = load_preset("lmp_like")
    env, model = envelope_from_vehicle(params), SingleTrack(params)
    lat = env.lateral(SPEEDS)
    assert_allclose(lat, cornering_limit(model, SPEEDS, 0.85 * lat, 1.15 * lat, speed_tol=0.003), rtol=0.05)
    assert env.top_speed == pytest.approx(top_speed_run(model), rel=0.02)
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
    assert power.lateral(78.0) > 1.1 * env.lateral(78.0)  # power-limited cornering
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
    # the plausibility ranges
    assert 290.0 <= s["top_speed_mps"] * 3.6 <= 340.0
    assert 2.3 <= s["decel_g_at_80mps"] <= 3.3
    assert 2.0 <= s["lat_g"]["70"] <= 3.0
