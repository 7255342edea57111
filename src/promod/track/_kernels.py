"""Compiled kernels for the periodic cubic reference line: evaluation and Frenet projection.

The line is a periodic cubic spline with uniform knots every `ds` metres; segment i covers
s in [i·ds, (i+1)·ds) and holds coefficients c[0..3, i] in powers of the local offset (highest
first, as scipy's PPoly). Kernels take arrays and floats, write `out`, never raise.
"""

import numpy as np
from numba import njit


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


@njit(cache=True)
def project_point(cx, cy, ds, length, px, py, s0):
    """(s, n) of the point (px, py) by Newton's method on the foot-point condition from s0.

    Steps are clamped to a few knots so a start on the correct branch of a hairpin stays there.
    Returns s wrapped to [0, length) and n > 0 left of the driving direction.
    """
    s = s0
    max_step = 4.0 * ds
    for _ in range(30):
        x, y, dx, dy, ddx, ddy = eval_line(cx, cy, ds, length, s)
        ex = px - x
        ey = py - y
        g2 = dx * dx + dy * dy
        f = ex * dx + ey * dy
        fp = -g2 + ex * ddx + ey * ddy
        if fp < -0.1 * g2:
            step = -f / fp
        else:
            step = f / g2
        if step > max_step:
            step = max_step
        elif step < -max_step:
            step = -max_step
        s += step
        if abs(step) < 1e-10:
            break
    x, y, dx, dy, ddx, ddy = eval_line(cx, cy, ds, length, s)
    g = np.sqrt(dx * dx + dy * dy)
    n = (dx * (py - y) - dy * (px - x)) / g
    s = s - length * np.floor(s / length)
    return s, n


@njit(cache=True)
def project_batch(cx, cy, ds, length, px, py, s0, out_s, out_n):
    """project_point over arrays px, py, s0 of equal shape (P,)."""
    for k in range(px.shape[0]):
        out_s[k], out_n[k] = project_point(cx, cy, ds, length, px[k], py[k], s0[k])


@njit(cache=True)
def to_cartesian_batch(cx, cy, ds, length, s, n, out_x, out_y, out_psi):
    """Inverse of the projection: the point n metres left of the line at s, and line heading."""
    for k in range(s.shape[0]):
        x, y, dx, dy, ddx, ddy = eval_line(cx, cy, ds, length, s[k])
        g = np.sqrt(dx * dx + dy * dy)
        out_x[k] = x - n[k] * dy / g
        out_y[k] = y + n[k] * dx / g
        out_psi[k] = np.arctan2(dy, dx)
