"""TUMFTM CSV files: parsing, every validation error, save/load round trips."""

import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from numpy.testing import assert_allclose

from promod.errors import TrackError
from promod.track import (
    TrackWarning,
    from_centerline,
    load_csv,
    save_csv,
    validate_centerline,
    wrap_ds,
)
from promod.track.io import HEADER, read_csv, write_centerline

MICRO = 5e-7  # m: files hold 6 decimals
FIXTURE = HealthCheck.function_scoped_fixture  # tmp_path is reused across examples: fine here


def oval(k=120, a=300.0, b=150.0, w=5.0):
    t = np.linspace(0.0, 2 * np.pi, k, endpoint=False)
    return a * np.cos(t), b * np.sin(t), np.full(k, w), np.full(k, w)


def write_rows(path: Path, rows, header=HEADER) -> Path:
    text = ([header] if header else []) + [",".join(str(v) for v in r) for r in rows]
    path.write_text("\n".join(text) + "\n")
    return path


@pytest.fixture
def oval_rows():
    return [list(r) for r in np.column_stack(oval())]


# --- parsing and validation errors ----------------------------------------------------------


def test_loads_a_valid_file_named_by_its_stem(tmp_path, oval_rows):
    c = load_csv(write_rows(tmp_path / "oval_track.csv", oval_rows))
    assert c.name == "oval_track"
    assert c.length == pytest.approx(1452.0, rel=0.01)  # ellipse perimeter 300 × 150 m


def test_header_is_optional_and_comments_are_skipped(tmp_path, oval_rows):
    bare = write_rows(tmp_path / "bare.csv", oval_rows, header="x_m,y_m,w_tr_right_m,w_tr_left_m")
    none = write_rows(tmp_path / "none.csv", oval_rows, header=None)
    commented = tmp_path / "c.csv"
    commented.write_text(HEADER + "\n# a comment\n\n" + "\n".join(",".join(map(str, r)) for r in oval_rows))
    for p in (bare, none, commented):
        assert read_csv(p).x.size == len(oval_rows)


def test_line_numbers_count_every_line(tmp_path, oval_rows):
    p = tmp_path / "c.csv"
    p.write_text(HEADER + "\n\n# x\n" + "\n".join(",".join(map(str, r)) for r in oval_rows))
    assert read_csv(p).lines[:2].tolist() == [4, 5]


def test_non_positive_width_names_file_line_and_field(tmp_path, oval_rows):
    oval_rows[39][3] = -1.2  # data row 40 is file line 41 (after the header)
    p = write_rows(tmp_path / "monza.csv", oval_rows)
    with pytest.raises(TrackError, match=r"^monza\.csv line 41: w_tr_left_m must be > 0, got -1\.2$"):
        load_csv(p)
    oval_rows[39][3] = 5.0
    oval_rows[9][2] = 0.0
    p = write_rows(tmp_path / "monza.csv", oval_rows)
    with pytest.raises(TrackError, match=r"monza\.csv line 11: w_tr_right_m must be > 0, got 0"):
        load_csv(p)


def test_non_numeric_field(tmp_path, oval_rows):
    oval_rows[3][1] = "abc"
    with pytest.raises(TrackError, match=r"^bad\.csv line 5: y_m is not a number: 'abc'$"):
        load_csv(write_rows(tmp_path / "bad.csv", oval_rows))


def test_wrong_column_count(tmp_path, oval_rows):
    oval_rows[6] = oval_rows[6][:3]
    with pytest.raises(TrackError, match=r"^bad\.csv line 8: expected 4 comma-separated .* got 3$"):
        load_csv(write_rows(tmp_path / "bad.csv", oval_rows))
    oval_rows[6] = oval_rows[7] + [1.0]
    with pytest.raises(TrackError, match=r"line 8: expected 4 .* got 5"):
        load_csv(write_rows(tmp_path / "bad.csv", oval_rows))


def test_semicolons_are_a_column_count_error(tmp_path):
    p = tmp_path / "semi.csv"
    p.write_text("# x_m;y_m\n" + "\n".join(f"{i};{i}" for i in range(20)))
    with pytest.raises(TrackError, match=r"semi\.csv line 2: expected 4 comma-separated fields"):
        load_csv(p)


def test_non_finite_value(tmp_path, oval_rows):
    oval_rows[12][0] = "nan"
    with pytest.raises(TrackError, match=r"bad\.csv line 14: x_m must be finite, got nan"):
        load_csv(write_rows(tmp_path / "bad.csv", oval_rows))


def test_fewer_than_ten_points(tmp_path, oval_rows):
    with pytest.raises(TrackError, match=r"^few\.csv: a circuit needs at least 10 points, got 9$"):
        load_csv(write_rows(tmp_path / "few.csv", oval_rows[::14][:9]))
    with pytest.raises(TrackError, match=r"empty\.csv: .* at least 10 points, got 0"):
        load_csv(write_rows(tmp_path / "empty.csv", []))


def test_centreline_that_does_not_close(tmp_path):
    th = np.linspace(0.0, np.deg2rad(300.0), 100)
    w = np.full(100, 5.0)
    rows = np.column_stack([100 * np.cos(th), 100 * np.sin(th), w, w])
    with pytest.raises(
        TrackError,
        match=r"^arc\.csv line 101: the centreline does not close: its last point is "
        r"100\.0 m from the first, more than 1\.5 times its longest segment \(5\.29 m\) and 3 "
        r"times its median point spacing \(5\.29 m\)$",
    ):
        load_csv(write_rows(tmp_path / "arc.csv", rows))


def test_repeated_first_point_is_a_closed_line(tmp_path, oval_rows):
    c = load_csv(write_rows(tmp_path / "closed.csv", oval_rows + [oval_rows[0]]))
    assert c.length == pytest.approx(1452.0, rel=0.01)


def test_duplicate_point(tmp_path, oval_rows):
    oval_rows.insert(20, list(oval_rows[19]))
    with pytest.raises(TrackError, match=r"dup\.csv line 22: same position as the previous point"):
        load_csv(write_rows(tmp_path / "dup.csv", oval_rows))


def _pinched(waist: float, width: float, k: int = 600):
    """An oval pinched in its middle: the two long sides come within `waist` metres."""
    t = np.linspace(0.0, 2 * np.pi, k, endpoint=False)
    g = 1.0 - (1.0 - waist / 300.0) * np.exp(-((np.cos(t) / 0.6) ** 2))
    w = np.full(k, width)
    return 300.0 * np.cos(t), 150.0 * np.sin(t) * g, w, w


def test_overlapping_edges(tmp_path):
    x, y, wr, wl = _pinched(waist=9.0, width=6.0)  # 6 + 6 m of track in a 9 m waist
    p = write_rows(tmp_path / "pinch.csv", np.column_stack([x, y, wr, wl]))
    with pytest.raises(TrackError, match=r"^pinch\.csv line \d+: the left edge crosses itself"):
        load_csv(p)
    validate_centerline("ok", *_pinched(waist=9.0, width=3.0))  # 3 + 3 m fit


def test_edge_folding_at_a_tight_corner():
    # a 180 deg bend of R 10 m with 14 m to its inside: the inside edge loops back
    th = np.linspace(0.0, np.pi, 30)
    bend = np.column_stack([10 * np.cos(th), 10 * np.sin(th)])
    left = np.column_stack([np.full(40, -10.0), np.linspace(0.0, -400.0, 40)])
    right = np.column_stack([np.full(40, 10.0), np.linspace(-400.0, 0.0, 40)])
    bottom = np.column_stack([np.linspace(-10.0, 10.0, 5)[1:-1] * 0 + 0, np.full(3, -420.0)])
    pts = np.vstack([right[:-1], bend, left[1:], bottom])
    pts = pts[np.concatenate([[True], np.linalg.norm(np.diff(pts, axis=0), axis=1) > 0])]
    w = np.full(pts.shape[0], 2.0)
    w_left = w.copy()
    w_left[39:69] = 14.0
    with pytest.raises(TrackError, match=r"bend point \d+: the left edge crosses itself"):
        validate_centerline("bend", pts[:, 0], pts[:, 1], w, w_left)


def test_crossover_is_allowed_but_not_a_shallow_or_repeated_one():
    # a figure of eight: the two lobes cross at right angles (a bridge, as at Suzuka)
    t = np.linspace(0.0, 2 * np.pi, 400, endpoint=False)
    w = np.full(t.size, 5.0)
    validate_centerline("eight", 400 * np.sin(t), 200 * np.sin(2 * t), w, w)
    # two laps of a wobbling circle cross at ~6 degrees
    th = np.linspace(0.0, 4 * np.pi, 800, endpoint=False)
    r = 100.0 + 10.0 * np.sin(th / 2)
    w = np.full(th.size, 3.0)
    with pytest.raises(TrackError, match=r"crosses itself at [5-6] degrees near point \d+; a"):
        validate_centerline("spiral", r * np.cos(th), r * np.sin(th), w, w)
    r = 100.0 + 20.0 * np.sin(1.5 * th)
    with pytest.raises(TrackError, match=r"the centreline crosses itself 3 times .*in order\?"):
        validate_centerline("knot", r * np.cos(th), r * np.sin(th), w, w)


def test_shape_mismatch():
    x, y, wr, wl = oval()
    with pytest.raises(TrackError, match=r"^arr: x, y, w_right, w_left must be 1-D of equal"):
        validate_centerline("arr", x, y[:-1], wr, wl)
    with pytest.raises(TrackError, match="1-D"):
        validate_centerline("arr", x[:, None], y[:, None], wr[:, None], wl[:, None])


def test_unreadable_file(tmp_path):
    with pytest.raises(TrackError, match="cannot read"):
        load_csv(tmp_path / "missing.csv")
    p = tmp_path / "binary.csv"
    p.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(TrackError, match="not a UTF-8 text file"):
        load_csv(p)


def test_every_real_file_validates(track_files):
    for path in track_files:
        data = read_csv(path)
        validate_centerline(data.name, data.x, data.y, data.w_right, data.w_left, lines=data.lines)
        assert data.lines[0] == 2  # under the header comment


# --- round trips ------------------------------------------------------------------------------

finite = dict(allow_nan=False, allow_infinity=False)


@settings(max_examples=40, deadline=None, suppress_health_check=[FIXTURE])
@given(
    data=arrays(np.float64, st.tuples(st.integers(1, 40), st.just(4)), elements=st.floats(-1e5, 1e5, **finite)),
)
def test_write_read_round_trip(tmp_path, data):
    """Parser round trip: what write_centerline writes, read_csv reads, to 6 decimals."""
    p = write_centerline(tmp_path / "rt.csv", *data.T)
    back = read_csv(p)
    got = np.column_stack([back.x, back.y, back.w_right, back.w_left])
    assert_allclose(got, data, rtol=0, atol=MICRO + 1e-11 * np.abs(data).max())
    assert back.lines.tolist() == list(range(2, data.shape[0] + 2))
    assert p.read_text().splitlines()[0] == HEADER
    assert [f.name for f in tmp_path.iterdir()] == ["rt.csv"]  # no temporary file left


@st.composite
def star_circuits(draw):
    """Star-shaped closed lines r(θ) = R (1 + Σ a_k cos(kθ + φ_k)), convex: Σ k²|a_k| < 0.5."""
    radius = draw(st.floats(150.0, 800.0))
    a = [draw(st.floats(-0.5 / k**2 / 3, 0.5 / k**2 / 3)) for k in (2, 3, 4)]
    phase = [draw(st.floats(0.0, 2 * np.pi)) for _ in range(3)]
    n = draw(st.integers(80, 400))
    w_right = draw(st.floats(2.0, 8.0))
    w_left = draw(st.floats(2.0, 8.0))
    th = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    r = radius * (1 + sum(ak * np.cos(k * th + p) for ak, k, p in zip(a, (2, 3, 4), phase, strict=True)))
    return r * np.cos(th), r * np.sin(th), np.full(n, w_right), np.full(n, w_left)


@settings(max_examples=25, deadline=None, suppress_health_check=[FIXTURE])
@given(line=star_circuits())
def test_save_load_round_trip(tmp_path, line):
    """save_csv → load_csv(smoothing=0) gives the same circuit back (knots to ~1e-5 m)."""
    x, y, wr, wl = line
    original = from_centerline("star", x, y, wr, wl, smoothing=0.0)
    path = save_csv(original, tmp_path / "star.csv")
    again = load_csv(path, smoothing=0.0)
    assert again.name == "star"
    assert again.length == pytest.approx(original.length, abs=1e-4)
    s, n = original.to_frenet(again.x, again.y)
    assert np.max(np.abs(n)) < 1e-5
    assert np.max(np.abs(wrap_ds(s - again.s, original.length))) < 1e-3
    assert_allclose(again.w_left, np.interp(again.s, original.s, original.w_left), atol=1e-5)
    assert_allclose(again.w_right, np.interp(again.s, original.s, original.w_right), atol=1e-5)


def test_save_load_real_circuit(real_circuits, tmp_path):
    c = real_circuits["Monza"]
    path = save_csv(c, tmp_path / "Monza.csv")
    exact = load_csv(path, smoothing=0.0)
    _, n = c.to_frenet(exact.x, exact.y)
    assert np.max(np.abs(n)) < 1e-4 and exact.length == pytest.approx(c.length, abs=1e-3)
    # smoothing again stays in its 0.5 m tube (it is not idempotent: tight corners ease further)
    again = load_csv(path)
    _, n = c.to_frenet(again.x, again.y)
    assert np.max(np.abs(n)) < 0.55


def test_save_replaces_atomically(tmp_path, circle):
    p = tmp_path / "circle.csv"
    p.write_text("old")
    save_csv(circle, p)
    assert p.read_text().startswith(HEADER)
    with warnings.catch_warnings():
        warnings.simplefilter("error", TrackWarning)
        assert load_csv(p).length == pytest.approx(circle.length, abs=1e-3)
    assert sorted(f.name for f in tmp_path.iterdir()) == ["circle.csv"]
