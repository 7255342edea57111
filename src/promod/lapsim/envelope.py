"""The performance envelope P (a GGV diagram): acceleration limits over speed.

Per speed on a grid: the lateral limit, the net longitudinal acceleration (power- and
traction-limited, drag included) and the net deceleration (brakes and drag), all in m/s² on a
flat road in quasi-steady state. Combined use follows a superellipse of exponent p:
(|ax|/ax_lim)^p + (|ay|/ay_lim)^p ≤ 1. `scaled(f)` gives the reduced envelope a cautious driver
uses on a new track. `envelope_from_vehicle` computes P from the race-car model itself, calling
the same compiled tire, load, aero and powertrain functions as the time-stepping kernel.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numba import njit

from promod._types import FloatArray
from promod.vehicle import VehicleParams, params_to_array
from promod.vehicle.layout import (
    G0, P_BRAKE_BIAS, P_BRAKE_TORQUE, P_D_LONG, P_EPS_LONG, P_FZ0, P_IZ, P_LF, P_LR, P_MASS,
    P_N_GEARS, P_RADIUS, P_REV_LIMIT, P_TRACK_F, P_TRACK_R,
)  # fmt: skip
from promod.vehicle.physics import (
    aero_forces, gear_ratio, initial_gear, peak_mu, rolling_resistance, slip_denominator,
    tire_forces, wheel_loads, wheel_torque,
)  # fmt: skip

__all__ = ["Envelope", "envelope_from_vehicle", "vehicle_summary"]


@dataclass(frozen=True, eq=False)
class Envelope:
    """GGV envelope tabulated on an ascending speed grid.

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
        Superellipse exponent p of the combined (ax, ay) limit.
    """

    v: FloatArray
    ay_max: FloatArray
    ax_max: FloatArray
    ax_min: FloatArray
    exponent: float = 2.0

    def lateral(self, v: FloatArray | float) -> FloatArray:
        """Lateral limit [m/s²] at speed v [m/s]."""
        return np.interp(v, self.v, self.ay_max)

    def accel(self, v: FloatArray | float, ay: FloatArray | float = 0.0) -> FloatArray:
        """Net forward acceleration available [m/s²] at speed v while using lateral ay."""
        return np.interp(v, self.v, self.ax_max) * self._longitudinal_share(v, ay)

    def decel(self, v: FloatArray | float, ay: FloatArray | float = 0.0) -> FloatArray:
        """Net deceleration available [m/s², positive] at speed v while using lateral ay."""
        return np.interp(v, self.v, self.ax_min) * self._longitudinal_share(v, ay)

    def _longitudinal_share(self, v: FloatArray | float, ay: FloatArray | float) -> FloatArray:
        ratio = np.clip(np.abs(ay) / self.lateral(v), 0.0, 1.0)
        return (1.0 - ratio**self.exponent) ** (1.0 / self.exponent)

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
            raise ValueError(f"envelope scale must be in (0, 1.5], got {factor}")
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
#: Below this speed [m/s] the lateral limit is extrapolated linearly in v² (grip ∝ normal load ∝
#: mg + ½ρClA·v²) from V_MIN_CORNER and 1.25·V_MIN_CORNER: steady circles there would be tighter
#: than the car's turning circle, so they say nothing about grip.
V_MIN_CORNER = 16.0
#: Sideslip [rad] beyond which a steady cornering state is not accepted as driveable.
BETA_MAX = 0.35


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
def _rear_slip(target, tan_a, fz, p):
    """Slip ratio κ at which a rear tire gives fx = target [N], by safeguarded Newton.

    Returns (κ, ok); ok is False when the target exceeds the tire's combined-slip capacity.
    """
    lo, hi = -1.0, 1.0
    k = 0.0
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
def _corner_residual(v, an, beta, delta, torque, p, res):
    """Steady-cornering residuals (Fx, Fy, Mz balance) at speed v, path acceleration an.

    Same car as the kernel: loads from the body accelerations, front wheels free rolling, the
    rear wheels sharing `torque` equally (open differential). Writes res (3,); returns ok.
    """
    vx = v * np.cos(beta)
    vy = v * np.sin(beta)
    r = an / v
    ax_b = -r * vy
    ay_b = r * vx
    fz_fl, fz_fr, fz_rl, fz_rr = wheel_loads(vx, ax_b, ay_b, p)
    lf = p[P_LF]
    lr = p[P_LR]
    hf = 0.5 * p[P_TRACK_F]
    hr = 0.5 * p[P_TRACK_R]
    cd = np.cos(delta)
    sd = np.sin(delta)
    vyf = vy + r * lf
    vyr = vy - r * lr
    fy_front = 0.0
    mz = 0.0
    fx_b = 0.0
    for side in range(2):
        sign = 1.0 if side == 0 else -1.0  # left, right
        vxw = vx - sign * r * hf
        ux = vxw * cd + vyf * sd
        uy = -vxw * sd + vyf * cd
        fz = fz_fl if side == 0 else fz_fr
        _, fy, _ = tire_forces(0.0, -uy / slip_denominator(ux, p), fz, p)
        fy_front += fy * cd
        fx_b -= fy * sd
        mz += lf * fy * cd + sign * hf * fy * sd
    ok = True
    fy_rear = 0.0
    target = 0.5 * torque / p[P_RADIUS]
    for side in range(2):
        sign = 1.0 if side == 0 else -1.0
        vxw = vx - sign * r * hr
        fz = fz_rl if side == 0 else fz_rr
        tan_a = -vyr / slip_denominator(vxw, p)
        k, good = _rear_slip(target, tan_a, fz, p)
        ok = ok and good
        fx, fy, _ = tire_forces(k, tan_a, fz, p)
        fy_rear += fy
        fx_b += fx
        mz += -lr * fy - sign * hr * fx
    drag, _, _ = aero_forces(vx, p)
    fx_b -= drag + rolling_resistance(vx, fz_fl + fz_fr + fz_rl + fz_rr, p)
    m = p[P_MASS]
    res[0] = fx_b - m * ax_b
    res[1] = fy_front + fy_rear - m * ay_b
    res[2] = mz * (p[P_MASS] / p[P_IZ])  # scaled to force-like units
    return ok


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
def _corner_newton(v, an, z, p):
    """Newton on (β, δ, T) for steady cornering at (v, an) from guess z (3,), in place.

    Returns True when it converged to a driveable state: |β| ≤ BETA_MAX and rear slips on the
    stable branch of the tire (drive torque is not limited by the engine: the GGV's lateral
    limit is the tires'; the power the tires' slip consumes is the lap simulation's concern).
    """
    res = np.zeros(3)
    res_j = np.zeros(3)
    trial = np.zeros(3)
    jac = np.zeros((3, 3))
    steps = np.array([1e-6, 1e-6, 1e-3])
    tol = 1e-3 * p[P_MASS]
    for _ in range(30):
        ok = _corner_residual(v, an, z[0], z[1], z[2], p, res)
        if not ok:
            return False
        norm = abs(res[0]) + abs(res[1]) + abs(res[2])
        if norm < tol:
            return abs(z[0]) <= BETA_MAX
        for j in range(3):
            for i in range(3):
                trial[i] = z[i]
            trial[j] += steps[j]
            _corner_residual(v, an, trial[0], trial[1], trial[2], p, res_j)
            for i in range(3):
                jac[i, j] = (res_j[i] - res[i]) / steps[j]
        dz, good = _solve3(jac, -res)
        if not good:
            return False
        # damp large steps (keeps Newton on the branch it started on)
        scale = 1.0
        if abs(dz[0]) > 0.05:
            scale = min(scale, 0.05 / abs(dz[0]))
        if abs(dz[1]) > 0.05:
            scale = min(scale, 0.05 / abs(dz[1]))
        for i in range(3):
            z[i] += scale * dz[i]
        if abs(z[0]) > 1.0 or abs(z[1]) > 1.0:
            return False
    return False


@njit(cache=True)
def _steady_lateral(v, p):
    """Largest steady path acceleration an = v²/R [m/s²] at speed v, by continuation in an."""
    drag, _, _ = aero_forces(v, p)
    z = np.array([0.0, 0.0, drag * p[P_RADIUS]])
    zt = np.zeros(3)
    an = 0.0
    step = 2.0
    while step > 2e-3:
        for i in range(3):
            zt[i] = z[i]
        if an == 0.0:
            zt[1] = (p[P_LF] + p[P_LR]) * step / (v * v)
        if _corner_newton(v, an + step, zt, p):
            an += step
            for i in range(3):
                z[i] = zt[i]
        else:
            step *= 0.5
    return an


@njit(cache=True)
def _lateral_limit(v, p):
    """Lateral limit [m/s²] at speed v; below V_MIN_CORNER linear in v² (see there)."""
    if v >= V_MIN_CORNER:
        return _steady_lateral(v, p)
    v1 = 1.25 * V_MIN_CORNER
    a0 = _steady_lateral(V_MIN_CORNER, p)
    a1 = _steady_lateral(v1, p)
    return a0 + (a1 - a0) * (v * v - V_MIN_CORNER**2) / (v1 * v1 - V_MIN_CORNER**2)


@njit(cache=True)
def _accel_limit(v, p):
    """Largest net forward acceleration [m/s²] at v, ay = 0: engine (best gear) or traction."""
    t_drive, _ = _best_wheel_torque(v, 1.0, p)
    f_engine = t_drive / p[P_RADIUS]
    m = p[P_MASS]
    ax = 0.0
    for _ in range(8):  # fixed point: longitudinal load transfer ↔ acceleration
        fz_fl, fz_fr, fz_rl, fz_rr = wheel_loads(v, ax, 0.0, p)
        grip = (peak_mu(fz_rl, p[P_D_LONG], p[P_EPS_LONG], p[P_FZ0]) * fz_rl
                + peak_mu(fz_rr, p[P_D_LONG], p[P_EPS_LONG], p[P_FZ0]) * fz_rr)
        drag, _, _ = aero_forces(v, p)
        fz_total = fz_fl + fz_fr + fz_rl + fz_rr
        ax = (min(f_engine, grip) - drag - rolling_resistance(v, fz_total, p)) / m
    return ax


@njit(cache=True)
def _decel_limit(v, p):
    """Largest net deceleration [m/s², > 0] at speed v, ay = 0: brakes at fixed bias within grip.

    The pedal rises until the first axle reaches its peak force (beyond, that axle locks); the
    closed-throttle engine brake in the gear the car holds adds to the rear.
    """
    m = p[P_MASS]
    r = p[P_RADIUS]
    gear = initial_gear(v / r, p)
    f_engine = -wheel_torque(v / r * gear_ratio(gear, p), 0.0, gear, p) / r
    bias = p[P_BRAKE_BIAS]
    t_max = p[P_BRAKE_TORQUE]
    decel = 0.0
    for _ in range(8):
        fl, fr, rl, rr = wheel_loads(v, -decel, 0.0, p)
        cap_f = (peak_mu(fl, p[P_D_LONG], p[P_EPS_LONG], p[P_FZ0]) * fl
                 + peak_mu(fr, p[P_D_LONG], p[P_EPS_LONG], p[P_FZ0]) * fr)
        cap_r = (peak_mu(rl, p[P_D_LONG], p[P_EPS_LONG], p[P_FZ0]) * rl
                 + peak_mu(rr, p[P_D_LONG], p[P_EPS_LONG], p[P_FZ0]) * rr)
        pedal_f = cap_f * r / (t_max * bias)
        pedal_r = max(cap_r - f_engine, 0.0) * r / (t_max * (1.0 - bias))
        pedal = min(1.0, pedal_f, pedal_r)
        drag, _, _ = aero_forces(v, p)
        resist = drag + rolling_resistance(v, fl + fr + rl + rr, p)
        decel = (pedal * t_max / r + f_engine + resist) / m
    return decel


@njit(cache=True)
def _envelope_table(v_grid, p, ay, ax, axn):
    for i in range(v_grid.shape[0]):
        ay[i] = _lateral_limit(v_grid[i], p)
        ax[i] = _accel_limit(v_grid[i], p)
        axn[i] = _decel_limit(v_grid[i], p)


#: Envelopes kept per (packed params, speed grid); the oldest is dropped beyond this many.
CACHE_SIZE = 256
_CACHE: dict[tuple[bytes, bytes], Envelope] = {}


def envelope_from_vehicle(params: VehicleParams, *, v_grid: FloatArray | None = None) -> Envelope:
    """The GGV envelope of a race car, from its own model in quasi-steady state on a flat road.

    Per speed: the lateral limit is the largest path acceleration v²/R of a steady cornering
    state of the four-tire model (force and yaw-moment balance solved for sideslip, steer and
    rear drive torque, by continuation to the fold; loads with downforce and load transfer,
    load-sensitive combined-slip tires, drive torque within the engine's at that speed,
    |β| ≤ 0.35 rad); the forward limit is the engine's best-gear force or the rear axle's
    peak traction, less drag and rolling resistance; the braking limit is the fixed-bias brake
    force when the first axle reaches its peak, plus drag, rolling resistance and engine brake.
    The combined shape is the friction ellipse of the normalised-slip tire model (exponent 2).
    All formulas are the compiled functions of `promod.vehicle.physics` the kernel uses.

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
        raise ValueError("v_grid must be a finite, strictly ascending 1-D grid of speeds ≥ 0")
    p = params_to_array(params)
    key = (p.tobytes(), v.tobytes())
    if key not in _CACHE:
        ay, ax, axn = np.empty_like(v), np.empty_like(v), np.empty_like(v)
        _envelope_table(v, p, ay, ax, axn)
        if len(_CACHE) >= CACHE_SIZE:
            del _CACHE[next(iter(_CACHE))]  # oldest first
        _CACHE[key] = Envelope(v=v.copy(), ay_max=ay, ax_max=ax, ax_min=axn, exponent=2.0)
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
