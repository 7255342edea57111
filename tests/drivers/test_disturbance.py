"""Disturbances a reference driver corrects while recording (DART): steering kicks and pedal gains."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from promod.drivers.reference import ReferenceDriver
from promod.sim import FailureCriteria, simulate_laps
from promod.track import builtin
from promod.vehicle import SingleTrack, load_preset

TRACK = "halvorsund"


@pytest.fixture(scope="module")
def car():
    return SingleTrack(load_preset("av21"))


def drive(car, steer=0.0, pedal=0.0, seconds=6.0):
    """A few seconds of two cars from the start; (applied inputs, own commands) per sample of car 0."""
    ref = ReferenceDriver("smooth", car, builtin(TRACK))
    ref.record_aims, ref.disturbance, ref.pedal_disturbance = True, steer, pedal
    res = simulate_laps(
        car,
        ref,
        ref.circuit,
        batch=2,
        laps=1,
        rng=np.random.default_rng(11),
        criteria=FailureCriteria(max_lap_time=seconds),
    )
    tr = res.laps[0][0].trace
    applied = np.stack([tr.steer, tr.throttle, tr.brake], axis=1)
    return applied, ref.commands(0, np.asarray(tr.t))


def test_without_disturbances_the_car_gets_the_drivers_commands(car):
    applied, own = drive(car)
    assert_allclose(applied, own)


def test_a_steering_kick_moves_the_wheel_only(car):
    applied, own = drive(car, steer=0.08)
    kick = applied[:, 0] - own[:, 0]
    assert 0.02 < kick.std() < 0.2 and np.abs(np.diff(kick)).max() < 0.1  # an OU process, not white noise
    assert_allclose(applied[:, 1:], own[:, 1:])


def test_a_pedal_gain_moves_throttle_and_brake_the_opposite_ways(car):
    applied, own = drive(car, pedal=0.1, seconds=12.0)
    assert_allclose(applied[:, 0], own[:, 0])
    on_throttle = (own[:, 1] > 0.05) & (own[:, 1] < 0.9) & (own[:, 2] < 0.01)
    on_brake = own[:, 2] > 0.05
    assert on_throttle.sum() > 20 and on_brake.sum() > 20  # the first braking zone, then the exit of the hairpin
    gain_t = applied[on_throttle, 1] / own[on_throttle, 1] - 1.0
    gain_b = 1.0 - applied[on_brake, 2] / own[on_brake, 2]
    assert 0.005 < np.abs(np.concatenate([gain_t, gain_b])).max() < 0.5
    assert np.all((applied[:, 1:] >= 0.0) & (applied[:, 1:] <= 1.0))


def test_the_pedal_stream_leaves_the_steering_kicks_as_they_were(car):
    """Adding a pedal disturbance to a recording recipe keeps its steering kicks (its own stream)."""
    a, own_a = drive(car, steer=0.08, seconds=2.0)
    b, own_b = drive(car, steer=0.08, pedal=0.1, seconds=2.0)
    n = min(len(a), len(b))
    assert_allclose((a[:, 0] - own_a[:, 0])[:n], (b[:, 0] - own_b[:, 0])[:n], atol=1e-12)
