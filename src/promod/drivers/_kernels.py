"""Compiled control law of the baseline driver, for a batch of cars.

Lateral. Each car is tracked on the driving line (its own arc length, heading, curvature). The
lateral error e and course-angle error are predicted `G_T_PRED` seconds ahead, with the course
turning at the measured yaw rate (the path lags the yaw by the sideslip build-up, ~0.2 s on this
car at speed; predicting with r puts that lead back). A curvature command is the line's curvature
a little ahead plus feedback chosen in the distance domain, e'' = -e/L² - 2ζe'/L with preview
L = max(L_min, T·v), so the error settles over about one preview length at any speed; a clamped
integral removes the offset understeer leaves. The command becomes a road-wheel angle through
the car's steady-state steering map δ(v, a_y), plus yaw-rate damping whose gain is normalised by
the car's own yaw gain (1/(v·∂δ/∂a_y), with the kinematic slope as a floor so that countersteer
still acts beyond the car's grip).
Longitudinal. The acceleration that reaches the profile's speed one preview ahead,
a = (v_ref(s + Δs)² − v²)/(2Δs), turned into pedal positions by the car's pedal maps; both pedals
ease off when the sideslip shows the rear letting go.
"""

import numpy as np
from numba import njit

from promod.track.frenet import eval_line, project_point
from promod.track.frenet import interp_knots as _interp_periodic

# gains vector entries
(G_T_PREVIEW, G_L_MIN, G_ZETA, G_T_LEAD, G_K_INT, G_INT_MAX, G_K_YAW, G_T_SPEED, G_K_SPEED,
 G_RATIO, G_MAX_STEER, G_T_PRED, G_SLIP_0, G_SLIP_1, G_WB) = range(15)  # fmt: skip
N_GAINS = 15
# state columns
C_X, C_Y, C_YAW, C_VX, C_VY, C_R = range(6)


@njit(cache=True)
def _interp(x, xp, fp):
    k = xp.shape[0]
    if x <= xp[0]:
        return fp[0]
    if x >= xp[k - 1]:
        return fp[k - 1]
    lo, hi = 0, k - 1
    while hi - lo > 1:
        mid = (lo + hi) >> 1
        if xp[mid] <= x:
            lo = mid
        else:
            hi = mid
    return fp[lo] + (x - xp[lo]) / (xp[hi] - xp[lo]) * (fp[hi] - fp[lo])


@njit(cache=True)
def _steer_map(v, ay, sv, sa, table):
    """Bilinear δ(v, |a_y|) on the grid sv × sa, clamped at the grid's ends."""
    nv, na = sv.shape[0], sa.shape[0]
    if v <= sv[0]:
        i, w = 0, 0.0
    elif v >= sv[nv - 1]:
        i, w = nv - 2, 1.0
    else:
        i = 0
        while sv[i + 1] < v:
            i += 1
        w = (v - sv[i]) / (sv[i + 1] - sv[i])
    if ay >= sa[na - 1]:
        j, u = na - 2, 1.0
    else:
        j = 0
        while sa[j + 1] < ay:
            j += 1
        u = (ay - sa[j]) / (sa[j + 1] - sa[j])
    lo = table[i, j] + u * (table[i, j + 1] - table[i, j])
    hi = table[i + 1, j] + u * (table[i + 1, j + 1] - table[i + 1, j])
    return lo + w * (hi - lo)


@njit(cache=True)
def read_car(state, b, cols):
    """(x, y, yaw, vx, vy, r) of car b, and whether all are finite (a failed car is not)."""
    x = state[b, cols[C_X]]
    y = state[b, cols[C_Y]]
    yaw = state[b, cols[C_YAW]]
    vx = state[b, cols[C_VX]]
    vy = state[b, cols[C_VY]]
    r = state[b, cols[C_R]]
    ok = (np.isfinite(x) and np.isfinite(y) and np.isfinite(yaw) and np.isfinite(vx)
          and np.isfinite(vy) and np.isfinite(r))  # fmt: skip
    return x, y, yaw, vx, vy, r, ok


@njit(cache=True)
def course_error(cx, cy, ds, length, s, yaw, vx, vy):
    """Angle [rad] of the car's course (heading + sideslip) to the line's tangent at s."""
    _, _, tx, ty, _, _ = eval_line(cx, cy, ds, length, s)
    dpsi = yaw + np.arctan2(vy, max(vx, 0.5)) - np.arctan2(ty, tx)
    return (dpsi + np.pi) % (2.0 * np.pi) - np.pi


@njit(cache=True)
def act_batch(
    state, dt, cols, cx, cy, ds, length, kappa, v_ref, a_ref, sv, sa, steer_tab,
    pv, thr_lv, a_thr, brk_lv, a_brk, gains, s_line, e_int, out,
):  # fmt: skip
    """Inputs for every car into out (B, 3); s_line (line arc length) and e_int are per-car memory."""
    for b in range(state.shape[0]):
        x, y, yaw, vx, vy, r, ok = read_car(state, b, cols)
        if not (ok and np.isfinite(s_line[b])):
            out[b, 0] = 0.0
            out[b, 1] = 0.0
            out[b, 2] = 1.0
            continue
        speed = np.sqrt(vx * vx + vy * vy)
        v = max(speed, 1.0)
        s, e = project_point(cx, cy, ds, length, x, y, s_line[b] + vx * dt)
        s_line[b] = s
        dpsi = course_error(cx, cy, ds, length, s, yaw, vx, vy)
        # lateral: curvature command in the distance domain (e'' = -e/L² - 2ζ e'/L)
        lp = max(gains[G_L_MIN], gains[G_T_PREVIEW] * v)
        lead = s + gains[G_T_LEAD] * v
        k_ff = (
            _interp_periodic(kappa, ds, length, lead - 0.25 * lp)
            + _interp_periodic(kappa, ds, length, lead)
            + _interp_periodic(kappa, ds, length, lead + 0.25 * lp)
        ) / 3.0
        ei = e_int[b] + e * v * dt / (lp * lp)
        lim = gains[G_INT_MAX]
        if ei > lim:
            ei = lim
        elif ei < -lim:
            ei = -lim
        e_int[b] = ei
        # errors predicted G_T_PRED ahead: the course turns at the yaw rate, which leads the path
        tau = gains[G_T_PRED]
        dpsi_p = dpsi + tau * (r - v * _interp_periodic(kappa, ds, length, s))
        e_p = e + v * tau * np.sin(0.5 * (dpsi + dpsi_p))
        k_cmd = k_ff - e_p / (lp * lp) - 2.0 * gains[G_ZETA] * np.sin(dpsi_p) / lp - gains[G_K_INT] * ei
        ay_cmd = v * v * k_cmd
        a_abs = abs(ay_cmd)
        delta = _steer_map(v, a_abs, sv, sa, steer_tab)
        if ay_cmd < 0.0:
            delta = -delta
        # yaw-rate damping with a dimensionless loop gain: the plant's dr/dδ is 1/(v·∂δ/∂a_y)
        a_lo = max(a_abs - 0.5, 0.0)
        slope = _steer_map(v, a_abs + 0.5, sv, sa, steer_tab) - _steer_map(v, a_lo, sv, sa, steer_tab)
        slope /= a_abs + 0.5 - a_lo
        # beyond the car's capacity the map is flat; countersteer still needs a yaw-rate lever
        slope = max(slope, gains[G_WB] / (v * v))
        delta += gains[G_K_YAW] * v * slope * (v * k_cmd - r)
        mx = gains[G_MAX_STEER]
        if delta > mx:
            delta = mx
        elif delta < -mx:
            delta = -mx
        out[b, 0] = delta * gains[G_RATIO]
        # longitudinal: the acceleration that reaches the profile's speed one preview ahead
        dsp = max(gains[G_T_SPEED] * v, 2.0)
        vt = _interp_periodic(v_ref, ds, length, s + dsp)
        a_cmd = (vt * vt - speed * speed) / (2.0 * dsp)
        a_cmd += gains[G_K_SPEED] * _interp_periodic(a_ref, ds, length, s + dsp)
        thr, brk = _pedals(a_cmd, speed, pv, thr_lv, a_thr, brk_lv, a_brk)
        # sideslip beyond what steady cornering needs means the rear is letting go: ease off the
        # pedals, as a driver would, to give the rear tires their lateral grip back
        if gains[G_SLIP_1] > 0.0:
            over = abs(np.arctan2(vy, max(vx, 0.5))) - gains[G_SLIP_0]
            if over > 0.0:
                f = max(1.0 - over / gains[G_SLIP_1], 0.0)
                thr *= f
                brk *= f
        out[b, 1] = thr
        out[b, 2] = brk


@njit(cache=True)
def _level_accel(speed, pv, table, j):
    return _interp(speed, pv, table[:, j])


@njit(cache=True)
def _pedals(a_cmd, speed, pv, thr_lv, a_thr, brk_lv, a_brk):
    """Throttle and brake that give net acceleration a_cmd at this speed (pedal maps inverted).

    a_thr[:, j] is the acceleration at throttle thr_lv[j] (thr_lv[0] = 0: coasting), a_brk[:, j]
    at brake brk_lv[j] (brk_lv[0] = 0); brake levels are used up to the strongest deceleration
    (beyond it the wheels lock). Between levels linear; beyond the range, the end level.
    """
    a0 = _level_accel(speed, pv, a_thr, 0)
    if a_cmd >= a0:
        prev_a, prev_p = a0, 0.0
        for j in range(1, thr_lv.shape[0]):
            aj = _level_accel(speed, pv, a_thr, j)
            if a_cmd <= aj and aj > prev_a:
                return prev_p + (thr_lv[j] - prev_p) * (a_cmd - prev_a) / (aj - prev_a), 0.0
            if aj > prev_a:
                prev_a, prev_p = aj, thr_lv[j]
        return prev_p, 0.0
    prev_a, prev_p = a0, 0.0
    for j in range(1, brk_lv.shape[0]):
        aj = _level_accel(speed, pv, a_brk, j)
        if aj >= prev_a:  # no more deceleration from more pedal: locking
            break
        if a_cmd >= aj:
            return 0.0, prev_p + (brk_lv[j] - prev_p) * (prev_a - a_cmd) / (prev_a - aj)
        prev_a, prev_p = aj, brk_lv[j]
    return 0.0, prev_p


@njit(cache=True)
def locate_batch(cx, cy, ds, length, px, py, s0, out_s):
    """Line arc length of each car from a starting guess (first call of a run)."""
    for b in range(px.shape[0]):
        out_s[b], _ = project_point(cx, cy, ds, length, px[b], py[b], s0[b])
