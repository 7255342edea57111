"""Frenet coordinates on a circuit: (x, y) → (s, n) by projection, and its inverse.

Other packages' numba kernels call the compiled `eval_line(cx, cy, ds, length, s)` and
`project_point(cx, cy, ds, length, px, py, s0)` re-exported here (never `_kernels`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from promod._types import FloatArray
from promod.track import _kernels
from promod.track._kernels import PROJECT_WINDOW, eval_line, interp_knots, project_point

__all__ = [
    "PROJECT_WINDOW",
    "eval_line",
    "interp_knots",
    "project_point",
    "to_cartesian",
    "to_frenet",
]

if TYPE_CHECKING:
    from promod.track.circuit import Circuit


#: m: a point this near the one before it continues its path (its s is searched near theirs)
PATH_MAX_STEP = 25.0
#: m: half-width of that search beyond twice the step (s moves faster than the point inside a
#: corner, by 1 / (1 - n·κ))
PATH_WINDOW = 20.0
#: m along the lap: knots near one point but this far apart along s are different parts of the
#: track (the two levels of a crossover)
BRANCH_GAP = 100.0
#: m: another part of the track counts as a candidate when it is this much further than the nearest
BRANCH_REACH = 15.0
#: m beyond an edge: a path's next point that far off the track near the previous s, but on it
#: elsewhere, was not on the same path (scattered points: two places of the lap side by side)
PATH_OFF_TRACK = 1.0
#: m of path from its first point that decide which part of the track a path starts on
BRANCH_LOOKAHEAD = 60.0


def to_frenet(
    circuit: Circuit, x: FloatArray, y: FloatArray, s_hint: FloatArray | None = None
) -> tuple[FloatArray, FloatArray]:
    """Project points onto the reference line of `circuit`, following paths continuously.

    With `s_hint` (e.g. a car's previous s), each point is the foot point nearest its hint and
    within `_kernels.PROJECT_WINDOW` (30 m) of it. Without, the points, flattened in C order, are
    taken as a path (a lap's samples, a line's points): a point within PATH_MAX_STEP of the one
    before is the nearest point of the line within PATH_WINDOW + 2·step of that one's s, so a
    path keeps to its own level through a crossover (Suzuka's bridge), where the nearest point
    of the line may lie on the other level (unless that point is more than PATH_OFF_TRACK off
    the track, and on it elsewhere: two places of the lap side by side, not one path). A point
    further from its predecessor (or the first) starts a path from its nearest knot (a k-d
    tree), which is on the right leg of a hairpin for any point on the track; where another
    part of the lap is about as near (a crossover), the path starts on the part that keeps its
    next BRANCH_LOOKAHEAD metres nearest the line.

    Parameters
    ----------
    circuit : Circuit
    x, y : array_like, m
        Points, any broadcastable shapes.
    s_hint : array_like, optional, m
        Start values of s, broadcastable to the points' shape.

    Returns
    -------
    s : ndarray, m
        Distance along the reference line in [0, length), the points' broadcast shape.
    n : ndarray, m
        Lateral offset, > 0 left of the driving direction, same shape.

    `s` is the distance along the reference line, wrapped to [0, length); `n` is the signed offset,
    positive to the left of the driving direction. The projection is the foot point of the point on
    the periodic cubic reference line (Newton's method on ⟨p − c(s), c'(s)⟩ = 0, in `_kernels`),
    which is continuous across the start/finish line because the line itself is periodic. A
    projection follows its start: a hint moves s at most 30 m, and a path of points (a lap, a line)
    is projected point after point near the previous s, so that neither jumps to the other level
    of a crossover, where that level may be the nearer.
    """
    x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
    shape = x.shape
    px, py = np.ascontiguousarray(x.ravel()), np.ascontiguousarray(y.ravel())
    out_s, out_n = np.empty_like(px), np.empty_like(px)
    args = (circuit.cx, circuit.cy, circuit.ds, circuit.length)
    if s_hint is not None:
        s0 = np.ascontiguousarray(np.broadcast_to(np.asarray(s_hint, float), shape).ravel())
        _kernels.project_batch(*args, px, py, s0, out_s, out_n)
        return out_s.reshape(shape), out_n.reshape(shape)
    if px.size == 0:
        return out_s.reshape(shape), out_n.reshape(shape)
    pts = np.column_stack([px, py])
    dist, idx = circuit._tree.query(pts)
    s0 = np.ascontiguousarray(circuit.s[np.minimum(idx, circuit.n_points - 1)], dtype=float)
    step = np.hypot(np.diff(px), np.diff(py))
    start = np.concatenate([[True], ~(step <= PATH_MAX_STEP)])  # NaN steps start a path too
    _resolve_branches(circuit, pts, dist, s0, start, step)
    _kernels.project_path(*args, *_widths(circuit), PATH_OFF_TRACK, px, py, s0, start, PATH_WINDOW, out_s, out_n)
    return out_s.reshape(shape), out_n.reshape(shape)


def _widths(circuit: Circuit) -> tuple[FloatArray, FloatArray]:
    return (np.ascontiguousarray(circuit.w_left, dtype=float), np.ascontiguousarray(circuit.w_right, dtype=float))


def _wrap(ds: FloatArray, length: float) -> FloatArray:
    return (ds + 0.5 * length) % length - 0.5 * length


def _resolve_branches(
    circuit: Circuit,
    pts: FloatArray,
    dist: FloatArray,
    s0: FloatArray,
    start: np.ndarray,
    step: FloatArray,
) -> None:
    """Where a path of several points starts on two parts of the lap (a crossover), set its s0
    to the part along which the path's next BRANCH_LOOKAHEAD metres stay nearest the line.

    A part counts when the first point is on its track (within PATH_OFF_TRACK of its edges).
    s0 is changed in place.
    """
    first = np.flatnonzero(start)
    nxt = np.append(first[1:], pts.shape[0])
    args = (circuit.cx, circuit.cy, circuit.ds, circuit.length)
    travelled = np.concatenate([[0.0], np.cumsum(np.nan_to_num(step))])
    for a, b in zip(first[nxt - first > 1], nxt[nxt - first > 1], strict=True):
        if not np.all(np.isfinite(pts[a])):
            continue
        near = np.asarray(circuit._tree.query_ball_point(pts[a], dist[a] + BRANCH_REACH), dtype=int)
        apart = np.abs(_wrap(circuit.s[near] - s0[a], circuit.length)) > BRANCH_GAP
        if not apart.any():
            continue
        options = [s0[a]]
        rest = near[apart]
        while rest.size:  # one option per other part: its nearest knot
            d = np.hypot(*(pts[a] - np.column_stack([circuit.x[rest], circuit.y[rest]])).T)
            best = rest[np.argmin(d)]
            options.append(circuit.s[best])
            rest = rest[np.abs(_wrap(circuit.s[rest] - circuit.s[best], circuit.length)) > BRANCH_GAP]
        end = max(int(np.searchsorted(travelled, travelled[a] + BRANCH_LOOKAHEAD, side="right")), a + 2)
        end = min(end, b)
        sub_x, sub_y = np.ascontiguousarray(pts[a:end, 0]), np.ascontiguousarray(pts[a:end, 1])
        flags = np.zeros(end - a, dtype=bool)
        flags[0] = True
        cost = []
        for option in options:
            o_s, o_n = np.empty(end - a), np.empty(end - a)
            _kernels.project_path(
                *args,
                *_widths(circuit),
                PATH_OFF_TRACK,
                sub_x,
                sub_y,
                np.full(end - a, option),
                flags,
                PATH_WINDOW,
                o_s,
                o_n,
            )
            wl, wr = circuit.widths(o_s[0])
            on_track = -(wr + PATH_OFF_TRACK) <= o_n[0] <= wl + PATH_OFF_TRACK
            cost.append(float(np.mean(np.abs(o_n))) if on_track else np.inf)
        if np.isfinite(min(cost)):
            s0[a] = options[int(np.argmin(cost))]


def to_cartesian(circuit: Circuit, s: FloatArray, n: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Points n metres left of the reference line at distance s, and the line heading there.

    Parameters
    ----------
    circuit : Circuit
    s, n : array_like, m
        Distance along the line (any real value; wraps at `circuit.length`) and lateral offset.

    Returns
    -------
    x, y : ndarray, m
        Positions, the broadcast shape of s and n.
    heading : ndarray, rad
        Heading of the reference line at s, in (-π, π].
    """
    s, n = np.broadcast_arrays(np.asarray(s, dtype=float), np.asarray(n, dtype=float))
    shape = s.shape
    s, n = np.ascontiguousarray(s.ravel()), np.ascontiguousarray(n.ravel())
    x, y, psi = np.empty_like(s), np.empty_like(s), np.empty_like(s)
    _kernels.to_cartesian_batch(circuit.cx, circuit.cy, circuit.ds, circuit.length, s, n, x, y, psi)
    return x.reshape(shape), y.reshape(shape), psi.reshape(shape)
