"""Smoothing a surveyed closed centreline: a periodic penalised spline kept in a tube.

Survey centrelines (OpenStreetMap, GPS) are polylines a few metres apart whose vertices carry
noise and kinks; an interpolating spline through them turns that into curvature spikes (Monza's
first chicane: R 6.7 m from points whose own turning gives R ≈ 10 m). Here the line is a
periodic sequence of points on a uniform grid of the chord-length parameter u, fitted to the
given points by penalised least squares (a Whittaker–Henderson / P-spline smoother):

    min_z  Σ_k w_k |A_k z − p_k|²  +  λ Σ_j h |Δ³ z_j / h³|²,      λ = ℓ⁶ · K / U,

where A_k interpolates z linearly at the given point's parameter u_k, Δ³ is the cyclic third
difference (∫|z'''|² du penalises changes of curvature, not curvature, so steady arcs are not
shrunk) and ℓ is a length scale (wiggles shorter than about 2πℓ are damped). The weights w_k
start at 1 and are raised where a point is further than `tolerance` from the line (iteratively
reweighted least squares), so the line stays in a tube of about that radius around the data.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from promod._types import FloatArray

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
    tolerance: float,
    spacing: float = 1.0,
    length_scale: float = SMOOTHING_LENGTH,
) -> tuple[FloatArray, FloatArray]:
    """Smooth closed line through noisy points, on a uniform grid of the chord parameter.

    Parameters
    ----------
    points : ndarray, shape (K, 2), m
        Closed polyline (first point not repeated), K ≥ 4, no duplicate neighbours.
    tolerance : float, m
        Radius of the tube around the points that the line should stay in (> 0).
    spacing : float, m
        Grid spacing in u; the result has N = ceil(U / spacing) points.
    length_scale : float, m
        ℓ of the penalty; larger is smoother (and cuts corners more, up to the tube).

    Returns
    -------
    line : ndarray, shape (N, 2), m
        The smoothed closed line at u = j · U / N (first point not repeated).
    deviation : ndarray, shape (K,), m
        Distance of each given point from its partner A_k z on the line (an upper bound on the
        distance to the line).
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
    lam = length_scale**6 * k / perimeter
    penalty = (d3.T @ d3) * (h * lam)
    weights = np.ones(k)
    for _ in range(_MAX_REWEIGHT + 1):
        lhs = (obs.T @ sp.diags(weights) @ obs + penalty).tocsc()
        line = splu(lhs).solve(np.asarray(obs.T @ (weights[:, None] * points)))
        deviation = np.linalg.norm(obs @ line - points, axis=1)
        if deviation.max() <= _TUBE_SLACK * tolerance:
            break
        weights = weights * np.maximum(1.0, deviation / tolerance) ** 2
    return line, deviation
