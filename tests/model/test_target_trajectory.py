"""Global Target Trajectory on synthetic laps of known line and speed."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from promod.data import LapData
from promod.errors import DataError, ModelError
from promod.model.target_lines import TargetLines
from promod.model.target_trajectory import DEFAULT_SPACING, TargetTrajectory, _lap_on_grid
from promod.promp import factor_matrix


def speed(s, length):
    """Known speed along the line [m/s]: slow in two places, fast in between."""
    return 40.0 + 8.0 * np.cos(4 * np.pi * s / length)


def offset(s, length, a, b):
    """Known lateral offset [m]: a constant plus a smooth periodic wave (3 per lap)."""
    return a + b * np.sin(6 * np.pi * s / length + 0.3)


def make_lap(circuit, a, b, *, gain=1.0, lap=1, driver="ann", start=0.2, ds=0.7, t0=12.5, track_length="circuit"):
    """A completed lap of the line n = offset(s) driven at gain·speed(s).

    Time follows the path: dt = |dp| / v on a fine polyline. Samples start `start` metres after
    the start line (negative: before it, so s wraps at the first sample) and end just before
    the line; t starts at t0 (session time), lap_time is the start-line to start-line time.
    """
    length = circuit.length
    fine = np.arange(-20.0, length + 20.0, 0.05)
    px, py, _ = circuit.to_cartesian(np.mod(fine, length), offset(fine, length, a, b))
    mid = 0.5 * (fine[1:] + fine[:-1])
    tf = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(px), np.diff(py)) / (gain * speed(mid, length)))])
    t_start = np.interp(0.0, fine, tf)
    lap_time = np.interp(length, fine, tf) - t_start
    ss = np.arange(start, length - 0.1, ds)
    samples = {
        "t": t0 + np.interp(ss, fine, tf) - t_start,
        "s": np.mod(ss, length),
        "x": np.interp(ss, fine, px),
        "y": np.interp(ss, fine, py),
        "n": offset(ss, length, a, b),
    }
    tl = length if track_length == "circuit" else track_length
    return LapData(
        session="sess",
        driver=driver,
        track=circuit.name,
        vehicle="v",
        setup_id="base",
        lap=lap,
        completed=True,
        lap_time=lap_time,
        track_length=tl,
        samples=samples,
    )


@pytest.fixture(scope="module")
def spread():
    """Per-lap line constants (a, b) and speed gains of 8 laps (seeded)."""
    g = np.random.default_rng(41)
    return g.normal(0.0, 0.5, 8), g.normal(1.5, 0.3, 8), 1.0 + 0.01 * g.standard_normal(8)


@pytest.fixture(scope="module")
def laps(circle, spread):
    a, b, gain = spread
    return [make_lap(circle, a[i], b[i], gain=gain[i], lap=i, start=(0.2, -0.3)[i % 2]) for i in range(8)]


@pytest.fixture(scope="module")
def tt(laps, circle):
    return TargetTrajectory.fit(laps, circle)


def test_gridding_is_exact_for_known_laps(circle):
    lap = make_lap(circle, 0.5, 1.0, start=-0.3)
    m = round(circle.length / 2.0)
    s = np.arange(m) * circle.length / m
    g = _lap_on_grid(lap, s, circle.length)
    x, y, _ = circle.to_cartesian(s, offset(s, circle.length, 0.5, 1.0))
    assert_allclose(g[:, 0], x, atol=2e-3)  # linear interpolation of 0.7 m samples on R ≈ 100 m
    assert_allclose(g[:, 1], y, atol=2e-3)
    assert g[:, 2].sum() == pytest.approx(lap.lap_time, rel=1e-12)  # dt closes at the lap time
    assert np.all(g[:, 2] > 0)


def test_fit_shapes_and_names(tt, circle):
    assert tt.driver == "ann" and tt.track == circle.name
    assert tt.s.shape == (round(circle.length / 2.0),)
    assert tt.length == pytest.approx(circle.length)
    assert tt.promp.variables == ("x", "y", "dt")
    assert tt.promp.basis.periodic and tt.promp.basis.n_basis == round(circle.length / DEFAULT_SPACING)


def test_mean_line_reproduces_the_mean_within_centimetres(tt, circle, spread):
    a, b, _ = spread
    mean = tt.mean_lines()
    assert isinstance(mean, TargetLines) and mean.batch == 1
    # on a circle the position is linear in n, so the mean line is the line of mean offset
    x, y, _ = circle.to_cartesian(tt.s, offset(tt.s, circle.length, a.mean(), b.mean()))
    assert np.max(np.hypot(mean.x[0] - x, mean.y[0] - y)) < 0.03


def test_mean_speed_profile_is_the_known_speed(tt, circle, spread):
    v = tt.mean_lines().v[0]
    gain = np.mean(spread[2])
    assert_allclose(v, gain * speed(tt.s, circle.length), rtol=0.01)  # basis resolution


def test_sampled_lines_and_speeds(tt, circle, rng):
    lines = tt.sample(32, rng=rng)
    assert lines.x.shape == (32, tt.s.size)
    known = speed(tt.s, circle.length)
    assert np.all(np.abs(lines.v / known - 1.0) < 0.05)  # laps differ by ~1 % in pace
    _, n = circle.to_frenet(lines.x, lines.y)
    assert np.all(np.abs(n) < 5.0)  # on the track, near the demonstrated offsets
    again = tt.sample(32, rng=np.random.default_rng(20261214))
    assert_allclose(again.x, lines.x)  # same seed, same lines


def test_reconstruct_equals_each_lap_within_basis_resolution(tt, laps, circle, spread):
    rec = tt.reconstruct(laps)
    assert rec.batch == len(laps)
    a, b, gain = spread
    for i in range(len(laps)):
        x, y, _ = circle.to_cartesian(tt.s, offset(tt.s, circle.length, a[i], b[i]))
        assert np.max(np.hypot(rec.x[i] - x, rec.y[i] - y)) < 0.03
        assert_allclose(rec.v[i], gain[i] * speed(tt.s, circle.length), rtol=0.01)


def test_corridor_follows_the_lateral_spread(laps, circle, spread):
    a, b, _ = spread
    fit0 = TargetTrajectory.fit(laps, circle, shrinkage=0.0)
    n_mean, lo, hi = fit0.corridor(circle, k=2.0)
    n_demo = offset(fit0.s[None], circle.length, a[:, None], b[:, None])
    assert_allclose(n_mean, n_demo.mean(0), atol=0.03)
    assert_allclose((hi - lo) / 4.0, n_demo.std(0), atol=0.03)  # 1/N sample std of the offsets
    # twice the spread, twice the corridor
    wide = [make_lap(circle, 2 * a[i], 2 * (b[i] - b.mean()) + b.mean(), lap=i) for i in range(8)]
    fit1 = TargetTrajectory.fit(wide, circle, shrinkage=0.0)
    _, lo1, hi1 = fit1.corridor(circle, k=2.0)
    assert_allclose(hi1 - lo1, 2.0 * (hi - lo), rtol=0.02)


def test_condition_moves_the_line_locally(tt, circle):
    s0 = 150.0
    x0, y0, _ = circle.to_cartesian(np.array([s0]), np.array([3.0]))
    f = factor_matrix(tt.promp.basis, 60.0)
    moved = tt.condition(s0, [x0[0], y0[0]], 1e-4, variables=("x", "y"), taper=f)
    assert isinstance(moved, TargetTrajectory) and moved.driver == tt.driver
    k = round(s0 / tt.ds)
    n_before = tt.corridor(circle)[0]
    n_after = moved.corridor(circle)[0]
    assert n_after[k] == pytest.approx(3.0, abs=0.05)
    far = round((s0 + circle.length / 2) / tt.ds) % tt.s.size
    assert abs(n_after[far] - n_before[far]) < 0.05 * abs(n_after[k] - n_before[k])


def test_halvorsund_fit(rng):
    from promod.track import builtin

    circ = builtin("halvorsund")
    g = np.random.default_rng(3)
    laps = [make_lap(circ, g.normal(0.0, 0.4), 0.0, lap=i, ds=1.5) for i in range(4)]
    # x, y are world coordinates: a 17 m hairpin needs ~10 m basis spacing (at 30 m the line
    # is off by ~1.2 m there and the speed from its point distances by ~12 %)
    tt = TargetTrajectory.fit(laps, circ, spacing=10.0)
    n_mean, lo, hi = tt.corridor(circ)
    assert np.all(lo < n_mean) and np.all(n_mean < hi)
    _, n_line = circ.to_frenet(tt.mean_lines().x[0], tt.mean_lines().y[0], s_hint=tt.s)
    assert_allclose(n_mean, n_line)
    assert np.max(np.abs(n_mean - np.mean([lap.n[0] for lap in laps]))) < 0.1
    assert_allclose(tt.mean_lines().v[0], speed(tt.s, circ.length), rtol=0.015)


def test_save_load_round_trip(tt, tmp_path):
    path = tt.save(tmp_path / "ann_circle.npz")
    back = TargetTrajectory.load(path)
    assert (back.driver, back.track, back.length) == (tt.driver, tt.track, tt.length)
    assert back.promp.basis == tt.promp.basis
    assert back.promp.variables == tt.promp.variables
    assert_allclose(back.promp.mean, tt.promp.mean, rtol=0)
    assert_allclose(back.promp.cov, tt.promp.cov, rtol=0)
    assert_allclose(back.s, tt.s, rtol=0)
    a = back.sample(3, rng=np.random.default_rng(5))
    b = tt.sample(3, rng=np.random.default_rng(5))
    assert_allclose(a.v, b.v, rtol=0)
    assert not list(tmp_path.glob("*.tmp"))  # the temporary file was renamed


def test_load_errors(tmp_path):
    with pytest.raises(ModelError, match="no such"):
        TargetTrajectory.load(tmp_path / "missing.npz")
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip file at all")
    with pytest.raises(ModelError, match="not a readable"):
        TargetTrajectory.load(junk)
    other = tmp_path / "other.npz"
    np.savez(other, mean=np.zeros(3))
    with pytest.raises(ModelError, match="not a readable"):
        TargetTrajectory.load(other)


def test_fit_errors(laps, circle):
    meta = {**laps[0].meta, "completed": False, "lap_time": np.nan}
    undone = [LapData(**meta, samples=dict(laps[0].samples))]
    with pytest.raises(DataError, match="no completed laps"):
        TargetTrajectory.fit(undone, circle)
    with pytest.raises(DataError, match="no completed laps"):
        TargetTrajectory.fit([], circle)
    wrong = make_lap(circle, 0.0, 1.0, track_length=500.0)
    with pytest.raises(DataError, match="another track"):
        TargetTrajectory.fit([wrong], circle)
    bob = make_lap(circle, 0.0, 1.0, driver="bob")
    with pytest.raises(DataError, match="several drivers"):
        TargetTrajectory.fit([laps[0], bob], circle)
    assert TargetTrajectory.fit([laps[0], bob], circle, driver="pool").driver == "pool"
    from promod.track import builtin

    with pytest.raises(DataError, match="another track"):
        TargetTrajectory.fit(laps[:2], builtin("halvorsund"))


def test_lap_without_track_length_is_accepted(circle):
    lap = make_lap(circle, 0.3, 1.0, track_length=np.nan)
    tt = TargetTrajectory.fit([lap], circle)  # one lap: only the variance floor
    assert np.all(tt.promp.std(tt.s) < 0.05)
    assert tt.mean_lines().v[0] == pytest.approx(speed(tt.s, circle.length), rel=0.01)


def test_fit_lines_gives_back_the_lines_and_their_speeds(tt, circle, spread):
    """Lines with speeds (what a driver aimed at) fit the same distribution as laps driven on them."""
    a, b, gain = spread
    s = TargetTrajectory.grid(circle.length)
    n = np.stack([offset(s, circle.length, a[i], b[i]) for i in range(a.size)])
    x, y, _ = circle.to_cartesian(np.broadcast_to(s, n.shape), n)
    v = gain[:, None] * speed(s, circle.length)[None]
    fitted = TargetTrajectory.fit_lines(TargetLines(s, circle.length, x, y, v), circle, driver="ann")
    assert fitted.track == circle.name and _same_line(fitted.mean_lines(), tt.mean_lines())
    assert_allclose(fitted.mean_lines().v[0], gain.mean() * speed(s, circle.length), rtol=0.01)
    # the spread of the lines is the spread of the laps driven on them
    assert_allclose(fitted.promp.std(s), tt.promp.std(s), rtol=0.05, atol=2e-3)
    with pytest.raises(DataError, match="at least 2 lines"):
        TargetTrajectory.fit_lines(TargetLines(s, circle.length, x[:1], y[:1], v[:1]), circle, driver="ann")
    with pytest.raises(ModelError, match="lines of a"):
        from promod.track import builtin

        TargetTrajectory.fit_lines(TargetLines(s, circle.length, x, y, v), builtin("halvorsund"), driver="ann")


def _same_line(got: TargetLines, want: TargetLines) -> bool:
    """Within 2 cm everywhere."""
    return bool(np.max(np.hypot(got.x - want.x, got.y - want.y)) < 0.02)
