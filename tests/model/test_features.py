"""Features x = [x_LP, x_P]: analytic cases, signs, wrap-around, live = recorded, JIT = no-JIT."""

import json

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.interpolate import CubicSpline

from promod.data import Dataset, lap_records_from_sim, write_dataset
from promod.errors import ModelError
from promod.model import _feature_kernels as K
from promod.model.features import (
    CAR_FIELDS,
    FEATURE_NAMES,
    CarState,
    LiveFeatures,
    car_state_from_lap,
    car_state_from_state,
    compute_features,
    feature_names,
)
from promod.model.local_path import (
    local_path_features,
    local_path_names,
    target_geometry,
)
from promod.model.perception import PERCEPTION_NAMES, perception_features
from promod.model.target_lines import TargetLines
from promod.track import builtin, from_centerline, wrap_ds

PREVIEW = (0.3, 0.6, 1.0, 1.5, 2.0)
N_LP = 3 + 5 * len(PREVIEW)


def col(name):
    return FEATURE_NAMES.index(name)


def target_on(circuit, n_line, v=40.0):
    """One target line n_line(s) metres left of the reference line, on the circuit's knots."""
    s = circuit.s
    n = np.broadcast_to(n_line(s) if callable(n_line) else n_line, s.shape)
    x, y, _ = circuit.to_cartesian(s, n)
    vv = np.broadcast_to(v(s) if callable(v) else v, s.shape)
    return TargetLines(s, circuit.length, x[None], y[None], np.array(vv, float)[None])


def car_at(circuit, s, n, *, speed=30.0, dpsi=0.0, r=0.0, vy=0.0, gear=3.0):
    s = np.atleast_1d(np.asarray(s, float))
    n = np.broadcast_to(np.asarray(n, float), s.shape)
    x, y, psi = circuit.to_cartesian(s, n)
    z = np.zeros_like(s)
    return CarState(
        x=x,
        y=y,
        psi=psi + dpsi,
        vx=z + speed,
        vy=z + vy,
        r=z + r,
        ax=z + 1.0,
        ay=z - 2.0,
        gear=z + gear,
        s=s,
        n=n,
        prev_steer=z + 0.1,
        prev_throttle=z + 0.5,
        prev_brake=z,
    )


@pytest.fixture(scope="module")
def stadium():
    """Two 400 m straights joined by R = 100 m half circles, counter-clockwise, 12 m wide.

    Starts at the middle of the lower straight, heading +x: s in [0, 200) is straight."""
    r, half = 100.0, 200.0
    lower = np.arange(-half, half, 1.0)
    th = np.arange(0.0, np.pi, 1.0 / r)
    pts = np.concatenate(
        [
            np.column_stack([lower, np.full_like(lower, -r)]),
            np.column_stack([half + r * np.sin(th), -r * np.cos(th)]),
            np.column_stack([-lower, np.full_like(lower, r)]),
            np.column_stack([-half - r * np.sin(th), r * np.cos(th)]),
        ]
    )
    start = np.argmin(np.abs(pts[:, 0]) + np.abs(pts[:, 1] + r))
    pts = np.roll(pts, -start, axis=0)
    w = np.full(len(pts), 6.0)
    return from_centerline("stadium", pts[:, 0], pts[:, 1], w, w, ds=1.0, smoothing=0.0)


@pytest.fixture(scope="module")
def track():
    return builtin("ostravel")


# ------------------------------------------------------------------ names, shapes, errors


def test_names_shapes_and_dtypes(circle):
    assert len(FEATURE_NAMES) == len(set(FEATURE_NAMES)) == N_LP + 15 == 43
    assert FEATURE_NAMES == feature_names(PREVIEW) == local_path_names(PREVIEW) + PERCEPTION_NAMES
    assert len(PERCEPTION_NAMES) == K.N_P
    tgt = target_on(circle, 0.0)
    car = car_at(circle, np.linspace(0, 600, 5), 0.5)
    f = compute_features(car, tgt, circle)
    assert f.shape == (5, 43) and f.dtype == np.float64 and np.all(np.isfinite(f))
    f32 = compute_features(car, tgt, circle, dtype=np.float32)
    assert f32.dtype == np.float32
    assert_allclose(f32, f, rtol=1e-6, atol=1e-6)
    assert_allclose(local_path_features(car, tgt, circle), f[:, :N_LP], rtol=0, atol=0)
    assert_allclose(perception_features(car, circle), f[:, N_LP:], rtol=0, atol=0)
    three = compute_features(car, tgt, circle, preview_times=(0.5, 1.0, 2.0))
    assert three.shape == (5, 3 + 15 + 15) and len(feature_names((0.5, 1.0, 2.0))) == 33
    # one line for all cars = the same line given to each car
    per_car = TargetLines(tgt.s, tgt.length, *(np.repeat(a, 5, axis=0) for a in (tgt.x, tgt.y, tgt.v)))
    assert_allclose(compute_features(car, per_car, circle), f, rtol=0, atol=0)


def test_errors_say_what_is_wrong(circle, track):
    car = car_at(circle, [1.0, 2.0, 3.0], 0.0)
    tgt = target_on(circle, 0.0)
    two = TargetLines(tgt.s, tgt.length, *(np.repeat(a, 2, axis=0) for a in (tgt.x, tgt.y, tgt.v)))
    with pytest.raises(ModelError, match="batch 2 does not fit 3 cars"):
        compute_features(car, two, circle)
    with pytest.raises(ModelError, match="is not the circuit's"):
        compute_features(car, target_on(track, 0.0), circle)
    with pytest.raises(ModelError, match="preview_times"):
        compute_features(car, tgt, circle, preview_times=(0.5, -1.0))
    with pytest.raises(ModelError, match="v_min"):
        compute_features(car, tgt, circle, v_min=np.nan)
    with pytest.raises(ModelError, match="same shape"):
        CarState(**{f: np.zeros(3) for f in CAR_FIELDS[:-1]}, prev_brake=np.zeros(4))
    state = np.zeros((3, 17))
    with pytest.raises(ModelError, match="state must have shape"):
        car_state_from_state(np.zeros((3, 5)), np.zeros(3), np.zeros(3), np.zeros((3, 3)))
    with pytest.raises(ModelError, match="prev_actions"):
        car_state_from_state(state, np.zeros(3), np.zeros(3), np.zeros((3, 2)))
    with pytest.raises(ModelError, match="s and n"):
        car_state_from_state(state, np.zeros(2), np.zeros(3), np.zeros((3, 3)))
    with pytest.raises(ModelError, match="lack"):
        car_state_from_state(np.zeros((3, 3)), np.zeros(3), np.zeros(3), np.zeros((3, 3)), fields=("x", "y", "vx"))


def test_state_without_optional_fields_gives_nan_columns():
    fields = ("x", "y", "yaw", "vx", "vy", "r")
    state = np.arange(12.0).reshape(2, 6)
    car = car_state_from_state(state, np.array([1.0, 2.0]), np.array([0.1, 0.2]), np.ones((2, 3)), fields=fields)
    assert_allclose(car.vx, [3.0, 9.0])
    assert_allclose(car.psi, [2.0, 8.0])
    assert np.all(np.isnan(car.ax)) and np.all(np.isnan(car.gear))
    assert_allclose(car.packed[:, K.C_S], [1.0, 2.0])


def test_extreme_states_give_finite_features(track, rng):
    """Cars off their line, facing any way, standing or reversing: finite (saturated) values."""
    b = 200
    s = rng.uniform(0.0, track.length, b)
    n = rng.uniform(-8.0, 8.0, b)
    car = car_at(track, s, n, speed=0.0, dpsi=rng.uniform(-np.pi, np.pi, b))
    packed = car.packed.copy()
    packed[:, K.C_VX] = rng.uniform(-5.0, 90.0, b)
    packed[:, K.C_VY] = rng.uniform(-10.0, 10.0, b)
    wild = CarState(**{f: packed[:, k] for k, f in enumerate(CAR_FIELDS)})
    f = compute_features(wild, target_on(track, lambda s: 3.0 * np.sin(s / 50.0)), track)
    assert np.all(np.isfinite(f))
    assert np.all(np.abs(f[:, [col("target_heading"), col("heading@1s")]]) <= np.pi)


def test_non_finite_state_gives_nan_features(circle):
    car = car_at(circle, [10.0, 20.0], 0.0)
    packed = car.packed.copy()
    packed[0, K.C_VX] = np.nan
    bad = CarState(**{f: packed[:, k] for k, f in enumerate(CAR_FIELDS)})
    f = compute_features(bad, target_on(circle, 0.0), circle)
    assert np.all(np.isnan(f[0, :N_LP])) and np.all(np.isfinite(f[1]))


# ------------------------------------------------------------------ analytic cases


def test_straight_target_aligned_car_sees_zeros(stadium):
    car = car_at(stadium, [20.0, 50.0, 100.0], 0.0, speed=20.0)  # previews reach 40 m: straight
    f = compute_features(car, target_on(stadium, 0.0), stadium)
    lp = f[:, :N_LP]
    dv = [i for i, name in enumerate(FEATURE_NAMES[:N_LP]) if "dv" in name]
    others = [i for i in range(N_LP) if i not in dv]
    assert_allclose(lp[:, others], 0.0, atol=1e-9)  # offsets, headings, curvatures, polynomial
    assert_allclose(lp[:, dv], 40.0 - 20.0, atol=1e-12)
    assert_allclose(f[:, col("dist_left")], 6.0, atol=1e-12)
    assert_allclose(f[:, col("dist_right")], 6.0, atol=1e-12)
    assert_allclose(f[:, col("heading_track")], 0.0, atol=1e-12)
    assert_allclose(f[:, col("track_curvature")], 0.0, atol=1e-9)


def test_target_to_the_left_is_positive_and_the_polynomial_is_analytic(stadium):
    """Target 1.5 m left of a car on a straight: offsets +1.5 m; the quartic to (X, 1.5) with
    slope and curvature 0 there is y = Y (6u² - 8u³ + 3u⁴), so y''(0) = 12 Y / X²."""
    speed = 20.0
    car = car_at(stadium, [30.0, 60.0], -0.5, speed=speed)  # car right of the reference line
    f = compute_features(car, target_on(stadium, 1.0), stadium)
    assert_allclose(f[:, col("target_offset")], 1.5, atol=1e-9)
    for t in PREVIEW:
        assert_allclose(f[:, col(f"lat@{t:g}s")], 1.5, atol=1e-9)
        assert_allclose(f[:, col(f"curv_req@{t:g}s")], 12 * 1.5 / (speed * t) ** 2, rtol=1e-6)
    assert_allclose(f[:, col("dist_left")], 6.5, atol=1e-12)  # n > 0 is left: -0.5 is right
    assert_allclose(f[:, col("dist_right")], 5.5, atol=1e-12)
    # the car yawed left of the line: the line's heading relative to the car is negative
    yawed = compute_features(car_at(stadium, [30.0], 1.0, dpsi=0.05), target_on(stadium, 1.0), stadium)
    assert_allclose(yawed[0, col("target_heading")], -0.05, atol=1e-9)
    assert_allclose(yawed[0, col("heading_track")], 0.05, atol=1e-9)
    assert yawed[0, col("lat@1s")] < 0.0  # the straight line ahead lies right of the car's axis


@pytest.mark.parametrize("direction", [1.0, -1.0], ids=["left", "right"])
def test_car_on_a_circle_sees_the_circle(direction):
    """Counter-clockwise (left turn) and clockwise circles of R = 100 m; car and target on the
    line n = 1 (radius 99 m on the left circle, 101 m on the right one)."""
    big = 100.0
    th = np.linspace(0.0, 2 * np.pi, 314, endpoint=False)
    half = np.full(th.size, 6.0)
    circ = from_centerline("c", big * np.cos(th), direction * big * np.sin(th), half, half, smoothing=0.0)
    r_line = big - direction * 1.0
    speed = 30.0
    car = car_at(circ, [5.0, 300.0, circ.length - 2.0], 1.0, speed=speed, r=direction * speed / r_line)
    f = compute_features(car, target_on(circ, 1.0, v=33.0), circ)
    assert_allclose(f[:, col("target_offset")], 0.0, atol=1e-6)
    assert_allclose(f[:, col("target_dv")], 3.0, atol=1e-9)
    for t in PREVIEW:
        phi = speed * t / r_line  # arc along the line
        lat, hdg, curv = (f[:, col(f"{k}@{t:g}s")] for k in ("lat", "heading", "curv"))
        assert_allclose(lat, direction * r_line * (1 - np.cos(phi)), atol=2e-5)
        assert_allclose(hdg, direction * phi, atol=2e-6)
        assert_allclose(curv, direction / r_line, rtol=1e-4)
        # the quartic through the circle's point, independently: a 3×3 solve
        x_end, y_end, slope, kap = (
            r_line * np.sin(phi),
            direction * r_line * (1 - np.cos(phi)),
            direction * np.tan(phi),
            direction / r_line,
        )
        a = np.array(
            [[x_end**2, x_end**3, x_end**4], [2 * x_end, 3 * x_end**2, 4 * x_end**3], [2.0, 6 * x_end, 12 * x_end**2]]
        )
        rhs = [y_end, slope, kap * (1 + slope**2) ** 1.5]
        assert_allclose(f[:, col(f"curv_req@{t:g}s")], 2 * np.linalg.solve(a, rhs)[0], rtol=2e-4)
    assert_allclose(f[:, col("curv_req@0.3s")], direction / r_line, rtol=2e-3)  # a short arc
    assert_allclose(f[:, col("track_curvature")], direction / big, rtol=1e-4)
    assert_allclose(f[:, col("dist_left")], 5.0, atol=1e-9)
    assert_allclose(f[:, col("dist_right")], 7.0, atol=1e-9)
    assert_allclose(f[:, col("yaw_rate")], direction * speed / r_line)


def test_target_grid_need_not_be_the_circuits(circle):
    """A target line on a 4 m grid (the circuit's knots are ~1 m apart) gives the same features."""
    m = int(circle.length // 4.0)
    s = np.arange(m) * circle.length / m
    x, y, _ = circle.to_cartesian(s, np.full(m, 2.0))
    coarse = TargetLines(s, circle.length, x[None], y[None], np.full((1, m), 40.0))
    car = car_at(circle, [3.0, 250.0, circle.length - 0.5], 1.0, r=0.3)
    want = compute_features(car, target_on(circle, 2.0, v=40.0), circle)
    assert_allclose(compute_features(car, coarse, circle), want, rtol=1e-4, atol=1e-5)


def test_quartic_matches_a_linear_solve(rng):
    for _ in range(50):
        x_end, y_end = rng.uniform(2.0, 80.0), rng.normal(0.0, 5.0)
        ang, kap = rng.uniform(-1.2, 1.2), rng.normal(0.0, 0.02)
        slope = np.tan(ang)
        a = np.array(
            [[x_end**2, x_end**3, x_end**4], [2 * x_end, 3 * x_end**2, 4 * x_end**3], [2.0, 6 * x_end, 12 * x_end**2]]
        )
        coef = np.linalg.solve(a, [y_end, slope, kap * (1 + slope**2) ** 1.5])
        got = K.path_curvature_at_start(x_end, y_end, np.cos(ang), np.sin(ang), kap)
        assert_allclose(got, 2 * coef[0], rtol=1e-9, atol=1e-12)
    # a direction beyond the clamp saturates; one pointing backwards too
    sat = K.path_curvature_at_start(20.0, 1.0, np.cos(1.3), np.sin(1.3), 0.0)
    assert K.path_curvature_at_start(20.0, 1.0, -1.0, 0.2, 0.0) == sat
    assert np.isfinite(K.path_curvature_at_start(-5.0, 1.0, -1.0, -0.2, 0.0))


def test_target_geometry_is_the_periodic_spline_and_its_arc_length(track, rng):
    tgt = target_on(track, lambda s: 2.0 * np.sin(2 * np.pi * 5 * s / track.length))
    geo = target_geometry(tgt)
    assert target_geometry(tgt) is geo  # cached per object
    s_knots = np.append(tgt.s, tgt.length)
    spl = CubicSpline(s_knots, np.append(tgt.x[0], tgt.x[0, 0]), bc_type="periodic")
    assert_allclose(geo.rows[0, :, K.R_CX : K.R_CX + 4], spl.c.T, rtol=1e-9, atol=1e-9)
    sy = CubicSpline(s_knots, np.append(tgt.y[0], tgt.y[0, 0]), bc_type="periodic")
    fine = np.linspace(0.0, tgt.length, 40 * tgt.s.size + 1)
    chord = np.sum(np.hypot(np.diff(spl(fine)), np.diff(sy(fine))))
    assert_allclose(geo.arc_length[0], chord, rtol=1e-7)


def test_perception_matches_the_circuit(track, rng):
    s = rng.uniform(0.0, track.length, 40)
    n = rng.uniform(-3.0, 3.0, 40)
    dpsi = rng.normal(0.0, 0.3, 40)
    car = car_at(track, s, n, speed=25.0, dpsi=dpsi, vy=0.4)
    p = perception_features(car, track)
    w_left, w_right = track.widths(s)
    assert_allclose(p[:, PERCEPTION_NAMES.index("dist_left")], w_left - n, atol=1e-9)
    assert_allclose(p[:, PERCEPTION_NAMES.index("dist_right")], w_right + n, atol=1e-9)
    rel = wrap_ds(car.psi - track.heading_at(s), 2 * np.pi)
    assert_allclose(p[:, PERCEPTION_NAMES.index("heading_track")], rel, atol=1e-9)
    assert_allclose(p[:, PERCEPTION_NAMES.index("track_curvature")], track.curvature_at(s), atol=1e-12)
    assert_allclose(p[:, PERCEPTION_NAMES.index("sideslip")], np.arctan2(0.4, 25.0))
    assert_allclose(p[:, PERCEPTION_NAMES.index("speed")], np.hypot(25.0, 0.4))
    assert_allclose(p[:, PERCEPTION_NAMES.index("prev_throttle")], 0.5)


# ------------------------------------------------------------------ wrap-around at the start line


def test_previews_cross_the_start_line_continuously(track):
    """A car at s = length − 1 sees preview points past the line where an independent route
    (dense polyline of the target, chord arc length) puts them; a sweep across s = 0 is smooth."""

    def n_line(s):
        return 1.5 * np.sin(2 * np.pi * 3 * s / track.length)

    tgt = target_on(track, n_line, v=lambda s: 40.0 + 5.0 * np.cos(2 * np.pi * s / track.length))
    speed = 35.0
    s_car = track.length - 1.0
    f = compute_features(car_at(track, s_car, n_line(s_car), speed=speed), tgt, track)[0]
    sd = s_car + np.linspace(0.0, 90.0, 90001)  # past the start line: to_cartesian wraps s
    xd, yd, _ = track.to_cartesian(sd, n_line(sd))
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(xd), np.diff(yd)))])
    x0, y0, psi0 = track.to_cartesian(s_car, n_line(s_car))
    for t in PREVIEW:
        k = np.searchsorted(arc, speed * t)
        ex, ey = xd[k] - x0, yd[k] - y0
        lat = -np.sin(psi0) * ex + np.cos(psi0) * ey
        assert sd[k] > track.length  # the point is past the start line
        assert_allclose(f[col(f"lat@{t:g}s")], lat, atol=2e-3)
        v_there = 40.0 + 5.0 * np.cos(2 * np.pi * sd[k] / track.length)
        assert_allclose(f[col(f"dv@{t:g}s")], v_there - speed, atol=1e-3)
    sweep = np.mod(np.linspace(track.length - 30.0, track.length + 30.0, 241), track.length)
    g = compute_features(car_at(track, sweep, n_line(sweep), speed=speed), tgt, track)
    jumps = np.abs(np.diff(g[:, :N_LP], axis=0))
    assert np.all(jumps < 0.05 * (1.0 + np.abs(g[:-1, :N_LP]))), np.max(jumps, axis=0)


# ------------------------------------------------------------------ live = recorded


class RecordingDriver:
    """Wraps a driver and computes the features live from each observation (the ProMoD face)."""

    def __init__(self, inner, target, fields):
        self.inner, self.target, self.fields = inner, target, fields
        self.line_n, self.speed_profile = inner.line_n, inner.speed_profile
        self.rows = []

    def reset(self, batch, *, rng):
        self.inner.reset(batch, rng=rng)
        self.prev = np.zeros((batch, 3))
        self.rows, self.fast_rows = [], []
        self.fast = LiveFeatures(batch, np.arange(len(FEATURE_NAMES)), fields=self.fields)

    def act(self, obs):
        car = car_state_from_state(obs.state, obs.s, obs.n, self.prev, fields=self.fields)
        self.rows.append(compute_features(car, self.target, obs.circuit))
        self.fast_rows.append(self.fast(obs.state, obs.s, obs.n, self.prev, self.target, obs.circuit).copy())
        u = self.inner.act(obs)
        self.prev = np.array(u, dtype=float)
        return u


def test_live_features_equal_recorded_features(track, tmp_path):
    """Three seconds of closed loop with the baseline driver: the features computed live from
    each observation equal those recomputed from the recorded laps (written to and read from a
    dataset), except the previous actions at the first sample, which the live driver cannot
    know (it starts from zeros; the recording repeats the first action)."""
    from promod.drivers import BaselineDriver
    from promod.sim import FailureCriteria, simulate_laps
    from promod.vehicle import SingleTrack, load_preset

    car_model = SingleTrack(load_preset("av21"))
    inner = BaselineDriver(car_model, track)
    offsets = np.array([0.0, 0.8])[:, None]
    x, y, _ = track.to_cartesian(track.s[None], inner.line_n[None] + offsets)
    target = TargetLines(track.s, track.length, x, y, np.full(x.shape, 45.0))
    driver = RecordingDriver(inner, target, tuple(car_model.state_fields))
    res = simulate_laps(
        car_model,
        driver,
        track,
        batch=2,
        laps=1,
        criteria=FailureCriteria(max_lap_time=3.0),
        rng=np.random.default_rng(3),
    )
    live = np.stack(driver.rows, axis=1)  # (B, K, F)
    # the closed loop's buffered path (`LiveFeatures`, what ProModDriver runs) is the same kernel
    np.testing.assert_array_equal(np.stack(driver.fast_rows, axis=1), live)
    records = lap_records_from_sim(res, session="s", driver="baseline", track=track, vehicle="av21", setup_id="base")
    laps = Dataset.open(write_dataset(tmp_path / "demo", records, {"seeds": [3]})).laps()
    assert len(laps) == 2
    prev_cols = [col(f"prev_{a}") for a in ("steer", "throttle", "brake")]
    for b, lap in enumerate(laps):
        assert 250 < len(lap) <= live.shape[1]
        rec = compute_features(car_state_from_lap(lap), target.take(b), track)
        got = live[b, : len(lap)]
        assert np.all(np.isfinite(rec))
        assert_allclose(rec[1:], got[1:], rtol=1e-12, atol=1e-12)
        keep = [i for i in range(rec.shape[1]) if i not in prev_cols]
        assert_allclose(rec[0, keep], got[0, keep], rtol=1e-12, atol=1e-12)
        assert_allclose(rec[0, prev_cols], [lap.steer[0], lap.throttle[0], lap.brake[0]])
        # steer in the recording is the steering-wheel command, the driver's output
        assert_allclose(rec[1:, col("prev_steer")], lap.steer[:-1])
        assert np.max(np.abs(lap.steer)) > 0.05  # it steered: the test compares something


# ------------------------------------------------------------------ JIT = no-JIT


def test_features_run_without_jit(track, rng, tmp_path, interpreted):
    """compute_features interpreted (NUMBA_DISABLE_JIT=1) gives the compiled features."""
    s = rng.uniform(0.0, track.length, 4)
    s[0] = track.length - 0.5
    n = rng.uniform(-2.0, 2.0, 4)
    car = car_at(track, s, n, speed=30.0, dpsi=rng.normal(0, 0.1, 4), vy=0.3, r=0.1)
    n_line = 1.0 * np.sin(2 * np.pi * 4 * track.s / track.length)[None] + rng.normal(0, 0.5, (4, 1))
    x, y, _ = track.to_cartesian(np.broadcast_to(track.s, n_line.shape), n_line)
    tgt = TargetLines(track.s, track.length, x, y, 40.0 + rng.uniform(-5, 5, x.shape))
    want = compute_features(car, tgt, track)
    arrays = {
        f: np.asarray(getattr(track, f))
        for f in ("s", "x", "y", "heading", "curvature", "w_left", "w_right", "cx", "cy")
    }
    np.savez(tmp_path / "args.npz", packed=car.packed, tx=tgt.x, ty=tgt.y, tv=tgt.v, **arrays)
    code = (
        "import json, numpy as np\n"
        "from promod.track import Circuit\n"
        "from promod.model.features import CarState, CAR_FIELDS, compute_features\n"
        "from promod.model.target_lines import TargetLines\n"
        f"d = np.load({str(tmp_path / 'args.npz')!r})\n"
        "c = Circuit('t', *(d[k] for k in ('s', 'x', 'y', 'heading', 'curvature', 'w_left',"
        " 'w_right', 'cx', 'cy')))\n"
        "car = CarState(**{f: d['packed'][:, k] for k, f in enumerate(CAR_FIELDS)})\n"
        "tgt = TargetLines(c.s, c.length, d['tx'], d['ty'], d['tv'])\n"
        "print(json.dumps(compute_features(car, tgt, c).tolist()))\n"
    )
    out = interpreted(code, timeout=120)
    assert_allclose(np.array(json.loads(out)), want, rtol=1e-10, atol=1e-12)
    assert np.all(np.isfinite(want))


def test_local_path_and_perception_do_not_import_their_caller():
    # CarState lives below the feature modules (model/car_state.py); features.py re-exports it
    import ast
    from pathlib import Path

    import promod.model.car_state as car_state
    import promod.model.features as features

    root = Path(car_state.__file__).parent
    for name in ("local_path.py", "perception.py", "car_state.py"):
        tree = ast.parse((root / name).read_text(encoding="utf-8"))
        imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
        imported |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        assert "promod.model.features" not in imported, name
    for public in car_state.__all__:
        assert getattr(features, public) is getattr(car_state, public)
        assert public in features.__all__
