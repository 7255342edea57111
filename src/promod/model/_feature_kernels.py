"""Compiled kernels of the features: local path (x_LP) and perception (x_P), per car into `out`.

One kernel for recorded laps and the live loop, so that the two give the same values. Cars arrive
packed (B, N_CAR); lines arrive as periodic cubics in s, one row per knot interval (the layouts
are below). Kernels write `out` from the given columns, allocate nothing and never raise: a
non-finite car state gives NaN features.
"""

import numpy as np
from numba import njit

from promod.track.frenet import PROJECT_WINDOW

#: Columns of the packed car array (see `promod.model.car_state.CarState`).
CAR_FIELDS: tuple[str, ...] = (
    "x",
    "y",
    "psi",
    "vx",
    "vy",
    "r",
    "ax",
    "ay",
    "gear",
    "s",
    "n",
    "prev_steer",
    "prev_throttle",
    "prev_brake",
)
N_CAR = len(CAR_FIELDS)
(
    C_X,
    C_Y,
    C_PSI,
    C_VX,
    C_VY,
    C_R,
    C_AX,
    C_AY,
    C_GEAR,
    C_S,
    C_N,
    C_PREV_STEER,
    C_PREV_THROTTLE,
    C_PREV_BRAKE,
) = range(N_CAR)

# Segment rows, one per knot interval, so that evaluating a segment touches one or two cache
# lines (B lines × 250 kB do not fit a cache; the track's (4, M) coefficient layout would touch
# eight): x coefficients 0..3 and y coefficients 4..7 (highest power first, as `Circuit.cx`),
# then target rows (Bt, M, 12) the line's own arc length and the target speed at both segment
# ends, circuit rows (M, 12) both widths at both ends.
R_CX, R_CY = 0, 4
R_ARC0, R_ARC1, R_V0, R_V1 = 8, 9, 10, 11  # target rows
R_WL0, R_WL1, R_WR0, R_WR1 = 8, 9, 10, 11  # circuit rows
N_ROW = 12

#: Local-path columns: N_LP_NOW at the car, then N_PER_PREVIEW per preview time.
N_LP_NOW = 3
N_PER_PREVIEW = 5
#: Perception columns.
N_P = 15

EPS_VX = 0.5  # m/s, floor of vx in the sideslip atan2(vy, max(vx, EPS_VX))
X_MIN = 1.0  # m, smallest forward reach of the path polynomial
MAX_REL_HEADING = 1.3  # rad, end heading of the path polynomial clamped to ±this (tan ≈ 3.6)

# 5-point Gauss-Legendre on [0, 1]
_GL_T = np.array([0.04691007703066800, 0.23076534494715845, 0.5, 0.76923465505284155, 0.95308992296933200])
_GL_W = np.array(
    [0.11846344252809454, 0.23931433524968324, 0.28444444444444444, 0.23931433524968324, 0.11846344252809454]
)


# ------------------------------------------------------------------ building the rows


@njit(cache=True)
def _periodic_second_derivatives(y, h, work, out):
    """Second derivatives of the periodic cubic interpolant of y (M,) on knots h apart.

    Solves the circulant system m[i-1] + 4 m[i] + m[i+1] = 6 (y[i+1] - 2 y[i] + y[i-1]) / h²
    by the Thomas algorithm with a Sherman-Morrison correction for the corners (Numerical
    Recipes `cyclic`); work: (3, M) scratch.
    """
    m = y.shape[0]
    gamma = -4.0
    diag = work[0]
    z = work[1]
    cp = work[2]
    for i in range(m):
        diag[i] = 4.0
    diag[0] = 4.0 - gamma
    diag[m - 1] = 4.0 - 1.0 / gamma
    # Thomas for the right-hand side (into out) and for u = (gamma, 0, ..., 0, 1) (into z)
    for i in range(m):
        rhs = 6.0 * (y[(i + 1) % m] - 2.0 * y[i] + y[i - 1]) / (h * h)
        u = gamma if i == 0 else (1.0 if i == m - 1 else 0.0)
        if i == 0:
            beta = diag[0]
            out[0] = rhs / beta
            z[0] = u / beta
        else:
            beta = diag[i] - cp[i - 1]
            out[i] = (rhs - out[i - 1]) / beta
            z[i] = (u - z[i - 1]) / beta
        cp[i] = 1.0 / beta
    for i in range(m - 2, -1, -1):
        out[i] -= cp[i] * out[i + 1]
        z[i] -= cp[i] * z[i + 1]
    fact = (out[0] + out[m - 1] / gamma) / (1.0 + z[0] + z[m - 1] / gamma)
    for i in range(m):
        out[i] -= fact * z[i]


@njit(cache=True)
def _spline_rows(y, h, col, work, m2, rows):
    """Coefficients of the periodic cubic through y (M,) into rows[:, col:col + 4]."""
    m = y.shape[0]
    _periodic_second_derivatives(y, h, work, m2)
    for i in range(m):
        j = (i + 1) % m
        rows[i, col + 0] = (m2[j] - m2[i]) / (6.0 * h)
        rows[i, col + 1] = 0.5 * m2[i]
        rows[i, col + 2] = (y[j] - y[i]) / h - h * (2.0 * m2[i] + m2[j]) / 6.0
        rows[i, col + 3] = y[i]


@njit(cache=True)
def build_target_rows(x, y, v, ds, out):
    """Segment rows (B, M, 12) of B target lines given at the knots x, y, v (B, M).

    Returns the smallest segment arc length found (≤ 0: a line with repeated points).
    """
    nb, m = x.shape
    work = np.empty((3, m))
    m2 = np.empty(m)
    shortest = np.inf
    for b in range(nb):
        rows = out[b]
        _spline_rows(x[b], ds, R_CX, work, m2, rows)
        _spline_rows(y[b], ds, R_CY, work, m2, rows)
        acc = 0.0
        for i in range(m):
            seg = 0.0
            for q in range(5):
                t = _GL_T[q] * ds
                dx = (3.0 * rows[i, R_CX] * t + 2.0 * rows[i, R_CX + 1]) * t + rows[i, R_CX + 2]
                dy = (3.0 * rows[i, R_CY] * t + 2.0 * rows[i, R_CY + 1]) * t + rows[i, R_CY + 2]
                seg += _GL_W[q] * np.sqrt(dx * dx + dy * dy)
            seg *= ds
            shortest = min(shortest, seg)
            rows[i, R_ARC0] = acc
            acc += seg
            rows[i, R_ARC1] = acc
            rows[i, R_V0] = v[b, i]
            rows[i, R_V1] = v[b, (i + 1) % m]
    return shortest


@njit(cache=True)
def build_circuit_rows(cx, cy, w_left, w_right, out):
    """Segment rows (M, 12) of a circuit: its cubic (4, M) coefficients and widths (M,)."""
    m = cx.shape[1]
    for i in range(m):
        j = (i + 1) % m
        for k in range(4):
            out[i, R_CX + k] = cx[k, i]
            out[i, R_CY + k] = cy[k, i]
        out[i, R_WL0] = w_left[i]
        out[i, R_WL1] = w_left[j]
        out[i, R_WR0] = w_right[i]
        out[i, R_WR1] = w_right[j]


# ------------------------------------------------------------------ evaluating rows


@njit(cache=True)
def _locate(ds, length, m, s):
    """Segment i and offset t in [0, ds] of distance s (wrapped at length)."""
    sw = s - length * np.floor(s / length)
    i = int(sw / ds)
    if i >= m:
        i = m - 1
    return i, sw - i * ds


@njit(cache=True)
def _eval(rows, i, t):
    """Position, first and second derivative in s of the cubic of segment i at offset t."""
    a0, a1, a2, a3 = rows[i, R_CX], rows[i, R_CX + 1], rows[i, R_CX + 2], rows[i, R_CX + 3]
    b0, b1, b2, b3 = rows[i, R_CY], rows[i, R_CY + 1], rows[i, R_CY + 2], rows[i, R_CY + 3]
    x = ((a0 * t + a1) * t + a2) * t + a3
    y = ((b0 * t + b1) * t + b2) * t + b3
    dx = (3.0 * a0 * t + 2.0 * a1) * t + a2
    dy = (3.0 * b0 * t + 2.0 * b1) * t + b2
    ddx = 6.0 * a0 * t + 2.0 * a1
    ddy = 6.0 * b0 * t + 2.0 * b1
    return x, y, dx, dy, ddx, ddy


@njit(cache=True)
def _foot_newton(rows, ds, length, px, py, s0, lo, hi):
    """Newton's method on the foot-point condition from s0, s kept in [lo, hi]; returns the
    segment i, offset t and derivatives of the last point evaluated and whether it converged
    inside (not pinned at a bound)."""
    m = rows.shape[0]
    s = s0
    max_step = 4.0 * ds
    i, t = _locate(ds, length, m, s)
    x, y, dx, dy, ddx, ddy = _eval(rows, i, t)
    ok = False
    for _ in range(50):
        ex = px - x
        ey = py - y
        g2 = dx * dx + dy * dy
        f = ex * dx + ey * dy
        fp = -g2 + ex * ddx + ey * ddy
        if fp < -1e-3 * g2:
            step = -f / fp
        else:
            step = f / g2
        if abs(step) < 1e-10:
            ok = True
            break
        if step > max_step:
            step = max_step
        elif step < -max_step:
            step = -max_step
        s_new = min(max(s + step, lo), hi)
        if s_new == s:  # pinned at a bound: the foot point lies beyond it
            break
        s = s_new
        i, t = _locate(ds, length, m, s)
        x, y, dx, dy, ddx, ddy = _eval(rows, i, t)
    return i, t, x, y, dx, dy, ok


@njit(cache=True)
def _foot(rows, ds, length, px, py, s0):
    """Foot point of (px, py) on a line of rows: Newton's method from s0, within
    PROJECT_WINDOW of it.

    The same projection as `promod.track.frenet.project_point` (steps clamped to 4 knots, so a
    start on the right leg of a hairpin stays there; s kept within PROJECT_WINDOW of s0, and
    where the foot point lies beyond, the nearest segment start in that window starts it
    again), on the row layout: the car's target follows the car's s, never another part of
    the lap (a crossover). Returns the segment i and offset t of the last point evaluated
    (within the last step, < 1e-10 m once converged), the signed offset n there (> 0: the point
    is left of the line) and the tangent dx, dy.
    """
    lo = s0 - PROJECT_WINDOW
    hi = s0 + PROJECT_WINDOW
    i, t, x, y, dx, dy, ok = _foot_newton(rows, ds, length, px, py, s0, lo, hi)
    if not ok:  # scan the window's segment starts for the nearest, then Newton from there
        m = rows.shape[0]
        best = np.inf
        s_best = s0
        for j in range(int(np.floor(lo / ds)), int(np.ceil(hi / ds)) + 1):
            k = j % m
            d2 = (px - rows[k, R_CX + 3]) ** 2 + (py - rows[k, R_CY + 3]) ** 2
            if d2 < best:
                best = d2
                s_best = j * ds
        s_best = min(max(s_best, lo), hi)
        i, t, x, y, dx, dy, ok = _foot_newton(rows, ds, length, px, py, s_best, lo, hi)
    n = (dx * (py - y) - dy * (px - x)) / np.sqrt(dx * dx + dy * dy)
    return i, t, n, dx, dy


_MAX_SLOPE = np.tan(MAX_REL_HEADING)


@njit(cache=True)
def path_curvature_at_start(px, py, tx, ty, curvature):
    """Initial curvature of the quartic y(x) = a2 x² + a3 x³ + a4 x⁴ reaching an end point.

    The polynomial starts at the origin along +x (y(0) = y'(0) = 0, its curvature there free)
    and ends at x = X = max(px, X_MIN) with y = py, the direction (tx, ty) (its angle to +x
    clamped to ±MAX_REL_HEADING: a slope of at most tan(1.3)) and curvature `curvature`
    (y'' = κ·(1 + y'²)^{3/2}). Returns y''(0) = 2·a2, the curvature a path from here must start
    with to join the end point smoothly.
    """
    xe = max(px, X_MIN)
    if tx > 0.0 and abs(ty) < _MAX_SLOPE * tx:
        slope = ty / tx
    else:
        slope = _MAX_SLOPE if ty >= 0.0 else -_MAX_SLOPE
    w = 1.0 + slope * slope
    # in u = x/X with y = X·(b2 u² + b3 u³ + b4 u⁴), b_k = a_k X^(k-1):
    # y(X)/X = b2 + b3 + b4 = p, y'(X) = 2 b2 + 3 b3 + 4 b4 = slope,
    # X·y''(X) = 2 b2 + 6 b3 + 12 b4 = q
    p = py / xe
    q = curvature * w * np.sqrt(w) * xe
    b4 = 0.5 * (q + 6.0 * p - 4.0 * slope)
    b3 = 5.0 * slope - 8.0 * p - q
    b2 = p - b3 - b4
    return 2.0 * b2 / xe


# ------------------------------------------------------------------ the features


@njit(cache=True)
def _curvature(dx, dy, ddx, ddy):
    g2 = dx * dx + dy * dy
    return (dx * ddy - dy * ddx) / (g2 * np.sqrt(g2))


@njit(cache=True)
def _local_path(car, b, c, sn, rows, t_ds, t_len, preview, v_min, out, col0):
    """Local-path columns of car b; (c, sn) = (cos, sin) of its yaw."""
    x = car[b, C_X]
    y = car[b, C_Y]
    vx = car[b, C_VX]
    vy = car[b, C_VY]
    s0 = car[b, C_S]
    n_prev = preview.shape[0]
    if not (
        np.isfinite(x) and np.isfinite(y) and np.isfinite(c) and np.isfinite(vx) and np.isfinite(vy) and np.isfinite(s0)
    ):
        for j in range(N_LP_NOW + N_PER_PREVIEW * n_prev):
            out[b, col0 + j] = np.nan
        return
    m = rows.shape[0]
    total = rows[m - 1, R_ARC1]
    speed = np.sqrt(vx * vx + vy * vy)
    # the car on its target line: the foot point, searched from the car's s
    i, t, e, dx, dy = _foot(rows, t_ds, t_len, x, y, s0)
    f = t / t_ds
    out[b, col0 + 0] = -e  # the target's offset from the car, > 0: target to the left
    out[b, col0 + 1] = np.arctan2(c * dy - sn * dx, c * dx + sn * dy)  # line heading - yaw
    out[b, col0 + 2] = rows[i, R_V0] + f * (rows[i, R_V1] - rows[i, R_V0]) - speed
    # course frame of the path polynomial: the velocity direction, yaw + atan2(vy, max(vx, eps))
    vxe = max(vx, EPS_VX)
    hv = np.sqrt(vxe * vxe + vy * vy)
    cc = (c * vxe - sn * vy) / hv
    sc = (sn * vxe + c * vy) / hv
    # arc lengths from the line's s = 0; `base` counts laps of the line
    a_car = rows[i, R_ARC0] + f * (rows[i, R_ARC1] - rows[i, R_ARC0])
    reach = max(vx, v_min)
    base = 0.0
    for k in range(n_prev):
        target = a_car + reach * preview[k]
        # jump by the local arc per segment, then walk to the bracketing segment
        ahead = target - base - rows[i, R_ARC1]
        if ahead > 0.0:
            i += int(ahead / (rows[i, R_ARC1] - rows[i, R_ARC0]))
            while i >= m:
                i -= m
                base += total
        for _ in range(4 * m):
            if target - base >= rows[i, R_ARC1]:
                i += 1
                if i == m:
                    i = 0
                    base += total
            elif target - base < rows[i, R_ARC0]:
                i -= 1
                if i < 0:
                    i = m - 1
                    base -= total
            else:
                break
        f = (target - base - rows[i, R_ARC0]) / (rows[i, R_ARC1] - rows[i, R_ARC0])
        px, py, dx, dy, ddx, ddy = _eval(rows, i, f * t_ds)
        kp = _curvature(dx, dy, ddx, ddy)
        ex = px - x
        ey = py - y
        j = col0 + N_LP_NOW + N_PER_PREVIEW * k
        out[b, j + 0] = -sn * ex + c * ey  # lateral position in the body frame, > 0 left
        out[b, j + 1] = np.arctan2(c * dy - sn * dx, c * dx + sn * dy)  # line heading - yaw
        out[b, j + 2] = kp
        out[b, j + 3] = path_curvature_at_start(
            cc * ex + sc * ey, -sc * ex + cc * ey, cc * dx + sc * dy, -sc * dx + cc * dy, kp
        )
        out[b, j + 4] = rows[i, R_V0] + f * (rows[i, R_V1] - rows[i, R_V0]) - speed


@njit(cache=True)
def _perception(car, b, c, sn, rows, c_ds, c_len, out, col0):
    """Perception columns of car b; (c, sn) = (cos, sin) of its yaw."""
    vx = car[b, C_VX]
    vy = car[b, C_VY]
    s = car[b, C_S]
    n = car[b, C_N]
    j = col0
    out[b, j + 0] = np.sqrt(vx * vx + vy * vy)
    out[b, j + 1] = vx
    out[b, j + 2] = vy
    out[b, j + 3] = car[b, C_R]
    out[b, j + 4] = car[b, C_AX]
    out[b, j + 5] = car[b, C_AY]
    out[b, j + 6] = np.arctan2(vy, max(vx, EPS_VX))
    out[b, j + 7] = car[b, C_PREV_STEER]
    out[b, j + 8] = car[b, C_PREV_THROTTLE]
    out[b, j + 9] = car[b, C_PREV_BRAKE]
    out[b, j + 10] = car[b, C_GEAR]
    if not np.isfinite(s):
        for k in range(11, N_P):
            out[b, j + k] = np.nan
        return
    i, t = _locate(c_ds, c_len, rows.shape[0], s)
    f = t / c_ds
    out[b, j + 11] = rows[i, R_WL0] + f * (rows[i, R_WL1] - rows[i, R_WL0]) - n
    out[b, j + 12] = rows[i, R_WR0] + f * (rows[i, R_WR1] - rows[i, R_WR0]) + n
    _, _, dx, dy, ddx, ddy = _eval(rows, i, t)
    out[b, j + 13] = np.arctan2(sn * dx - c * dy, c * dx + sn * dy)  # yaw - track heading
    out[b, j + 14] = _curvature(dx, dy, ddx, ddy)


@njit(cache=True)
def features_batch(
    car,
    t_rows,
    t_ds,
    t_len,
    preview,
    v_min,
    c_rows,
    c_ds,
    c_len,
    out,
    lp_col,
    p_col,
):
    """Features of every car into out (B, F): local path from column lp_col, perception from
    p_col (a negative column skips that part). t_rows: (1, M, 12) shared by all cars, or
    (B, M, 12), car b on line b."""
    shared = t_rows.shape[0] == 1
    for b in range(car.shape[0]):
        psi = car[b, C_PSI]
        c = np.cos(psi)
        sn = np.sin(psi)
        if lp_col >= 0:
            _local_path(car, b, c, sn, t_rows[0] if shared else t_rows[b], t_ds, t_len, preview, v_min, out, lp_col)
        if p_col >= 0:
            _perception(car, b, c, sn, c_rows, c_ds, c_len, out, p_col)


@njit(cache=True)
def live_batch(
    state,
    state_cols,
    s,
    n,
    prev,
    t_rows,
    t_ds,
    t_len,
    preview,
    v_min,
    c_rows,
    c_ds,
    c_len,
    columns,
    car,
    f,
    x,
):
    """One closed-loop step in one call: pack B cars into car (B, N_CAR), all features into
    f (B, F) by `features_batch`, and f's `columns` into x (B, len(columns)).

    state_cols : (C_S,) state column of x … gear (-1: absent, NaN); prev : (B, 3) commands.
    """
    nb = state.shape[0]
    for b in range(nb):
        for k in range(C_S):
            j = state_cols[k]
            car[b, k] = state[b, j] if j >= 0 else np.nan
        car[b, C_S] = s[b]
        car[b, C_N] = n[b]
        for k in range(3):
            car[b, C_PREV_STEER + k] = prev[b, k]
    n_lp = N_LP_NOW + N_PER_PREVIEW * preview.shape[0]
    features_batch(car, t_rows, t_ds, t_len, preview, v_min, c_rows, c_ds, c_len, f, 0, n_lp)
    for b in range(nb):
        for k in range(columns.shape[0]):
            x[b, k] = f[b, columns[k]]
