"""Standard closed-loop manoeuvres that measure a car's limits by driving its model.

Open loop: a constant-speed steer ramp (ISO 4138), braking at the best constant pedal, a top-speed
run; path following (`follow_path`): the cornering limit on a tightening spiral, the speed held
on a circle at full power, braking in a turn. They work on any `VehicleModel` that names "vx",
"vy", "ax", "ay", and check the envelope (`promod.lapsim.envelope`) against the time-stepping model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from promod._types import FloatArray
from promod.errors import ConfigError
from promod.vehicle.protocol import VehicleModel

__all__ = [
    "BrakingResult",
    "PathRun",
    "TurnBrakingResult",
    "braking_in_turn",
    "braking_test",
    "cornering_limit",
    "follow_path",
    "full_throttle_circle",
    "steer_ramp",
    "top_speed_run",
]

#: Braking slip ratio magnitude counted as a locking wheel (the tires peak near 0.1).
LOCK_SLIP = 0.2


def _control_steps(model: VehicleModel, control_dt: float) -> int:
    return max(1, round(control_dt / model.dt))


def steer_ramp(
    model: VehicleModel,
    speeds: FloatArray,
    *,
    duration: float = 20.0,
    rate: float = 0.3,
    control_dt: float = 0.01,
    window: float = 0.5,
    speed_tol: float = 0.01,
) -> FloatArray:
    """Largest quasi-steady lateral acceleration [m/s²] at each constant speed (ISO 4138 ramp).

    Each car starts straight at its speed; the road-wheel angle rises at `rate`/v [rad/s] while
    a PI throttle holds the speed. The result is the largest `window`-second mean of the
    body-frame ay over the time the speed is within `speed_tol` (relative) of its target.

    speeds : shape (B,), m/s. Returns shape (B,), m/s².
    """
    v0 = np.asarray(speeds, dtype=np.float64)
    f = model.state_fields
    vx, ay = f.index("vx"), f.index("ay")
    n = _control_steps(model, control_dt)
    t_step = n * model.dt
    state = model.initial_state(v0)
    inputs = np.zeros((v0.size, 3))
    integ = np.zeros(v0.size)
    steps = int(duration / t_step)
    ay_rec = np.empty((steps, v0.size))
    ok_rec = np.empty((steps, v0.size), dtype=bool)
    for k in range(steps):
        err = v0 - state[:, vx]
        integ += err * t_step
        inputs[:, 0] = model.steering_ratio * rate / np.maximum(v0, 1.0) * k * t_step
        inputs[:, 1] = np.clip(0.3 + 0.5 * err + 0.5 * integ, 0.0, 1.0)
        state = model.advance(state, inputs, n)
        ay_rec[k] = state[:, ay]
        ok_rec[k] = np.abs(state[:, vx] - v0) <= speed_tol * v0
    w = max(1, round(window / t_step))
    kernel = np.ones(w) / w
    best = np.full(v0.size, np.nan)
    for b in range(v0.size):
        mean = np.convolve(ay_rec[:, b], kernel, mode="valid")  # mean over [k, k + w)
        held = np.convolve(ok_rec[:, b].astype(float), kernel, mode="valid") > 1.0 - 1e-9
        if np.any(held):
            best[b] = np.max(np.abs(mean[held]))
    return best


@dataclass(frozen=True, slots=True)
class BrakingResult:
    """Straight-line braking at constant pedal from just above `speed`.

    Attributes
    ----------
    speed : float, m/s
        Speed at which the deceleration is measured (mean over speed ± 1 m/s).
    pedals : ndarray, shape (P,)
        Pedal positions tried.
    decel : ndarray, shape (P,), m/s²
        Net deceleration measured at each pedal (positive).
    locked : ndarray, shape (P,), bool
        Whether any wheel locked or was running away to lock (slip beyond -LOCK_SLIP, far past
        the tire's peak) at that pedal before or during the measurement.
    """

    speed: float
    pedals: FloatArray
    decel: FloatArray
    locked: np.ndarray

    @property
    def best(self) -> float:
        """Largest deceleration over the pedals at which no wheel locked [m/s²] (nan if none)."""
        free = np.where(self.locked, np.nan, self.decel)
        return float(np.nanmax(free)) if np.any(np.isfinite(free)) else float("nan")

    @property
    def best_pedal(self) -> float:
        """Pedal position of `best`."""
        free = np.where(self.locked, -np.inf, np.nan_to_num(self.decel, nan=-np.inf))
        return float(self.pedals[np.argmax(free)])


def braking_test(
    model: VehicleModel,
    speed: float = 80.0,
    *,
    pedals: FloatArray | None = None,
    run_in: float = 20.0,
) -> BrakingResult:
    """Brake straight from speed + `run_in` m/s at constant pedal; measure decel at `speed`.

        The run-in (about half a second of braking) lets a wheel that is going to lock do so before
    the measurement. No ABS: past the best pedal the wheels lock and the deceleration falls.
    Locking is detected
        when the model has "omega_*" wheel-speed states and `params.tire.radius` (else never).
    """
    pedal = np.linspace(0.3, 1.0, 36) if pedals is None else np.asarray(pedals, dtype=float)
    f = model.state_fields
    vx, ax = f.index("vx"), f.index("ax")
    wheels = [f.index(k) for k in f if k.startswith("omega_")]
    tire = getattr(getattr(model, "params", None), "tire", None)  # lock detection needs R
    radius = getattr(tire, "radius", None)
    state = model.initial_state(np.full(pedal.size, speed + run_in))
    inputs = np.zeros((pedal.size, 3))
    inputs[:, 2] = pedal
    total = np.zeros(pedal.size)
    count = np.zeros(pedal.size)
    locked = np.zeros(pedal.size, dtype=bool)
    n = _control_steps(model, 0.002)
    for _ in range(int(3.0 / (n * model.dt))):
        state = model.advance(state, inputs, n)
        sel = np.abs(state[:, vx] - speed) <= 1.0
        total[sel] += -state[sel, ax]
        count[sel] += 1
        if wheels and radius is not None:
            surface = state[:, wheels] * radius
            slow = np.any(surface < (1.0 - LOCK_SLIP) * state[:, vx : vx + 1], axis=1)
            locked |= slow & (state[:, vx] >= speed - 1.0)  # until the measurement ends
        if np.all(state[:, vx] < speed - 1.0):
            break
    decel = np.where(count > 0, total / np.maximum(count, 1), np.nan)
    return BrakingResult(speed=float(speed), pedals=pedal, decel=decel, locked=locked)


def top_speed_run(model: VehicleModel, *, start: float = 60.0, duration: float = 150.0) -> float:
    """Speed [m/s] after `duration` seconds of full throttle, straight, from `start` m/s."""
    vx = model.state_fields.index("vx")
    state = model.initial_state(np.array([start]))
    inputs = np.array([[0.0, 1.0, 0.0]])
    n = _control_steps(model, 1.0)
    for _ in range(int(duration / (n * model.dt))):
        state = model.advance(state, inputs, n)
    return float(state[0, vx])


# ---------------------------------------------------------------------------------------------
# Path following: a steering controller that holds a reference path, a speed controller that
# holds a reference speed (using all the power and brake the car has)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class PathRun:
    """Cars following reference paths (`follow_path`), sampled at control rate.

    Attributes
    ----------
    t : ndarray, shape (T,), s
    s : ndarray, shape (T, B), m
        Arc length of each car's projection on its path.
    e : ndarray, shape (T, B), m
        Lateral error from the path, positive to the left.
    beta : ndarray, shape (T, B), rad
        Sideslip atan2(vy, vx).
    speed, v_ref : ndarray, shape (T, B), m/s
        Speed and the path's reference speed at s.
    an : ndarray, shape (T, B), m/s²
        Acceleration normal to the velocity (v²/R of the path the car drives), positive left,
        from the body accelerations after each step.
    kappa_ref : ndarray, shape (T, B), 1/m
        The path's curvature at s.
    locked : ndarray, shape (T, B), bool
        A wheel's surface speed below (1 - LOCK_SLIP)·vx (needs "omega_*" states and a radius).
    states : ndarray, shape (T, B, n_state)
        The model's states after each control step.
    inputs : ndarray, shape (T, B, 3)
        The inputs applied over each control step.
    """

    t: FloatArray
    s: FloatArray
    e: FloatArray
    beta: FloatArray
    speed: FloatArray
    v_ref: FloatArray
    an: FloatArray
    kappa_ref: FloatArray
    locked: np.ndarray
    states: FloatArray
    inputs: FloatArray


def _path_geometry(kappa: FloatArray, ds: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Heading and position (B, M) of paths from the origin along x with curvature kappa (B, M)."""
    heading = np.concatenate(
        [np.zeros((kappa.shape[0], 1)), np.cumsum(0.5 * ds * (kappa[:, 1:] + kappa[:, :-1]), axis=1)],
        axis=1,
    )
    mid = 0.5 * (heading[:, 1:] + heading[:, :-1])
    px = np.concatenate([np.zeros((kappa.shape[0], 1)), np.cumsum(ds * np.cos(mid), axis=1)], axis=1)
    py = np.concatenate([np.zeros((kappa.shape[0], 1)), np.cumsum(ds * np.sin(mid), axis=1)], axis=1)
    return heading, px, py


def _sample(table: FloatArray, ds: float, s: FloatArray) -> FloatArray:
    """Linear interpolation of table (B, M) at s (B,) [m] on the grid k·ds, clamped at its ends."""
    m = table.shape[1]
    u = np.clip(s / ds, 0.0, m - 1.000001)
    i = u.astype(np.int64)
    w = u - i
    rows = np.arange(table.shape[0])
    return table[rows, i] * (1.0 - w) + table[rows, i + 1] * w


def follow_path(
    model: VehicleModel,
    kappa: FloatArray,
    v_ref: FloatArray,
    ds: float,
    *,
    duration: float,
    control_dt: float = 0.01,
    preview_time: float = 0.5,
    min_preview: float = 10.0,
    damping: float = 1.0,
    yaw_gain: float = 2.0,
    yaw_integral: float = 4.0,
    speed_gain: float = 2.0,
) -> PathRun:
    """Drive B cars along reference paths with reference speeds; record how well they hold them.

    Each car starts at the origin heading along x at v_ref[:, 0], straight (so kappa[:, 0]
    should be 0 and rise gently). Steering: a curvature command (the path's curvature one
    preview time ahead, plus lateral- and course-error feedback over the preview distance L,
    e'' = -e/L² - 2ζe'/L) held by yaw-rate control, δ = (L_wb/v)·(v·κ_cmd + k_p·ε_r) + ∫k_i·(L_wb/v)·ε_r,
    ε_r = v·κ_cmd - r: the integral finds the car's understeer or oversteer, the proportional
    term stabilises the yaw of a car past its steering reversal. Pedals: the path tangential
    acceleration is driven to a_ref(s) + k_v·(v_ref(s) - v) by integrating the pedal position
    (throttle up to 1 when the corner needs all the power, brake without ABS).

    Parameters
    ----------
    kappa, v_ref : ndarray, shape (B, M)
        Curvature [1/m] and speed [m/s] of each car's path at arc lengths k·ds.
    ds : float, m
    duration : float, s

    Returns
    -------
    PathRun
    """
    kappa = np.atleast_2d(np.asarray(kappa, dtype=np.float64))
    v_ref = np.atleast_2d(np.asarray(v_ref, dtype=np.float64))
    if kappa.shape != v_ref.shape or kappa.shape[1] < 2:
        raise ConfigError(f"kappa and v_ref must have the same shape (B, M ≥ 2), got {kappa.shape}, {v_ref.shape}")
    b_n = kappa.shape[0]
    heading, px, py = _path_geometry(kappa, ds)
    a_ref = np.gradient(0.5 * v_ref**2, ds, axis=1)
    f = model.state_fields
    ix, iy, iyaw, ivx, ivy, ir = (f.index(k) for k in ("x", "y", "yaw", "vx", "vy", "r"))
    iax, iay = f.index("ax"), f.index("ay")
    wheels = [f.index(k) for k in f if k.startswith("omega_")]
    radius = getattr(getattr(getattr(model, "params", None), "tire", None), "radius", None)
    wb, ratio, mx = float(model.wheelbase), float(model.steering_ratio), float(model.max_steer)
    n = _control_steps(model, control_dt)
    dt = n * model.dt
    steps = round(duration / dt)
    state = np.ascontiguousarray(model.initial_state(v_ref[:, 0].copy()))
    out = np.empty_like(state)
    inputs = np.zeros((b_n, 3))
    s = np.zeros(b_n)
    d_int = np.zeros(b_n)
    pedal = np.zeros(b_n)  # > 0 throttle, < 0 brake
    rec = {k: np.empty((steps, b_n)) for k in ("s", "e", "beta", "speed", "v_ref", "an", "kappa_ref")}
    locked = np.zeros((steps, b_n), dtype=bool)
    states = np.empty((steps, b_n, state.shape[1]))
    applied = np.empty((steps, b_n, 3))
    for k in range(steps):
        x, y, yaw = state[:, ix], state[:, iy], state[:, iyaw]
        vx, vy, r = state[:, ivx], state[:, ivy], state[:, ir]
        speed = np.hypot(vx, vy)
        v = np.maximum(speed, 1.0)
        for _ in range(2):  # projection on the path: Newton steps along its tangent
            th = _sample(heading, ds, s)
            s = s + (x - _sample(px, ds, s)) * np.cos(th) + (y - _sample(py, ds, s)) * np.sin(th)
        th = _sample(heading, ds, s)
        e = -(x - _sample(px, ds, s)) * np.sin(th) + (y - _sample(py, ds, s)) * np.cos(th)
        beta = np.arctan2(vy, np.maximum(vx, 0.5))
        dpsi = (yaw + beta - th + np.pi) % (2.0 * np.pi) - np.pi
        lp = np.maximum(min_preview, preview_time * v)
        k_cmd = _sample(kappa, ds, s + 0.1 * v) - e / lp**2 - 2.0 * damping * np.sin(dpsi) / lp
        eps_r = v * k_cmd - r
        d_int = np.clip(d_int + dt * yaw_integral * wb / v * eps_r, -mx, mx)
        delta = np.clip(wb / v * (v * k_cmd + yaw_gain * eps_r) + d_int, -mx, mx)
        inputs[:, 0] = delta * ratio
        # longitudinal: integrate the pedal towards the commanded tangential acceleration
        vr = _sample(v_ref, ds, s)
        a_cmd = _sample(a_ref, ds, s) + speed_gain * (vr - speed)
        a_t = state[:, iax] * np.cos(beta) + state[:, iay] * np.sin(beta)
        gain = np.where(pedal > 0.0, 2.5, 0.5)
        pedal = np.clip(pedal + dt * gain * (a_cmd - a_t), -1.0, 1.0)
        inputs[:, 1] = np.maximum(pedal, 0.0)
        inputs[:, 2] = np.maximum(-pedal, 0.0)
        model.advance_into(state, inputs, n, out)
        state, out = out, state
        states[k], applied[k] = state, inputs
        rec["s"][k], rec["e"][k], rec["beta"][k] = s, e, beta
        rec["speed"][k], rec["v_ref"][k] = speed, vr
        b_new = np.arctan2(state[:, ivy], np.maximum(state[:, ivx], 0.5))
        rec["an"][k] = state[:, iay] * np.cos(b_new) - state[:, iax] * np.sin(b_new)
        rec["kappa_ref"][k] = _sample(kappa, ds, s)
        if wheels and radius is not None:
            surface = state[:, wheels] * radius
            locked[k] = np.any(surface < (1.0 - LOCK_SLIP) * state[:, ivx : ivx + 1], axis=1)
    t = (np.arange(steps) + 1) * dt
    return PathRun(t=t, locked=locked, states=states, inputs=applied, **rec)


@dataclass(frozen=True, slots=True)
class TurnBrakingResult:
    """Braking in a turn (`braking_in_turn`): the run and how well each car held its path.

    Attributes
    ----------
    run : PathRun
    brake_from, brake_to : ndarray, shape (B,), m
        Arc lengths where the braking phase starts and ends on each car's path.
    max_error : ndarray, shape (B,), m
        Largest |lateral error| from the start of braking to the end of the run.
    max_sideslip : ndarray, shape (B,), rad
        Largest |sideslip| over the same stretch.
    locked : ndarray, shape (B,), bool
        Whether a wheel locked over that stretch.
    """

    run: PathRun
    brake_from: FloatArray
    brake_to: FloatArray
    max_error: FloatArray
    max_sideslip: FloatArray
    locked: np.ndarray

    def controllable(self, *, error: float = 1.0, sideslip: float = 0.2) -> np.ndarray:
        """Cars that held the path within `error` [m] and their sideslip within `sideslip` [rad]."""
        return (self.max_error <= error) & (self.max_sideslip <= sideslip)


def braking_in_turn(
    model: VehicleModel,
    v0: float,
    v_end: float,
    v_grid: FloatArray,
    ay: FloatArray,
    decel: FloatArray,
    *,
    lead_in: float = 1.5,
    hold: float = 2.0,
    hold_after: float = 1.0,
    ds: float = 0.25,
) -> TurnBrakingResult:
    """Brake from v0 to v_end in a turn at the lateral and longitudinal accelerations given.

    Each car's path is a corner entry as a quasi-steady-state lap simulation drives it: a
    clothoid (`lead_in` s) into an arc at v0 held for `hold` s, then, from `brake_from`, a
    tightening spiral along which the reference speed falls at decel(v) while the curvature
    keeps the lateral acceleration at ay(v), down to v_end, then an arc at v_end for
    `hold_after` s. `follow_path` steers and pedals along it.

    Parameters
    ----------
    v0, v_end : float, m/s
    v_grid : ndarray, shape (K,), m/s, ascending
    ay, decel : ndarray, shape (B, K), m/s²
        Path-normal acceleration and deceleration (positive) the reference asks of each car.
    """
    v_grid = np.asarray(v_grid, dtype=float)
    ay = np.atleast_2d(np.asarray(ay, dtype=float))
    decel = np.atleast_2d(np.asarray(decel, dtype=float))
    b_n = ay.shape[0]
    if not (0.0 < v_end < v0) or not np.all(decel > 0.0) or ay.shape != decel.shape:
        raise ConfigError("braking_in_turn needs 0 < v_end < v0 and decel > 0 everywhere, ay and decel (B, K)")
    kap_rows, v_rows, s_from, s_to = [], [], np.empty(b_n), np.empty(b_n)
    for b in range(b_n):
        a0 = np.interp(v0, v_grid, ay[b])
        s1, s2 = v0 * lead_in, ds * round(v0 * (lead_in + hold) / ds)
        ss = [np.arange(0.0, s2, ds)]
        kk = [a0 / v0**2 * np.clip(ss[0] / s1, 0.0, 1.0)]
        vv = [np.full(ss[0].size, v0)]
        v2, s = v0 * v0, s2
        seg_s, seg_v = [], []
        while v2 > v_end * v_end:
            v = np.sqrt(v2)
            seg_s.append(s)
            seg_v.append(v)
            v2 -= 2.0 * ds * np.interp(v, v_grid, decel[b])
            s += ds
        seg_v = np.array(seg_v)
        ss.append(np.array(seg_s))
        vv.append(seg_v)
        kk.append(np.interp(seg_v, v_grid, ay[b]) / seg_v**2)
        tail = s + ds * np.arange(round(v_end * hold_after / ds))
        ss.append(tail)
        vv.append(np.full(tail.size, v_end))
        kk.append(np.full(tail.size, np.interp(v_end, v_grid, ay[b]) / v_end**2))
        kap_rows.append(np.concatenate(kk))
        v_rows.append(np.concatenate(vv))
        s_from[b], s_to[b] = s2, s
    m = max(k.size for k in kap_rows)
    kappa = np.array([np.pad(k, (0, m - k.size), mode="edge") for k in kap_rows])
    v_ref = np.array([np.pad(v, (0, m - v.size), mode="edge") for v in v_rows])
    duration = max(float(np.sum(ds / v)) for v in v_rows)  # the slowest car to its path's end
    run = follow_path(model, kappa, v_ref, ds, duration=duration)
    after = run.s >= s_from[None, :]
    max_e = np.max(np.where(after, np.abs(run.e), 0.0), axis=0)
    max_b = np.max(np.where(after, np.abs(run.beta), 0.0), axis=0)
    locked = np.any(after & run.locked, axis=0)
    return TurnBrakingResult(
        run=run, brake_from=s_from, brake_to=s_to, max_error=max_e, max_sideslip=max_b, locked=locked
    )


def cornering_limit(
    model: VehicleModel,
    speeds: FloatArray,
    ay_start: FloatArray,
    ay_end: FloatArray,
    *,
    rate: float = 0.3,
    lead_in: float = 2.0,
    speed_tol: float = 0.01,
    error_tol: float = 0.5,
    window: float = 1.0,
) -> FloatArray:
    """Largest lateral acceleration [m/s²] each car holds on a tightening spiral at constant speed.

    Path-following (`follow_path`): a clothoid into a curve of ay_start = v²κ in `lead_in` s,
    after another `lead_in` s the curvature keeps rising at `rate` [m/s² per s] of v²κ up to
    ay_end. The speed controller may use all the power (so at high speed the limit is the
    cornering the car can still hold at that speed: its drive must cover drag plus cornering
    drag). Result: the largest `window`-second mean of the car's path-normal acceleration over
    which the car stayed within `speed_tol` (relative) of its speed and `error_tol` [m] of the
    path, after the lead-in (nan if never).

    speeds, ay_start, ay_end : shape (B,). Returns shape (B,).
    """
    v = np.asarray(speeds, dtype=float)
    a0 = np.broadcast_to(np.asarray(ay_start, dtype=float), v.shape)
    a1 = np.broadcast_to(np.asarray(ay_end, dtype=float), v.shape)
    duration = 2.0 * lead_in + float(np.max((a1 - a0) / rate)) + 2.0
    ds = 0.25
    s = np.arange(int(np.max(v) * (duration + 2.0) / ds)) * ds
    t = s[None, :] / v[:, None]
    ramp = a0[:, None] + rate * np.maximum(t - 2.0 * lead_in, 0.0)
    ay = np.where(t < lead_in, a0[:, None] * t / lead_in, np.minimum(ramp, a1[:, None]))
    kappa = ay / v[:, None] ** 2
    run = follow_path(model, kappa, np.repeat(v[:, None], s.size, axis=1), ds, duration=duration)
    held = (np.abs(run.speed - v[None, :]) <= speed_tol * v[None, :]) & (np.abs(run.e) <= error_tol)
    held &= run.t[:, None] >= 2.0 * lead_in
    w = max(1, round(window / (run.t[1] - run.t[0])))
    kernel = np.ones(w) / w
    out = np.full(v.size, np.nan)
    for b in range(v.size):
        mean = np.convolve(np.abs(run.an[:, b]), kernel, mode="valid")  # mean over [k, k + w)
        ok = np.convolve(held[:, b].astype(float), kernel, mode="valid") > 1.0 - 1e-9
        if np.any(ok):
            out[b] = np.max(mean[ok])
    return out


def full_throttle_circle(
    model: VehicleModel,
    radius: FloatArray,
    v_start: FloatArray,
    *,
    duration: float = 40.0,
    lead_in: float = 3.0,
    window: float = 5.0,
) -> tuple[FloatArray, FloatArray]:
    """Speed [m/s] and lateral acceleration v²/R [m/s²] a car settles at on circles at full power.

    Path following (`follow_path`) on a circle of each radius [m] (after a `lead_in`-second
    clothoid), speed target far above reach, so the pedal ends at full throttle: the car
    settles where the drive covers drag plus cornering drag. Means over the last `window` s;
    nan where the car left the circle (lateral error above 1 m). radius, v_start : shape (B,).
    """
    r_ = np.asarray(radius, dtype=float)
    v0 = np.broadcast_to(np.asarray(v_start, dtype=float), r_.shape)
    ds = 0.5
    s = np.arange(int((np.max(v0) + 20.0) * (duration + 5.0) / ds)) * ds
    kappa = np.minimum(s[None, :] / (v0[:, None] * lead_in), 1.0) / r_[:, None]
    v_ref = np.concatenate([v0[:, None], np.full((r_.size, s.size - 1), 200.0)], axis=1)
    v_ref[:, 1:] = np.where(s[None, 1:] < v0[:, None] * lead_in, v0[:, None], 200.0)
    run = follow_path(model, kappa, v_ref, ds, duration=duration)
    last = run.t >= duration - window
    speed = run.speed[last].mean(axis=0)
    ay = np.abs(run.an[last]).mean(axis=0)
    lost = np.abs(run.e[last]).max(axis=0) > 1.0
    return np.where(lost, np.nan, speed), np.where(lost, np.nan, ay)
