"""Time-stepping kernels of the dynamic single-track model with four tires (two-track loads).

Per 1 ms substep (the why is in `SingleTrack`): loads from the last substep's accelerations, tire
forces with low-speed regularised slips; the body by semi-implicit Euler; each wheel by linearly
implicit Euler on its slip velocity, brakes as Coulomb friction that cannot reverse it. State is
read into locals once per call and written back once; nothing allocates, prints or raises.
"""

import numpy as np
from numba import njit, prange

from promod.vehicle.layout import (
    AX,
    AY,
    BRAKE,
    ENGINE_SPEED,
    GEAR,
    OMEGA_FL,
    OMEGA_FR,
    OMEGA_RL,
    OMEGA_RR,
    P_BRAKE_BIAS,
    P_BRAKE_TORQUE,
    P_INERTIA_F,
    P_INERTIA_R,
    P_IZ,
    P_LAUNCH_SPEED,
    P_LF,
    P_LR,
    P_MASS,
    P_MAX_STEER,
    P_N_GEARS,
    P_RADIUS,
    P_SHIFT_DOWN,
    P_SHIFT_HOLD,
    P_SHIFT_TIME,
    P_SHIFT_UP,
    P_STEERING_RATIO,
    P_TRACK_F,
    P_TRACK_R,
    SHIFT_TIMER,
    STEER,
    STEER_ANGLE,
    TC_FACTOR,
    THROTTLE,
    VX,
    VY,
    YAW,
    R,
    X,
    Y,
)
from promod.vehicle.physics import (
    aero_forces,
    gear_ratio,
    rolling_resistance,
    slip_denominator,
    tc_factor,
    tire_forces,
    wheel_loads,
    wheel_torque,
)

SHIFT_TIMER_CAP = 10.0


@njit(cache=True)
def _wheel_update(omega, torque, dtorque, fx, dfx_dk, den, t_brake, inertia, radius, accel, dt):
    """New spin rate of one wheel: linearly implicit Euler on the slip, brakes as stick-slip.

    I·ω̇ = T(ω) − R·Fx(κ) − T_b·sign(ω). The stiff variable is the slip velocity Rω − v (v the
    wheel-centre speed, whose rate `accel` [m/s²] is the slow forcing), with Jacobian
    J = dT/dω − R²·max(∂Fx/∂κ, 0)/den. Integrating the slip (not ω) implicitly keeps the
    slow manifold exact (steady acceleration needs T − R·Fx = I·a/R, with no dt·J "numerical
    inertia"): Δω = dt·(T − R·Fx)/I_eff + dt·(a/R)·(1 − I/I_eff), I_eff = I − dt·J ≥ I. The
    brake reduces |ω| by at most dt·T_b/I_eff and holds a stopped wheel at 0 (locked).
    """
    jac = dtorque if dtorque < 0.0 else 0.0
    if dfx_dk > 0.0:
        jac -= radius * radius * dfx_dk / den
    i_eff = inertia - dt * jac
    w = omega + dt * ((torque - radius * fx) / i_eff + accel / radius * (1.0 - inertia / i_eff))
    db = dt * t_brake / i_eff
    if w > db:
        return w - db
    if w < -db:
        return w + db
    return 0.0


@njit(cache=True)
def _advance_one(state, inputs, p, dt, n_substeps, out, b):
    """Advance car b by n_substeps·dt [s]; reads state[b], inputs[b], writes out[b]."""
    x = state[b, X]
    y = state[b, Y]
    yaw = state[b, YAW]
    vx = state[b, VX]
    vy = state[b, VY]
    r = state[b, R]
    ax = state[b, AX]
    ay = state[b, AY]
    gear = state[b, GEAR]
    w_fl = state[b, OMEGA_FL]
    w_fr = state[b, OMEGA_FR]
    w_rl = state[b, OMEGA_RL]
    w_rr = state[b, OMEGA_RR]
    timer = state[b, SHIFT_TIMER]
    omega_e = state[b, ENGINE_SPEED]
    tc = state[b, TC_FACTOR]

    # inputs: steering-wheel angle → road-wheel angle within the lock; pedals within [0, 1]
    # (written so that a NaN input passes through to the state: trouble is a non-finite state)
    delta = inputs[b, STEER] / p[P_STEERING_RATIO]
    max_steer = p[P_MAX_STEER]
    if delta > max_steer:
        delta = max_steer
    elif delta < -max_steer:
        delta = -max_steer
    throttle = inputs[b, THROTTLE]
    if throttle < 0.0:
        throttle = 0.0
    elif throttle > 1.0:
        throttle = 1.0
    brake = inputs[b, BRAKE]
    if brake < 0.0:
        brake = 0.0
    elif brake > 1.0:
        brake = 1.0

    cd = np.cos(delta)
    sd = np.sin(delta)
    cy = np.cos(yaw)
    sy = np.sin(yaw)
    m = p[P_MASS]
    iz = p[P_IZ]
    lf = p[P_LF]
    lr = p[P_LR]
    hf = 0.5 * p[P_TRACK_F]
    hr = 0.5 * p[P_TRACK_R]
    rad = p[P_RADIUS]
    inertia_f = p[P_INERTIA_F]
    inertia_r = p[P_INERTIA_R]
    tb_f = 0.5 * brake * p[P_BRAKE_TORQUE] * p[P_BRAKE_BIAS]
    tb_r = 0.5 * brake * p[P_BRAKE_TORQUE] * (1.0 - p[P_BRAKE_BIAS])
    n_gears = p[P_N_GEARS]

    ratio = gear_ratio(gear, p)
    for _ in range(n_substeps):
        # --- gearbox: automatic sequential shifting with hysteresis and a least hold time
        w_drive = 0.5 * (w_rl + w_rr)
        if timer >= p[P_SHIFT_HOLD]:
            if w_drive * ratio > p[P_SHIFT_UP] and gear < n_gears - 0.5:
                gear += 1.0
                timer = 0.0
                ratio = gear_ratio(gear, p)
            elif w_drive * ratio < p[P_SHIFT_DOWN] and gear > 1.5:
                if w_drive * gear_ratio(gear - 1.0, p) < 0.97 * p[P_SHIFT_UP]:
                    gear -= 1.0
                    timer = 0.0
                    ratio = gear_ratio(gear, p)
        omega_e = w_drive * ratio
        t_drive = 0.0
        if timer >= p[P_SHIFT_TIME]:
            t_drive = wheel_torque(omega_e, throttle, gear, p)
        if omega_e < p[P_LAUNCH_SPEED]:
            omega_e = p[P_LAUNCH_SPEED]  # clutch slips: the engine holds the launch speed

        # --- loads (quasi-static transfer from the last substep's accelerations)
        fz_fl, fz_fr, fz_rl, fz_rr = wheel_loads(vx, ax, ay, p)

        # --- wheel-centre velocities; front ones in the steered wheel frame
        vyf = vy + r * lf
        vyr = vy - r * lr
        vx_fl = vx - r * hf
        vx_fr = vx + r * hf
        vx_rl = vx - r * hr
        vx_rr = vx + r * hr
        ux_fl = vx_fl * cd + vyf * sd
        uy_fl = -vx_fl * sd + vyf * cd
        ux_fr = vx_fr * cd + vyf * sd
        uy_fr = -vx_fr * sd + vyf * cd

        # --- slips (regularised) and combined-slip tire forces, wheel frame
        den_fl = slip_denominator(ux_fl, p)
        den_fr = slip_denominator(ux_fr, p)
        den_rl = slip_denominator(vx_rl, p)
        den_rr = slip_denominator(vx_rr, p)
        k_fl = (rad * w_fl - ux_fl) / den_fl
        k_fr = (rad * w_fr - ux_fr) / den_fr
        k_rl = (rad * w_rl - vx_rl) / den_rl
        k_rr = (rad * w_rr - vx_rr) / den_rr
        fx_fl, fy_fl, dk_fl = tire_forces(k_fl, -uy_fl / den_fl, fz_fl, p)
        fx_fr, fy_fr, dk_fr = tire_forces(k_fr, -uy_fr / den_fr, fz_fr, p)
        fx_rl, fy_rl, dk_rl = tire_forces(k_rl, -vyr / den_rl, fz_rl, p)
        fx_rr, fy_rr, dk_rr = tire_forces(k_rr, -vyr / den_rr, fz_rr, p)

        # --- traction control on the engine torque (open differential: equal split)
        dt_rl = 0.0
        dt_rr = 0.0
        tc = 1.0
        if t_drive > 0.0:
            if k_rl >= k_rr:
                tc, dtc = tc_factor(k_rl, p)
                dt_rl = 0.5 * t_drive * dtc * rad / den_rl
            else:
                tc, dtc = tc_factor(k_rr, p)
                dt_rr = 0.5 * t_drive * dtc * rad / den_rr
            t_drive *= tc
        t_half = 0.5 * t_drive

        # --- body forces and moment
        bx_fl = fx_fl * cd - fy_fl * sd
        by_fl = fx_fl * sd + fy_fl * cd
        bx_fr = fx_fr * cd - fy_fr * sd
        by_fr = fx_fr * sd + fy_fr * cd
        drag, _, _ = aero_forces(vx, p)
        fx_tot = bx_fl + bx_fr + fx_rl + fx_rr - drag - rolling_resistance(vx, fz_fl + fz_fr + fz_rl + fz_rr, p)
        fy_tot = by_fl + by_fr + fy_rl + fy_rr
        mz = lf * (by_fl + by_fr) - lr * (fy_rl + fy_rr)
        mz += hf * (bx_fr - bx_fl) + hr * (fx_rr - fx_rl)
        ax = fx_tot / m
        ay = fy_tot / m

        # --- wheels: linearly implicit in the slip, forced by the wheel-centre acceleration
        dvx = ax + r * vy
        dvy = ay - r * vx
        acc_f = dvx * cd + dvy * sd
        i_f, i_r = inertia_f, inertia_r
        w_fl = _wheel_update(w_fl, 0.0, 0.0, fx_fl, dk_fl, den_fl, tb_f, i_f, rad, acc_f, dt)
        w_fr = _wheel_update(w_fr, 0.0, 0.0, fx_fr, dk_fr, den_fr, tb_f, i_f, rad, acc_f, dt)
        w_rl = _wheel_update(w_rl, t_half, dt_rl, fx_rl, dk_rl, den_rl, tb_r, i_r, rad, dvx, dt)
        w_rr = _wheel_update(w_rr, t_half, dt_rr, fx_rr, dk_rr, den_rr, tb_r, i_r, rad, dvx, dt)

        # --- body: symplectic Euler (vx, then vy with the new vx; pose with new velocities)
        vx = vx + dt * (ax + r * vy)
        vy = vy + dt * (ay - r * vx)
        r = r + dt * mz / iz
        # heading: rotate (cos, sin) of yaw by θ = r·dt (series to θ³: error θ⁴/24 < 1e-12)
        th = dt * r
        c_th = 1.0 - 0.5 * th * th
        s_th = th * (1.0 - th * th / 6.0)
        cy, sy = cy * c_th - sy * s_th, sy * c_th + cy * s_th
        yaw = yaw + th
        x = x + dt * (vx * cy - vy * sy)
        y = y + dt * (vx * sy + vy * cy)
        timer = timer + dt
        if timer > SHIFT_TIMER_CAP:
            timer = SHIFT_TIMER_CAP

    out[b, X] = x
    out[b, Y] = y
    out[b, YAW] = yaw
    out[b, VX] = vx
    out[b, VY] = vy
    out[b, R] = r
    out[b, AX] = ax
    out[b, AY] = ay
    out[b, GEAR] = gear
    out[b, STEER_ANGLE] = delta
    out[b, OMEGA_FL] = w_fl
    out[b, OMEGA_FR] = w_fr
    out[b, OMEGA_RL] = w_rl
    out[b, OMEGA_RR] = w_rr
    out[b, ENGINE_SPEED] = omega_e
    out[b, SHIFT_TIMER] = timer
    out[b, TC_FACTOR] = tc


@njit(cache=True)
def advance_batch(state, inputs, p, dt, n_substeps, out):
    """Advance B cars by n_substeps·dt [s], one car after another.

    state, out : ndarray, shape (B, N_STATE) (may be the same array); inputs : (B, 3) held
    constant over the call; p : (N_PARAM,) from `params_to_array`; dt : substep [s].
    """
    for b in range(state.shape[0]):
        _advance_one(state, inputs, p, dt, n_substeps, out, b)


@njit(cache=True, parallel=True)
def advance_batch_parallel(state, inputs, p, dt, n_substeps, out):
    """`advance_batch` with the batch split over threads (numba prange); same results."""
    for b in prange(state.shape[0]):
        _advance_one(state, inputs, p, dt, n_substeps, out, b)
