"""What the baseline driver learns about its car before driving: pedal and steering maps.

Both come from short batched runs of the vehicle model itself (net acceleration on a straight
per pedal level and speed; the steady road-wheel angle that holds a lateral acceleration at a
held speed), so a driver fits any `VehicleModel` without knowing its equations.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from promod._types import FloatArray
from promod.drivers._kernels import _pedals
from promod.errors import ModelError

THROTTLE_LEVELS = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
BRAKE_LEVELS = np.array([0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0])


def _columns(model) -> tuple[int, ...]:
    fields = tuple(model.state_fields)
    return tuple(fields.index(f) for f in ("x", "y", "yaw", "vx", "vy", "r"))


def pedal_maps(
    model, speeds: FloatArray, *, settle: float = 0.05, window: float = 0.1
) -> tuple[FloatArray, FloatArray]:
    """Net acceleration [m/s²] at each speed (nv,) for THROTTLE_LEVELS and BRAKE_LEVELS.

    Returns a_thr (nv, len(THROTTLE_LEVELS)) and a_brk (nv, len(BRAKE_LEVELS)); level 0 of both
    is coasting. Each car starts straight at its speed, holds its pedal `settle` s, then the mean
    acceleration over `window` s is taken.
    """
    speeds = np.asarray(speeds, dtype=float)
    nv, nt, nb = speeds.size, THROTTLE_LEVELS.size, BRAKE_LEVELS.size
    v0 = np.repeat(speeds, nt + nb)
    u = np.zeros((v0.size, 3))
    u[:, 1] = np.tile(np.concatenate([THROTTLE_LEVELS, np.zeros(nb)]), nv)
    u[:, 2] = np.tile(np.concatenate([np.zeros(nt), BRAKE_LEVELS]), nv)
    cols = _columns(model)
    n_settle = max(int(round(settle / model.dt)), 1)
    n_window = max(int(round(window / model.dt)), 1)
    state = np.ascontiguousarray(model.initial_state(v0, x=0.0 * v0, y=0.0 * v0, yaw=0.0 * v0))
    out = np.empty_like(state)
    model.advance_into(state, u, n_settle, out)
    va = np.hypot(out[:, cols[3]], out[:, cols[4]])
    model.advance_into(out.copy(), u, n_window, state)
    vb = np.hypot(state[:, cols[3]], state[:, cols[4]])
    acc = ((vb - va) / (n_window * model.dt)).reshape(nv, nt + nb)
    return acc[:, :nt].copy(), acc[:, nt:].copy()


@njit(cache=True)
def _hold_speed(state, delta, v_target, cols, ratio, ramp, pv, thr_lv, a_thr, brk_lv, a_brk, u):
    """Inputs for one control step: steering ramp·delta, pedals holding v_target."""
    for b in range(state.shape[0]):
        vx = state[b, cols[3]]
        vy = state[b, cols[4]]
        v = np.sqrt(vx * vx + vy * vy)
        u[b, 0] = ramp * delta[b] * ratio
        thr, brk = _pedals(3.0 * (v_target[b] - v), v, pv, thr_lv, a_thr, brk_lv, a_brk)
        u[b, 1] = thr
        u[b, 2] = brk


def steering_sweep(
    model,
    speeds: FloatArray,
    pedal: tuple[FloatArray, FloatArray, FloatArray],
    *,
    n_angles: int = 32,
    ay_guess: float = 25.0,
    duration: float = 4.0,
    control_hz: float = 100.0,
) -> tuple[FloatArray, FloatArray, np.ndarray]:
    """Steady lateral acceleration for a sweep of constant road-wheel angles at each speed.

    Each car holds a road-wheel angle (ramped in over 40 % of `duration`) and its speed (pedals
    from the pedal maps) for `duration` s. Angles are spaced geometrically from 0.1 to 3 times
    the kinematic angle for `ay_guess`, within the steering lock.

    Returns
    -------
    delta, ay : ndarray (nv, n_angles)
        Road-wheel angle [rad] and the lateral acceleration v·r held at the end [m/s²].
    steady : ndarray (nv, n_angles), bool
        Whether that point is a steady state: speed within 3 %, v·r within 3 % of the
        accelerometer, sideslip below 0.2 rad, state finite.
    """
    speeds = np.asarray(speeds, float)
    nv = speeds.size
    wb, ratio, mx = float(model.wheelbase), float(model.steering_ratio), float(model.max_steer)
    kin = np.arctan(wb * ay_guess / speeds**2)
    delta = np.minimum(kin[:, None] * np.geomspace(0.1, 3.0, n_angles)[None, :], mx)
    d = np.ascontiguousarray(delta.ravel())
    v_t = np.repeat(speeds, n_angles)
    fields = tuple(model.state_fields)
    cols = np.array(_columns(model), dtype=np.int64)
    iay = fields.index("ay") if "ay" in fields else -1
    n_sub = max(int(round(1.0 / (control_hz * model.dt))), 1)
    dt_ctl = n_sub * model.dt
    n_steps = int(round(duration / dt_ctl))
    n_ramp = max(int(round(0.4 * duration / dt_ctl)), 1)
    state = np.ascontiguousarray(model.initial_state(v_t, x=0.0 * v_t, y=0.0 * v_t, yaw=0.0 * v_t))
    out = np.empty_like(state)
    u = np.zeros((v_t.size, 3))
    pv, a_thr, a_brk = (np.ascontiguousarray(a, dtype=float) for a in pedal)
    beta_max = np.zeros(v_t.size)
    for k in range(n_steps):
        _hold_speed(
            state, d, v_t, cols, ratio, min(k / n_ramp, 1.0), pv, THROTTLE_LEVELS, a_thr, BRAKE_LEVELS, a_brk, u
        )
        model.advance_into(state, u, n_sub, out)
        state, out = out, state
        if k >= n_ramp:
            beta = np.abs(np.arctan2(state[:, cols[4]], np.maximum(state[:, cols[3]], 0.5)))
            np.maximum(beta_max, np.nan_to_num(beta, nan=np.inf), out=beta_max)
    with np.errstate(invalid="ignore"):
        v = np.hypot(state[:, cols[3]], state[:, cols[4]])
        ay = np.abs(state[:, cols[5]] * v)
        steady = np.all(np.isfinite(state), axis=1) & (np.abs(v - v_t) <= 0.03 * v_t) & (beta_max < 0.2)
        if iay >= 0:
            steady &= np.abs(np.abs(state[:, iay]) - ay) <= 0.03 * np.maximum(ay, 1.0)
    return delta, ay.reshape(nv, n_angles), steady.reshape(nv, n_angles)


def steering_table(
    delta: FloatArray, ay: FloatArray, steady: np.ndarray, ay_grid: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Invert a sweep into δ(v, a_y) on `ay_grid`, and each speed's steady lateral capacity.

    Per speed the steady points up to the largest held a_y form a rising curve a_y(δ); it is
    inverted by interpolation; beyond the capacity the angle stays at the capacity's (more lock
    would only scrub the front tires). Rows without steady points fall back to the neighbour row.

    Returns table (nv, na) [rad] and capacity (nv,) [m/s²].
    """
    nv = delta.shape[0]
    table = np.full((nv, ay_grid.size), np.nan)
    capacity = np.full(nv, np.nan)
    for i in range(nv):
        ok = np.flatnonzero(steady[i])
        if ok.size < 2:
            continue
        j_peak = ok[np.argmax(ay[i, ok])]
        ok = ok[ok <= j_peak]
        d_i = np.concatenate([[0.0], delta[i, ok]])
        a_i = np.maximum.accumulate(np.concatenate([[0.0], ay[i, ok]]))
        a_i = a_i + 1e-9 * np.arange(a_i.size)  # strictly rising for np.interp
        table[i] = np.interp(ay_grid, a_i, d_i)  # beyond the peak: np.interp holds the last δ
        capacity[i] = ay[i, j_peak]
    for i in range(nv):  # fill rows that could not be identified from the nearest good row
        if np.isnan(capacity[i]):
            good = np.flatnonzero(np.isfinite(capacity))
            if good.size == 0:
                raise ModelError("steering sweep found no steady state at any speed; the vehicle preset cannot corner")
            k = good[np.argmin(np.abs(good - i))]
            table[i], capacity[i] = table[k], capacity[k]
    return table, capacity
