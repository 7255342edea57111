"""Compiled kernels for the periodic cubic reference line: evaluation and Frenet projection.

The line is a periodic cubic spline with uniform knots every `ds` metres; segment i covers
s in [i·ds, (i+1)·ds) and holds coefficients c[0..3, i] in powers of the local offset (highest
first, as scipy's PPoly). Kernels take arrays and floats, write `out`, never raise.
"""

import numpy as np
from numba import njit


@njit(cache=True)
def interp_knots(values, ds, length, s):
    """Periodic linear interpolation of per-knot values (M,) at distance s (wrapped)."""
    m = values.shape[0]
    u = (s - length * np.floor(s / length)) / ds
    i = int(u)
    f = u - i
    i = i % m
    return values[i] + f * (values[(i + 1) % m] - values[i])


@njit(cache=True)
def eval_line(cx, cy, ds, length, s):
    """Position, first and second derivative of the line at distance s (wrapped)."""
    m = cx.shape[1]
    sw = s - length * np.floor(s / length)
    i = int(sw / ds)
    if i >= m:
        i = m - 1
    t = sw - i * ds
    x = ((cx[0, i] * t + cx[1, i]) * t + cx[2, i]) * t + cx[3, i]
    y = ((cy[0, i] * t + cy[1, i]) * t + cy[2, i]) * t + cy[3, i]
    dx = (3.0 * cx[0, i] * t + 2.0 * cx[1, i]) * t + cx[2, i]
    dy = (3.0 * cy[0, i] * t + 2.0 * cy[1, i]) * t + cy[2, i]
    ddx = 6.0 * cx[0, i] * t + 2.0 * cx[1, i]
    ddy = 6.0 * cy[0, i] * t + 2.0 * cy[1, i]
    return x, y, dx, dy, ddx, ddy


#: m, how far from its start value a projection may move s: a car's s follows the car, never
#: the other level of a crossover (Suzuka's bridge is 2378 m of lap away from its other level)
PROJECT_WINDOW = 30.0


@njit(cache=True)
def _newton(cx, cy, ds, length, px, py, s0, lo, hi):
    """Foot point of (px, py) by Newton's method from s0, kept in [lo, hi] (unwrapped s).

    Steps are clamped to 4 knots, so a start on the correct branch of a hairpin stays there.
    Returns s (unwrapped) and whether the iteration converged inside (lo, hi).
    """
    s = s0
    max_step = 4.0 * ds
    for _ in range(50):
        x, y, dx, dy, ddx, ddy = eval_line(cx, cy, ds, length, s)
        ex = px - x
        ey = py - y
        g2 = dx * dx + dy * dy
        f = ex * dx + ey * dy
        fp = -g2 + ex * ddx + ey * ddy
        if fp < -1e-3 * g2:  # Newton, also near the centre of curvature (n·κ → 1)
            step = -f / fp
        else:
            step = f / g2
        if step > max_step:
            step = max_step
        elif step < -max_step:
            step = -max_step
        s_new = min(max(s + step, lo), hi)
        if abs(step) < 1e-10:
            return s_new, True
        if s_new == s:  # pinned at a bound: the foot point lies beyond it
            return s, False
        s = s_new
    return s, False


@njit(cache=True)
def _finish(cx, cy, ds, length, px, py, s):
    """(s wrapped to [0, length), n > 0 left) of the point (px, py) against the line at s."""
    x, y, dx, dy, ddx, ddy = eval_line(cx, cy, ds, length, s)
    g = np.sqrt(dx * dx + dy * dy)
    n = (dx * (py - y) - dy * (px - x)) / g
    s = s - length * np.floor(s / length)
    if s >= length or s < 0.0:  # a tiny negative s rounds to length, or underflows s / length
        s = 0.0
    return s, n


@njit(cache=True)
def nearest_in_window(cx, cy, ds, length, px, py, s0, window):
    """Nearest point of the line to (px, py) among s in [s0 - window, s0 + window].

    A scan of the knots in the window (the constant coefficients cx[3], cy[3] are the knot
    positions) gives the start of a Newton iteration kept inside the window. Returns (s, n) as
    `project_point`, s within `window` of s0 (modulo length), and whether s is inside the
    window (a foot point) rather than at its edge.
    """
    m = cx.shape[1]
    lo = s0 - window
    hi = s0 + window
    j0 = int(np.floor(lo / ds))
    j1 = int(np.ceil(hi / ds))
    if j1 - j0 >= m:  # the window covers the lap
        j1 = j0 + m - 1
    best = np.inf
    s_best = s0
    for j in range(j0, j1 + 1):
        i = j % m
        d2 = (px - cx[3, i]) ** 2 + (py - cy[3, i]) ** 2
        if d2 < best:
            best = d2
            s_best = j * ds
    s_best = min(max(s_best, lo), hi)
    s, _ = _newton(cx, cy, ds, length, px, py, s_best, lo, hi)
    s_out, n = _finish(cx, cy, ds, length, px, py, s)
    return s_out, n, lo < s < hi


@njit(cache=True)
def _nearest_in_window(cx, cy, ds, length, px, py, s0, window):
    s, n, _ = nearest_in_window(cx, cy, ds, length, px, py, s0, window)
    return s, n


@njit(cache=True)
def project_point(cx, cy, ds, length, px, py, s0):
    """(s, n) of the point (px, py): the foot point nearest s0, within PROJECT_WINDOW of it.

    Newton's method from s0 (a car's previous s, advanced), kept within PROJECT_WINDOW metres of
    s0; where the foot point lies beyond (a poor start), the nearest point in that window. So s
    follows its start continuously and never jumps to another part of the lap, e.g. the other
    level of a crossover. Returns s wrapped to [0, length) and n > 0 left of the driving direction.
    """
    s, ok = _newton(cx, cy, ds, length, px, py, s0, s0 - PROJECT_WINDOW, s0 + PROJECT_WINDOW)
    if not ok:
        return _nearest_in_window(cx, cy, ds, length, px, py, s0, PROJECT_WINDOW)
    return _finish(cx, cy, ds, length, px, py, s)


@njit(cache=True)
def project_batch(cx, cy, ds, length, px, py, s0, out_s, out_n):
    """project_point over arrays px, py, s0 of equal shape (P,)."""
    for k in range(px.shape[0]):
        out_s[k], out_n[k] = project_point(cx, cy, ds, length, px[k], py[k], s0[k])


@njit(cache=True)
def _on_track(w_left, w_right, margin, ds, length, s, n):
    return -(interp_knots(w_right, ds, length, s) + margin) <= n <= (interp_knots(w_left, ds, length, s) + margin)


@njit(cache=True)
def project_path(cx, cy, ds, length, w_left, w_right, margin, px, py, s0, start, base_window, out_s, out_n):
    """Project an ordered path of points (P,), each near its predecessor's s.

    A point with `start[k]` begins a new stretch: Newton from s0[k] (its nearest knot, say),
    within PROJECT_WINDOW. Any other point is the nearest point of the line within
    base_window + 2·(its distance from the previous point) of the previous point's s, so the
    path's s moves continuously with it through hairpins and crossovers; unless that point is
    no foot point (the window's edge) or is off the track (beyond an edge by more than
    `margin` [m]) while the one from s0[k] is on it: then the points were not one path there
    (two places of the lap side by side), and the point's own projection from s0[k] stands.
    """
    s_prev = 0.0
    for k in range(px.shape[0]):
        if start[k] or k == 0:
            s, n = project_point(cx, cy, ds, length, px[k], py[k], s0[k])
        else:
            step = np.sqrt((px[k] - px[k - 1]) ** 2 + (py[k] - py[k - 1]) ** 2)
            window = base_window + 2.0 * step
            s, n, inside = nearest_in_window(cx, cy, ds, length, px[k], py[k], s_prev, window)
            if not (inside and _on_track(w_left, w_right, margin, ds, length, s, n)):
                s_g, n_g = project_point(cx, cy, ds, length, px[k], py[k], s0[k])
                if not inside or _on_track(w_left, w_right, margin, ds, length, s_g, n_g):
                    s, n = s_g, n_g
        out_s[k] = s
        out_n[k] = n
        s_prev = s


@njit(cache=True)
def to_cartesian_batch(cx, cy, ds, length, s, n, out_x, out_y, out_psi):
    """Inverse of the projection: the point n metres left of the line at s, and line heading."""
    for k in range(s.shape[0]):
        x, y, dx, dy, ddx, ddy = eval_line(cx, cy, ds, length, s[k])
        g = np.sqrt(dx * dx + dy * dy)
        out_x[k] = x - n[k] * dy / g
        out_y[k] = y + n[k] * dx / g
        out_psi[k] = np.arctan2(dy, dx)


@njit(cache=True)
def eval_batch(cx, cy, ds, length, s, out):
    """eval_line over s (P,); out (P, 6): x, y, x', y', x'', y'' (derivatives in s)."""
    for k in range(s.shape[0]):
        x, y, dx, dy, ddx, ddy = eval_line(cx, cy, ds, length, s[k])
        out[k, 0] = x
        out[k, 1] = y
        out[k, 2] = dx
        out[k, 3] = dy
        out[k, 4] = ddx
        out[k, 5] = ddy


@njit(cache=True)
def _orient(ax, ay, bx, by, cx, cy):
    """Twice the signed area of triangle abc (> 0: counter-clockwise)."""
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


@njit(cache=True)
def _on_segment(ax, ay, bx, by, px, py):
    """Whether p, collinear with segment a-b, lies on it (its bounding box)."""
    return min(ax, bx) <= px <= max(ax, bx) and min(ay, by) <= py <= max(ay, by)


@njit(cache=True)
def segments_cross(p0x, p0y, p1x, p1y, q0x, q0y, q1x, q1y):
    """Whether the half-open segments [p0, p1) and [q0, q1) share a point.

    Half-open, so that where a closed polyline passes through a point of another (or of
    itself) at a vertex, the two segments that meet there count once, not two or four times:
    a shared point counts when it is the start or an inner point of both segments.
    """
    d1 = _orient(q0x, q0y, q1x, q1y, p0x, p0y)
    d2 = _orient(q0x, q0y, q1x, q1y, p1x, p1y)
    d3 = _orient(p0x, p0y, p1x, p1y, q0x, q0y)
    d4 = _orient(p0x, p0y, p1x, p1y, q1x, q1y)
    if ((d1 > 0.0 and d2 < 0.0) or (d1 < 0.0 and d2 > 0.0)) and ((d3 > 0.0 and d4 < 0.0) or (d3 < 0.0 and d4 > 0.0)):
        return True
    if d1 == 0.0 and d2 == 0.0:  # collinear: an overlap of positive length, or a start inside
        if p0x != p1x:
            a0, a1, b0, b1 = p0x, p1x, q0x, q1x
        else:
            a0, a1, b0, b1 = p0y, p1y, q0y, q1y
        lo = max(min(a0, a1), min(b0, b1))
        hi = min(max(a0, a1), max(b0, b1))
        if lo < hi:
            return True
    # touching: p0 on [q0, q1) or q0 on [p0, p1) (an end point is the next segment's start)
    if d1 == 0.0 and _on_segment(q0x, q0y, q1x, q1y, p0x, p0y) and not (p0x == q1x and p0y == q1y):
        return True
    if d3 == 0.0 and _on_segment(p0x, p0y, p1x, p1y, q0x, q0y) and not (q0x == p1x and q0y == p1y):
        return True
    return False


@njit(cache=True)
def closed_polyline_crossings(ax, ay, bx, by, same, out):
    """Crossing segment pairs of the closed polylines a (P points) and b (Q points).

    Segment i of a joins point i to point (i + 1) mod P, half-open (`segments_cross`): a
    crossing through a vertex is one pair. With `same` (a is b), neighbouring segments, which
    share a point, are skipped and each pair is reported once with i < j.
    A sweep over segments sorted by their smallest x visits only pairs overlapping in x.
    Writes pairs (i, j) into out (max_out, 2) and returns how many there are (may exceed
    max_out; only the first max_out are written).
    """
    p = ax.shape[0]
    q = bx.shape[0]
    tot = p + q
    lo = np.empty(tot)
    hi = np.empty(tot)
    for i in range(p):
        i1 = (i + 1) % p
        lo[i] = min(ax[i], ax[i1])
        hi[i] = max(ax[i], ax[i1])
    for j in range(q):
        j1 = (j + 1) % q
        lo[p + j] = min(bx[j], bx[j1])
        hi[p + j] = max(bx[j], bx[j1])
    order = np.argsort(lo)
    count = 0
    for u in range(tot):
        e = order[u]
        for v in range(u + 1, tot):
            f = order[v]
            if lo[f] > hi[e]:
                break
            if same:
                if e >= p or f >= p:
                    continue
                i, j = min(e, f), max(e, f)
                if j - i <= 1 or (i == 0 and j == p - 1):
                    continue
                i1, j1 = (i + 1) % p, (j + 1) % p
                hit = segments_cross(ax[i], ay[i], ax[i1], ay[i1], ax[j], ay[j], ax[j1], ay[j1])
            else:
                if (e < p) == (f < p):
                    continue
                i, j = (e, f - p) if e < p else (f, e - p)
                i1, j1 = (i + 1) % p, (j + 1) % q
                hit = segments_cross(ax[i], ay[i], ax[i1], ay[i1], bx[j], by[j], bx[j1], by[j1])
            if hit:
                if count < out.shape[0]:
                    out[count, 0] = i
                    out[count, 1] = j
                count += 1
    return count


@njit(cache=True)
def normal_reach(x, y, nx, ny, w_left, w_right, window, ratio, out_left, out_right):
    """Distance along each knot's normal to its nearest crossing with a neighbouring normal.

    x, y: knots (M,); nx, ny: unit left normals (M,). For knot i and each knot j within
    `window` knots (cyclic), the normal lines cross at t along normal i and u along normal j
    (> 0 left). A crossing counts on the left when t, u > 0 and ratio·u ≤ w_left[j] (it lies on
    j's normal segment, with margin), on the right alike with -t, -u and w_right. Writes the
    smallest such |t| per knot (inf if none).
    """
    m = x.shape[0]
    for i in range(m):
        best_l = np.inf
        best_r = np.inf
        for k in range(-window, window + 1):
            if k == 0:
                continue
            j = (i + k) % m
            den = nx[i] * ny[j] - ny[i] * nx[j]
            if den == 0.0:
                continue
            qx = x[j] - x[i]
            qy = y[j] - y[i]
            t = (qx * ny[j] - qy * nx[j]) / den
            u = (qx * ny[i] - qy * nx[i]) / den
            if t > 0.0 and u > 0.0 and ratio * u <= w_left[j]:
                if t < best_l:
                    best_l = t
            elif t < 0.0 and u < 0.0 and -ratio * u <= w_right[j]:
                if -t < best_r:
                    best_r = -t
        out_left[i] = best_l
        out_right[i] = best_r
