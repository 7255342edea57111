"""The closed loop one control step at a time, for callers that own the loop (Gymnasium, agents).

`simulate_laps` runs a driver to the end; an environment instead hands one action in and gets one
observation out. `Stepper` keeps the same buffers and calls the same compiled bookkeeping
(`sim._kernels.update`: Frenet tracking, lap counting, failure classification), so a car fails
here exactly when it would fail in `simulate_laps`.
"""

from __future__ import annotations

import numpy as np

from promod._types import FloatArray
from promod.errors import ConfigError
from promod.sim import _kernels as K
from promod.sim.driver import Observation
from promod.sim.results import Failure
from promod.sim.rollout import FailureCriteria, _state_index, _substeps
from promod.track import Circuit
from promod.vehicle.protocol import VehicleModel

__all__ = ["Stepper"]


class Stepper:
    """B cars on one circuit advanced one control period per `step`.

    Parameters
    ----------
    model : VehicleModel
    circuit : Circuit
    batch, laps : int
        Cars, and the laps after which a car stops (finished).
    control_hz : float, Hz
        1/control_hz must be a whole number of model steps.
    off_track_margin : float, m
    criteria : FailureCriteria or None
        Spin, stall, timeout; `max_lap_time` None means 600 s here (there is no driver profile).
    """

    def __init__(
        self,
        model: VehicleModel,
        circuit: Circuit,
        *,
        batch: int = 1,
        laps: int = 1,
        control_hz: float = 100.0,
        off_track_margin: float = 1.0,
        criteria: FailureCriteria | None = None,
    ) -> None:
        if batch < 1 or laps < 1:
            raise ConfigError(f"batch and laps must be ≥ 1, got batch={batch}, laps={laps}")
        if not (np.isfinite(off_track_margin) and off_track_margin >= 0.0):
            raise ConfigError(f"off_track_margin must be ≥ 0 m, got {off_track_margin}")
        criteria = criteria or FailureCriteria()
        self.model, self.circuit, self.batch, self.laps = model, circuit, int(batch), int(laps)
        self._idx = _state_index(model)
        self._n_sub = _substeps(model, control_hz)
        self.dt = self._n_sub * float(model.dt)
        max_lap = 600.0 if criteria.max_lap_time is None else criteria.max_lap_time
        self._crit = np.array(
            [
                off_track_margin,
                criteria.spin_sideslip,
                criteria.spin_min_speed,
                criteria.stall_speed,
                criteria.stall_time,
                max_lap,
            ]
        )
        self._w_left = np.ascontiguousarray(circuit.w_left, dtype=float)
        self._w_right = np.ascontiguousarray(circuit.w_right, dtype=float)
        self._trace = np.empty((K.N_TRACE, batch, 1))  # one sample, overwritten every step
        self.state = np.zeros((batch, len(model.state_fields)))
        self.t = 0.0

    def reset(self, state: FloatArray) -> Observation:
        """Start from `state` (B, n_state) at t = 0; the first observation."""
        state = np.asarray(state, dtype=float)
        if state.shape != (self.batch, len(self.model.state_fields)):
            n_state = len(self.model.state_fields)
            raise ConfigError(f"state must have shape ({self.batch}, {n_state}), got {state.shape}")
        b, c = self.batch, self.circuit
        self.state = np.ascontiguousarray(state.copy())
        self._new = np.empty_like(self.state)
        self._fcar = np.zeros((K.N_FCAR, b))
        self._fcar[K.F_FAIL_S] = np.nan
        self._icar = np.zeros((K.N_ICAR, b), dtype=np.int64)
        self._active = np.ones(b, dtype=bool)
        self._lap_end_t = np.full((b, self.laps), np.nan)
        self._lap_first = np.zeros((b, self.laps + 1), dtype=np.int64)
        x, y = self.state[:, self._idx[0]].copy(), self.state[:, self._idx[1]].copy()
        K.project_many(c.cx, c.cy, c.ds, c.length, x, y, np.zeros(b), self._fcar[K.F_S], self._fcar[K.F_N])
        self._fcar[K.F_PROG] = (self._fcar[K.F_S] + 0.5 * c.length) % c.length - 0.5 * c.length
        self.t = 0.0
        return self.observation()

    def step(self, inputs: FloatArray) -> Observation:
        """Hold `inputs` (B, 3) for one control period; the next observation (inactive cars frozen)."""
        u = np.ascontiguousarray(np.broadcast_to(np.asarray(inputs, dtype=np.float64), (self.batch, 3)))
        c = self.circuit
        self.model.advance_into(self.state, u, self._n_sub, self._new)
        K.update(
            0,
            self.t + self.dt,
            self.dt,
            self.state,
            self._new,
            u,
            self._idx,
            c.cx,
            c.cy,
            c.ds,
            c.length,
            self._w_left,
            self._w_right,
            self._crit,
            self.laps,
            self._fcar,
            self._icar,
            self._active,
            self._lap_end_t,
            self._lap_first,
            self._trace,
        )
        self.t += self.dt
        return self.observation()

    def observation(self) -> Observation:
        """The current observation (copies: valid after the next step)."""
        f = self._fcar
        return Observation(
            self.state.copy(),
            f[K.F_S].copy(),
            f[K.F_N].copy(),
            self.t,
            self.circuit,
            self._icar[K.I_LAP].copy(),
            f[K.F_PROG].copy(),
            self._active.copy(),
        )

    @property
    def failures(self) -> list[Failure | None]:
        """Per car the failure that stopped it, None if none (driving or finished)."""
        return [Failure(int(c)) if c else None for c in self._icar[K.I_FAIL]]

    @property
    def lap_times(self) -> FloatArray:
        """Completed lap times [s], shape (B, laps); nan where not (yet) completed."""
        start = np.concatenate([np.zeros((self.batch, 1)), self._lap_end_t[:, :-1]], axis=1)
        return self._lap_end_t - start
