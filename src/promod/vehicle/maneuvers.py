"""Standard closed-loop manoeuvres that measure a car's limits by driving its model.

Constant-speed steer ramp (ISO 4138, slowly increasing steer), braking from speed with the best
constant pedal, and a full-throttle top-speed run. They work on any `VehicleModel` whose state
names "vx", "vy", "ax", "ay" and check the envelope (`promod.lapsim.envelope`) against the
time-stepping model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from promod._types import FloatArray
from promod.vehicle.protocol import VehicleModel

__all__ = ["BrakingResult", "braking_test", "steer_ramp", "top_speed_run"]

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
