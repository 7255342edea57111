"""Closed loop on analytic cases: a kinematic car on a circle, and every failure kind."""

import numpy as np
import pytest
from numpy.testing import assert_allclose
from toy_vehicle import ToyVehicle

from promod.errors import ModelError
from promod.sim import (
    TRACE_FIELDS,
    Failure,
    FailureCriteria,
    Observation,
    SimResult,
    check_driver,
    simulate_laps,
)
from promod.track import circle_circuit


class ConstantDriver:
    """Same inputs for every car; optional line offset for the start; NaN throttle after t_nan."""

    def __init__(self, steer=0.0, throttle=0.0, brake=0.0, *, line_n=None, t_nan=np.inf):
        self.u = np.array([steer, throttle, brake], dtype=float)
        self.t_nan = t_nan
        if line_n is not None:
            self.line_n = line_n
        self.seen: list[Observation] = []

    def reset(self, batch, *, rng):
        self.out = np.tile(self.u, (batch, 1))
        self.seen = []

    def act(self, obs):
        if len(self.seen) < 3:
            self.seen.append(obs)
        if obs.t >= self.t_nan:
            self.out[:, 1] = np.nan
        return self.out


@pytest.fixture(scope="module")
def toy():
    return ToyVehicle()


@pytest.fixture(scope="module")
def wide_circle():
    return circle_circuit(radius=100.0, width=60.0)


def run(model, driver, circuit, **kw):
    kw.setdefault("rng", np.random.default_rng(0))
    return simulate_laps(model, driver, circuit, **kw)


def test_circle_lap_time_is_analytic(toy, circle):
    speeds = np.array([20.0, 30.0, 45.0])
    res = run(toy, ConstantDriver(toy.steer_for(1 / 100.0)), circle, batch=3, laps=2, start_speed=speeds)
    assert isinstance(res, SimResult) and len(res) == 3 and all(len(car) == 2 for car in res)
    assert res.completed.all() and res.failures == [None] * 3
    # exact arcs: the car drives the R = 100 m circle; the spline's arc length matches 2πR to ~1e-6
    assert_allclose(res.lap_times, (2 * np.pi * 100.0 / speeds)[:, None] * np.ones(2), rtol=1e-5)
    for car, v in zip(res, speeds, strict=True):
        for lap in car:
            tr = lap.trace
            assert lap.failure is None and np.isnan(lap.failure_s)
            period = 1 / res.control_hz
            assert 0.0 <= tr.t[0] < period + 1e-12 and np.all(np.diff(tr.t) > 0)
            assert_allclose(np.diff(tr.t), period, rtol=1e-9)
            assert tr.t[-1] <= lap.lap_time < tr.t[-1] + period + 1e-9
            assert_allclose(tr.n, 0.0, atol=1e-4)
            assert_allclose(tr.speed, v)
            assert_allclose(tr.sideslip, 0.0, atol=1e-12)
            assert_allclose(tr.gear, 1.0)
            assert np.all(np.diff(tr.s) > 0)  # one lap: s rises from ~0 to ~length
            assert all(getattr(tr, f).shape == tr.t.shape for f in TRACE_FIELDS)


def test_start_on_the_driver_line_at_its_offset(toy, circle):
    offset = 2.0  # 2 m left, i.e. inside: a circle of radius 98 m
    line_n = np.full(circle.n_points, offset)
    res = run(toy, ConstantDriver(toy.steer_for(1 / 98.0), line_n=line_n), circle, start_speed=25.0)
    lap = res[0][0]
    assert lap.completed
    assert_allclose(lap.trace.n, offset, atol=1e-4)
    assert_allclose(lap.lap_time, 2 * np.pi * 98.0 / 25.0, rtol=1e-5)


def test_off_track_is_detected_where_the_geometry_says(toy, circle):
    # radius 90 m from (100, 0) heading +y: the centre is (10, 0); r(φ)² = 8200 + 1800 cos φ
    res = run(toy, ConstantDriver(toy.steer_for(1 / 90.0)), circle, laps=3, start_speed=30.0)
    first, *later = res[0]
    assert first.failure is Failure.OFF_TRACK and not first.completed and np.isnan(first.lap_time)
    r_off = 100.0 - 6.0 - 1.0  # 6 m half width + the default 1 m margin
    phi = np.arccos((r_off**2 - 8200.0) / 1800.0)
    s_exact = 100.0 * np.arctan2(90.0 * np.sin(phi), 10.0 + 90.0 * np.cos(phi))
    assert s_exact - 0.1 < first.failure_s < s_exact + 0.7  # detected within one step (0.6 m)
    assert first.trace.n[-1] <= 7.0 < first.trace.n[-1] + 0.2
    assert [lap.failure for lap in later] == [Failure.NOT_STARTED] * 2
    assert all(len(lap.trace) == 0 and np.isnan(lap.failure_s) for lap in later)
    # a larger margin lets the car go further
    wider = run(toy, ConstantDriver(toy.steer_for(1 / 90.0)), circle, start_speed=30.0, off_track_margin=3.0)
    assert wider[0][0].failure_s > first.failure_s + 5.0


def test_spin_by_heading_reversal(toy, wide_circle):
    res = run(toy, ConstantDriver(toy.steer_for(1 / 5.0)), wide_circle, start_speed=10.0)
    lap = res[0][0]
    assert lap.failure is Failure.SPIN
    assert lap.failure_s < 15.0


def test_spin_by_sideslip(circle):
    slider = ToyVehicle(slide=0.8)  # atan(0.8) ≈ 0.67 rad > 0.5 rad
    res = run(slider, ConstantDriver(slider.steer_for(0.01)), circle, start_speed=20.0)
    assert res[0][0].failure is Failure.SPIN
    loose = run(
        slider,
        ConstantDriver(slider.steer_for(0.01)),
        circle,
        start_speed=20.0,
        criteria=FailureCriteria(spin_sideslip=0.8),
    )
    assert loose[0][0].completed


def test_stall_when_the_car_stops(toy, circle):
    res = run(toy, ConstantDriver(toy.steer_for(0.01), brake=1.0), circle, start_speed=20.0)
    lap = res[0][0]
    assert lap.failure is Failure.STALL
    assert_allclose(lap.failure_s, 20.0**2 / (2 * 30.0), atol=0.2)  # stopped at v²/(2b)
    # stopped after 2/3 s, stall after 2 s below 1 m/s
    assert 2.0 < lap.trace.t[-1] < 2.0 + 2 / 3 + 0.1


def test_numerical_failure_on_non_finite_state(toy, circle):
    res = run(toy, ConstantDriver(toy.steer_for(0.01), t_nan=0.5), circle, start_speed=20.0)
    lap = res[0][0]
    assert lap.failure is Failure.NUMERICAL
    assert_allclose(lap.failure_s, 0.5 * 20.0, atol=0.5)
    assert np.all(np.isfinite(lap.trace.x))


def test_timeout(toy, circle):
    res = run(
        toy, ConstantDriver(toy.steer_for(0.01)), circle, start_speed=30.0, criteria=FailureCriteria(max_lap_time=5.0)
    )
    assert res[0][0].failure is Failure.TIMEOUT
    assert_allclose(res[0][0].failure_s, 150.0, atol=1.0)


def test_mixed_batch_each_car_on_its_own(toy, circle):
    speeds = np.array([30.0, 0.0, 25.0])  # the standing car stalls, the others finish two laps
    res = run(toy, ConstantDriver(toy.steer_for(0.01)), circle, batch=3, laps=2, start_speed=speeds)
    assert res.failures == [None, Failure.STALL, None]
    assert res.completed.tolist() == [[True, True], [False, False], [True, True]]
    assert res[1][1].failure is Failure.NOT_STARTED


def test_observation_is_live_read_only_and_timed(toy, circle):
    drv = ConstantDriver(toy.steer_for(0.01))
    run(toy, drv, circle, batch=2, start_speed=30.0, control_hz=100.0)
    o0, o1, o2 = drv.seen
    assert [o.t for o in (o0, o1, o2)] == pytest.approx([0.0, 0.01, 0.02])
    for arr in (o0.state, o0.s, o0.n, o0.lap, o0.progress, o0.active):
        assert not arr.flags.writeable
    with pytest.raises(ValueError, match="read-only"):
        o0.state[0, 0] = 1.0
    assert o0.circuit is circle and o0.state.shape == (2, len(toy.state_fields))


def test_same_inputs_same_results(toy, circle):
    a = run(toy, ConstantDriver(toy.steer_for(1 / 99.0)), circle, start_speed=30.0, laps=2)
    b = run(toy, ConstantDriver(toy.steer_for(1 / 99.0)), circle, start_speed=30.0, laps=2)
    assert_allclose(a.lap_times, b.lap_times, rtol=0, atol=0)
    assert np.array_equal(a[0][1].trace.x, b[0][1].trace.x)


def test_progress_is_reported(toy, circle):
    seen = []
    run(toy, ConstantDriver(toy.steer_for(0.01)), circle, start_speed=40.0, progress=seen.append)
    assert seen[-1] == 1.0 and seen == sorted(seen) and len(seen) > 2


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"control_hz": 33.0}, "whole number"),
        ({"start_speed": None}, "start_speed"),
        ({"batch": 0}, "batch"),
        ({"off_track_margin": -1.0}, "margin"),
        ({"start_speed": -3.0}, "start_speed"),
    ],
)
def test_bad_arguments_are_rejected(toy, circle, kwargs, match):
    kw = {"start_speed": 20.0} | kwargs
    with pytest.raises(ValueError, match=match):
        run(toy, ConstantDriver(), circle, **kw)


def test_wrong_action_shape_is_rejected(toy, circle):
    class Bad(ConstantDriver):
        def act(self, obs):
            return np.zeros((obs.state.shape[0], 2))

    with pytest.raises(ValueError, match="shape"):
        run(toy, Bad(), circle, start_speed=20.0)


def test_check_driver_accepts_a_good_and_rejects_bad_drivers(toy, circle):
    check_driver(ConstantDriver(0.1, 0.5, 0.0), toy, circle)

    class Unseeded(ConstantDriver):
        def act(self, obs):
            return np.column_stack([np.random.default_rng().normal(size=obs.s.size), np.zeros((obs.s.size, 2))])

    class Writes(ConstantDriver):
        def act(self, obs):
            obs.s[:] = 0.0
            return self.out

    class OutOfRange(ConstantDriver):
        def act(self, obs):
            return self.out * 2.0

    for bad, match in ((Unseeded(), "same seed"), (Writes(), "read-only"), (OutOfRange(0.0, 0.8), r"\[0, 1\]")):
        with pytest.raises(ModelError, match=match):
            check_driver(bad, toy, circle)


def test_simulator_kernels_run_without_jit(toy, circle, tmp_path, interpreted):
    """The same closed loop under NUMBA_DISABLE_JIT=1 (a twin: compiled = interpreted)."""
    import json
    from pathlib import Path

    code = (
        "import json, sys, numpy as np\n"
        f"sys.path.insert(0, {str(Path(__file__).parent)!r})\n"
        "from toy_vehicle import ToyVehicle\n"
        "from test_rollout import ConstantDriver\n"
        "from promod.sim import simulate_laps\n"
        "from promod.track import circle_circuit\n"
        "toy = ToyVehicle()\n"
        "res = simulate_laps(toy, ConstantDriver(toy.steer_for(1 / 99.0)), circle_circuit(100.0, 12.0),\n"
        "                    batch=2, start_speed=np.array([30.0, 35.0]), rng=np.random.default_rng(0))\n"
        "print(json.dumps([res.lap_times.tolist(), res[1][0].trace.n.tolist()]))\n"
    )
    out = interpreted(code)
    lap_times, n = json.loads(out.strip().splitlines()[-1])
    res = run(toy, ConstantDriver(toy.steer_for(1 / 99.0)), circle, batch=2, start_speed=np.array([30.0, 35.0]))
    assert_allclose(lap_times, res.lap_times, rtol=1e-12)
    assert_allclose(n, res[1][0].trace.n, rtol=1e-9, atol=1e-9)
