"""Corner feedback on synthetic laps whose differences are known by construction."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from promod.adapt import Corner, TrackInfo
from promod.evaluate.corner_feedback import (
    FeedbackError,
    corner_feedback,
    delta_time,
    median_lap,
    time_at_distance,
)
from promod.sim.results import LapResult, Trace
from promod.vehicle import load_preset

L = 1000.0
HZ = 50.0
# two corners: T1 braking at 200 m, apex 300 m, exit 380 m; T2 braking at 900 m, across the line
T1 = Corner(0, 200.0, 250.0, 300.0, 380.0, 900.0, +1, 60.0, 30.0)
T2 = Corner(1, 900.0, 930.0, 980.0, 40.0, 200.0, -1, 60.0, 35.0)
INFO = TrackInfo((T1, T2), L)


def _speed(s, slow_in_t1=0.0):
    """A speed profile [m/s]: 50 m/s, dips at the apexes; `slow_in_t1` lowers T1 only."""
    u2 = (s - 980.0 + 500.0) % L - 500.0  # distance from T2's apex, across the line
    v = 50.0 - 20.0 * np.exp(-(((s - 300.0) / 40.0) ** 2)) - 15.0 * np.exp(-((u2 / 40.0) ** 2))
    bump = np.where((s > 220.0) & (s < 360.0), np.sin(np.pi * (s - 220.0) / 140.0) ** 2, 0.0)
    return v - slow_in_t1 * bump


def _lap(slow_in_t1=0.0, *, brake_at=200.0, understeer=0.0, stop_at=None, tap_at=None):
    """Integrate a lap at the speed profile (s → t), with brake from `brake_at` to the apex."""
    s_fine = np.linspace(0.0, L, 20001)
    v_fine = _speed(s_fine, slow_in_t1)
    t_fine = np.concatenate([[0.0], np.cumsum(np.diff(s_fine) / (0.5 * (v_fine[1:] + v_fine[:-1])))])
    t = np.arange(0.0, t_fine[-1], 1.0 / HZ)
    s = np.interp(t, t_fine, s_fine)
    if stop_at is not None:
        keep = s <= stop_at
        t, s = t[keep], s[keep]
    v = _speed(s, slow_in_t1)
    brake = np.where((s >= brake_at) & (s < 300.0), 0.8, 0.0) + np.where((s >= 900.0) & (s < 980.0), 0.6, 0.0)
    if tap_at is not None:  # a short brake tap on the straight before T1 (a mistake, not a brake point)
        brake += np.where((s >= tap_at) & (s < tap_at + 4.0), 0.2, 0.0)
    params = load_preset("av21")
    wb, ratio = params.chassis.wheelbase, params.steering.ratio
    kappa = np.where((s > 250.0) & (s < 380.0), 1 / 80.0, 0.0) - np.where((s > 930.0) | (s < 40.0), 1 / 90.0, 0.0)
    r = v * kappa
    steer = ratio * (wb * kappa + understeer * np.sign(kappa))  # road wheel beyond kinematic: understeer
    z = np.zeros_like(t)
    tr = Trace(
        t=t,
        s=np.mod(s, L),
        n=z,
        x=s,
        y=z,
        psi=z,
        vx=v,
        vy=z,
        r=r,
        ax=z,
        ay=z,
        steer=steer,
        throttle=np.where(brake > 0, 0.0, 1.0),
        brake=brake,
        gear=z,
        sideslip=z,
    )
    done = stop_at is None
    return LapResult(done, float(t_fine[-1]) if done else float("nan"), None, float("nan"), tr)


def test_time_at_distance_is_the_lap_integral():
    lap = _lap()
    t = time_at_distance(lap, L, np.array([0.0, 500.0, L]))
    assert t[0] == pytest.approx(0.0, abs=1e-9)
    assert t[2] == pytest.approx(lap.trace.t[-1], abs=0.03)  # one control step of the last sample


def test_delta_time_only_in_the_slower_corner():
    fast, slow = _lap(), _lap(slow_in_t1=5.0)
    s = np.linspace(0.0, L - 25.0, 400)
    d = delta_time(slow, fast, L, s)
    before, after = s < 215.0, s > 365.0
    assert_allclose(d[before], 0.0, atol=1e-3)
    lost = slow.lap_time - fast.lap_time
    assert lost > 0.1  # the construction: 5 m/s slower over 140 m of T1
    assert_allclose(d[after], lost, atol=0.02)  # the whole offset is there by the corner's exit
    fb = corner_feedback(slow, fast, INFO, load_preset("av21"))
    assert [f.corner for f in fb] == [1, 2]
    assert fb[0].delta_time_s == pytest.approx(lost, abs=0.02)
    assert fb[1].delta_time_s == pytest.approx(0.0, abs=0.02)  # T2 wraps across the line: nothing lost
    assert fb[0].min_speed < fb[0].min_speed_ref - 4.0
    assert fb[1].min_speed == pytest.approx(fb[1].min_speed_ref, abs=0.01)  # samples fall elsewhere


def test_brake_points_speeds_and_balance():
    ref = _lap()
    late = _lap(brake_at=230.0, understeer=0.01)
    fb = corner_feedback(late, ref, INFO, load_preset("av21"))
    t1, t2 = fb
    assert t1.brake_point_m == pytest.approx(230.0, abs=1.5) and t1.brake_point_ref_m == pytest.approx(200.0, abs=1.5)
    assert t1.brake_point_delta_m == pytest.approx(30.0, abs=2.0)  # later than the reference
    assert t2.brake_point_m == pytest.approx(900.0, abs=1.5)  # T2 brakes before the line
    tapped = corner_feedback(_lap(tap_at=120.0), ref, INFO, load_preset("av21"))[0]
    assert tapped.brake_point_m == pytest.approx(200.0, abs=1.5)  # the main braking, not the tap at 120 m
    assert t1.peak_brake == pytest.approx(0.8) and t2.peak_brake == pytest.approx(0.6)
    assert t1.apex_speed == pytest.approx(_speed(np.array([300.0]))[0], abs=0.2)
    for f in fb:  # +10 mrad beyond kinematic steering, either direction of turn, is understeer
        assert f.balance["apex"].verdict == "understeer"
        assert f.balance["apex"].understeer_mrad == pytest.approx(10.0, abs=0.5)
        assert f.balance_ref["apex"].verdict == "neutral"


def test_a_failed_lap_has_no_figures_past_its_end():
    ref, failed = _lap(), _lap(stop_at=600.0)
    fb = corner_feedback(failed, ref, INFO, load_preset("av21"))
    assert fb[0].delta_time_s is not None and fb[0].apex_speed is not None
    assert fb[1].delta_time_s is None and fb[1].apex_speed is None
    with pytest.raises(FeedbackError, match="no completed lap"):
        median_lap([failed])
    assert median_lap([_lap(3.0), ref, _lap(5.0)]).lap_time == pytest.approx(_lap(3.0).lap_time)
