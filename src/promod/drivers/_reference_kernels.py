"""Compiled control law of the reference drivers (virtual professionals), for a batch of cars.

A human in front of the steering law of `drivers/_kernels.py`: a two-point preview model
(Salvucci & Gray 2004) whose internal model of the car bridges its own delay, a speed controller
within the car's combined limit, this lap's per-corner targets, and motor output with rate
limits, signal-dependent noise, a delay line and a neuromuscular lag (`act_batch` tells how).
"""

from typing import NamedTuple

import numpy as np
from numba import njit

from promod.drivers._kernels import (
    _interp_periodic,
    _steer_map,
    course_error,
    feedforward,
    integrate,
    kappa_at,
    pedals,
    predict_errors,
    read_car,
    slip_factor,
    steer_law,
)
from promod.track.frenet import eval_line, project_point

# gains vector entries
(
    G_T_NEAR,
    G_L_MIN,
    G_ZETA,
    G_T_FAR,
    G_K_INT,
    G_INT_MAX,
    G_K_YAW,
    G_T_SPEED,
    G_RATIO,
    G_MAX_STEER,
    G_T_PRED,
    G_SLIP_0,
    G_SLIP_1,
    G_WB,
    G_DELAY_STEPS,
    G_LAG_STEER,
    G_LAG_PEDAL,
    G_NOISE_A,
    G_NOISE_STEER,
    G_NOISE_STEER_0,
    G_NOISE_PEDAL,
    G_THR_RATE,
    G_BRK_RELEASE,
    G_T_YAW,
    G_P_ACCEL,
    G_P_BRAKE,
    G_CLAMP_R0,
) = range(27)
N_GAINS = 27
# per-corner geometry entries (local coordinates from the corner's start, m)
(K_START, K_LEN, K_BRAKE, K_APEX, K_EXIT, K_LAT_H1, K_LAT_H2, K_V_H1, K_V_H2) = range(9)
N_GEO = 9
# per-car, per-lap, per-corner draws
F_APEX, F_BRAKE, F_THROTTLE, F_VSCALE, F_ENTRY, F_EXIT_N = range(6)
N_FIELDS = 6
N_BUF = 64  # delay buffer length (steps): 0.32 s at 200 Hz
#: Channels of the delay line: steering-wheel angle, throttle, brake, road-wheel angle.
N_CHANNELS = 4


class Corners(NamedTuple):
    """This lap's targets per corner, as the kernel reads them (`ReferenceDriver._corner_tables`)."""

    dom: np.ndarray  # (M,) int64: the corner owning each knot of the line, −1 none
    geo: np.ndarray  # (n_corners, N_GEO) corner geometry, K_* entries
    par: np.ndarray  # (B, 2, n_corners, N_FIELDS) per-car draws of two laps, F_* entries


class Memory(NamedTuple):
    """Per-car memory of the reference law (B cars)."""

    s_line: np.ndarray  # (B,) arc length on the line [m]
    prog: np.ndarray  # (B,) unwrapped progress along the line [m]
    e_int: np.ndarray  # (B,) the lateral error's clamped integral
    init: np.ndarray  # (B,) int64; 0: locate the car and fill its delay line at the next call
    cmd: np.ndarray  # (B, 3) the rate-limited command
    nz: np.ndarray  # (B, 3) the motor-noise filter's state
    buf: np.ndarray  # (B, N_BUF, N_CHANNELS) the delay line
    pos: np.ndarray  # (1,) int64: the delay line's write index


@njit(cache=True)
def _corner(s, prog, line, corners):
    """Corner index c owning line position s (−1: none), its lap slot and the local u [m]."""
    dom, geo, ds, length = corners.dom, corners.geo, line.ds, line.length
    m = dom.shape[0]
    i = int((s - length * np.floor(s / length)) / ds) % m
    c = dom[i]
    if c < 0:
        return -1, 0, 0.0
    start = geo[c, K_START]
    u = s - start
    u -= length * np.floor(u / length)
    lap_c = int(np.floor((prog - start) / length)) + 1
    slot = lap_c % 2
    if slot < 0:
        slot += 2
    return c, slot, u


@njit(cache=True)
def _bump(u, centre, h1, h2):
    """Raised cosine of height 1 at `centre`, half widths h1 before and h2 after; and d/du."""
    d = u - centre
    h = h1 if d < 0.0 else h2
    if h <= 0.0 or abs(d) >= h:
        return 0.0, 0.0
    x = np.pi * d / h
    return 0.5 * (1.0 + np.cos(x)), -0.5 * np.sin(x) * np.pi / h


@njit(cache=True)
def warp(s, prog, line, corners, b):
    """Where on the persona's profile this lap's target at s is read, and the speed factor.

    Within corner c the map is piecewise linear through (0→0, brake−Δb→brake, apex→apex,
    exit−Δt→exit, len→len): Δb > 0 brakes earlier (and gentler), Δt > 0 opens the throttle
    earlier. Returns (s', factor) with factor = 1 + vscale·bump around the apex.
    """
    c, slot, u = _corner(s, prog, line, corners)
    if c < 0:
        return s, 1.0
    g, par = corners.geo[c], corners.par
    q1 = g[K_BRAKE] - par[b, slot, c, F_BRAKE]
    q2 = g[K_APEX]
    q3 = g[K_EXIT] - par[b, slot, c, F_THROTTLE]
    q4 = g[K_LEN]
    if u < q1:
        phi = u * g[K_BRAKE] / q1
    elif u < q2:
        phi = g[K_BRAKE] + (u - q1) * (g[K_APEX] - g[K_BRAKE]) / (q2 - q1)
    elif u < q3:
        phi = g[K_APEX] + (u - q2) * (g[K_EXIT] - g[K_APEX]) / (q3 - q2)
    else:
        phi = g[K_EXIT] + (u - q3) * (q4 - g[K_EXIT]) / (q4 - q3)
    w, _ = _bump(u, g[K_APEX], g[K_V_H1], g[K_V_H2])
    return g[K_START] + phi, 1.0 + par[b, slot, c, F_VSCALE] * w


@njit(cache=True)
def target_offset(s, prog, line, corners, b):
    """This lap's lateral target relative to the persona's line at s [m], and its slope d/ds.

    Three raised cosines per corner: the apex offset (half widths K_LAT_H1, K_LAT_H2), the
    turn-in offset at the brake point and the exit offset at the exit point, each of the last two
    reaching to the apex and to the corner's end, so the lap's line is continuous.
    """
    c, slot, u = _corner(s, prog, line, corners)
    if c < 0:
        return 0.0, 0.0
    g, par = corners.geo[c], corners.par
    w, dw = _bump(u, g[K_APEX], g[K_LAT_H1], g[K_LAT_H2])
    a = par[b, slot, c, F_APEX]
    off, slope = a * w, a * dw
    a = par[b, slot, c, F_ENTRY]
    if a != 0.0:
        w, dw = _bump(u, g[K_BRAKE], g[K_BRAKE], g[K_APEX] - g[K_BRAKE])
        off, slope = off + a * w, slope + a * dw
    a = par[b, slot, c, F_EXIT_N]
    if a != 0.0:
        w, dw = _bump(u, g[K_EXIT], g[K_EXIT] - g[K_APEX], g[K_LEN] - g[K_EXIT])
        off, slope = off + a * w, slope + a * dw
    return off, slope


@njit(cache=True)
def _ay_of_delta(v, delta, sv, sa, steer_tab):
    """Steady lateral acceleration [m/s²] the road-wheel angle delta ≥ 0 holds at speed v
    (the steering map inverted by bisection; beyond the car's capacity, the capacity)."""
    lo, hi = 0.0, sa[sa.shape[0] - 1]
    d_max = _steer_map(v, hi, sv, sa, steer_tab)  # the map is flat beyond the capacity
    if delta >= d_max:
        delta = d_max - 1e-9
    for _ in range(12):
        mid = 0.5 * (lo + hi)
        if _steer_map(v, mid, sv, sa, steer_tab) < delta:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


@njit(cache=True)
def _yaw_of_delta(v, delta, sv, sa, steer_tab):
    """Steady yaw rate [rad/s] of road-wheel angle delta at speed v (internal model).

    Below the map's lowest speed the path curvature the angle holds there is kept (the car
    turns kinematically at walking pace: curvature, not lateral acceleration, follows δ).
    """
    vm = max(v, sv[0])
    k = _ay_of_delta(vm, abs(delta), sv, sa, steer_tab) / (vm * vm)
    return v * k if delta >= 0.0 else -v * k


@njit(cache=True)
def _combined_clamp(a_cmd, v, ay, env, gains):
    """a_cmd [m/s²] held within the car's combined limit at lateral acceleration ay.

    env rows: v, ay_max, ax_max, ax_min on the envelope's speed grid. Braking is held within the
    superellipse share (1 − r^p_b)^(1/p_b) of the braking limit, r = ay/ay_max; the throttle is
    free below r0 = G_CLAMP_R0 and held within the share of the accelerating limit over the rest,
    ((r − r0)/(1 − r0) in place of r, exponent p_a).
    """
    ev = env[0]
    k = ev.shape[0]
    i = 0
    while i < k - 2 and ev[i + 1] < v:
        i += 1
    w = min(max((v - ev[i]) / (ev[i + 1] - ev[i]), 0.0), 1.0)
    lat = env[1, i] + w * (env[1, i + 1] - env[1, i])
    acc = env[2, i] + w * (env[2, i + 1] - env[2, i])
    dec = env[3, i] + w * (env[3, i + 1] - env[3, i])
    ratio = min(ay / lat, 1.0) if lat > 0.0 else 1.0
    r0 = gains[G_CLAMP_R0]
    ratio_a = max(ratio - r0, 0.0) / (1.0 - r0)
    pa = gains[G_P_ACCEL]
    pb = gains[G_P_BRAKE]
    acc = max(acc, 0.0) * (1.0 - ratio_a**pa) ** (1.0 / pa)
    dec *= (1.0 - ratio**pb) ** (1.0 / pb)
    return min(max(a_cmd, -dec), acc)


@njit(cache=True)
def act_batch(state, dt, cols, line, maps, v_ref, env, corners, gains, noise, mem, out, aim):
    """Inputs for every car into out (B, 3): steering-wheel angle [rad], throttle, brake.

    Per car:

    - Perception and anticipation. Each car is tracked on the persona's line. The driver's
      internal model first predicts where the commands already issued but not yet at the wheels
      (delay line and lag) take the car: the road-wheel angle through the lag, the yaw rate
      towards the change in steady yaw rate those angles make (the car's measured steering map;
      incremental, so the model's bias, e.g. the extra yaw of a car braking into a corner,
      cancels), heading and lateral error integrated along. From that predicted state, the far
      point (`G_T_FAR` seconds ahead) gives the anticipatory part: the line's curvature there.
      The near point (L = max(L_min, T_near·v) ahead) gives the compensatory part: lateral and
      heading error to this lap's target line, predicted `G_T_PRED` further (the course turning
      at the felt yaw rate), with a clamped integral. Both go through the shared `steer_law`,
      whose yaw-rate damping (on the predicted yaw rate) stands for the vestibular cue.
    - Speed. The acceleration that reaches this lap's target one preview ahead, held within the
      car's combined (a_x, a_y) limit at the lateral acceleration the line asks for (throttle
      free below `G_CLAMP_R0` of the lateral limit), through the car's pedal maps; a sideslip
      beyond what steady cornering needs eases both pedals at once (a reflex, past the rate
      limits).
    - This lap's targets. Per corner and lap (`corners.par[b, slot, c, field]`, drawn by the
      Python face): a lateral apex offset (a raised-cosine bump around the apex), a brake-point
      and a throttle-point shift and a corner speed factor. The shifts warp s piecewise linearly
      within the corner's domain (start → brake point → apex → exit → end), so the braking curve
      keeps the apex speed but starts earlier or later (softer or harder), and the exit curve
      likewise. Corner c occupies [start_c, start_c + len_c) of the line's arc length; its lap
      slot at a car's unwrapped line progress p is (⌊(p − start_c)/L⌋ + 1) mod 2, so a corner's
      draw changes on the straight before it, never inside it.
    - Motor output. Commands pass a throttle-rise and brake-release rate limit, signal-dependent
      motor noise (std = floor + fraction·|command|, band-limited by an AR(1) filter), a pure
      delay of `G_DELAY_STEPS` control steps (sensory-motor delay; at most N_BUF − 1) and a
      first-order lag (neuromuscular).

    Parameters
    ----------
    state : (B, n_state), x, y, yaw, vx, vy, r at columns `cols` (int64, (6,))
    dt : float, s, the control period
    line : Line;  maps : Maps (`drivers/_kernels.py`)
    v_ref : (M,), m/s, the persona's speed profile at the line's knots
    env : (4, nv), the car's envelope rows v, ay_max, ax_max, ax_min
    corners : Corners;  gains : (N_GAINS,), G_* entries
    noise : (B, 3), white normals for this step
    mem : Memory, per-car memory (its delay line `buf` is (B, N_BUF, N_CHANNELS))
    out : (B, 3), written; also memory: the lagged output
    aim : (B, 3), written: where the driver aims this step, this lap's target at the car's place
        on the line (x, y [m], speed [m/s]); NaN for a car that is not driving
    """
    s_line, prog, e_int, init, cmd, nz, buf, pos = mem
    sv, sa, steer_tab = maps.steer_speeds, maps.steer_ay, maps.steer
    cx, cy, ds, length = line.cx, line.cy, line.ds, line.length
    n_delay = int(gains[G_DELAY_STEPS])
    if n_delay > N_BUF - 1:
        n_delay = N_BUF - 1
    p_w = pos[0]
    p_r = (p_w - n_delay) % N_BUF
    a_s = 1.0 - np.exp(-dt / max(gains[G_LAG_STEER], 1e-6))
    a_p = 1.0 - np.exp(-dt / max(gains[G_LAG_PEDAL], 1e-6))
    an = gains[G_NOISE_A]
    bn = np.sqrt(max(1.0 - an * an, 0.0))
    mx = gains[G_MAX_STEER]
    ratio = gains[G_RATIO]
    for b in range(state.shape[0]):
        x, y, yaw, vx, vy, r, ok = read_car(state, b, cols)
        if not (ok and np.isfinite(s_line[b])):
            out[b, 0] = 0.0
            out[b, 1] = 0.0
            out[b, 2] = 1.0
            aim[b, 0] = aim[b, 1] = aim[b, 2] = np.nan
            continue
        speed = np.sqrt(vx * vx + vy * vy)
        v = max(speed, 1.0)
        first = init[b] == 0
        s_old = s_line[b]
        s, e = project_point(cx, cy, ds, length, x, y, s_old if first else s_old + vx * dt)
        if first:
            prog[b] = s if s < 0.5 * length else s - length
        else:
            dmove = s - s_old
            dmove -= length * np.floor(dmove / length + 0.5)
            prog[b] += dmove
        s_line[b] = s
        pg = prog[b]
        # the aim: this lap's target line and speed where the car is now
        e_aim, _ = target_offset(s, pg, line, corners, b)
        xl, yl, tlx, tly, _, _ = eval_line(cx, cy, ds, length, s)
        tl = np.sqrt(tlx * tlx + tly * tly)
        aim[b, 0] = xl - e_aim * tly / tl
        aim[b, 1] = yl + e_aim * tlx / tl
        sw0, fac0 = warp(s, pg, line, corners, b)
        aim[b, 2] = _interp_periodic(v_ref, ds, length, sw0) * fac0
        dpsi = course_error(line, s, yaw, vx, vy)

        # ---- steering: far point (anticipation through the internal model) + near point
        tau = gains[G_T_PRED]
        lp = max(gains[G_L_MIN], gains[G_T_NEAR] * v)
        # internal model: where the commands already issued (delay line + lag) take the car
        # before the new one acts; the near-point law then acts on that predicted state
        r_p = r
        s_p = s
        e_pp = e
        dpsi_pp = dpsi
        if not first and n_delay > 0:
            # incremental: the model predicts only the change the pending commands make (so
            # its bias, e.g. the extra yaw of a car braking into a corner, cancels)
            w = out[b, 0] / ratio
            r_ss0 = _yaw_of_delta(v, w, sv, sa, steer_tab)
            t_yaw = max(gains[G_T_YAW], dt)
            for j in range(n_delay):
                w += a_s * (buf[b, (p_w - n_delay + j) % N_BUF, 3] - w)
                r_target = r + _yaw_of_delta(v, w, sv, sa, steer_tab) - r_ss0
                r_p += (dt / t_yaw) * (r_target - r_p)
                dpsi_pp += dt * (r_p - v * kappa_at(line, s_p))
                e_pp += dt * v * np.sin(dpsi_pp)
                s_p += dt * v
        k_ff = feedforward(line, s_p + gains[G_T_FAR] * v, lp)
        # errors to this lap's target line, predicted over the driver's horizon tau
        e_now, dpsi_p = predict_errors(e_pp, dpsi_pp, r_p, v, kappa_at(line, s_p), tau)
        et, det = target_offset(s_p + v * tau, pg + (s_p - s) + v * tau, line, corners, b)
        e_p = e_now - et
        dpsi_p -= np.arctan(det)
        ei = integrate(e_int[b], e_p, v, dt, lp, gains[G_INT_MAX])
        e_int[b] = ei
        # the shared law; yaw-rate damping on the internal model's yaw rate (vestibular cue)
        delta = steer_law(
            k_ff, e_p, dpsi_p, ei, r_p, v, lp, maps, gains[G_ZETA], gains[G_K_INT], gains[G_K_YAW], gains[G_WB], mx
        )

        # ---- speed: this lap's target one preview ahead
        dsp = max(gains[G_T_SPEED] * v, 2.0)
        sw, fac = warp(s + dsp, pg + dsp, line, corners, b)
        vt = _interp_periodic(v_ref, ds, length, sw) * fac
        a_cmd = (vt * vt - speed * speed) / (2.0 * dsp)
        # within the car's combined limit at the lateral acceleration its path asks for now
        a_cmd = _combined_clamp(a_cmd, v, v * v * abs(kappa_at(line, s)), env, gains)
        thr, brk = pedals(a_cmd, speed, maps)
        # the rear letting go: ease both pedals, a reflex that bypasses the rate limits below
        f_slip = slip_factor(vx, vy, gains[G_SLIP_0], gains[G_SLIP_1])

        # ---- motor output: rate limits, signal-dependent noise, delay, neuromuscular lag
        sw_cmd = delta * ratio
        if first:
            cmd[b, 0] = sw_cmd
            cmd[b, 1] = thr
            cmd[b, 2] = brk
            for k in range(3):
                nz[b, k] = 0.0
        else:
            cmd[b, 0] = sw_cmd
            up = gains[G_THR_RATE] * dt
            cmd[b, 1] = min(thr, cmd[b, 1] + up)
            down = gains[G_BRK_RELEASE] * dt
            cmd[b, 2] = max(brk, cmd[b, 2] - down)
        for k in range(3):
            nz[b, k] = an * nz[b, k] + bn * noise[b, k]
        u0 = cmd[b, 0] + (gains[G_NOISE_STEER_0] * ratio + gains[G_NOISE_STEER] * abs(cmd[b, 0])) * nz[b, 0]
        u1 = f_slip * cmd[b, 1] * (1.0 + gains[G_NOISE_PEDAL] * nz[b, 1])
        u2 = f_slip * cmd[b, 2] * (1.0 + gains[G_NOISE_PEDAL] * nz[b, 2])
        u1 = min(max(u1, 0.0), 1.0)
        u2 = min(max(u2, 0.0), 1.0)
        if first:
            for j in range(N_BUF):
                buf[b, j, 0] = u0
                buf[b, j, 1] = u1
                buf[b, j, 2] = u2
                buf[b, j, 3] = u0 / ratio
            out[b, 0] = u0
            out[b, 1] = u1
            out[b, 2] = u2
            init[b] = 1
        else:
            buf[b, p_w, 0] = u0
            buf[b, p_w, 1] = u1
            buf[b, p_w, 2] = u2
            buf[b, p_w, 3] = u0 / ratio
            out[b, 0] += a_s * (buf[b, p_r, 0] - out[b, 0])
            out[b, 1] += a_p * (buf[b, p_r, 1] - out[b, 1])
            out[b, 2] += a_p * (buf[b, p_r, 2] - out[b, 2])
        lim_sw = mx * ratio
        out[b, 0] = min(max(out[b, 0], -lim_sw), lim_sw)
        out[b, 1] = min(max(out[b, 1], 0.0), 1.0)
        out[b, 2] = min(max(out[b, 2], 0.0), 1.0)
    pos[0] = (p_w + 1) % N_BUF
