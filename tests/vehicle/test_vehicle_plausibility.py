"""AV-21 plausibility, measured by driving the model in closed loop (not by formula).

Ranges (from the project's vehicle issue and public IAC figures, in g = 9.80665 m/s²):
top speed 290–340 km/h; best unlocked braking at 80 m/s 2.3–3.3 g; quasi-steady lateral
1.6–2.6 g at 30 m/s, 1.8–2.8 g at 50 m/s, 2.0–3.0 g at 70 m/s (downforce makes it rise).
"""

import numpy as np
import pytest

from promod.vehicle import layout as L
from promod.vehicle.layout import G0
from promod.vehicle.maneuvers import braking_test, steer_ramp, top_speed_run

LATERAL_RANGES_G = {30.0: (1.6, 2.6), 50.0: (1.8, 2.8), 70.0: (2.0, 3.0)}


@pytest.fixture(scope="module")
def lateral(av21_model):
    speeds = np.array(list(LATERAL_RANGES_G))
    return dict(zip(speeds, steer_ramp(av21_model, speeds) / G0, strict=True))


def test_top_speed(av21_model):
    v = top_speed_run(av21_model)
    assert 290.0 <= v * 3.6 <= 340.0


def test_braking_at_80_mps_best_pedal_and_lock_up(av21_model):
    res = braking_test(av21_model, 80.0)
    assert 2.3 <= res.best / G0 <= 3.3
    assert 0.5 < res.best_pedal < 1.0  # the maximum is not at full pedal (no ABS) ...
    assert res.locked[-1]  # ... full pedal locks wheels
    assert res.decel[-1] < res.best  # and brakes less
    assert not np.any(res.locked[res.pedals <= res.best_pedal])


def test_steady_lateral_in_documented_ranges(lateral):
    for v, (lo, hi) in LATERAL_RANGES_G.items():
        assert lo <= lateral[v] <= hi, (v, lateral[v])
    assert lateral[30.0] < lateral[50.0] < lateral[70.0]  # downforce


def _corner_then(model, speed, steer_road, action, t_hold=6.0, t_after=2.0):
    """Speed-held constant-steer corner (steer eased in over 3 s), then `action` for t_after s.

    Returns (ay before [m/s²], max |sideslip| after while faster than 15 m/s [rad]).
    """
    b = len(steer_road)
    v0 = np.full(b, speed)
    s = model.initial_state(v0)
    u = np.zeros((b, 3))
    integ = np.zeros(b)
    beta_max = np.zeros(b)
    for k in range(int((t_hold + t_after) / 0.01)):
        t = k * 0.01
        err = v0 - s[:, L.VX]
        integ += err * 0.01
        u[:, 0] = model.steering_ratio * np.asarray(steer_road) * min(t / 3.0, 1.0)
        u[:, 1] = np.clip(0.3 + 0.5 * err + 0.5 * integ, 0.0, 1.0)
        if t >= t_hold:
            u[:, 1:] = action
        s = model.advance(s, u, 10)
        if abs(t - (t_hold - 0.01)) < 1e-9:
            ay_before = s[:, L.AY].copy()
        if t >= t_hold:
            beta = np.abs(np.arctan2(s[:, L.VY], s[:, L.VX]))
            beta_max = np.maximum(beta_max, np.where(s[:, L.VX] > 15.0, beta, 0.0))
    return ay_before, beta_max


def test_lift_off_at_the_limit_spins_but_not_well_below_it(av21_model):
    """Lift-off oversteer: sideslip diverges after a lift at the limit, not at ~50 % of it."""
    steer = [0.01, 0.035, 0.05]  # road-wheel angle at 50 m/s: ~0.85 g, at and past the limit
    ay, beta = _corner_then(av21_model, 50.0, steer, action=[0.0, 0.0], t_after=3.0)
    assert ay[0] / G0 < 1.0 and np.all(ay[1:] / G0 > 2.2)
    assert beta[0] < 0.05  # controllable
    assert np.all(beta[1:] > 0.5)  # spin: more than 30° of sideslip


def test_brake_in_a_fast_corner_spins(av21_model):
    """Trail braking hard with the steering held: the unloaded rear lets go."""
    ay, beta = _corner_then(av21_model, 50.0, [0.035], action=[0.0, 0.4], t_after=1.5)
    assert ay[0] / G0 > 2.0 and beta[0] > 0.5
