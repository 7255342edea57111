"""`check_vehicle_model`: the contract every `VehicleModel` implementation must keep.

Run by the tests over each implementation (numba, no-JIT, adapters), as Gymnasium's
env_checker is run over every environment. Failures raise `ModelError` saying what broke.
"""

from __future__ import annotations

import numpy as np

from promod.errors import ModelError
from promod.vehicle.protocol import VehicleModel

__all__ = ["check_vehicle_model"]

REQUIRED_PREFIX = ("x", "y", "yaw", "vx", "vy", "r")
REQUIRED_FIELDS = ("ax", "ay", "gear", "steer")


def _fail(msg: str) -> None:
    raise ModelError(f"check_vehicle_model: {msg}")


def check_vehicle_model(model: VehicleModel, *, seconds: float = 2.0) -> None:
    """Check shapes, dtype, layout, finiteness under extreme inputs and determinism.

    Parameters
    ----------
    model : VehicleModel
        The model under test.
    seconds : float, s
        Simulated time of each extreme-input run (at 50 Hz control).

    Raises
    ------
    ModelError
        On the first broken promise, naming it.
    """
    if not isinstance(model, VehicleModel):
        _fail(f"{type(model).__name__} does not implement the VehicleModel protocol")
    fields = tuple(model.state_fields)
    if fields[:6] != REQUIRED_PREFIX:
        _fail(f"state_fields must start with {REQUIRED_PREFIX}, got {fields[:6]}")
    missing = [f for f in REQUIRED_FIELDS if f not in fields]
    if missing:
        _fail(f"state_fields lack {missing}")
    if not 0.0 < model.dt <= 1e-3 * (1 + 1e-12):
        _fail(f"dt must be in (0, 1 ms] (physics at ≥ 1 kHz), got {model.dt}")
    for name in ("steering_ratio", "max_steer", "wheelbase"):
        value = getattr(model, name)
        if not (np.isfinite(value) and value > 0):
            _fail(f"{name} must be finite and > 0, got {value}")
    n = len(fields)
    vx, gear = fields.index("vx"), fields.index("gear")

    # shapes and dtype
    one = model.initial_state(30.0)
    if one.shape != (1, n) or one.dtype != np.float64:
        _fail(f"initial_state(float) must be float64 (1, {n}), got {one.dtype} {one.shape}")
    speeds = np.array([0.0, 10.0, 40.0, 80.0])
    s0 = model.initial_state(speeds, x=1.0, y=-2.0, yaw=0.3)
    if s0.shape != (4, n) or not np.all(np.isfinite(s0)):
        _fail(f"initial_state((4,)) must be finite (4, {n}), got {s0.shape}")
    if not np.allclose(s0[:, vx], speeds) or not np.allclose(s0[:, :3], [1.0, -2.0, 0.3]):
        _fail("initial_state does not place the cars at the given pose and speed")
    if not np.all(s0[:, gear] >= 1):
        _fail("initial_state gears must be ≥ 1")
    keep = s0.copy()
    out = model.advance(s0, np.zeros((4, 3)), 10)
    if out.shape != s0.shape or out.dtype != np.float64:
        _fail(f"advance must return float64 {s0.shape}, got {out.dtype} {out.shape}")
    if not np.array_equal(s0, keep):
        _fail("advance modified its input state")
    if not np.array_equal(model.advance(s0, np.zeros((4, 3)), 0), s0):
        _fail("advance with 0 substeps must return the state unchanged")

    # extreme inputs, each from standstill and from high speed, 2 s at 50 Hz
    lock = 2.0 * model.max_steer * model.steering_ratio  # beyond the lock: must be clipped
    cases = np.array(
        [
            [lock, 1.0, 0.0],  # full lock, full throttle
            [-lock, 0.0, 1.0],  # full lock, full brake
            [0.0, 1.0, 1.0],  # both pedals
            [0.0, 5.0, -3.0],  # pedals out of range: clipped
            [lock, 1.0, 1.0],
            [0.0, 0.0, 1.0],  # braking (at standstill for the first speed)
            [0.0, 1.0, 0.0],  # full throttle (from standstill for the first speed)
        ]
    )
    start = np.array([0.0, 80.0])
    state = model.initial_state(np.repeat(start, len(cases)))
    inputs = np.tile(cases, (len(start), 1))
    steps = max(1, round(0.02 / model.dt))
    trace = []
    for _ in range(int(seconds * 50)):
        state = model.advance(state, inputs, steps)
        trace.append(state)
    if not np.all(np.isfinite(state)):
        bad = sorted({int(i) for i in np.argwhere(~np.isfinite(state))[:, 0]})
        _fail(f"non-finite state under extreme inputs {inputs[bad].tolist()}")

    # determinism and batch independence: the same car alone gives the same numbers
    again = model.initial_state(np.repeat(start, len(cases)))
    solo = model.initial_state(start[1:])
    for _ in range(int(seconds * 50)):
        again = model.advance(again, inputs, steps)
        solo = model.advance(solo, inputs[-1:], steps)
    if not np.array_equal(again, state):
        _fail("advance is not deterministic: the same run gave different states")
    if not np.allclose(solo[0], state[-1], rtol=1e-12, atol=1e-12):
        _fail("a car's result depends on the other cars in its batch")
