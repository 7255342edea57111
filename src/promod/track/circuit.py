"""A closed circuit: a smooth periodic reference line with left and right widths over s.

`s` is distance along the reference line, wrapping at `length`; `n` is the lateral offset,
positive to the left of the driving direction. The line is a periodic cubic spline with uniform
knots (spacing `ds` ≤ 2 m), so evaluation and projection are O(1) per point.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from scipy.interpolate import CubicSpline, splev, splprep
from scipy.spatial import cKDTree

from promod._types import FloatArray
from promod.errors import TrackError
from promod.track import _kernels

DEFAULT_DS = 1.0  # m, knot spacing of the resampled reference line


def wrap_ds(ds: FloatArray | float, length: float) -> FloatArray | float:
    """Wrap a distance difference into [-length/2, length/2)."""
    return (np.asarray(ds) + 0.5 * length) % length - 0.5 * length


@dataclass(frozen=True, eq=False)
class Circuit:
    """A closed circuit sampled at M uniform knots of its reference line.

    Attributes
    ----------
    name : str
        The circuit's name (a CSV circuit's name is its file stem).
    s, x, y, heading, curvature, w_left, w_right : ndarray, shape (M,)
        Knot distance [m] from 0 to length - ds, position [m], heading [rad], signed curvature
        [1/m] (> 0 turning left), widths to the left and right boundary [m].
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
        return int(self.s.size)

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
        """Left and right width [m] at distances s."""
        return self.interp(self.w_left, s), self.interp(self.w_right, s)

    def to_cartesian(self, s: FloatArray, n: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Points n metres left of the reference line at s, and the line heading there.

        Returns x, y [m] and heading [rad], each with the broadcast shape of s and n.
        """
        s, n = np.broadcast_arrays(np.asarray(s, dtype=float), np.asarray(n, dtype=float))
        shape = s.shape
        s, n = np.ascontiguousarray(s.ravel()), np.ascontiguousarray(n.ravel())
        x, y, psi = np.empty_like(s), np.empty_like(s), np.empty_like(s)
        _kernels.to_cartesian_batch(self.cx, self.cy, self.ds, self.length, s, n, x, y, psi)
        return x.reshape(shape), y.reshape(shape), psi.reshape(shape)

    def to_frenet(
        self, x: FloatArray, y: FloatArray, s_hint: FloatArray | None = None
    ) -> tuple[FloatArray, FloatArray]:
        """Project points (x, y) onto the reference line: distance s in [0, length) and offset n.

        Without `s_hint`, each point starts from its nearest knot (a k-d tree), which is the right
        branch on hairpins for any point on the track; with it (e.g. the previous s of a car),
        Newton's method starts there, which is faster and follows a car through crossings.
        """
        x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        shape = x.shape
        px, py = np.ascontiguousarray(x.ravel()), np.ascontiguousarray(y.ravel())
        if s_hint is None:
            _, idx = self._tree.query(np.column_stack([px, py]))
            s0 = self.s[idx]
        else:
            s0 = np.ascontiguousarray(np.broadcast_to(np.asarray(s_hint, float), shape).ravel())
        out_s, out_n = np.empty_like(px), np.empty_like(px)
        _kernels.project_batch(self.cx, self.cy, self.ds, self.length, px, py, s0, out_s, out_n)
        return out_s.reshape(shape), out_n.reshape(shape)


def from_centerline(
    name: str,
    x: FloatArray,
    y: FloatArray,
    w_right: FloatArray,
    w_left: FloatArray,
    *,
    ds: float = DEFAULT_DS,
    smoothing: float = 0.05,
) -> Circuit:
    """Build a Circuit from an implicitly closed centreline with widths.

    A periodic smoothing spline (rms deviation about `smoothing` metres from the given points)
    removes survey noise, then the line is resampled at uniform arc length with spacing at most
    `ds` and refitted as an exact periodic cubic, so that s is arc length to ~1e-6.

    Parameters
    ----------
    x, y, w_right, w_left : ndarray, shape (K,)
        Centreline points [m] (first point not repeated at the end) and widths [m].
    """
    pts = np.column_stack([x, y]).astype(float)
    w = np.column_stack([w_right, w_left]).astype(float)
    if np.hypot(*(pts[-1] - pts[0])) < 1e-9:
        pts, w = pts[:-1], w[:-1]
    if pts.shape[0] < 4:
        raise TrackError(f"{name}: a circuit needs at least 4 distinct points, got {pts.shape[0]}")
    closed = np.vstack([pts, pts[:1]])
    seg = np.hypot(*np.diff(closed, axis=0).T)
    if np.any(seg < 1e-9):
        raise TrackError(f"{name}: consecutive duplicate centreline points")
    u = np.concatenate([[0.0], np.cumsum(seg)])
    tck, _ = splprep(closed.T, u=u, s=pts.shape[0] * smoothing**2, per=1, k=3, quiet=2)
    # uniform arc-length resampling of the smoothing spline
    ud = np.linspace(0.0, u[-1], 20 * pts.shape[0] + 1)
    xd, yd = splev(ud, tck)
    sd = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(xd), np.diff(yd)))])
    m = max(int(np.ceil(sd[-1] / ds)), 8)
    s_nodes = np.linspace(0.0, sd[-1], m + 1)
    u_nodes = np.interp(s_nodes, sd, ud)
    xn, yn = (np.asarray(a) for a in splev(u_nodes, tck))
    xn[-1], yn[-1] = xn[0], yn[0]
    gl_t, gl_w = np.polynomial.legendre.leggauss(5)
    for _ in range(2):  # refit on the true arc length of the previous fit
        spl = CubicSpline(s_nodes, np.column_stack([xn, yn]), bc_type="periodic")
        h = np.diff(s_nodes)
        q = s_nodes[:-1, None] + 0.5 * h[:, None] * (gl_t[None, :] + 1.0)
        speed = np.linalg.norm(spl(q, 1), axis=-1)
        arc = np.concatenate([[0.0], np.cumsum(0.5 * h * (speed @ gl_w))])
        s_nodes = np.linspace(0.0, arc[-1], m + 1)
        par = _invert_arc(spl, arc, s_nodes)
        xy = spl(par)
        xn, yn = xy[:, 0], xy[:, 1]
        xn[-1], yn[-1] = xn[0], yn[0]
    spl = CubicSpline(s_nodes, np.column_stack([xn, yn]), bc_type="periodic")
    d1, d2 = spl(s_nodes[:-1], 1), spl(s_nodes[:-1], 2)
    heading = np.arctan2(d1[:, 1], d1[:, 0])
    curvature = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / np.linalg.norm(d1, axis=1) ** 3
    # widths follow the original points by their share of the lap
    frac_in = u[:-1] / u[-1]
    frac_nodes = u_nodes[:-1] / u[-1]
    wr = np.interp(frac_nodes, frac_in, w[:, 0], period=1.0)
    wl = np.interp(frac_nodes, frac_in, w[:, 1], period=1.0)
    c = spl.c  # (4, m, 2)
    return Circuit(
        name=name,
        s=s_nodes[:-1].copy(),
        x=xn[:-1].copy(),
        y=yn[:-1].copy(),
        heading=heading,
        curvature=curvature,
        w_left=wl,
        w_right=wr,
        cx=np.ascontiguousarray(c[:, :, 0]),
        cy=np.ascontiguousarray(c[:, :, 1]),
    )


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
    return from_centerline(
        "circle", radius * np.cos(th), radius * np.sin(th), half, half, ds=ds, smoothing=0.0
    )
