"""The baseline driver on the AV-21: conformance, laps on real and built-in circuits, failures."""

import warnings

import numpy as np
import pytest
from numpy.testing import assert_allclose

from promod.drivers import BaselineDriver, identify_car
from promod.sim import Failure, check_driver, simulate_laps
from promod.track import builtin, builtin_names, load_csv
from promod.vehicle import SingleTrack, load_preset

# lap time of the baseline against the QSS estimate on its own line (flying lap): the car
# drives slightly off the profile (tracking, gear shifts, transients), never faster by more
# than the start transient allows
LAP_RATIO = (0.99, 1.03)


@pytest.fixture(scope="module")
def car():
    return SingleTrack(load_preset("av21"))


@pytest.fixture(scope="module")
def small_circuit():
    return builtin("ostravel")


def _load(shared_tracks, name):
    path = next(p for p in shared_tracks if p.stem == name)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # TrackWarning about tight corners: expected, not tested here
        return load_csv(path)


@pytest.fixture(scope="module")
def ostravel_driver(car, small_circuit):
    return BaselineDriver(car, small_circuit)


def test_passes_check_driver(car, small_circuit, ostravel_driver):
    check_driver(ostravel_driver, car, small_circuit, batch=4)


def test_car_maps_are_sane(car):
    maps = identify_car(car, top_speed=84.0)
    assert np.all(maps.a_throttle[:, 0] < 0.0)  # coasting: drag, rolling and engine braking
    assert np.all(maps.a_throttle[:6, -1] > 2.0)  # full throttle accelerates below ~60 m/s
    assert np.all(np.diff(maps.a_brake[:, :4], axis=1) < 0.0)  # first brake levels: more decel
    assert np.all(np.diff(maps.steer, axis=1) >= -1e-12)  # more lateral acceleration, more lock
    # the steady lateral capacity of the AV-21 model lies between 1.4 g and 3 g above 20 m/s
    fast = maps.steer_speeds >= 20.0
    assert np.all((maps.lateral_capacity[fast] > 14.0) & (maps.lateral_capacity[fast] < 30.0))


def test_lap_on_a_builtin_circuit_matches_qss(car, small_circuit, ostravel_driver):
    res = simulate_laps(car, ostravel_driver, small_circuit, laps=2, rng=np.random.default_rng(1))
    assert res.completed.all(), res.failures
    ratio = res.lap_times[0] / ostravel_driver.speed_profile.lap_time
    assert np.all((ratio > LAP_RATIO[0]) & (ratio < LAP_RATIO[1])), ratio
    first = res[0][0].trace
    # flying start on the line at the profile's speed
    assert_allclose(first.speed[0], ostravel_driver.speed_profile.v[0], rtol=1e-9)
    assert_allclose(first.n[0], ostravel_driver.line_n[0], atol=1e-6)
    # the line is tracked to within a couple of metres
    err = first.n - np.interp(first.s, small_circuit.s, ostravel_driver.line_n, period=small_circuit.length)
    assert np.sqrt(np.mean(err**2)) < 1.0 and np.abs(err).max() < 3.0


@pytest.mark.parametrize("name", ["Norisring", "Spielberg"])
def test_lap_on_a_real_circuit(car, shared_tracks, name):
    circuit = _load(shared_tracks, name)
    drv = BaselineDriver(car, circuit)
    res = simulate_laps(car, drv, circuit, laps=1, rng=np.random.default_rng(2))
    assert res.completed.all(), (res.failures, res[0][0].failure_s)
    ratio = res.lap_times[0, 0] / drv.speed_profile.lap_time
    assert LAP_RATIO[0] < ratio < LAP_RATIO[1]


def test_batch_of_identical_cars_drives_identical_laps(car, small_circuit, ostravel_driver):
    res = simulate_laps(car, ostravel_driver, small_circuit, batch=3, rng=np.random.default_rng(3))
    one = simulate_laps(car, ostravel_driver, small_circuit, batch=1, rng=np.random.default_rng(3))
    assert_allclose(res.lap_times, np.repeat(one.lap_times, 3, axis=0), rtol=1e-12)


def test_overspeed_leaves_the_track(car, small_circuit):
    fast = BaselineDriver(car, small_circuit, envelope_scale=1.3)
    res = simulate_laps(car, fast, small_circuit, laps=2, rng=np.random.default_rng(4))
    lap = res[0][0]
    assert not lap.completed and lap.failure in (Failure.OFF_TRACK, Failure.SPIN)
    assert 0.0 <= lap.failure_s < small_circuit.length
    assert res[0][1].failure is Failure.NOT_STARTED


class _Override:
    """Wraps a driver; from time t_from on, replaces its inputs by `inputs` (broadcast)."""

    def __init__(self, driver, t_from, inputs):
        self.driver, self.t_from, self.inputs = driver, t_from, np.asarray(inputs, dtype=float)
        self.line_n, self.speed_profile = driver.line_n, driver.speed_profile

    def reset(self, batch, *, rng):
        self.driver.reset(batch, rng=rng)
        self.out = np.zeros((batch, 3))

    def act(self, obs):
        u = self.driver.act(obs)
        if obs.t < self.t_from:
            return u
        self.out[:] = u
        self.out[:, 1:] = self.inputs[1:]
        if np.isnan(self.inputs[0]):
            self.out[:, 0] = np.nan
        return self.out


def test_a_car_that_stops_is_a_stall(car, small_circuit, ostravel_driver):
    drv = _Override(ostravel_driver, 1.0, [0.0, 0.0, 0.6])  # steer as before, brake to a halt
    lap = simulate_laps(car, drv, small_circuit, rng=np.random.default_rng(5))[0][0]
    assert lap.failure is Failure.STALL, lap.failure
    assert lap.trace.speed[-1] < 1.0


def test_non_finite_inputs_are_a_numerical_failure(car, small_circuit, ostravel_driver):
    drv = _Override(ostravel_driver, 0.5, [np.nan, 0.0, 0.0])
    lap = simulate_laps(car, drv, small_circuit, rng=np.random.default_rng(6))[0][0]
    assert lap.failure is Failure.NUMERICAL
    assert np.all(np.isfinite(lap.trace.x))  # the trace stops at the last finite state


@pytest.mark.slow
def test_sweep_of_the_real_circuits(car, shared_tracks):
    """2 laps at 95 % of the car's own envelope (its combined shape too) on each real circuit."""
    done, ratios = {}, []
    for path in shared_tracks:
        circuit = _load(shared_tracks, path.stem)
        drv = BaselineDriver(car, circuit, envelope_scale=0.95)
        res = simulate_laps(car, drv, circuit, laps=2, rng=np.random.default_rng(7))
        done[path.stem] = bool(res.completed.all())
        ratios.extend(res.lap_times[res.completed] / drv.speed_profile.lap_time)
    assert len(done) == 23 and sum(done.values()) >= 20, done
    assert LAP_RATIO[0] < min(ratios) and max(ratios) < LAP_RATIO[1], (min(ratios), max(ratios))


@pytest.mark.slow
@pytest.mark.parametrize("name", builtin_names())
def test_every_builtin_circuit(car, name):
    circuit = builtin(name)
    drv = BaselineDriver(car, circuit, envelope_scale=0.95)
    res = simulate_laps(car, drv, circuit, laps=2, rng=np.random.default_rng(8))
    assert res.completed.all(), (res.failures, res[0][0].failure_s)
    ratio = res.lap_times[0] / drv.speed_profile.lap_time
    assert np.all((ratio > LAP_RATIO[0]) & (ratio < LAP_RATIO[1])), ratio


def test_control_law_runs_without_jit(car, small_circuit, ostravel_driver, tmp_path, interpreted):
    """act_batch interpreted (NUMBA_DISABLE_JIT=1) gives the compiled inputs (a twin)."""
    import json
    import pickle

    from promod.drivers import _kernels as K

    drv = ostravel_driver
    gen = np.random.default_rng(9)
    s = gen.uniform(0.0, small_circuit.length, 6)
    n = np.interp(s, small_circuit.s, drv.line_n) + gen.normal(0.0, 0.5, 6)
    x, y, psi = small_circuit.to_cartesian(s, n)
    state = car.initial_state(gen.uniform(20.0, 80.0, 6), x=x, y=y, yaw=psi + gen.normal(0, 0.03, 6))
    state[:, list(car.state_fields).index("r")] = gen.normal(0.0, 0.2, 6)
    drv.reset(6, rng=np.random.default_rng(0))
    drv._s_line[:], _ = drv.line.to_frenet(x, y)
    # the kernel's arguments: arrays, floats and named tuples of them (pickled: copies)
    args = (drv._cols, drv._line, drv.maps.kernel, drv._profile, drv._gains, drv._mem, drv._out)
    (tmp_path / "args.pkl").write_bytes(pickle.dumps((state, args)))
    code = (
        "import json, pickle\n"
        "from promod.drivers import _kernels as K\n"
        f"state, args = pickle.loads(open({str(tmp_path / 'args.pkl')!r}, 'rb').read())\n"
        "K.act_batch(state, 0.02, *args)\n"
        "print(json.dumps(args[-1].tolist()))\n"
    )
    out = interpreted(code)
    K.act_batch(state, 0.02, *args)
    assert_allclose(np.array(json.loads(out)), drv._out, rtol=1e-10, atol=1e-12)
    assert np.all(np.isfinite(drv._out))


def test_below_the_steering_maps_lowest_speed_the_curvature_is_kept(car, small_circuit, ostravel_driver):
    """At walking pace the car turns kinematically: the road-wheel angle for a curvature stays
    that of the map's lowest speed (the reference drivers' law, now shared), not the angle for
    the lateral acceleration v²·κ there, which is (v/v_0)² of it."""
    from promod.drivers import _kernels as K

    drv = ostravel_driver
    kappa = drv._line.kappa
    k = int(np.argmax(np.abs(kappa)))  # the tightest corner of the line
    s = drv.line.s[k]
    x, y, psi = drv.line.to_cartesian(np.array([s, s]), np.zeros(2))
    v0 = float(drv.maps.steer_speeds[0])
    speeds = np.array([0.5 * v0, v0])
    state = car.initial_state(speeds, x=x, y=y, yaw=psi)
    state[:, list(car.state_fields).index("r")] = speeds * kappa[k]  # turning with the line
    mem = K.Memory(np.array([s, s]) - speeds * 0.01, np.zeros(2))
    out = np.zeros((2, 3))
    K.act_batch(state, 0.01, drv._cols, drv._line, drv.maps.kernel, drv._profile, drv._gains, mem, out)
    slow, at_v0 = out[:, 0]
    assert abs(at_v0) > 0.02  # a real corner: the test measures something
    assert_allclose(slow, at_v0, rtol=0.15)  # not a quarter of it


def test_both_drivers_share_one_steering_law():
    """One copy of the lateral law (drivers/_kernels.py); the kernels take named tuples."""
    import inspect

    from promod.drivers import _kernels as K
    from promod.drivers import _reference_kernels as R

    for name in ("steer_law", "predict_errors", "integrate", "feedforward", "slip_factor", "pedals"):
        assert getattr(R, name) is getattr(K, name), name
    assert "_steer_map(" not in inspect.getsource(R.act_batch.py_func)
    for kernel in (K.act_batch, R.act_batch):
        assert len(inspect.signature(kernel.py_func).parameters) <= 13


def test_a_state_of_another_layout_gives_the_same_inputs(car, small_circuit, ostravel_driver):
    """The kernel's entry point is taken for C-ordered float64 states; others go through numba's
    dispatcher (`Specialised`), with the same inputs."""
    from promod.sim import Observation

    drv = ostravel_driver
    s = np.array([10.0, 200.0, 400.0])
    n = np.interp(s, small_circuit.s, drv.line_n)
    x, y, psi = small_circuit.to_cartesian(s, n)
    state = car.initial_state(np.array([30.0, 50.0, 70.0]), x=x, y=y, yaw=psi)
    lap, live = np.zeros(3, dtype=np.int64), np.ones(3, bool)
    out = []
    for st in (state, np.asfortranarray(state)):
        drv.reset(3, rng=np.random.default_rng(0))
        for t in (0.0, 0.01):
            act = drv.act(Observation(st, s, n, t, small_circuit, lap, s, live)).copy()
        out.append(act)
    assert_allclose(out[1], out[0], rtol=0, atol=0)
