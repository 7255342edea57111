"""Compiled control laws of the drivers: the steering law they share, and the baseline's.

One copy of the lateral law (`steer_law`: curvature feedback in the distance domain through the
car's steady-state steering map, with yaw-rate damping) serves the baseline (`act_batch`) and the
reference drivers (`_reference_kernels.py`), so a fix reaches both. Arguments are arrays, floats
and named tuples of them (`Line`, `Maps`, `Memory`); nothing allocates or raises.
"""

from typing import NamedTuple

import numpy as np
from numba import njit, typeof

from promod.track.frenet import eval_line, project_point
from promod.track.frenet import interp_knots as _interp_periodic

# gains vector entries
(
    G_T_PREVIEW,
    G_L_MIN,
    G_ZETA,
    G_T_LEAD,
    G_K_INT,
    G_INT_MAX,
    G_K_YAW,
    G_T_SPEED,
    G_K_SPEED,
    G_RATIO,
    G_MAX_STEER,
    G_T_PRED,
    G_SLIP_0,
    G_SLIP_1,
    G_WB,
) = range(15)
N_GAINS = 15
# state columns
C_X, C_Y, C_YAW, C_VX, C_VY, C_R = range(6)


class Line(NamedTuple):
    """The line a driver follows, as its kernels read it (`Circuit` spline of the line)."""

    cx: np.ndarray  # (4, M) cubic coefficients of x per knot interval
    cy: np.ndarray  # (4, M) of y
    ds: float  # knot spacing [m]
    length: float  # [m]
    kappa: np.ndarray  # (M,) curvature at the knots [1/m], > 0 turning left


class Maps(NamedTuple):
    """A car's steering and pedal maps as the kernels read them (`baseline.CarMaps`)."""

    steer_speeds: np.ndarray  # (ns,) [m/s]
    steer_ay: np.ndarray  # (na,) [m/s²]
    steer: np.ndarray  # (ns, na) steady road-wheel angle [rad]
    pedal_speeds: np.ndarray  # (nv,) [m/s]
    throttle_levels: np.ndarray  # (lt,) throttle positions, [0] = 0
    a_throttle: np.ndarray  # (nv, lt) net acceleration [m/s²]
    brake_levels: np.ndarray  # (lb,) brake positions, [0] = 0
    a_brake: np.ndarray  # (nv, lb) [m/s²]


class Profile(NamedTuple):
    """The baseline's speed profile on its line, at the line's knots."""

    v: np.ndarray  # (M,) [m/s]
    ax: np.ndarray  # (M,) [m/s²]


class Memory(NamedTuple):
    """The baseline's per-car memory, shape (B,) each."""

    s_line: np.ndarray  # arc length on the line [m]; NaN: locate the car first
    e_int: np.ndarray  # the lateral error's clamped integral


class Specialised:
    """A compiled kernel called without dispatch, for the argument types of its first call.

    A numba dispatcher types every argument at every call, and a named tuple costs it ~5 µs (an
    array a fraction of that): for one car, more than the control law itself. The first call
    compiles (or loads) the kernel for its arguments' types; later calls go to that entry point
    when the state (the one argument from outside the driver) is a C-ordered float64 matrix, as
    the simulator's is, and through the dispatcher otherwise. Under NUMBA_DISABLE_JIT: the function.
    """

    def __init__(self, kernel) -> None:
        self.kernel = kernel
        self._entry = None

    def __call__(self, state, *args):
        if not (state.dtype == np.float64 and state.ndim == 2 and state.flags.c_contiguous):
            return self.kernel(state, *args)
        if self._entry is None:
            kernel = self.kernel
            if not hasattr(kernel, "overloads"):  # NUMBA_DISABLE_JIT: a plain function
                self._entry = kernel
            else:
                sig = tuple(typeof(a) for a in (state, *args))
                kernel.compile(sig)
                self._entry = kernel.overloads[sig].entry_point
        return self._entry(state, *args)


def kernel_line(line) -> Line:
    """The `Line` of a line given as a `Circuit` (`lines.line_as_circuit`)."""
    kappa = np.ascontiguousarray(line.curvature, dtype=float)
    return Line(line.cx, line.cy, float(line.ds), float(line.length), kappa)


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
    ok = (
        np.isfinite(x)
        and np.isfinite(y)
        and np.isfinite(yaw)
        and np.isfinite(vx)
        and np.isfinite(vy)
        and np.isfinite(r)
    )
    return x, y, yaw, vx, vy, r, ok


@njit(cache=True)
def course_error(line, s, yaw, vx, vy):
    """Angle [rad] of the car's course (heading + sideslip) to the line's tangent at s."""
    _, _, tx, ty, _, _ = eval_line(line.cx, line.cy, line.ds, line.length, s)
    dpsi = yaw + np.arctan2(vy, max(vx, 0.5)) - np.arctan2(ty, tx)
    return (dpsi + np.pi) % (2.0 * np.pi) - np.pi


@njit(cache=True)
def kappa_at(line, s):
    """The line's curvature [1/m] at s (wrapped)."""
    return _interp_periodic(line.kappa, line.ds, line.length, s)


@njit(cache=True)
def feedforward(line, at, lp):
    """The line's curvature [1/m] around `at`: the mean at at − L/4, at and at + L/4."""
    return (kappa_at(line, at - 0.25 * lp) + kappa_at(line, at) + kappa_at(line, at + 0.25 * lp)) / 3.0


@njit(cache=True)
def predict_errors(e, dpsi, r, v, kappa_here, tau):
    """Lateral [m] and course [rad] errors tau [s] ahead, the course turning at the yaw rate r
    (the path lags the yaw by the sideslip build-up; predicting with r puts that lead back)."""
    dpsi_p = dpsi + tau * (r - v * kappa_here)
    return e + v * tau * np.sin(0.5 * (dpsi + dpsi_p)), dpsi_p


@njit(cache=True)
def integrate(ei, e, v, dt, lp, lim):
    """The lateral error's integral in the distance domain (∫ e/L² ds), clamped to ±lim."""
    ei += e * v * dt / (lp * lp)
    return min(max(ei, -lim), lim)


@njit(cache=True)
def steer_law(k_ff, e_p, dpsi_p, ei, r, v, lp, maps, zeta, k_int, k_yaw, wb, max_steer):
    """Road-wheel angle [rad] for predicted errors e_p [m], dpsi_p [rad] at speed v ≥ 1 m/s.

    The curvature command k = k_ff − e_p/L² − 2ζ·sin(dpsi_p)/L − k_int·ei becomes an angle
    through the car's steady-state steering map; below the map's lowest speed it is read at
    that speed with the same curvature (the car there turns kinematically: curvature, not
    lateral acceleration, follows δ). Yaw-rate damping toward v·k with a dimensionless loop
    gain: the plant's dδ/dκ is slope·v², slope = ∂δ/∂a_y, with the kinematic wb/v² as a floor
    (beyond the car's grip the map is flat, and countersteer still needs a yaw-rate lever).
    Clamped to ±max_steer.
    """
    k_cmd = k_ff - e_p / (lp * lp) - 2.0 * zeta * np.sin(dpsi_p) / lp - k_int * ei
    sv, sa, tab = maps.steer_speeds, maps.steer_ay, maps.steer
    vm = max(v, sv[0])
    ay_cmd = vm * vm * k_cmd
    a_abs = abs(ay_cmd)
    delta = _steer_map(vm, a_abs, sv, sa, tab)
    if ay_cmd < 0.0:
        delta = -delta
    a_lo = max(a_abs - 0.5, 0.0)
    slope = (_steer_map(vm, a_abs + 0.5, sv, sa, tab) - _steer_map(vm, a_lo, sv, sa, tab)) / (a_abs + 0.5 - a_lo)
    slope = max(slope, wb / (vm * vm))
    delta += k_yaw * slope * vm * vm * (k_cmd - r / v)
    return min(max(delta, -max_steer), max_steer)


@njit(cache=True)
def slip_factor(vx, vy, slip_0, slip_1):
    """Share [0, 1] of the pedals left when the sideslip exceeds what steady cornering needs
    (slip_0 [rad]): the rear is letting go, and easing off gives it its lateral grip back;
    zero at slip_0 + slip_1 (slip_1 = 0: off)."""
    if slip_1 <= 0.0:
        return 1.0
    over = abs(np.arctan2(vy, max(vx, 0.5))) - slip_0
    return max(1.0 - over / slip_1, 0.0) if over > 0.0 else 1.0


@njit(cache=True)
def act_batch(state, dt, cols, line, maps, profile, gains, mem, out):
    """The baseline's inputs for every car into out (B, 3): steering-wheel angle [rad], throttle, brake.

    Lateral. Each car is tracked on the line (its own arc length). The lateral error e and the
    course-angle error are predicted `G_T_PRED` seconds ahead, with the course turning at the
    measured yaw rate (the path lags the yaw by the sideslip build-up, ~0.2 s on this car at
    speed); the line's curvature a little ahead (`G_T_LEAD`) is the feedforward, and
    `steer_law` closes e'' = -e/L² - 2ζe'/L with preview L = max(L_min, T·v), so the error
    settles over about one preview length at any speed; the clamped integral of the current
    error removes the offset understeer leaves.
    Longitudinal. The acceleration that reaches the profile's speed one preview ahead,
    a = (v_ref(s + Δs)² − v²)/(2Δs), turned into pedal positions by the car's pedal maps; both
    pedals ease off when the sideslip shows the rear letting go.

    state is (B, n_state) with x, y, yaw, vx, vy, r at `cols`; `mem` holds each car's place on
    the line and its integral (a NaN place: a car not driving, which gets full brake).
    """
    s_line, e_int = mem.s_line, mem.e_int
    for b in range(state.shape[0]):
        x, y, yaw, vx, vy, r, ok = read_car(state, b, cols)
        if not (ok and np.isfinite(s_line[b])):
            out[b, 0] = 0.0
            out[b, 1] = 0.0
            out[b, 2] = 1.0
            continue
        speed = np.sqrt(vx * vx + vy * vy)
        v = max(speed, 1.0)
        s, e = project_point(line.cx, line.cy, line.ds, line.length, x, y, s_line[b] + vx * dt)
        s_line[b] = s
        dpsi = course_error(line, s, yaw, vx, vy)
        # lateral: the line's curvature a little ahead, errors predicted G_T_PRED ahead
        lp = max(gains[G_L_MIN], gains[G_T_PREVIEW] * v)
        k_ff = feedforward(line, s + gains[G_T_LEAD] * v, lp)
        ei = integrate(e_int[b], e, v, dt, lp, gains[G_INT_MAX])
        e_int[b] = ei
        e_p, dpsi_p = predict_errors(e, dpsi, r, v, kappa_at(line, s), gains[G_T_PRED])
        delta = steer_law(
            k_ff,
            e_p,
            dpsi_p,
            ei,
            r,
            v,
            lp,
            maps,
            gains[G_ZETA],
            gains[G_K_INT],
            gains[G_K_YAW],
            gains[G_WB],
            gains[G_MAX_STEER],
        )
        out[b, 0] = delta * gains[G_RATIO]
        # longitudinal: the acceleration that reaches the profile's speed one preview ahead
        dsp = max(gains[G_T_SPEED] * v, 2.0)
        vt = _interp_periodic(profile.v, line.ds, line.length, s + dsp)
        a_cmd = (vt * vt - speed * speed) / (2.0 * dsp)
        a_cmd += gains[G_K_SPEED] * _interp_periodic(profile.ax, line.ds, line.length, s + dsp)
        thr, brk = pedals(a_cmd, speed, maps)
        f = slip_factor(vx, vy, gains[G_SLIP_0], gains[G_SLIP_1])
        out[b, 1] = thr * f
        out[b, 2] = brk * f


@njit(cache=True)
def pedals(a_cmd, speed, maps):
    """Throttle and brake [0, 1] that give net acceleration a_cmd at this speed (`_pedals`)."""
    return _pedals(
        a_cmd, speed, maps.pedal_speeds, maps.throttle_levels, maps.a_throttle, maps.brake_levels, maps.a_brake
    )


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
