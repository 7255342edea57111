"""Conformance checks for drivers (Gymnasium's env_checker, for the Driver protocol).

`check_driver` feeds a driver observations built from a vehicle model's own states (ordinary
and extreme: standing, fast, sideways, at the track edge) and checks what every driver must do:
shapes and dtype, finite inputs within their ranges, no writing into the observation, and the
same seed giving the same actions. Run by the tests over every driver implementation.
"""

from __future__ import annotations

import numpy as np

from promod.errors import ModelError
from promod.sim.driver import Driver, Observation
from promod.sim.rollout import start_pose
from promod.track import Circuit
from promod.vehicle.protocol import VehicleModel

__all__ = ["check_driver"]


def _observations(model: VehicleModel, circuit: Circuit, batch: int, steps: int, seed: int):
    """A fixed sequence of observations: cars spread over the lap, some in extreme states."""
    gen = np.random.default_rng(seed)
    fields = tuple(model.state_fields)
    ivx, ivy, ir = (fields.index(f) for f in ("vx", "vy", "r"))
    out = []
    for step in range(steps):
        s = np.mod(gen.uniform(0.0, circuit.length, batch) + 10.0 * step, circuit.length)
        wl, wr = circuit.widths(s)
        n = gen.uniform(-1.0, 1.0, batch) * np.minimum(wl, wr)
        speed = gen.uniform(0.0, 90.0, batch)
        speed[0] = 0.0  # standing
        x, y, psi = circuit.to_cartesian(s, n)
        yaw = psi + gen.normal(0.0, 0.05, batch)
        if batch > 1:
            n[1] = wl[1] + 0.9  # just beyond the left edge
            x[1], y[1], _ = circuit.to_cartesian(s[1], n[1])
        if batch > 2:
            yaw[2] = psi[2] + 0.4  # sliding
        state = np.ascontiguousarray(model.initial_state(speed, x=x, y=y, yaw=yaw), dtype=float)
        if batch > 2:
            state[2, ivy] = 0.3 * state[2, ivx]
            state[2, ir] = 0.8
        state.flags.writeable = False
        arrays = [s.copy(), n.copy(), np.zeros(batch, dtype=np.int64), s.copy(), np.ones(batch, bool)]
        for a in arrays:
            a.flags.writeable = False
        s_ro, n_ro, lap, prog, active = arrays
        out.append(Observation(state, s_ro, n_ro, 0.02 * step, circuit, lap, prog, active))
    return out


def check_driver(
    driver: Driver,
    model: VehicleModel,
    circuit: Circuit,
    *,
    batch: int = 4,
    steps: int = 6,
    seed: int = 0,
) -> None:
    """Raise `ModelError` saying what is wrong if `driver` breaks the Driver protocol.

    Checks: `reset`/`act` exist; `act` returns shape (batch, 3) float64, finite, throttle and
    brake in [0, 1], for ordinary and extreme states; the observation is not written (its
    arrays are read-only); two runs reset with the same seed give identical actions; a
    `StartingDriver`'s `line_n` fits the circuit and its speed profile is positive and finite.
    """
    name = type(driver).__name__
    for meth in ("reset", "act"):
        if not callable(getattr(driver, meth, None)):
            raise ModelError(f"{name} has no {meth}() method; a Driver needs reset and act")
    observations = _observations(model, circuit, batch, steps, seed)
    runs = []
    for _ in range(2):
        driver.reset(batch, rng=np.random.default_rng(seed))
        actions = []
        for k, obs in enumerate(observations):
            try:
                u = driver.act(obs)
            except ValueError as exc:  # read-only arrays raise "assignment destination is read-only"
                raise ModelError(f"{name}.act failed at step {k}: {exc}") from exc
            u = np.asarray(u)
            if u.shape != (batch, 3):
                raise ModelError(f"{name}.act returned shape {u.shape} at step {k}, expected ({batch}, 3)")
            if u.dtype != np.float64:
                raise ModelError(f"{name}.act returned dtype {u.dtype} at step {k}, expected float64")
            if not np.all(np.isfinite(u)):
                raise ModelError(f"{name}.act returned non-finite inputs at step {k}: {u}")
            if np.any(u[:, 1:] < 0.0) or np.any(u[:, 1:] > 1.0):
                raise ModelError(f"{name}.act throttle/brake outside [0, 1] at step {k}: {u[:, 1:]}")
            actions.append(u.copy())
        runs.append(np.stack(actions))
    if not np.array_equal(runs[0], runs[1]):
        worst = float(np.max(np.abs(runs[0] - runs[1])))
        raise ModelError(f"{name}: same seed, different actions (max difference {worst:g})")
    line_n = getattr(driver, "line_n", None)
    if line_n is not None:
        try:
            start_pose(circuit, line_n)
        except ValueError as exc:
            raise ModelError(f"{name}.line_n: {exc}") from exc
    profile = getattr(driver, "speed_profile", None)
    if profile is not None and not (np.all(np.isfinite(profile.v)) and np.all(profile.v > 0.0)):
        raise ModelError(f"{name}.speed_profile must be positive and finite")
