"""Component models of the race car as small compiled functions: tires, loads, aero, powertrain.

The one implementation of each formula: the time-stepping kernel (`vehicle/_kernels.py`) and the
steady-state envelope (`lapsim/envelope.py`) both call them, so a GGV and a simulated lap describe
the same car. Floats and the packed parameters `p` in; nothing allocates, prints or raises.
Sources: MF-simple (Pacejka, *Tire and Vehicle Dynamics*, 3rd ed., §4.3; combined slip §4.3.2).
"""

import numpy as np
from numba import njit

from promod.vehicle.layout import (
    P_B_LAT,
    P_B_LONG,
    P_C_LAT,
    P_C_LONG,
    P_CDA,
    P_CLA_F,
    P_CLA_R,
    P_CRR,
    P_CURVE_T0,
    P_CURVE_W0,
    P_D_LAT,
    P_D_LONG,
    P_E_LAT,
    P_E_LONG,
    P_EFFICIENCY,
    P_ENGINE_BRAKE,
    P_EPS_LAT,
    P_EPS_LONG,
    P_FINAL_DRIVE,
    P_FZ0,
    P_G,
    P_GEAR_1,
    P_H_CG,
    P_LAUNCH_SPEED,
    P_LF,
    P_LLTD_F,
    P_LR,
    P_MASS,
    P_N_CURVE,
    P_N_GEARS,
    P_REV_LIMIT,
    P_RHO,
    P_SHIFT_UP,
    P_SLIP_REF_LAT,
    P_SLIP_REF_LONG,
    P_TC_BAND,
    P_TC_ON,
    P_TC_SLIP,
    P_TRACK_F,
    P_TRACK_R,
    P_V_LOW,
    P_WHEELBASE,
)

#: Rev-limiter fade: full-load torque falls linearly to 0 over the last 2 % below the limit.
REV_FADE = 0.02
#: Least peak-friction factor left by the linear load sensitivity at extreme loads.
MU_FLOOR = 0.2


@njit(cache=True)
def magic_formula(x, b, c, d, e):
    """MF pure-slip curve y = d·sin(c·atan(bx − e(bx − atan bx))) and its slope dy/dx."""
    bx = b * x
    phi = bx - e * (bx - np.arctan(bx))
    ang = c * np.arctan(phi)
    dphi = b - e * (b - b / (1.0 + bx * bx))
    return d * np.sin(ang), d * np.cos(ang) * c * dphi / (1.0 + phi * phi)


@njit(cache=True)
def magic_formula_value(x, b, c, d, e):
    """MF pure-slip curve value only (see `magic_formula`)."""
    bx = b * x
    return d * np.sin(c * np.arctan(bx - e * (bx - np.arctan(bx))))


@njit(cache=True)
def peak_mu(fz, d, eps, fz0):
    """Load-sensitive peak friction μ = D·(1 + ε·(Fz − Fz0)/Fz0), at least MU_FLOOR·D."""
    m = 1.0 + eps * (fz - fz0) / fz0
    if m < MU_FLOOR:
        m = MU_FLOOR
    return d * m


@njit(cache=True)
def tire_forces(kappa, tan_alpha, fz, p):
    """Combined-slip MF-simple forces of one tire in its wheel frame.

    MF-simple with a linear load sensitivity of the peak factor; combined slip by the
    normalised-slip similarity method (Pacejka §4.3.2): both pure-slip curves are evaluated at
    the magnitude of the slip vector normalised by reference slips, and the force points along
    that normalised vector.

    Parameters
    ----------
    kappa : float
        Longitudinal slip ratio (Rω − vx)/vx, regularised by the caller; > 0 driving.
    tan_alpha : float
        Lateral slip −vy/vx (tangent of the slip angle); > 0 gives a force to the left.
    fz : float, N
        Vertical load; ≤ 0 gives no force.
    p : ndarray, shape (N_PARAM,)

    Returns
    -------
    fx, fy : float, N
        Longitudinal and lateral force.
    dfx_dkappa : float, N
        ∂fx/∂κ at fixed tan_alpha (may be negative beyond the peak).
    """
    if fz <= 0.0:
        return 0.0, 0.0, 0.0
    kref = p[P_SLIP_REF_LONG]
    aref = p[P_SLIP_REF_LAT]
    sx = kappa / kref
    sy = tan_alpha / aref
    s = np.sqrt(sx * sx + sy * sy + 1e-24)
    cx = sx / s
    cy = sy / s
    dx = peak_mu(fz, p[P_D_LONG], p[P_EPS_LONG], p[P_FZ0]) * fz
    dy = peak_mu(fz, p[P_D_LAT], p[P_EPS_LAT], p[P_FZ0]) * fz
    fx0, dfx0 = magic_formula(s * kref, p[P_B_LONG], p[P_C_LONG], dx, p[P_E_LONG])
    fy0 = magic_formula_value(s * aref, p[P_B_LAT], p[P_C_LAT], dy, p[P_E_LAT])
    # fx = fx0(s)·sx/s  →  ∂fx/∂sx = (fx0/s)·(sy/s)² + fx0'·(sx/s)²
    dfx = (fx0 / (s * kref)) * cy * cy + dfx0 * cx * cx
    return fx0 * cx, fy0 * cy, dfx


@njit(cache=True)
def slip_denominator(vx_wheel, p):
    """Low-speed regularised slip denominator max(|vx|, v_low) [m/s]."""
    a = abs(vx_wheel)
    v_low = p[P_V_LOW]
    return a if a > v_low else v_low


@njit(cache=True)
def aero_forces(vx, p):
    """Drag [N] (opposes vx) and front, rear downforce [N] at body speed vx [m/s]."""
    q = 0.5 * p[P_RHO] * vx * vx
    drag = q * p[P_CDA]
    if vx < 0.0:
        drag = -drag
    return drag, q * p[P_CLA_F], q * p[P_CLA_R]


@njit(cache=True)
def rolling_resistance(vx, fz_total, p):
    """Rolling-resistance force [N] opposing vx, linear below v_low (no chatter at rest)."""
    return p[P_CRR] * fz_total * vx / slip_denominator(vx, p)


@njit(cache=True)
def wheel_loads(vx, ax, ay, p):
    """Vertical loads (FL, FR, RL, RR) [N]: weight, downforce, quasi-static load transfer.

    Longitudinal transfer m·ax·h/L; lateral transfer m·ay·h split between the axles by
    `lltd_f` and divided by each track; ay > 0 (turning left) loads the right wheels. A wheel
    that would carry a negative load lifts (0 N).
    """
    m = p[P_MASS]
    wb = p[P_WHEELBASE]
    h = p[P_H_CG]
    _, down_f, down_r = aero_forces(vx, p)
    mg = m * p[P_G]
    long_t = m * ax * h / wb
    front = mg * p[P_LR] / wb + down_f - long_t
    rear = mg * p[P_LF] / wb + down_r + long_t
    lat = m * ay * h
    dfront = p[P_LLTD_F] * lat / p[P_TRACK_F]
    drear = (1.0 - p[P_LLTD_F]) * lat / p[P_TRACK_R]
    fl = 0.5 * front - dfront
    fr = 0.5 * front + dfront
    rl = 0.5 * rear - drear
    rr = 0.5 * rear + drear
    return max(fl, 0.0), max(fr, 0.0), max(rl, 0.0), max(rr, 0.0)


@njit(cache=True)
def gear_ratio(gear, p):
    """Total ratio (gearbox × final drive) of the 1-based gear (float, rounded, clipped)."""
    k = int(gear + 0.5)
    n = int(p[P_N_GEARS] + 0.5)
    if k < 1:
        k = 1
    elif k > n:
        k = n
    return p[P_GEAR_1 + k - 1] * p[P_FINAL_DRIVE]


@njit(cache=True)
def full_load_torque(omega_e, p):
    """Full-load engine torque [N m] at engine speed omega_e [rad/s] (curve, rev-limit fade).

    Linear in the tabulated curve, held at its first value below it; the clutch keeps the
    engine at least at the launch speed, so the torque there is the launch-speed torque.
    """
    w = omega_e
    if w < p[P_LAUNCH_SPEED]:
        w = p[P_LAUNCH_SPEED]
    n = int(p[P_N_CURVE] + 0.5)
    if w <= p[P_CURVE_W0]:
        t = p[P_CURVE_T0]
    elif w >= p[P_CURVE_W0 + n - 1]:
        t = p[P_CURVE_T0 + n - 1]
    else:
        t = p[P_CURVE_T0]
        for i in range(1, n):
            w1 = p[P_CURVE_W0 + i]
            if w <= w1:
                w0 = p[P_CURVE_W0 + i - 1]
                t0 = p[P_CURVE_T0 + i - 1]
                t = t0 + (p[P_CURVE_T0 + i] - t0) * (w - w0) / (w1 - w0)
                break
    limit = p[P_REV_LIMIT]
    fade = (limit - w) / (REV_FADE * limit)
    if fade < 1.0:
        t *= fade if fade > 0.0 else 0.0
    return t


@njit(cache=True)
def engine_torque(omega_e, throttle, p):
    """Engine torque [N m] at the crank: throttle × full load, engine braking at closed throttle.

    Engine braking (negative) only acts above the launch speed, where the clutch is closed.
    """
    t = throttle * full_load_torque(omega_e, p)
    if omega_e > p[P_LAUNCH_SPEED]:
        t -= (1.0 - throttle) * p[P_ENGINE_BRAKE]
    return t


@njit(cache=True)
def wheel_torque(omega_e, throttle, gear, p):
    """Total drive torque [N m] at the rear wheels from the engine, through gear and final drive."""
    t = engine_torque(omega_e, throttle, p)
    g = gear_ratio(gear, p)
    if t > 0.0:
        return t * g * p[P_EFFICIENCY]
    return t * g


@njit(cache=True)
def initial_gear(omega_wheel, p):
    """Lowest gear in which wheel speed omega_wheel [rad/s] turns the engine below upshift speed."""
    n = int(p[P_N_GEARS] + 0.5)
    for k in range(1, n + 1):
        if omega_wheel * gear_ratio(k, p) < p[P_SHIFT_UP]:
            return float(k)
    return float(n)


@njit(cache=True)
def tc_factor(kappa, p):
    """Traction-control torque factor in [0, 1] for driven-wheel slip κ, and d(factor)/dκ.

    1 up to the target slip, falling linearly to 0 over the band above it (a proportional cut,
    made stable at 1 kHz by the wheel update's implicit treatment of this slope).
    """
    if p[P_TC_ON] < 0.5:
        return 1.0, 0.0
    excess = (kappa - p[P_TC_SLIP]) / p[P_TC_BAND]
    if excess <= 0.0:
        return 1.0, 0.0
    if excess >= 1.0:
        return 0.0, 0.0
    return 1.0 - excess, -1.0 / p[P_TC_BAND]
