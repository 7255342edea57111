"""Compiled bookkeeping of the closed loop: one call per control step for the whole batch.

After the vehicle model has advanced every car, `update` records the control-step sample (state
and the action taken from it), accepts the new state, tracks each car in Frenet coordinates from
its previous s, counts laps, and classifies failures. Arrays and floats in, buffers written, the
number of cars still driving returned; no allocation, no raise.
"""

import numpy as np
from numba import njit

from promod.track.frenet import eval_line, interp_knots, project_point

# rows of the per-car float buffer `fcar` (each row contiguous, shape (B,))
F_S, F_N, F_PROG, F_LAP_T0, F_STALL, F_FAIL_S = 0, 1, 2, 3, 4, 5
N_FCAR = 6
# rows of the per-car int buffer `icar`
I_LAP, I_FAIL, I_LAST = 0, 1, 2
N_ICAR = 3
# state columns looked up by name (-1: the model has no such field)
K_X, K_Y, K_YAW, K_VX, K_VY, K_R, K_AX, K_AY, K_GEAR = range(9)
# entries of the criteria vector
C_MARGIN, C_BETA, C_SPIN_V, C_STALL_V, C_STALL_T, C_MAX_LAP = range(6)
# trace rows, in promod.sim.results.TRACE_FIELDS order
(T_T, T_S, T_N, T_X, T_Y, T_PSI, T_VX, T_VY, T_R, T_AX, T_AY, T_STEER, T_THROTTLE, T_BRAKE, T_GEAR, T_BETA) = range(16)
N_TRACE = 16
# failure codes, as promod.sim.results.Failure
OFF_TRACK, SPIN, STALL, NUMERICAL, TIMEOUT = 1, 2, 3, 4, 5


@njit(cache=True)
def _field(state, b, col):
    return state[b, col] if col >= 0 else np.nan


@njit(cache=True)
def record(k, t, state, inputs, idx, fcar, active, trace):
    """Write sample k (state at time t and the inputs chosen from it) for every active car."""
    for b in range(state.shape[0]):
        if not active[b]:
            continue
        vx = state[b, idx[K_VX]]
        vy = state[b, idx[K_VY]]
        trace[T_T, b, k] = t
        trace[T_S, b, k] = fcar[F_S, b]
        trace[T_N, b, k] = fcar[F_N, b]
        trace[T_X, b, k] = state[b, idx[K_X]]
        trace[T_Y, b, k] = state[b, idx[K_Y]]
        trace[T_PSI, b, k] = state[b, idx[K_YAW]]
        trace[T_VX, b, k] = vx
        trace[T_VY, b, k] = vy
        trace[T_R, b, k] = state[b, idx[K_R]]
        trace[T_AX, b, k] = _field(state, b, idx[K_AX])
        trace[T_AY, b, k] = _field(state, b, idx[K_AY])
        trace[T_STEER, b, k] = inputs[b, 0]
        trace[T_THROTTLE, b, k] = inputs[b, 1]
        trace[T_BRAKE, b, k] = inputs[b, 2]
        trace[T_GEAR, b, k] = _field(state, b, idx[K_GEAR])
        trace[T_BETA, b, k] = np.arctan2(vy, vx)


@njit(cache=True)
def update(
    k,
    t_next,
    dt,
    state,
    new_state,
    inputs,
    idx,
    cx,
    cy,
    ds,
    length,
    w_left,
    w_right,
    crit,
    n_laps,
    fcar,
    icar,
    active,
    lap_end_t,
    lap_first,
    trace,
):
    """Record sample k, accept the states at t_next = t_k + dt, track, count laps, detect failures.

    Returns the number of cars still driving. A car that fails or finishes its last lap is made
    inactive and keeps its last state (later calls skip it).
    """
    record(k, t_next - dt, state, inputs, idx, fcar, active, trace)
    n_state = state.shape[1]
    n_active = 0
    for b in range(state.shape[0]):
        if not active[b]:
            continue
        icar[I_LAST, b] = k
        finite = True
        for j in range(n_state):
            if not np.isfinite(new_state[b, j]):
                finite = False
                break
        if not finite:
            icar[I_FAIL, b] = NUMERICAL
            fcar[F_FAIL_S, b] = fcar[F_S, b]
            active[b] = False
            continue
        for j in range(n_state):
            state[b, j] = new_state[b, j]
        vx = state[b, idx[K_VX]]
        vy = state[b, idx[K_VY]]
        yaw = state[b, idx[K_YAW]]
        s_old = fcar[F_S, b]
        s_new, n_new = project_point(cx, cy, ds, length, state[b, idx[K_X]], state[b, idx[K_Y]], s_old + vx * dt)
        d = s_new - s_old
        d = (d + 0.5 * length) % length - 0.5 * length
        prog_old = fcar[F_PROG, b]
        prog = prog_old + d
        fcar[F_S, b] = s_new
        fcar[F_N, b] = n_new
        fcar[F_PROG, b] = prog
        # lap counting: the line is crossed when progress passes a multiple of the lap length
        lap = icar[I_LAP, b]
        target = (lap + 1) * length
        if prog >= target and d > 0.0:
            t_cross = t_next - dt + dt * (target - prog_old) / d
            lap_end_t[b, lap] = t_cross
            lap += 1
            icar[I_LAP, b] = lap
            lap_first[b, lap] = k + 1
            fcar[F_LAP_T0, b] = t_cross
            if lap >= n_laps:
                active[b] = False
                continue
        # failures, in order of precedence
        fail = 0
        wl = interp_knots(w_left, ds, length, s_new)
        wr = interp_knots(w_right, ds, length, s_new)
        speed = np.sqrt(vx * vx + vy * vy)
        if n_new > wl + crit[C_MARGIN] or n_new < -(wr + crit[C_MARGIN]):
            fail = OFF_TRACK
        elif speed > crit[C_SPIN_V]:
            _, _, tx, ty, _, _ = eval_line(cx, cy, ds, length, s_new)
            if abs(np.arctan2(vy, vx)) > crit[C_BETA] or np.cos(yaw) * tx + np.sin(yaw) * ty < 0.0:
                fail = SPIN
        if fail == 0:
            if speed < crit[C_STALL_V]:
                fcar[F_STALL, b] += dt
                if fcar[F_STALL, b] >= crit[C_STALL_T]:
                    fail = STALL
            else:
                fcar[F_STALL, b] = 0.0
            if fail == 0 and t_next - fcar[F_LAP_T0, b] > crit[C_MAX_LAP]:
                fail = TIMEOUT
        if fail != 0:
            icar[I_FAIL, b] = fail
            fcar[F_FAIL_S, b] = s_new
            active[b] = False
            continue
        n_active += 1
    return n_active


@njit(cache=True)
def project_many(cx, cy, ds, length, px, py, s0, out_s, out_n):
    """project_point over cars (the start of a run)."""
    for b in range(px.shape[0]):
        out_s[b], out_n[b] = project_point(cx, cy, ds, length, px[b], py[b], s0[b])
