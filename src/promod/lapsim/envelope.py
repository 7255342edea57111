"""The performance envelope P (a GGV diagram): acceleration limits over speed.

Per speed: the lateral limit and the net forward and braking accelerations on a flat road in
quasi-steady state, combined on superellipses (`Envelope`). `envelope_from_vehicle` computes P
from the race-car model itself, with the same compiled tire, load, aero and powertrain functions
as the time-stepping kernel, so a GGV and a simulated lap describe the same car.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numba import njit

from promod._types import FloatArray
from promod.errors import ConfigError
from promod.vehicle import VehicleParams, params_to_array
from promod.vehicle.layout import (
    G0,
    P_BRAKE_BIAS,
    P_BRAKE_TORQUE,
    P_G,
    P_INERTIA_F,
    P_INERTIA_R,
    P_IZ,
    P_LF,
    P_LR,
    P_MASS,
    P_MAX_STEER,
    P_N_GEARS,
    P_RADIUS,
    P_REV_LIMIT,
    P_TRACK_F,
    P_TRACK_R,
)
from promod.vehicle.physics import (
    aero_forces,
    gear_ratio,
    initial_gear,
    rolling_resistance,
    slip_denominator,
    tc_factor,
    tire_forces,
    wheel_loads,
    wheel_torque,
)

__all__ = ["Envelope", "envelope_from_vehicle", "vehicle_summary"]

#: Least lateral limit [m/s²] an envelope reports (beyond top speed no corner is holdable; the
#: floor keeps the combined shares defined there).
AY_FLOOR = 1e-3


@dataclass(frozen=True, eq=False)
class Envelope:
    """GGV envelope tabulated on an ascending speed grid.

    Per speed: the lateral limit, the net longitudinal acceleration (power- and traction-limited,
    drag included) and the net deceleration (brakes and drag), all in m/s². Combined use follows
    superellipses, one for braking and one for accelerating: (|ax|/ax_lim)^p + (|ay|/ay_lim)^p ≤ 1
    with p = `exponent` when braking and p = `exponent_accel` when accelerating. `scaled(f)` gives
    the reduced envelope a cautious driver uses on a new track.

    Attributes
    ----------
    v : ndarray, shape (K,), m/s
        Speed grid, ascending, starting at or near 0.
    ay_max : ndarray, shape (K,), m/s²
        Largest steady lateral acceleration at each speed.
    ax_max : ndarray, shape (K,), m/s²
        Largest net forward acceleration at ay = 0 (≤ 0 beyond top speed).
    ax_min : ndarray, shape (K,), m/s²
        Largest net deceleration at ay = 0, as a positive magnitude.
    exponent : float
        Superellipse exponent p of the combined (ax, ay) limit when braking (`decel`), and when
        accelerating too unless `exponent_accel` is given.
    exponent_accel : float or None
        Superellipse exponent of the combined limit when accelerating (`accel`); None: `exponent`.
    """

    v: FloatArray
    ay_max: FloatArray
    ax_max: FloatArray
    ax_min: FloatArray
    exponent: float = 2.0
    exponent_accel: float | None = None

    @property
    def accel_exponent(self) -> float:
        """The exponent `accel` uses: `exponent_accel`, or `exponent` when that is None."""
        return float(self.exponent if self.exponent_accel is None else self.exponent_accel)

    def lateral(self, v: FloatArray | float) -> FloatArray:
        """Lateral limit [m/s²] at speed v [m/s]."""
        return np.interp(v, self.v, self.ay_max)

    def accel(self, v: FloatArray | float, ay: FloatArray | float = 0.0) -> FloatArray:
        """Net forward acceleration available [m/s²] at speed v while using lateral ay."""
        return np.interp(v, self.v, self.ax_max) * self._longitudinal_share(v, ay, self.accel_exponent)

    def decel(self, v: FloatArray | float, ay: FloatArray | float = 0.0) -> FloatArray:
        """Net deceleration available [m/s², positive] at speed v while using lateral ay."""
        return np.interp(v, self.v, self.ax_min) * self._longitudinal_share(v, ay, float(self.exponent))

    def _longitudinal_share(self, v: FloatArray | float, ay: FloatArray | float, p: float) -> FloatArray:
        lat = self.lateral(v)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.clip(np.where(lat > 0.0, np.abs(ay) / lat, np.where(ay == 0.0, 0.0, 1.0)), 0.0, 1.0)
        return (1.0 - ratio**p) ** (1.0 / p)

    @property
    def top_speed(self) -> float:
        """Speed [m/s] where the forward acceleration reaches zero (grid end if it never does)."""
        neg = np.flatnonzero(self.ax_max <= 0.0)
        if neg.size == 0 or neg[0] == 0:
            return float(self.v[-1])
        i = neg[0]
        a0, a1 = self.ax_max[i - 1], self.ax_max[i]
        return float(self.v[i - 1] + (self.v[i] - self.v[i - 1]) * a0 / (a0 - a1))

    def scaled(self, factor: float) -> Envelope:
        """The envelope with every limit multiplied by `factor` (0 < factor ≤ 1.5)."""
        if not 0.0 < factor <= 1.5:
            raise ConfigError(f"envelope scale must be in (0, 1.5], got {factor}")
        return replace(
            self,
            ay_max=self.ay_max * factor,
            ax_max=np.where(self.ax_max > 0, self.ax_max * factor, self.ax_max),
            ax_min=self.ax_min * factor,
        )


# ---------------------------------------------------------------------------------------------
# The envelope of the race-car model (quasi-steady state, flat road)
# ---------------------------------------------------------------------------------------------

#: Default speed grid [m/s] of `envelope_from_vehicle`: beyond any preset's top speed.
DEFAULT_V_GRID = np.arange(0.0, 122.5, 2.5)
#: Below this speed [m/s] the lateral limit keeps the curvature it has there (the turning circle
#: at the steering lock, ay ∝ v²), floored at half this speed: there the slips are regularised
#: (v_low) and a steady state says little more.
V_MIN_CORNER = 5.0
#: Sideslip [rad] beyond which a quasi-steady state is not accepted as driveable.
BETA_MAX = 0.35
#: Growth rate [1/s] of the sideslip–yaw motion (largest real eigenvalue of the lateral
#: dynamics at fixed steer and wheel torques) beyond which a state that needs lateral
#: acceleration is not accepted: a steering controller catches a slow divergence, not a fast
#: one (braking in a turn with the fixed bias diverges ever faster as the rear unloads; closed
#: loop with `promod.vehicle.maneuvers.braking_in_turn` loses the path at about 3 1/s).
LAMBDA_MAX = 2.0
#: Speeds [m/s] and lateral fractions ay/ay_max at which the combined limits are solved for the
#: superellipse fits.
FIT_SPEEDS = np.array([20.0, 30.0, 40.0, 50.0, 60.0, 70.0])
FIT_FRACTIONS = np.array([0.25, 0.5, 0.7, 0.85, 0.95])
#: Range of the fitted superellipse exponents.
EXPONENT_RANGE = (1.0, 3.0)

_DRIVE, _BRAKE = 0, 1  # quasi-steady actuation: rear drive torque [N m], or brake pedal [0, 1]


@njit(cache=True)
def _best_wheel_torque(v, throttle, p):
    """Largest rear-axle drive torque [N m] over the gears at speed v (rolling), and its gear."""
    omega = v / p[P_RADIUS]
    best = -1e300
    best_gear = 1.0
    for k in range(1, int(p[P_N_GEARS] + 0.5) + 1):
        we = omega * gear_ratio(k, p)
        if we > p[P_REV_LIMIT] and k < p[P_N_GEARS]:
            continue
        t = wheel_torque(we, throttle, float(k), p)
        if t > best:
            best = t
            best_gear = float(k)
    return best, best_gear


@njit(cache=True)
def _wheel_slip(target, tan_a, fz, p):
    """Slip ratio κ at which a tire gives fx = target [N], by safeguarded Newton.

    Returns (κ, ok); ok is False when the target exceeds the tire's combined-slip capacity
    (the wheel would lock or spin up: no quasi-steady state on the stable branch).
    """
    lo, hi = -1.0, 1.0
    k = 1e-7 if target >= 0.0 else -1e-7  # off exactly zero slip (no direction there)
    for _ in range(60):
        fx, _, dfx = tire_forces(k, tan_a, fz, p)
        err = fx - target
        if abs(err) < 1e-6 * (1.0 + abs(target)):
            return k, True
        if dfx <= 0.0:  # beyond the peak: the target is not reachable on the stable branch
            return k, False
        if err < 0.0:
            lo = k
        else:
            hi = k
        kn = k - err / dfx
        if kn <= lo or kn >= hi:
            kn = 0.5 * (lo + hi)
        k = kn
    return k, False


@njit(cache=True)
def _wheel_targets(v, at, beta, delta, u, mode, p):
    """Longitudinal tire forces [N] (front, rear wheel) that the wheels' torque balance sets.

    I·ω̇ = T - R·Fx with ω̇ = (wheel-centre acceleration)/R, as in the kernel: the front wheels
    roll free or brake (bias share), the rear ones share the drive torque equally (open
    differential). _DRIVE: u is the rear drive torque [N m]; _BRAKE: u ≥ 0 is the brake pedal
    with the closed-throttle engine brake of the gear the car holds, u < 0 a throttle -u.
    """
    rad = p[P_RADIUS]
    if mode == _DRIVE:
        t_f = 0.0
        t_r = 0.5 * u
    else:
        gear = initial_gear(v / rad, p)
        omega_e = v / rad * gear_ratio(gear, p)
        if u >= 0.0:  # brake pedal u, closed throttle
            t_b = u * p[P_BRAKE_TORQUE]
            t_f = -0.5 * t_b * p[P_BRAKE_BIAS]
            t_r = -0.5 * t_b * (1.0 - p[P_BRAKE_BIAS]) + 0.5 * wheel_torque(omega_e, 0.0, gear, p)
        else:  # throttle -u (continuous at 0: the coasting car)
            t_f = 0.0
            t_r = 0.5 * wheel_torque(omega_e, -u, gear, p)
    a_f = at * np.cos(beta - delta)
    a_r = at * np.cos(beta)
    return (t_f - p[P_INERTIA_F] * a_f / rad) / rad, (t_r - p[P_INERTIA_R] * a_r / rad) / rad


@njit(cache=True)
def _body_forces(vx, vy, r, delta, fl, fr, rl, rr, tgt_f, tgt_r, p):
    """Tire forces on the body: Fx, Fy [N], Mz [N m], all wheels on the stable branch, max rear κ.

    Same geometry as the kernel: wheel-centre velocities, front ones in the steered frame,
    slips regularised; each wheel's slip ratio is the one that gives its target force.
    """
    lf = p[P_LF]
    lr = p[P_LR]
    hf = 0.5 * p[P_TRACK_F]
    hr = 0.5 * p[P_TRACK_R]
    cd = np.cos(delta)
    sd = np.sin(delta)
    vyf = vy + r * lf
    vyr = vy - r * lr
    ok = True
    fx_b = 0.0
    fy_b = 0.0
    mz = 0.0
    k_rear = -1.0
    for w in range(4):
        sign = 1.0 if w % 2 == 0 else -1.0  # left, right
        if w < 2:
            vxw = vx - sign * r * hf
            ux = vxw * cd + vyf * sd
            uy = -vxw * sd + vyf * cd
            fz = fl if w == 0 else fr
            target = tgt_f
        else:
            ux = vx - sign * r * hr
            uy = vyr
            fz = rl if w == 2 else rr
            target = tgt_r
        tan_a = -uy / slip_denominator(ux, p)
        k, good = _wheel_slip(target, tan_a, fz, p)
        ok = ok and good
        fx, fy, _ = tire_forces(k, tan_a, fz, p)
        if w < 2:
            bx = fx * cd - fy * sd
            by = fx * sd + fy * cd
            fx_b += bx
            fy_b += by
            mz += lf * by - sign * hf * bx
        else:
            k_rear = max(k_rear, k)
            fx_b += fx
            fy_b += fy
            mz += -lr * fy - sign * hr * fx
    return fx_b, fy_b, mz, ok, k_rear


@njit(cache=True)
def _kinematics(v, an, at, beta):
    """Body velocity (vx, vy), yaw rate r and body accelerations (ax, ay) of the path state.

    Speed v [m/s] along a path with tangential acceleration at and normal an [m/s²], sideslip
    beta held (quasi-steady: yaw rate = course rate an/v).
    """
    cb = np.cos(beta)
    sb = np.sin(beta)
    return v * cb, v * sb, an / v, at * cb - an * sb, at * sb + an * cb


@njit(cache=True)
def _residual(v, an, at, z, mode, p, res):
    """Quasi-steady balance of Fx, Fy, Mz at (v, an, at) for z = (β, δ, u); writes res (3,).

    Loads from the body accelerations (quasi-static transfer, downforce), combined-slip tires
    with the torque-balance longitudinal forces. Returns (all wheels stable, max rear κ).
    """
    vx, vy, r, ax_b, ay_b = _kinematics(v, an, at, z[0])
    fl, fr, rl, rr = wheel_loads(vx, ax_b, ay_b, p)
    tgt_f, tgt_r = _wheel_targets(v, at, z[0], z[1], z[2], mode, p)
    fx_b, fy_b, mz, ok, k_rear = _body_forces(vx, vy, r, z[1], fl, fr, rl, rr, tgt_f, tgt_r, p)
    drag, _, _ = aero_forces(vx, p)
    fx_b -= drag + rolling_resistance(vx, fl + fr + rl + rr, p)
    m = p[P_MASS]
    res[0] = fx_b - m * ax_b
    res[1] = fy_b - m * ay_b
    res[2] = mz * (m / p[P_IZ])  # scaled to force-like units
    return ok, k_rear


@njit(cache=True)
def _solve3(a, b):
    """Solve the 3×3 system a·x = b (Cramer); returns (x, ok)."""
    det = (
        a[0, 0] * (a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1])
        - a[0, 1] * (a[1, 0] * a[2, 2] - a[1, 2] * a[2, 0])
        + a[0, 2] * (a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0])
    )
    x = np.zeros(3)
    if det == 0.0 or not np.isfinite(det):
        return x, False
    for j in range(3):
        m = a.copy()
        for i in range(3):
            m[i, j] = b[i]
        x[j] = (
            m[0, 0] * (m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1])
            - m[0, 1] * (m[1, 0] * m[2, 2] - m[1, 2] * m[2, 0])
            + m[0, 2] * (m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0])
        ) / det
    return x, True


@njit(cache=True)
def _newton(v, an, at, z, mode, p):
    """Newton on z = (β, δ, u) for the quasi-steady state at (v, an, at), from guess z, in place.

    Returns (converged with all wheels on the stable branch, max rear κ).
    """
    res = np.zeros(3)
    res_j = np.zeros(3)
    trial = np.zeros(3)
    jac = np.zeros((3, 3))
    steps = np.array([1e-6, 1e-6, 1e-3 if mode == _DRIVE else 1e-6])
    tol = 1e-3 * p[P_MASS]
    for _ in range(30):
        ok, k_rear = _residual(v, an, at, z, mode, p, res)
        if not ok:
            return False, k_rear
        if abs(res[0]) + abs(res[1]) + abs(res[2]) < tol:
            return True, k_rear
        for j in range(3):
            for i in range(3):
                trial[i] = z[i]
            trial[j] += steps[j]
            _residual(v, an, at, trial, mode, p, res_j)
            for i in range(3):
                jac[i, j] = (res_j[i] - res[i]) / steps[j]
        dz, good = _solve3(jac, -res)
        if not good:
            return False, k_rear
        # damp large steps (keeps Newton on the branch it started on)
        scale = 1.0
        if abs(dz[0]) > 0.05:
            scale = min(scale, 0.05 / abs(dz[0]))
        if abs(dz[1]) > 0.05:
            scale = min(scale, 0.05 / abs(dz[1]))
        for i in range(3):
            z[i] += scale * dz[i]
        if abs(z[0]) > 1.0 or abs(z[1]) > 1.0:
            return False, k_rear
    return False, 0.0


@njit(cache=True)
def _divergence_rate(v, an, at, z, mode, p):
    """Largest real part [1/s] of the eigenvalues of the sideslip–yaw motion at state z.

    Linearised (vy, r) dynamics m(v̇y + r·vx) = Fy, Iz·ṙ = Mz at fixed steer and wheel torques
    (each wheel's force along its heading held by its torque balance, the wheel motion being
    fast), loads held. > 0: the state diverges without steering corrections.
    """
    vx, vy, r, ax_b, ay_b = _kinematics(v, an, at, z[0])
    fl, fr, rl, rr = wheel_loads(vx, ax_b, ay_b, p)
    tf, tr = _wheel_targets(v, at, z[0], z[1], z[2], mode, p)
    hv = 1e-4
    hr = 1e-5
    d = z[1]
    _, fy1, mz1, _, _ = _body_forces(vx, vy + hv, r, d, fl, fr, rl, rr, tf, tr, p)
    _, fy0, mz0, _, _ = _body_forces(vx, vy - hv, r, d, fl, fr, rl, rr, tf, tr, p)
    m = p[P_MASS]
    iz = p[P_IZ]
    a11 = (fy1 - fy0) / (2.0 * hv * m)
    a21 = (mz1 - mz0) / (2.0 * hv * iz)
    _, fy1, mz1, _, _ = _body_forces(vx, vy, r + hr, d, fl, fr, rl, rr, tf, tr, p)
    _, fy0, mz0, _, _ = _body_forces(vx, vy, r - hr, d, fl, fr, rl, rr, tf, tr, p)
    a12 = (fy1 - fy0) / (2.0 * hr * m) - vx
    a22 = (mz1 - mz0) / (2.0 * hr * iz)
    half = 0.5 * (a11 + a22)
    disc = half * half - (a11 * a22 - a12 * a21)
    return half + np.sqrt(disc) if disc > 0.0 else half


@njit(cache=True)
def _admissible(v, an, at, z, mode, k_rear, p, stability):
    """Whether a converged quasi-steady state is one the car can hold.

    Sideslip within BETA_MAX, road-wheel angle within the steering lock; drive torque within
    what the engine (best gear) delivers at full throttle through the traction control at the
    rear slip, brake pedal (or throttle, u < 0) at most 1;
    with `stability`, a sideslip–yaw divergence no faster than LAMBDA_MAX.
    """
    if abs(z[0]) > BETA_MAX or abs(z[1]) > p[P_MAX_STEER]:
        return False
    if mode == _DRIVE:
        t_full, _ = _best_wheel_torque(v, 1.0, p)
        tc, _ = tc_factor(k_rear, p)
        if z[2] > t_full * tc:
            return False
    elif z[2] > 1.0 or z[2] < -1.0:
        return False
    return not (stability and _divergence_rate(v, an, at, z, mode, p) > LAMBDA_MAX)


@njit(cache=True)
def _steady_lateral(v, p, z):
    """Largest path acceleration an = v²/R [m/s²] held at speed v, by continuation in an.

    The steady corner (at = 0) the car can hold: tires on their stable branch, steer within
    the lock (low speed), drive within the power (high speed), stable enough. z (3,) returns
    the state (β, δ, T) at the limit.
    """
    drag, _, _ = aero_forces(v, p)
    z[0] = 0.0
    z[1] = 0.0
    z[2] = drag * p[P_RADIUS]
    zt = np.zeros(3)
    an = 0.0
    step = 2.0
    while step > 5e-3:
        for i in range(3):
            zt[i] = z[i]
        if an == 0.0:
            zt[1] = (p[P_LF] + p[P_LR]) * step / (v * v)
        ok, k_rear = _newton(v, an + step, 0.0, zt, _DRIVE, p)
        if ok and _admissible(v, an + step, 0.0, zt, _DRIVE, k_rear, p, True):
            an += step
            for i in range(3):
                z[i] = zt[i]
        else:
            step *= 0.5
    return an


@njit(cache=True)
def _lateral_limit(v, p):
    """Lateral limit [m/s²] at speed v; below V_MIN_CORNER at the curvature it has there."""
    z = np.zeros(3)
    if v >= V_MIN_CORNER:
        return _steady_lateral(v, p, z)
    a0 = _steady_lateral(V_MIN_CORNER, p, z)
    u = max(v, 0.5 * V_MIN_CORNER) / V_MIN_CORNER
    return a0 * u * u


@njit(cache=True)
def _longitudinal_limit(v, an, z, mode, p, stability):
    """Largest |at| [m/s²] at (v, an), accelerating (_DRIVE) or braking (_BRAKE).

    Continuation in the tangential acceleration from about the coast-down deceleration of the
    straight car (beyond top speed a driving result is negative: the least deceleration), z (3,)
    the steady corner state at an as the first guess (updated to the state at the limit);
    nan when that start is not admissible.
    """
    drag, _, _ = aero_forces(v, p)
    a0 = -(drag + rolling_resistance(v, p[P_MASS] * p[P_G], p)) / p[P_MASS] - 0.5
    sign = 1.0 if mode == _DRIVE else -1.0
    at = a0 if mode == _DRIVE else a0 - 1.0
    zt = np.zeros(3)
    for i in range(3):
        zt[i] = z[i]
    if mode == _BRAKE:  # the corner's drive torque as a throttle
        t_full, _ = _best_wheel_torque(v, 1.0, p)
        zt[2] = -min(max(zt[2] / t_full, 0.0), 1.0) if t_full > 0.0 else 0.0
    ok, k_rear = _newton(v, an, at, zt, mode, p)
    if not (ok and _admissible(v, an, at, zt, mode, k_rear, p, stability)):
        return np.nan
    for i in range(3):
        z[i] = zt[i]
    step = 2.0
    while step > 5e-3:
        for i in range(3):
            zt[i] = z[i]
        ok, k_rear = _newton(v, an, at + sign * step, zt, mode, p)
        if ok and _admissible(v, an, at + sign * step, zt, mode, k_rear, p, stability):
            at += sign * step
            for i in range(3):
                z[i] = zt[i]
        else:
            step *= 0.5
    return sign * at


@njit(cache=True)
def _steady_state(v, an, z, p):
    """Steady corner state z = (β, δ, T) at (v, an) by continuation from straight; ok."""
    drag, _, _ = aero_forces(v, p)
    z[0] = 0.0
    z[1] = 0.0
    z[2] = drag * p[P_RADIUS]
    n = int(an / 3.0) + 1
    for k in range(1, n + 1):
        a = an * k / n
        if k == 1:
            z[1] = (p[P_LF] + p[P_LR]) * a / (v * v)
        ok, _ = _newton(v, a, 0.0, z, _DRIVE, p)
        if not ok:
            return False
    return True


@njit(cache=True)
def _envelope_table(v_grid, p, ay, ax, axn):
    """Lateral, forward and braking limits [m/s²] per speed of v_grid (longitudinal ones at
    least at V_MIN_CORNER: a quasi-steady state needs some speed, and they barely change there)."""
    z = np.zeros(3)
    for i in range(v_grid.shape[0]):
        v = max(v_grid[i], V_MIN_CORNER)
        ay[i] = _lateral_limit(v_grid[i], p)
        z[:] = 0.0
        ax[i] = _longitudinal_limit(v, 0.0, z, _DRIVE, p, False)
        z[:] = 0.0
        axn[i] = _longitudinal_limit(v, 0.0, z, _BRAKE, p, False)


@njit(cache=True)
def _combined_table(speeds, fractions, p, lat, acc0, dec0, acc, dec):
    """Combined limits for the superellipse fits, at `speeds` (S,) and `fractions` (F,).

    Writes the lateral limit lat (S,), the straight-line limits acc0, dec0 (S,) and the
    limits acc, dec (S, F) [m/s²] at path acceleration an = fraction·lat (nan: none found).
    """
    z = np.zeros(3)
    zs = np.zeros(3)
    for i in range(speeds.shape[0]):
        v = speeds[i]
        lat[i] = _steady_lateral(v, p, z)
        z[:] = 0.0
        acc0[i] = _longitudinal_limit(v, 0.0, z, _DRIVE, p, False)
        z[:] = 0.0
        dec0[i] = _longitudinal_limit(v, 0.0, z, _BRAKE, p, False)
        for j in range(fractions.shape[0]):
            an = fractions[j] * lat[i]
            if not _steady_state(v, an, zs, p):
                acc[i, j] = np.nan
                dec[i, j] = np.nan
                continue
            z[:] = zs
            acc[i, j] = _longitudinal_limit(v, an, z, _DRIVE, p, True)
            z[:] = zs
            dec[i, j] = _longitudinal_limit(v, an, z, _BRAKE, p, True)


def combined_limits(
    params: VehicleParams, speeds: FloatArray | None = None, fractions: FloatArray | None = None
) -> dict[str, FloatArray]:
    """The car's combined (ax, ay) limits in quasi-steady state, the points the exponents fit.

    For each speed (default FIT_SPEEDS) and lateral fraction f (default FIT_FRACTIONS): the
    largest net acceleration and deceleration [m/s²] at path acceleration an = f·ay_max(v)
    from a steady corner, with the fixed brake bias, the open differential and the traction
    control, each wheel on its stable branch, within the steering lock and the power, and a
    sideslip–yaw divergence no faster than LAMBDA_MAX. Returns {"v", "fraction", "lateral",
    "accel_straight", "decel_straight", "accel", "decel"} ((S,), (F,), (S,)×3, (S, F)×2).
    """
    v = FIT_SPEEDS if speeds is None else np.asarray(speeds, dtype=np.float64)
    f = FIT_FRACTIONS if fractions is None else np.asarray(fractions, dtype=np.float64)
    p = params_to_array(params)
    lat, acc0, dec0 = np.empty(v.size), np.empty(v.size), np.empty(v.size)
    acc, dec = np.empty((v.size, f.size)), np.empty((v.size, f.size))
    _combined_table(v, f, p, lat, acc0, dec0, acc, dec)
    return {
        "v": v.copy(),
        "fraction": f.copy(),
        "lateral": lat,
        "accel_straight": acc0,
        "decel_straight": dec0,
        "accel": acc,
        "decel": dec,
    }


def _superellipse_exponent(fraction: FloatArray, share: FloatArray) -> float:
    """Exponent p of the superellipse f^p + x^p = 1 fitted to points (f, x) in (0, 1)².

    Each point's own exponent solves its equation (bisection); the fit is their median,
    clipped to EXPONENT_RANGE (a superellipse is monotone in p at fixed f, so the median puts
    half the points inside the curve).
    """
    f = np.asarray(fraction, dtype=float).ravel()
    x = np.asarray(share, dtype=float).ravel()
    good = np.isfinite(f) & np.isfinite(x) & (f > 0) & (f < 1)
    f, x = f[good], np.clip(x[good], 1e-6, 1.0 - 1e-9)
    if f.size == 0:
        return 2.0
    lo = np.full(f.size, 0.2)
    hi = np.full(f.size, 20.0)
    for _ in range(60):
        mid = np.sqrt(lo * hi)
        inside = f**mid + x**mid < 1.0  # the point lies inside the curve of exponent mid
        hi = np.where(inside, mid, hi)
        lo = np.where(inside, lo, mid)
    return float(np.clip(np.median(np.sqrt(lo * hi)), *EXPONENT_RANGE))


#: Envelopes kept per (packed params, speed grid); the oldest is dropped beyond this many.
CACHE_SIZE = 256
_CACHE: dict[tuple[bytes, bytes], Envelope] = {}


def envelope_from_vehicle(params: VehicleParams, *, v_grid: FloatArray | None = None) -> Envelope:
    """The GGV envelope of a race car, from its own model in quasi-steady state on a flat road.

    Every figure is a quasi-steady state of the four-tire model: force and yaw-moment balance
    solved (Newton, continuation to the limit) for sideslip, steer and the drive torque or
    brake pedal, with loads from downforce and quasi-static load transfer, load-sensitive
    combined-slip tires whose slip ratios follow from each wheel's torque balance (wheel
    inertia included), the open differential and the fixed brake bias. A state is admissible
    when every wheel is on its stable branch (none locks or spins up), |β| ≤ BETA_MAX, the
    road-wheel angle is within the steering lock and the drive torque within what the engine
    gives at full throttle through the traction control.

    - lateral: the largest v²/R of a steady corner the car can hold at v. At low speed the
      steering lock limits it (the front slip angles the corner needs included), at high
      speed the power (the drive must cover drag plus cornering drag: at the top speed no
      corner is holdable); also the corner must not diverge faster than LAMBDA_MAX.
    - forward / braking: the largest net acceleration / deceleration on the straight (engine
      in its best gear or the rear traction; brakes at the fixed bias until the first axle's
      wheels reach their peak, engine brake, drag, rolling resistance).
    - combined: superellipse exponents fitted (`_superellipse_exponent`) to the largest
      acceleration and deceleration from steady corners at FIT_FRACTIONS of the lateral limit,
      FIT_SPEEDS (`combined_limits`), where the state must also keep its sideslip–yaw
      divergence within LAMBDA_MAX: braking in a turn with a fixed 54 % front bias unloads and
      overworks the rear (and locks the inner front), so p ≈ 1.3 for the AV-21, not the
      tire's friction ellipse; the traction side (open differential, inner rear wheel) ≈ 1.75.

    All formulas are the compiled functions of `promod.vehicle.physics` the kernel uses; the
    closed-loop checks are in `promod.vehicle.maneuvers` (`cornering_limit`,
    `full_throttle_circle`, `braking_in_turn`, `braking_test`, `top_speed_run`).

    Parameters
    ----------
    params : VehicleParams
        The car (setup applied).
    v_grid : ndarray, shape (K,), m/s, optional
        Ascending speeds, starting at or near 0; default 0–120 m/s every 2.5 m/s.

    Returns
    -------
    Envelope
        Cached per (params, v_grid): the same object for the same inputs (shared: do not
        modify its arrays in place; `scaled` and `dataclasses.replace` make new ones).
    """
    v = DEFAULT_V_GRID if v_grid is None else np.asarray(v_grid, dtype=np.float64)
    bad = v.ndim != 1 or v.size < 2 or not np.all(np.isfinite(v))
    if bad or np.any(np.diff(v) <= 0) or v[0] < 0:
        raise ConfigError("v_grid must be a finite, strictly ascending 1-D grid of speeds ≥ 0")
    p = params_to_array(params)
    key = (p.tobytes(), v.tobytes())
    if key not in _CACHE:
        ay, ax, axn = np.empty_like(v), np.empty_like(v), np.empty_like(v)
        _envelope_table(v, p, ay, ax, axn)
        lim = combined_limits(params)
        f = np.broadcast_to(lim["fraction"][None, :], lim["accel"].shape)
        fast = lim["accel_straight"] > 0.5  # well below top speed: a share means something
        p_accel = _superellipse_exponent(f[fast], lim["accel"][fast] / lim["accel_straight"][fast, None])
        p_brake = _superellipse_exponent(f, lim["decel"] / lim["decel_straight"][:, None])
        if len(_CACHE) >= CACHE_SIZE:
            del _CACHE[next(iter(_CACHE))]  # oldest first
        _CACHE[key] = Envelope(
            v=v.copy(), ay_max=np.maximum(ay, AY_FLOOR), ax_max=ax, ax_min=axn, exponent=p_brake, exponent_accel=p_accel
        )
    return _CACHE[key]


def vehicle_summary(params: VehicleParams) -> dict:
    """Headline figures of a car from its envelope (for `promod vehicle envelope --json`).

    Returns {"top_speed_mps": float, "decel_g_at_80mps": float, "lat_g": {"30": g, "50": g,
    "70": g}}: top speed [m/s], braking and lateral limits in g (9.80665 m/s²).
    """
    env = envelope_from_vehicle(params)
    return {
        "top_speed_mps": float(env.top_speed),
        "decel_g_at_80mps": float(env.decel(80.0) / G0),
        "lat_g": {k: float(env.lateral(float(k)) / G0) for k in ("30", "50", "70")},
    }
