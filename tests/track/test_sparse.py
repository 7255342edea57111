"""Sparse, irregular survey centrelines (GPS, OpenStreetMap): closing, following, crossing once."""

import re
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree
from track_helpers import brute_force_crossings

from promod.errors import TrackError
from promod.track import TrackWarning, from_centerline, load_csv, validate_centerline
from promod.track.circuit import LINE_TOLERANCE
from promod.track.geometry import crossing_point, polyline_crossings
from promod.track.io import write_centerline
from promod.track.smoothing import densify


def hausdorff(circuit, points, spacing=0.1):
    """Largest distance between the reference line and the closed polyline, either way
    (both sampled every `spacing` metres or finer; brute force with k-d trees)."""
    poly, _, _ = densify(points, np.zeros((points.shape[0], 1)), spacing)
    s = np.linspace(0.0, circuit.length, int(circuit.length / spacing), endpoint=False)
    line = np.column_stack(circuit.position(s))
    return max(cKDTree(line).query(poly)[0].max(), cKDTree(poly).query(line)[0].max())


def stadium():
    """213 points: two 500 m straights given by their ends, two semicircles of points 13 m
    apart; the file starts 264 m into the lower straight, so its closing segment is 236 m."""
    r = 13.0 * 105 / np.pi
    arc = np.linspace(-np.pi / 2, np.pi / 2, 106)
    right = np.column_stack([500 + r * np.cos(arc), r + r * np.sin(arc)])
    left = np.column_stack([-r * np.cos(arc), r - r * np.sin(arc)])  # top to bottom
    return np.vstack([[236.0, 0.0], right, left])


def square(points=(8, 7, 8, 7), side=1000.0):
    """A 1 km square given by 30 points (its corners among them): 90 degree corners."""
    corners = np.array([[0, 0], [side, 0], [side, side], [0, side]], dtype=float)
    out = []
    for k, m in enumerate(points):
        a, b = corners[k], corners[(k + 1) % 4]
        out += [a + f * (b - a) for f in np.arange(m) / m]
    return np.array(out)


def test_sparse_stadium_closes_and_loads(tmp_path):
    pts = stadium()
    step = np.linalg.norm(np.diff(np.vstack([pts, pts[:1]]), axis=0), axis=1)
    assert pts.shape[0] == 213 and np.median(step) == pytest.approx(13.0, abs=0.01)
    assert step.max() == pytest.approx(500.0) and step[-1] == pytest.approx(236.0)
    assert step[-1] / np.median(step) > 18  # the median rule rejected it
    w = np.full(pts.shape[0], 6.0)
    path = write_centerline(tmp_path / "stadium.csv", pts[:, 0], pts[:, 1], w, w)
    c = load_csv(path)
    assert hausdorff(c, pts) < LINE_TOLERANCE
    assert c.length == pytest.approx(1000.0 + 2 * np.pi * 13.0 * 105 / np.pi, rel=2e-3)


def test_open_line_with_long_segments_does_not_close():
    """The rule compares the gap with the longest segment: a missing half lap is still open."""
    pts = stadium()[:150]
    w = np.full(pts.shape[0], 6.0)
    with pytest.raises(
        TrackError,
        match=r"point 149: the centreline does not close: its last "
        r"point is \d+\.\d m from the first, more than 1\.5 times",
    ):
        validate_centerline("half", pts[:, 0], pts[:, 1], w, w)


def test_sharp_sparse_corners_are_followed(tmp_path):
    """30 points, 1 km sides, 90 degree corners: the line keeps within the stated tolerance
    of points and segments (the spline through the points swung 14.6 m outside), and the
    corner, tight as the data has it, narrows the inside width with a warning."""
    pts = square()
    assert pts.shape[0] == 30
    w = np.full(30, 6.0)
    path = write_centerline(tmp_path / "square.csv", pts[:, 0], pts[:, 1], w, w)
    with pytest.warns(TrackWarning, match="inside width narrowed"):
        c = load_csv(path)
    assert hausdorff(c, pts) < LINE_TOLERANCE
    assert c.length == pytest.approx(4000.0, rel=2e-3)
    # the outside edge keeps the data's 6 m
    assert np.percentile(np.where(c.curvature > 0, c.w_right, c.w_left), 5) > 5.9


def test_a_line_that_cannot_follow_fails_naming_the_place(tmp_path):
    pts = square()
    w = np.full(30, 6.0)
    path = write_centerline(tmp_path / "square.csv", pts[:, 0], pts[:, 1], w, w)
    with pytest.raises(TrackError) as err:
        load_csv(path, smoothing=0.0)  # an interpolating spline through 1 km sides
    msg = str(err.value)
    assert "\n" not in msg
    # the worst place is next to a corner (points 0, 8, 15, 23: file lines 2, 10, 17, 25)
    m = re.match(
        r"square\.csv line (\d+): the (centreline passes|reference line swings) "
        r"\d+\.\d m .* at s ≈ \d+ m, more than the 1\.0 m it may: add points between "
        r"line \1 and line (\d+) ",
        msg,
    )
    assert m, msg
    assert min(abs(int(m.group(1)) - c) for c in (2, 10, 17, 25, 32)) <= 1


def _eight_with_vertex_on_crossing(k=200):
    t = np.linspace(0.0, 2 * np.pi, k, endpoint=False)
    x, y = 200.0 * np.cos(t), 100.0 * np.sin(2 * t)
    x[[k // 4, 3 * k // 4]] = y[[k // 4, 3 * k // 4]] = 0.0  # both passes through the vertex
    return x, y


def test_figure_eight_through_a_vertex_crosses_once():
    x, y = _eight_with_vertex_on_crossing()
    pts = np.column_stack([x, y])
    pairs = polyline_crossings(pts)
    assert pairs.shape == (1, 2)
    point, angle = crossing_point(pts, pairs[0][0], pts, pairs[0][1])
    np.testing.assert_allclose(point, 0.0, atol=1e-9)
    assert np.rad2deg(angle) == pytest.approx(90.0, abs=2.0)
    w = np.full(x.size, 5.0)
    validate_centerline("eight", x, y, w, w)


# --- properties over random polylines ------------------------------------------------------


@st.composite
def sparse_polylines(draw):
    """A star-shaped closed polyline: 10 to 40 points at random angles and radii (irregular
    spacing, from metres to hundreds of metres, sharp corners), scaled and moved far from the
    origin (survey coordinates: UTM eastings and northings)."""
    k = draw(st.integers(10, 40))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    gaps = rng.uniform(0.2, 1.0, k)
    ang = np.cumsum(gaps) * 2 * np.pi / gaps.sum()
    radius = draw(st.floats(200.0, 700.0)) * rng.uniform(0.75, 1.0, k)
    offset = np.array([draw(st.floats(-1e6, 1e6)), draw(st.floats(-1e6, 1e6))])
    pts = np.column_stack([radius * np.cos(ang), radius * np.sin(ang)])
    half = draw(st.floats(3.0, 8.0))
    return pts + offset, offset, half


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(sparse_polylines())
def test_sparse_polyline_loads_within_tolerance_or_fails_in_one_line(data):
    pts, offset, half = data
    w = np.full(pts.shape[0], half)
    try:
        validate_centerline("poly", pts[:, 0], pts[:, 1], w, w)
    except TrackError as exc:
        assert "\n" not in str(exc)
        return
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TrackWarning)
        try:
            c = from_centerline("poly", pts[:, 0], pts[:, 1], w, w)
        except TrackError as exc:
            assert "\n" not in str(exc) and "poly point " in str(exc)
            return
    assert hausdorff(c, pts, spacing=0.25) < LINE_TOLERANCE + 0.1  # + sampling of the check
    perimeter = np.sum(np.linalg.norm(np.diff(np.vstack([pts, pts[:1]]), axis=0), axis=1))
    # corners cut by up to the tube, or rounded just outside it
    assert perimeter - 30.0 * pts.shape[0] < c.length < 1.002 * perimeter
    assert np.all(c.w_left > 0) and np.all(c.w_right > 0)
    # the line is where the data is, in survey coordinates too
    s, n = c.to_frenet(pts[:, 0], pts[:, 1])
    assert np.max(np.abs(n)) < LINE_TOLERANCE
    assert np.all(np.diff(np.unwrap(2 * np.pi * s / c.length)) > 0)  # in order along the lap
    assert abs(np.mean(c.x) - offset[0]) < 2000.0


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), k=st.integers(6, 40))
def test_crossings_through_vertices_count_once(seed, k):
    """Splitting both segments of every crossing at their crossing point (a vertex on both, as
    a survey point on a bridge) changes no count, and the count is the brute-force one."""
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-100.0, 100.0, size=(k, 2))
    pairs = polyline_crossings(pts)
    assert pairs.shape[0] == brute_force_crossings(pts)
    inserts: dict[int, list] = {}
    for i, j in pairs:
        point, _ = crossing_point(pts, i, pts, j)
        for seg in (i, j):
            a = pts[seg]
            inserts.setdefault(int(seg), []).append((float(np.linalg.norm(point - a)), point))
    rows = []
    for seg in range(k):
        rows.append(pts[seg])
        rows += [p for _, p in sorted(inserts.get(seg, []), key=lambda e: e[0])]
    split = np.array(rows)
    keep = np.concatenate([[True], np.linalg.norm(np.diff(split, axis=0), axis=1) > 0])
    assert polyline_crossings(split[keep]).shape[0] == pairs.shape[0]
