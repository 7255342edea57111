"""Plane geometry of closed polylines: normals, boundaries, crossings and close approaches.

These are the checks behind validation (a file's edges must not cross) and behind the circuit
generator (edges must not cross, separate parts of the track must keep a gap). Crossings come
from a compiled sweep over segments sorted by x (`_kernels.closed_polyline_crossings`).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from promod._types import FloatArray, IntArray
from promod.track import _kernels

_MAX_REPORTED = 4096  # crossing pairs kept per call; more only means "many"


def polyline_normals(points: FloatArray) -> FloatArray:
    """Unit left normals of a closed polyline from centred differences, shape (K, 2).

    `points` has shape (K, 2) [m], first point not repeated; left is +90° from the direction
    of travel (point k to k + 1).
    """
    t = np.roll(points, -1, axis=0) - np.roll(points, 1, axis=0)
    t = t / np.maximum(np.linalg.norm(t, axis=1), 1e-300)[:, None]
    return np.column_stack([-t[:, 1], t[:, 0]])


def offset_polylines(points: FloatArray, w_right: FloatArray, w_left: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Left and right edges of a closed centreline (K, 2) with widths (K,) [m], each (K, 2)."""
    normal = polyline_normals(points)
    return points + w_left[:, None] * normal, points - w_right[:, None] * normal


def polyline_crossings(a: FloatArray, b: FloatArray | None = None) -> IntArray:
    """Crossing segment pairs of closed polylines.

    Segment i of a polyline joins point i to point (i + 1) mod K, without its end point (the
    next segment's start), so that a crossing through a vertex of either line counts once (a
    figure-eight whose passes share a point: one pair, not four). With `b` omitted, the
    self-crossings of `a` (neighbouring segments, which share a point, do not count) as pairs
    i < j; otherwise pairs (i, j) of segment i of `a` crossing segment j of `b`.

    Parameters
    ----------
    a : ndarray, shape (P, 2), m
    b : ndarray, shape (Q, 2), m, optional

    Returns
    -------
    ndarray, shape (C, 2), int64
        At most a few thousand pairs, ordered by the sweep.
    """
    same = b is None
    b = a if b is None else b
    out = np.empty((_MAX_REPORTED, 2), dtype=np.int64)
    count = _kernels.closed_polyline_crossings(
        np.ascontiguousarray(a[:, 0], dtype=float),
        np.ascontiguousarray(a[:, 1], dtype=float),
        np.ascontiguousarray(b[:, 0], dtype=float),
        np.ascontiguousarray(b[:, 1], dtype=float),
        same,
        out,
    )
    return out[: min(count, _MAX_REPORTED)].copy()


def crossing_point(a: FloatArray, i: int, b: FloatArray, j: int) -> tuple[FloatArray, float]:
    """Intersection point (2,) [m] of segment i of `a` and segment j of `b`, and their angle [rad].

    The angle is in [0, π/2]; both polylines are closed.
    """
    p0, p1 = a[i], a[(i + 1) % a.shape[0]]
    q0, q1 = b[j], b[(j + 1) % b.shape[0]]
    r, t = p1 - p0, q1 - q0
    den = r[0] * t[1] - r[1] * t[0]
    norm = np.linalg.norm(r) * np.linalg.norm(t)
    if abs(den) <= 1e-12 * norm:
        return 0.5 * (p0 + p1), 0.0
    lam = ((q0[0] - p0[0]) * t[1] - (q0[1] - p0[1]) * t[0]) / den
    angle = float(np.arcsin(min(abs(den) / norm, 1.0)))
    return p0 + lam * r, angle


def close_approaches(
    points: FloatArray, s: FloatArray, length: float, reach: FloatArray, *, detour: float = 2.0
) -> IntArray:
    """Pairs of points of a closed line that are nearer than their reach but far apart along it.

    A pair (i, j) counts when |p_i - p_j| < reach_i + reach_j while the way along the line
    between them is more than `detour` times that distance, which leaves out neighbours on the
    same stretch (and both sides of a hairpin wider than `detour` / π of its radius).

    Parameters
    ----------
    points : ndarray, shape (K, 2), m
    s : ndarray, shape (K,), m
        Distance of each point along the line.
    length : float, m
        Lap length (s wraps there).
    reach : ndarray, shape (K,), m
        How far each point's clearance zone extends (half width plus half the wanted gap).
    detour : float
        Ratio of along-line to straight distance above which two points are separate parts.

    Returns
    -------
    ndarray, shape (C, 2), int64
    """
    tree = cKDTree(points)
    pairs = tree.query_pairs(2.0 * float(np.max(reach)), output_type="ndarray")
    if pairs.size == 0:
        return pairs.reshape(0, 2).astype(np.int64)
    i, j = pairs[:, 0], pairs[:, 1]
    dist = np.linalg.norm(points[i] - points[j], axis=1)
    along = np.abs(s[i] - s[j])
    along = np.minimum(along, length - along)
    bad = (dist < reach[i] + reach[j]) & (along > detour * dist)
    return pairs[bad].astype(np.int64)
