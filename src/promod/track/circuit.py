"""A closed circuit: a smooth periodic reference line with left and right widths over s.

`s` is distance along the reference line, wrapping at `length`; `n` is the lateral offset,
positive to the left of the driving direction. The line is a periodic cubic spline with uniform
knots (spacing `ds` ≤ 2 m), so evaluation and projection are O(1) per point.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial import cKDTree

from promod._types import FloatArray, IntArray
from promod.errors import TrackError
from promod.track import _kernels, frenet
from promod.track.smoothing import chord_parameter, densify, smooth_closed_line

DEFAULT_DS = 1.0  # m, knot spacing of the resampled reference line
ARC_REFITS = 2  # refits on the true arc length: s is arc length to ~1e-10 m per knot
DEFAULT_SMOOTHING = 0.5  # m, tube radius of the smoothed reference line (see from_centerline)
MIN_WIDTH = 0.05  # m, smallest width kept after moving the reference line
DENSIFY_SPACING = 5.5  # m, longer segments get points added (survey files: 5 m, OSM: up to 500 m)
SEGMENT_TUBE = 0.7  # m, tube radius of the smoother around points added along segments
ADDED_WEIGHT = 0.05  # starting weight of an added point in the smoother (a given point: 1)
LINE_TOLERANCE = 1.0  # m, on sparse data the line stays this near the polyline (or 2·smoothing)
CHECK_SPACING = 0.25  # m, samples of the polyline for that check
MAX_INSIDE_RATIO = 0.9  # inside width at most this share of the line's radius of curvature
INSIDE_WINDOW = 30.0  # m, normals this far apart along s are checked for crossings


class TrackWarning(UserWarning):
    """A circuit was built, but its data had to be adjusted (e.g. an inside width narrowed)."""


def wrap_ds(ds: FloatArray | float, length: float) -> FloatArray | float:
    """Wrap a distance difference into [-length/2, length/2)."""
    return (np.asarray(ds) + 0.5 * length) % length - 0.5 * length


@dataclass(frozen=True, eq=False, repr=False)
class Circuit:
    """A closed circuit sampled at M uniform knots of its reference line.

    Knot arrays are consistent by construction: heading and curvature are those of the cubic
    reference line at the knots (d heading / ds = curvature), and the `*_at(s)` methods evaluate
    the same cubic anywhere.

    Attributes
    ----------
    name : str
        The circuit's name (a CSV circuit's name is its file stem).
    s, x, y, heading, curvature, w_left, w_right : ndarray, shape (M,)
        Knot distance [m] from 0 to length - ds, position [m], heading [rad] in (-π, π], signed
        curvature [1/m] (> 0 turning left), widths to the left and right boundary [m] (> 0).
    cx, cy : ndarray, shape (4, M)
        Periodic cubic coefficients of x(s), y(s) per segment, highest power first.
    """

    name: str
    s: FloatArray
    x: FloatArray
    y: FloatArray
    heading: FloatArray
    curvature: FloatArray
    w_left: FloatArray
    w_right: FloatArray
    cx: FloatArray = field(repr=False)
    cy: FloatArray = field(repr=False)

    def __post_init__(self) -> None:
        m = self.s.shape[0] if self.s.ndim == 1 else -1
        if m < 8:
            raise TrackError(f"{self.name}: a circuit needs at least 8 knots, got shape {self.s.shape}")
        for key in ("x", "y", "heading", "curvature", "w_left", "w_right"):
            if getattr(self, key).shape != (m,):
                raise TrackError(f"{self.name}: {key} must have shape ({m},), got {getattr(self, key).shape}")
        for key in ("cx", "cy"):
            if getattr(self, key).shape != (4, m):
                raise TrackError(f"{self.name}: {key} must have shape (4, {m}), got {getattr(self, key).shape}")
        if not (np.all(self.w_left > 0) and np.all(self.w_right > 0)):
            raise TrackError(f"{self.name}: widths must be > 0")

    def __repr__(self) -> str:
        return f"Circuit({self.name!r}, length={self.length:.1f} m, n_points={self.n_points})"

    @property
    def length(self) -> float:
        """Lap length along the reference line [m]."""
        return float(self.s[1] * self.s.size)

    @property
    def ds(self) -> float:
        """Knot spacing [m]."""
        return float(self.s[1])

    @property
    def n_points(self) -> int:
        """Number of knots M."""
        return int(self.s.size)

    @property
    def width(self) -> FloatArray:
        """Total width w_left + w_right at the knots, shape (M,) [m]."""
        return self.w_left + self.w_right

    @cached_property
    def normal(self) -> FloatArray:
        """Unit left normals at the knots, shape (M, 2)."""
        return np.column_stack([-np.sin(self.heading), np.cos(self.heading)])

    @cached_property
    def left_boundary(self) -> FloatArray:
        """Left track edge at the knots, shape (M, 2) [m]."""
        return np.column_stack([self.x, self.y]) + self.w_left[:, None] * self.normal

    @cached_property
    def right_boundary(self) -> FloatArray:
        """Right track edge at the knots, shape (M, 2) [m]."""
        return np.column_stack([self.x, self.y]) - self.w_right[:, None] * self.normal

    @cached_property
    def _tree(self) -> cKDTree:
        return cKDTree(np.column_stack([self.x, self.y]))

    def interp(self, values: FloatArray, s: FloatArray | float) -> FloatArray:
        """Periodic linear interpolation of knot values (M,) at distances s (any shape)."""
        s = np.asarray(s, dtype=float)
        grid = np.append(self.s, self.length)
        return np.interp(np.mod(s, self.length), grid, np.append(values, values[0]))

    def widths(self, s: FloatArray | float) -> tuple[FloatArray, FloatArray]:
        """Left and right width [m] at distances s (linear between knots)."""
        return self.interp(self.w_left, s), self.interp(self.w_right, s)

    def _eval(self, s: FloatArray | float) -> tuple[tuple[int, ...], FloatArray]:
        s = np.asarray(s, dtype=float)
        flat = np.ascontiguousarray(s.ravel())
        out = np.empty((flat.size, 6))
        _kernels.eval_batch(self.cx, self.cy, self.ds, self.length, flat, out)
        return s.shape, out

    def position(self, s: FloatArray | float) -> tuple[FloatArray, FloatArray]:
        """Reference-line position x, y [m] at distances s (any shape; wraps at length)."""
        shape, e = self._eval(s)
        return e[:, 0].reshape(shape), e[:, 1].reshape(shape)

    def heading_at(self, s: FloatArray | float) -> FloatArray:
        """Heading [rad] in (-π, π] of the reference line at distances s."""
        shape, e = self._eval(s)
        return np.arctan2(e[:, 3], e[:, 2]).reshape(shape)

    def curvature_at(self, s: FloatArray | float) -> FloatArray:
        """Signed curvature [1/m] (> 0 turning left) of the reference line at distances s."""
        shape, e = self._eval(s)
        g = np.hypot(e[:, 2], e[:, 3])
        return ((e[:, 2] * e[:, 5] - e[:, 3] * e[:, 4]) / g**3).reshape(shape)

    def normal_at(self, s: FloatArray | float) -> FloatArray:
        """Unit left normal of the reference line at distances s, shape s.shape + (2,)."""
        shape, e = self._eval(s)
        g = np.hypot(e[:, 2], e[:, 3])
        return np.column_stack([-e[:, 3] / g, e[:, 2] / g]).reshape(shape + (2,))

    def boundaries_at(self, s: FloatArray | float) -> tuple[FloatArray, FloatArray]:
        """Left and right track edge points at distances s, each shape s.shape + (2,) [m]."""
        w_left, w_right = self.widths(s)
        x, y = self.position(s)
        centre, normal = np.stack([x, y], axis=-1), self.normal_at(s)
        return centre + w_left[..., None] * normal, centre - w_right[..., None] * normal

    def to_cartesian(self, s: FloatArray, n: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Points n metres left of the reference line at s, and its heading; see `frenet`."""
        return frenet.to_cartesian(self, s, n)

    def to_frenet(
        self, x: FloatArray, y: FloatArray, s_hint: FloatArray | None = None
    ) -> tuple[FloatArray, FloatArray]:
        """Project points onto the reference line: (s in [0, length), n); `frenet.to_frenet`."""
        return frenet.to_frenet(self, x, y, s_hint)


def from_centerline(
    name: str,
    x: FloatArray,
    y: FloatArray,
    w_right: FloatArray,
    w_left: FloatArray,
    *,
    ds: float = DEFAULT_DS,
    smoothing: float = DEFAULT_SMOOTHING,
    lines: IntArray | None = None,
) -> Circuit:
    """Build a Circuit from an implicitly closed centreline with widths.

    With `smoothing` > 0 the reference line is a penalised spline that stays within about
    `smoothing` metres of every given point (`smoothing.smooth_closed_line`: it damps the
    curvature spikes that survey noise gives an interpolating spline); with 0 it interpolates the
    points. The line is then resampled at uniform arc length with spacing at most `ds` and refitted
    as an exact periodic cubic, so that s is arc length to ~1e-6. The track edges stay where the
    data puts them: each given point is projected onto the new line (offset n_k) and the widths
    become w_left - n_k and w_right + n_k, interpolated over s. Where an inside width reaches
    the line's radius of curvature (the inside edge would fold, and (s, n) stop being
    one-to-one), it is narrowed, with a `TrackWarning` (`_limit_inside_widths`).

    Sparse data (GPS, OpenStreetMap: a straight given by its two ends, 500 m apart) is
    densified first: points every DENSIFY_SPACING metres at most along segments longer than
    that, which start light in the smoother and hold the line within SEGMENT_TUBE (1 m) of the
    segments, as the given points hold it within `smoothing`. On such data, the line must then
    stay within max(LINE_TOLERANCE, 2·smoothing) metres (1 m by default) of every given point
    and segment, and every point of the line as near them, or the load fails with a
    `TrackError` that names the worst place (with `smoothing` = 0, nothing holds an
    interpolating spline near long segments, and a sharp corner between them makes it swing
    metres outside). A sharp corner of the data stays a sharp corner of the line (a 90°
    corner within `smoothing` of its vertex is about 1.2 m in radius), whose inside width is
    then narrowed, with a warning.

    The default smoothing, a 0.5 m tube, was chosen on the 23 TUMFTM circuits (OpenStreetMap
    centrelines every 5 m). An interpolating spline turns the kinks of those polylines into
    curvature spikes: max |κ| is 0.108 1/m in the median circuit, 0.18 at Spa, Sochi and
    Shanghai (R 5.6 m), and FITPACK's smoothing spline (the former default, s = K·0.05²) gave
    Monza 0.150 (R 6.7 m). The tube smoother brings the median to 0.086 1/m and Spa to 0.087
    (R 11.5 m), Monza to 0.100 (R 10 m) while no given point is more than 0.52 m from the line
    (rms 0.02–0.08 m). More is not to be had within ~0.5 m: the data itself turns 96° within 30 m
    at Monza's first chicane (three-point radius ≈ 10 m) and 148° within 30 m at Shanghai's turn
    14 (R ≈ 6 m); a larger radius there would move the line metres off the survey.

    Parameters
    ----------
    name : str
    x, y : ndarray, shape (K,), m
        Centreline points, K >= 4 (the first point may be repeated at the end).
    w_right, w_left : ndarray, shape (K,), m
        Widths from each point to the right and left track edge.
    ds : float, m
        Largest knot spacing of the result.
    smoothing : float, m
        Tube radius for the smoothed line; 0 interpolates.
    lines : ndarray, shape (K,), int, optional
        File line of each point, for messages ("line L"; without: "point i").

    Returns
    -------
    Circuit
        Arrays read-only.

    Raises
    ------
    TrackError
        Fewer than 4 distinct points, non-finite values, duplicate neighbours; a reference line
        that cannot follow sparse data within its tolerance. Full validation of file data is
        `io.validate_centerline`.
    """
    pts = np.column_stack([x, y]).astype(float)
    w = np.column_stack([w_right, w_left]).astype(float)
    if not np.all(np.isfinite(pts)) or not np.all(np.isfinite(w)):
        raise TrackError(f"{name}: centreline and widths must be finite")
    if pts.shape[0] > 1 and np.hypot(*(pts[-1] - pts[0])) < 1e-9:
        pts, w = pts[:-1], w[:-1]
    if lines is not None:
        lines = np.asarray(lines)[: pts.shape[0]]
    if pts.shape[0] < 4:
        raise TrackError(f"{name}: a circuit needs at least 4 distinct points, got {pts.shape[0]}")
    if not ds > 0 or not smoothing >= 0:
        raise TrackError(f"{name}: need ds > 0 and smoothing >= 0, got {ds} and {smoothing}")
    u = chord_parameter(pts)
    if np.any(np.diff(u) < 1e-9):
        i = int(np.argmax(np.diff(u) < 1e-9))
        raise TrackError(f"{name}: consecutive duplicate centreline points at index {i}")
    given = pts
    sparse = bool(np.max(np.diff(u)) > DENSIFY_SPACING)
    if smoothing > 0:
        if sparse:  # densify, then smooth: the added points hold the line near the segments
            pts, w, segment = densify(pts, w, DENSIFY_SPACING)
            added = np.concatenate([[False], np.diff(segment) == 0])
            u = chord_parameter(pts)
            tol = np.where(added, max(SEGMENT_TUBE, smoothing), smoothing)
            weights = np.where(added, ADDED_WEIGHT, 1.0)
        else:
            tol, weights = smoothing, None
        dense, _ = smooth_closed_line(pts, tolerance=tol, spacing=min(ds, 1.0), weights=weights)
        line = CubicSpline(
            np.linspace(0.0, u[-1], dense.shape[0] + 1),
            np.vstack([dense, dense[:1]]),
            bc_type="periodic",
        )
    else:
        line = CubicSpline(u, np.vstack([pts, pts[:1]]), bc_type="periodic")
    s_nodes, xn, yn, u_nodes = _arc_length_nodes(line, u[-1], ds)
    spl = CubicSpline(s_nodes, np.column_stack([xn, yn]), bc_type="periodic")
    c = spl.c  # (4, m, 2)
    cx, cy = np.ascontiguousarray(c[:, :, 0]), np.ascontiguousarray(c[:, :, 1])
    m = s_nodes.size - 1
    length = float(s_nodes[-1])
    knot_ds = length / m
    d1, d2 = spl(s_nodes[:-1], 1), spl(s_nodes[:-1], 2)
    heading = np.arctan2(d1[:, 1], d1[:, 0])
    curvature = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / np.linalg.norm(d1, axis=1) ** 3
    # keep the track edges where the data has them: project the given points onto the new line
    s_guess = np.interp(u[:-1], u_nodes, s_nodes)
    s_pts, n_pts = np.empty(pts.shape[0]), np.empty(pts.shape[0])
    _kernels.project_batch(
        cx,
        cy,
        knot_ds,
        length,
        np.ascontiguousarray(pts[:, 0]),
        np.ascontiguousarray(pts[:, 1]),
        s_guess,
        s_pts,
        n_pts,
    )
    if sparse:
        _check_line_follows(
            name,
            given,
            lines,
            cx,
            cy,
            knot_ds,
            length,
            u_nodes,
            s_nodes,
            xn[:-1],
            yn[:-1],
            max(LINE_TOLERANCE, 2.0 * smoothing),
        )
    s_knots = s_nodes[:-1]
    wr = np.maximum(_periodic_interp(s_knots, s_pts, w[:, 0] + n_pts, length), MIN_WIDTH)
    wl = np.maximum(_periodic_interp(s_knots, s_pts, w[:, 1] - n_pts, length), MIN_WIDTH)
    wl, wr = _limit_inside_widths(name, xn[:-1], yn[:-1], heading, curvature, wl, wr, knot_ds)
    for a in (heading, curvature, wl, wr, cx, cy):
        a.setflags(write=False)
    return Circuit(
        name=name,
        s=_readonly(np.arange(m) * knot_ds),
        x=_readonly(xn[:-1].copy()),
        y=_readonly(yn[:-1].copy()),
        heading=heading,
        curvature=curvature,
        w_left=wl,
        w_right=wr,
        cx=cx,
        cy=cy,
    )


def _check_line_follows(
    name: str,
    given: FloatArray,
    lines: IntArray | None,
    cx: FloatArray,
    cy: FloatArray,
    ds: float,
    length: float,
    u_nodes: FloatArray,
    s_nodes: FloatArray,
    x: FloatArray,
    y: FloatArray,
    tolerance: float,
) -> None:
    """Raise a `TrackError` where the reference line is further than `tolerance` from the given
    polyline (K, 2), or the polyline from the line, naming the worst place.

    The polyline is sampled every CHECK_SPACING metres; each sample is projected onto the line
    from its own place on it (the line's parameter is the polyline's chord length), and each
    knot (x, y) of the line looks up its nearest sample.
    """
    pts, _, segment = densify(given, np.zeros((given.shape[0], 1)), CHECK_SPACING)
    u = chord_parameter(pts)[:-1]
    s_guess = np.interp(u, u_nodes, s_nodes)
    s_p, n_p = np.empty(u.size), np.empty(u.size)
    _kernels.project_batch(
        cx, cy, ds, length, np.ascontiguousarray(pts[:, 0]), np.ascontiguousarray(pts[:, 1]), s_guess, s_p, n_p
    )
    away, nearest = cKDTree(pts).query(np.column_stack([x, y]))
    d_poly, d_line = float(np.max(np.abs(n_p))), float(np.max(away))
    if max(d_poly, d_line) <= tolerance:
        return
    if d_poly >= d_line:
        k = int(np.argmax(np.abs(n_p)))
        what = f"the centreline passes {d_poly:.1f} m from the reference line at s ≈ {s_p[k]:.0f} m"
    else:
        i = int(np.argmax(away))
        k = int(nearest[i])
        what = f"the reference line swings {d_line:.1f} m off the centreline at s ≈ {i * ds:.0f} m"
    seg = int(segment[k])

    def at(i: int) -> str:
        return f"line {int(lines[i])}" if lines is not None else f"point {i}"

    a, b = at(seg), at((seg + 1) % given.shape[0])
    raise TrackError(
        f"{name} {a}: {what}, more than the {tolerance:.1f} m it may: add points between "
        f"{a} and {b} (a sharp corner between long segments), or load with smoothing > 0"
    )


def _readonly(a: FloatArray) -> FloatArray:
    a.setflags(write=False)
    return a


def _limit_inside_widths(
    name: str,
    x: FloatArray,
    y: FloatArray,
    heading: FloatArray,
    curvature: FloatArray,
    w_left: FloatArray,
    w_right: FloatArray,
    ds: float,
) -> tuple[FloatArray, FloatArray]:
    """Narrow the inside width where normals of the reference line cross inside the track.

    (s, n) is one-to-one on the track only if no two normal segments [0, w] cross: the inside
    edge would fold back on itself there. Nearby normals cross at the radius of curvature, and
    in a tightening corner normals from a few metres apart cross earlier still. Survey data of
    very tight hairpins get there (Shanghai's turn 14: R 6 m against 6.8 m to the inside edge).
    Each inside width is capped at MAX_INSIDE_RATIO times the distance to its nearest crossing
    with another normal segment (of the given widths) within INSIDE_WINDOW metres along s, and
    at MAX_INSIDE_RATIO / |κ|, with a `TrackWarning` saying how much and where.
    """
    reach_left, reach_right = np.empty_like(x), np.empty_like(x)
    window = max(int(np.ceil(INSIDE_WINDOW / ds)), 1)
    _kernels.normal_reach(
        x,
        y,
        -np.sin(heading),
        np.cos(heading),
        w_left,
        w_right,
        window,
        MAX_INSIDE_RATIO,
        reach_left,
        reach_right,
    )
    radius = 1.0 / np.maximum(np.abs(curvature), 1e-12)  # neighbours' limit, exactly at knots
    reach_left = np.minimum(reach_left, np.where(curvature > 0, radius, np.inf))
    reach_right = np.minimum(reach_right, np.where(curvature < 0, radius, np.inf))
    new_left = np.minimum(w_left, MAX_INSIDE_RATIO * reach_left)
    new_right = np.minimum(w_right, MAX_INSIDE_RATIO * reach_right)
    cut = (w_left - new_left) + (w_right - new_right)
    if cut.max() > 0.01:
        i = int(np.argmax(cut))
        warnings.warn(
            f"{name}: inside width narrowed by up to {cut[i]:.2f} m near s = {i * ds:.0f} m, "
            f"where normals of the reference line cross {min(reach_left[i], reach_right[i]):.1f} m "
            "from it (a corner too tight for the width)",
            TrackWarning,
            stacklevel=3,
        )
    return new_left, new_right


def _periodic_interp(s_out: FloatArray, s_in: FloatArray, values: FloatArray, length: float):
    """Linear interpolation of values given at unordered s_in on a loop of `length`."""
    order = np.argsort(s_in, kind="stable")
    return np.interp(s_out, s_in[order], values[order], period=length)


def _arc_length_nodes(
    line: CubicSpline, period: float, ds: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Nodes at uniform arc length on a periodic parametric curve (parameter in [0, period]).

    Returns s_nodes (m + 1,), node positions x, y (m + 1,) (last = first) and the curve
    parameter of each node (m + 1,) before the refits, which move nodes by ~1e-4 of ds.
    """
    ud = np.linspace(0.0, period, max(int(np.ceil(period / 0.25)), 1280) + 1)  # chords ≤ 0.25 m
    xy = line(ud)
    sd = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    m = max(int(np.ceil(sd[-1] / ds)), 8)
    s_nodes = np.linspace(0.0, sd[-1], m + 1)
    u_nodes = np.interp(s_nodes, sd, ud)
    xy = line(u_nodes)
    xn, yn = xy[:, 0].copy(), xy[:, 1].copy()
    xn[-1], yn[-1] = xn[0], yn[0]
    gl_t, gl_w = np.polynomial.legendre.leggauss(5)
    for _ in range(ARC_REFITS):  # refit on the true arc length of the previous fit
        spl = CubicSpline(s_nodes, np.column_stack([xn, yn]), bc_type="periodic")
        h = np.diff(s_nodes)
        q = s_nodes[:-1, None] + 0.5 * h[:, None] * (gl_t[None, :] + 1.0)
        speed = np.linalg.norm(spl(q, 1), axis=-1)
        arc = np.concatenate([[0.0], np.cumsum(0.5 * h * (speed @ gl_w))])
        s_nodes = np.linspace(0.0, arc[-1], m + 1)
        par = _invert_arc(spl, arc, s_nodes)
        xy = spl(par)
        xn, yn = xy[:, 0].copy(), xy[:, 1].copy()
        xn[-1], yn[-1] = xn[0], yn[0]
    return s_nodes, xn, yn, u_nodes


def _invert_arc(spl: CubicSpline, arc: FloatArray, targets: FloatArray) -> FloatArray:
    """Spline parameters at which the arc length (known at the knots) reaches `targets`."""
    knots = spl.x
    par = np.interp(targets, arc, knots)
    gl_t, gl_w = np.polynomial.legendre.leggauss(5)
    for _ in range(3):  # Newton on arc(p) - target, arc integrated from the nearest knot
        i = np.clip(np.searchsorted(knots, par, side="right") - 1, 0, knots.size - 2)
        h = par - knots[i]
        q = knots[i, None] + 0.5 * h[:, None] * (gl_t[None, :] + 1.0)
        speed_q = np.linalg.norm(spl(q, 1), axis=-1)
        a = arc[i] + 0.5 * h * (speed_q @ gl_w)
        par = par - (a - targets) / np.linalg.norm(spl(par, 1), axis=-1)
    return par


def circle_circuit(radius: float = 100.0, width: float = 12.0, *, ds: float = DEFAULT_DS) -> Circuit:
    """A counter-clockwise circle centred at the origin, starting at (radius, 0): s = R·θ."""
    k = max(int(2 * np.pi * radius / 2.0), 32)
    th = np.linspace(0.0, 2 * np.pi, k, endpoint=False)
    half = np.full(k, width / 2)
    return from_centerline("circle", radius * np.cos(th), radius * np.sin(th), half, half, ds=ds, smoothing=0.0)


def figure_eight_circuit(radius: float = 60.0, width: float = 12.0, *, ds: float = DEFAULT_DS) -> Circuit:
    """A figure-eight: two circles of `radius` joined by two straights that cross at right angles.

    The circles' centres are at (±√2·R, 0); the straights run along y = ±x, tangent to both,
    and cross at the origin (a crossover, as Suzuka's bridge). The lap starts at (√2·R + R, 0)
    heading +y, turns 270° left around the right circle, crosses the origin heading south-west
    at s = (3π/4 + 1)·R, turns 270° right around the left circle and crosses the origin again
    heading south-east, 3π/2·R + 2R later; the lap is (3π + 4)·R long (R = 60 m: 806 m).
    """
    r, d = radius, np.sqrt(2.0) * radius
    h = 1.0  # m between points

    def arc(cx: float, a0: float, a1: float) -> FloatArray:
        k = max(int(np.ceil(abs(a1 - a0) * r / h)), 2)
        a = np.linspace(a0, a1, k, endpoint=False)
        return np.column_stack([cx + r * np.cos(a), r * np.sin(a)])

    def line(p0: tuple[float, float], p1: tuple[float, float]) -> FloatArray:
        k = max(int(np.ceil(np.hypot(p1[0] - p0[0], p1[1] - p0[1]) / h)), 2)
        f = np.linspace(0.0, 1.0, k, endpoint=False)[:, None]
        return (1 - f) * np.array(p0) + f * np.array(p1)

    q = np.pi / 4
    pts = np.vstack(
        [
            arc(d, 0.0, 3 * q),
            line((d / 2, d / 2), (-d / 2, -d / 2)),
            arc(-d, -q, -7 * q),
            line((-d / 2, d / 2), (d / 2, -d / 2)),
            arc(d, -3 * q, 0.0),
        ]
    )
    half = np.full(pts.shape[0], width / 2)
    return from_centerline("figure-eight", pts[:, 0], pts[:, 1], half, half, ds=ds, smoothing=0.0)
