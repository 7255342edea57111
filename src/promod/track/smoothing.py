"""Smoothing a surveyed closed centreline: a periodic penalised spline kept in a tube.

Survey centrelines (OpenStreetMap, GPS) are polylines a few metres apart whose vertices carry
noise and kinks; an interpolating spline through them turns that into curvature spikes (Monza's
first chicane: R 6.7 m from points whose own turning gives R ≈ 10 m).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from promod._types import FloatArray, IntArray

SMOOTHING_LENGTH = 5.0  # m, length scale ℓ of the curvature-change penalty
_MAX_REWEIGHT = 8  # reweighting rounds that pull the line back into the tube
_TUBE_SLACK = 1.05  # accept deviations up to this factor times the tolerance


def chord_parameter(points: FloatArray) -> FloatArray:
    """Cumulative chord length of a closed polyline, shape (K + 1,) [m]; last entry = perimeter."""
    closed = np.vstack([points, points[:1]])
    seg = np.hypot(*np.diff(closed, axis=0).T)
    return np.concatenate([[0.0], np.cumsum(seg)])


def _cyclic_third_difference(n: int, h: float) -> sp.csr_matrix:
    coef = np.array([-1.0, 3.0, -3.0, 1.0]) / h**3
    rows = np.repeat(np.arange(n), 4)
    cols = (rows + np.tile(np.arange(4), n)) % n
    return sp.csr_matrix((np.tile(coef, n), (rows, cols)), shape=(n, n))


def smooth_closed_line(
    points: FloatArray,
    *,
    tolerance: float | FloatArray,
    spacing: float = 1.0,
    length_scale: float = SMOOTHING_LENGTH,
    weights: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Smooth closed line through noisy points, on a uniform grid of the chord parameter.

    Parameters
    ----------
    points : ndarray, shape (K, 2), m
        Closed polyline (first point not repeated), K ≥ 4, no duplicate neighbours.
    tolerance : float or ndarray, shape (K,), m
        Radius of the tube around each point that the line should stay in (> 0).
    spacing : float, m
        Grid spacing in u; the result has N = ceil(U / spacing) points.
    length_scale : float, m
        ℓ of the penalty; larger is smoother (and cuts corners more, up to the tube).
    weights : ndarray, shape (K,), optional
        Starting weights w_k (default 1): points added between sparse survey points (see
        `densify`) start light, so that they hold the line only where it leaves their tube.
        λ scales with their sum (the data's weight per metre) instead of K.

    Returns
    -------
    line : ndarray, shape (N, 2), m
        The smoothed closed line at u = j · U / N (first point not repeated).
    deviation : ndarray, shape (K,), m
        Distance of each given point from its partner A_k z on the line (an upper bound on the
        distance to the line).

    The line is a periodic sequence of points on a uniform grid of the chord-length parameter u,
    fitted to the given points by penalised least squares (a Whittaker–Henderson / P-spline
    smoother)::

        min_z  Σ_k w_k |A_k z − p_k|²  +  λ Σ_j h |Δ³ z_j / h³|²,      λ = ℓ⁶ · K / U,

    where A_k interpolates z linearly at the given point's parameter u_k, Δ³ is the cyclic third
    difference (∫|z'''|² du penalises changes of curvature, not curvature, so steady arcs are not
    shrunk) and ℓ is a length scale (wiggles shorter than about 2πℓ are damped). The weights w_k
    start at 1 and are raised where a point is further than `tolerance` from the line (iteratively
    reweighted least squares), so the line stays in a tube of about that radius around the data.
    """
    k = points.shape[0]
    u = chord_parameter(points)
    perimeter = u[-1]
    n = max(int(np.ceil(perimeter / spacing)), 8)
    h = perimeter / n
    grid = u[:-1] / h
    j0 = np.minimum(np.floor(grid).astype(np.int64), n - 1)
    a = grid - j0
    rows = np.concatenate([np.arange(k), np.arange(k)])
    cols = np.concatenate([j0, (j0 + 1) % n])
    obs = sp.csr_matrix((np.concatenate([1.0 - a, a]), (rows, cols)), shape=(k, n))
    d3 = _cyclic_third_difference(n, h)
    weights = np.ones(k) if weights is None else np.array(weights, dtype=float)
    tolerance = np.broadcast_to(np.asarray(tolerance, dtype=float), (k,))
    lam = length_scale**6 * float(weights.sum()) / perimeter
    penalty = (d3.T @ d3) * (h * lam)
    for _ in range(_MAX_REWEIGHT + 1):
        lhs = (obs.T @ sp.diags(weights) @ obs + penalty).tocsc()
        line = splu(lhs).solve(np.asarray(obs.T @ (weights[:, None] * points)))
        deviation = np.linalg.norm(obs @ line - points, axis=1)
        if np.all(deviation <= _TUBE_SLACK * tolerance):
            break
        weights = weights * np.maximum(1.0, deviation / tolerance) ** 2
    return line, deviation


def densify(points: FloatArray, values: FloatArray, spacing: float) -> tuple[FloatArray, FloatArray, IntArray]:
    """Points added along the segments of a closed polyline longer than `spacing`.

    Survey exports (GPS, OpenStreetMap) give a straight by its two ends, 500 m apart; a smooth
    line through only those ends swings off the straight. The added points (evenly spaced, at
    most `spacing` apart, values interpolated linearly) let a fit see the segments too.

    Parameters
    ----------
    points : ndarray, shape (K, 2), m
        Closed polyline, first point not repeated.
    values : ndarray, shape (K, V)
        Per-point values (e.g. widths), interpolated along the segments.
    spacing : float, m
        Largest spacing of the result (> 0).

    Returns
    -------
    points, values : ndarray, shape (N, 2) and (N, V)
        The polyline with the added points, in order (the given points are among them).
    segment : ndarray, shape (N,), int64
        For each point, the given point it starts from (k) or follows on segment k → k + 1;
        the given points are where `segment` changes (np.diff(segment) != 0, and index 0).
    """
    nxt = np.roll(np.arange(points.shape[0]), -1)
    seg = np.hypot(*(points[nxt] - points).T)
    parts = np.maximum(np.ceil(seg / spacing - 1e-9).astype(np.int64), 1)
    segment = np.repeat(np.arange(points.shape[0]), parts)
    start = np.concatenate([[0], np.cumsum(parts)[:-1]])
    f = (np.arange(segment.size) - start[segment]) / parts[segment]
    out_p = points[segment] + f[:, None] * (points[nxt][segment] - points[segment])
    out_v = values[segment] + f[:, None] * (values[nxt][segment] - values[segment])
    return out_p, out_v, segment
