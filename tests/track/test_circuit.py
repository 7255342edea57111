"""The reference line: arc length, heading/curvature/width consistency, smoothing of real data."""

import warnings

import numpy as np
import pytest
from numpy.testing import assert_allclose
from track_helpers import menger_curvature

from promod.errors import TrackError
from promod.track import Circuit, TrackWarning, circle_circuit, from_centerline, wrap_ds
from promod.track.io import read_csv


def _gauss_segment_lengths(c: Circuit) -> np.ndarray:
    t, w = np.polynomial.legendre.leggauss(8)
    h = 0.5 * c.ds * (t + 1.0)
    dx = (3 * c.cx[0][:, None] * h + 2 * c.cx[1][:, None]) * h + c.cx[2][:, None]
    dy = (3 * c.cy[0][:, None] * h + 2 * c.cy[1][:, None]) * h + c.cy[2][:, None]
    return 0.5 * c.ds * (np.hypot(dx, dy) @ w)


def test_circle_is_exact(circle):
    assert circle.length == pytest.approx(2 * np.pi * 100.0, abs=1e-6)
    assert_allclose(circle.curvature, 0.01, rtol=1e-4)  # spline through a 314-gon
    assert_allclose(np.hypot(circle.x, circle.y), 100.0, atol=1e-6)
    assert_allclose(circle.w_left, 6.0) and assert_allclose(circle.w_right, 6.0)
    assert circle.ds <= 1.0


def test_s_is_arc_length(real_circuits, builtin_circuits, circle):
    for c in [circle, *real_circuits.values(), *list(builtin_circuits.values())[:3]]:
        assert c.ds <= 2.0
        assert_allclose(_gauss_segment_lengths(c), c.ds, rtol=1e-6)
        assert_allclose(c.s, np.arange(c.n_points) * c.ds, atol=1e-9)


def test_knot_arrays_are_consistent(real_circuits, builtin_circuits):
    for c in [*real_circuits.values(), *builtin_circuits.values()]:
        m = c.n_points
        for a in (c.s, c.x, c.y, c.heading, c.curvature, c.w_left, c.w_right):
            assert a.shape == (m,) and a.dtype == np.float64 and np.all(np.isfinite(a))
        assert c.cx.shape == c.cy.shape == (4, m)
        assert np.all(c.w_left > 0) and np.all(c.w_right > 0)
        # heading in (-π, π]; the change of heading over a segment is ∫ κ ds (Gauss, 8 points)
        assert np.all(np.abs(c.heading) <= np.pi)
        t, w = np.polynomial.legendre.leggauss(8)
        q = c.s[:, None] + 0.5 * c.ds * (t[None, :] + 1.0)
        integral = 0.5 * c.ds * (c.curvature_at(q) @ w)
        dpsi = wrap_ds(np.roll(c.heading, -1) - c.heading, 2 * np.pi)
        # |c'(s)| = 1 to ~1e-5 between knots, quadrature of the rational κ(s) ~3e-8
        assert_allclose(dpsi, integral, rtol=2e-5, atol=1e-7)
        # one full turn per lap (none on Suzuka's figure of eight)
        turn = np.sum(c.curvature) * c.ds
        assert abs(abs(turn) - (0.0 if c.name == "Suzuka" else 2 * np.pi)) < 0.02
        # the methods at the knots agree with the knot arrays
        x, y = c.position(c.s)
        assert_allclose(x, c.x, atol=1e-9) and assert_allclose(y, c.y, atol=1e-9)
        assert_allclose(wrap_ds(c.heading_at(c.s) - c.heading, 2 * np.pi), 0.0, atol=1e-12)
        assert_allclose(c.curvature_at(c.s), c.curvature, atol=1e-12)
        assert_allclose(c.normal_at(c.s), c.normal, atol=1e-12)
        left, right = c.boundaries_at(c.s)
        assert_allclose(left, c.left_boundary, atol=1e-9)
        assert_allclose(right, c.right_boundary, atol=1e-9)


def test_curvature_matches_three_point_circles(real_circuits):
    """Independent curvature: circles through neighbouring points 0.2 m apart (Menger)."""
    for c in real_circuits.values():
        s = np.arange(0.0, c.length, 0.2)
        x, y = c.position(s)
        k = menger_curvature(np.column_stack([x, y]))
        # three-point circles are O(h κ') off where κ' of the cubic jumps (at knots); the last
        # point wraps onto a shorter step
        assert_allclose(k[1:-1], c.curvature_at(s)[1:-1], atol=3e-3 * np.abs(c.curvature).max())


def test_functions_of_s_wrap(circle):
    s = np.array([-10.0, 5.0, circle.length + 5.0, 3 * circle.length - 10.0])
    x, y = circle.position(s)
    assert_allclose(x[[1, 2]], x[[1, 1]], atol=1e-9) and assert_allclose(y[0], y[3], atol=1e-9)
    assert circle.curvature_at(s).shape == (4,)
    assert circle.normal_at(s.reshape(2, 2)).shape == (2, 2, 2)
    left, right = circle.boundaries_at(0.0)
    assert_allclose(left, [94.0, 0.0], atol=1e-6)
    assert_allclose(right, [106.0, 0.0], atol=1e-6)


def test_arrays_are_read_only(circle):
    with pytest.raises(ValueError):
        circle.w_left[0] = 1.0
    with pytest.raises(ValueError):
        circle.cx[0, 0] = 1.0


def test_circuit_checks_its_shapes(circle):
    with pytest.raises(TrackError, match="w_left must have shape"):
        Circuit(
            "bad",
            circle.s,
            circle.x,
            circle.y,
            circle.heading,
            circle.curvature,
            circle.w_left[:-1],
            circle.w_right,
            circle.cx,
            circle.cy,
        )
    assert "length=628.3 m" in repr(circle)


def test_from_centerline_rejects_degenerate_input():
    with pytest.raises(TrackError, match="at least 4 distinct points"):
        from_centerline("tiny", [0, 1, 0], [0, 0, 1], [1, 1, 1], [1, 1, 1])
    with pytest.raises(TrackError, match="must be finite"):
        from_centerline("nan", [0, 1, np.nan, 0], [0, 0, 1, 1], [1] * 4, [1] * 4)
    with pytest.raises(TrackError, match="duplicate"):
        from_centerline("dup", [0, 10, 10, 10, 0], [0, 0, 0, 10, 10], [1] * 5, [1] * 5)


def test_default_smoothing_on_real_circuits(real_circuits, track_files):
    """The smoothed line stays near the data and has plausible curvature.

    The interpolating spline through OSM points gives Monza max |κ| 0.150 1/m (R 6.7 m); the
    data's own three-point circles there give R ≈ 10 m, which the smoothed line keeps.
    """
    for path in track_files:
        c = real_circuits[path.stem]
        data = read_csv(path)
        _, n = c.to_frenet(data.x, data.y)
        assert np.max(np.abs(n)) < 0.6, path.stem  # tube of 0.5 m (+5 % slack, linear A_k)
        assert np.sqrt(np.mean(n**2)) < 0.25, path.stem
    monza = real_circuits["Monza"]
    assert np.abs(monza.curvature).max() < 0.11  # R > 9 m; the spline through the points: 0.15
    # nowhere tighter than R 5 m; only Shanghai's turn 14 below R 9 m in the data itself
    tight = {name for name, c in real_circuits.items() if np.abs(c.curvature).max() > 1 / 9.0}
    assert tight <= {"Shanghai"}
    assert all(np.abs(c.curvature).max() < 1 / 5.0 for c in real_circuits.values())


def test_smoothing_zero_interpolates(real_circuits, track_files):
    path = next(p for p in track_files if p.stem == "Monza")
    data = read_csv(path)
    c = from_centerline("Monza", data.x, data.y, data.w_right, data.w_left, smoothing=0.0)
    _, n = c.to_frenet(data.x, data.y)
    assert np.max(np.abs(n)) < 1e-3  # through the points (refit at uniform arc length)
    # interpolating: 0.115 1/m (R 8.7 m) at the first chicane, smoothed: 0.100 (R 10 m)
    assert np.abs(c.curvature).max() > np.abs(real_circuits["Monza"].curvature).max() + 0.01


def test_edges_stay_where_the_data_has_them(real_circuits, track_files):
    """Moving the reference line by smoothing moves the widths, not the track edges."""
    fitting = {"Monza", "Spa", "Catalunya", "Hockenheim", "Sochi", "Budapest"}  # none narrowed
    for path in (p for p in track_files if p.stem in fitting):
        c, data = real_circuits[path.stem], read_csv(path)
        pts = np.column_stack([data.x, data.y])
        s, n = c.to_frenet(data.x, data.y)
        w_left, w_right = c.widths(s)
        # the data's edges are at offsets n + w_left and n - w_right from the new line
        moved = np.abs(n) > 0.05  # where the line moved noticeably
        assert moved.sum() > 5
        # widths are linear between 1 m knots, the data's between 5 m points: ~0.1 m apart
        assert_allclose((w_left - (data.w_left - n))[moved], 0.0, atol=0.15)
        assert_allclose((w_right - (data.w_right + n))[moved], 0.0, atol=0.15)
        assert pts.shape[0] == s.size


def test_tight_hairpin_inside_width_is_narrowed_with_a_warning(track_files):
    path = next(p for p in track_files if p.stem == "Shanghai")
    data = read_csv(path)
    with pytest.warns(TrackWarning, match=r"Shanghai: inside width narrowed by up to"):
        c = from_centerline("Shanghai", data.x, data.y, data.w_right, data.w_left)
    inside = np.where(c.curvature > 0, c.w_left, c.w_right)
    assert np.all(inside * np.abs(c.curvature) <= 0.9 + 1e-9)


def test_no_warning_where_widths_fit(circle):
    with warnings.catch_warnings():
        warnings.simplefilter("error", TrackWarning)
        circle_circuit(radius=50.0, width=20.0)
    with pytest.warns(TrackWarning):
        circle_circuit(radius=10.0, width=20.0)  # inside width 10 m on a 10 m radius
