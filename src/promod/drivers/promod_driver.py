"""The ProMoD driver: a sampled target line, local-path and perception features, a recurrent policy.

Per lap each car draws its target line from the track's global target trajectory
(`TargetTrajectory`); every control step its features against that line go through the trained
network (`model.bundle`), whose hidden state runs on across laps as a driver's does.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np

from promod._types import FloatArray
from promod.drivers._promod_kernels import commands
from promod.errors import ModelError
from promod.lapsim.qss import SpeedProfile
from promod.model.bundle import Bundle
from promod.model.demonstrations import input_columns
from promod.model.ensemble import PolicyEnsemble, load_model
from promod.model.features import LiveFeatures
from promod.model.target_lines import TargetLines
from promod.model.target_trajectory import TargetTrajectory
from promod.sim.driver import Observation
from promod.track import Circuit
from promod.vehicle.layout import STATE_FIELDS

__all__ = ["ProModDriver"]

#: Control steps the network runs on the first observation before it acts: a car starts at
#: speed on its line, so the recurrent state should be that of a driver already driving, not
#: zero (from zero the first commands are a transient that can unsettle the car).
WARM_UP_STEPS = 100


class ProModDriver:
    """ProMoD for a batch of cars (a `StartingDriver`: cars start on the mean line).

    Parameters
    ----------
    bundle : Bundle, sequence of Bundle, or path
        The trained policy (`promod train`), or an ensemble's members (their mean action); a
        path may be a bundle or an ensemble directory (`model.ensemble`).
    target : TargetTrajectory
        The track's global target trajectory (fitted on demonstrations, generalized, adapted).
    circuit : Circuit
        The circuit driven (the target's track).
    sample_lines : bool
        Draw a line per car and lap (True, ProMoD); False: every car follows the mean line.
    state_fields : sequence of str
        The columns of the states it observes: the driven model's `state_fields` (default the
        native `SingleTrack`'s); an `FmuVehicle` has its own.
    """

    def __init__(
        self,
        bundle: Bundle | Sequence[Bundle] | str | os.PathLike[str],
        target: TargetTrajectory,
        circuit: Circuit,
        *,
        sample_lines: bool = True,
        state_fields: Sequence[str] = STATE_FIELDS,
    ) -> None:
        if isinstance(bundle, Bundle):
            members = [bundle]
        elif isinstance(bundle, (str, os.PathLike)):
            members = load_model(bundle)
        else:
            members = list(bundle)
        self.members: list[Bundle] = members
        self.bundle = members[0]
        self.preview_times = tuple(float(t) for t in self.bundle.extra.get("preview_times", ()))
        if not self.preview_times:
            raise ModelError(f"{self.bundle.path}: config.json has no preview_times; retrain the bundle")
        try:
            self._columns = input_columns(self.bundle.feature_names, self.preview_times)
        except ModelError as exc:
            raise ModelError(f"{self.bundle.path}: {exc}; retrain the bundle") from None
        self.v_min = float(self.bundle.extra.get("v_min", 5.0))
        if abs(target.length - circuit.length) > 1e-6 * circuit.length:
            raise ModelError(
                f"target trajectory of {target.track!r} ({target.length:.1f} m) does not fit "
                f"circuit {circuit.name!r} ({circuit.length:.1f} m)"
            )
        self.target = target
        self.circuit = circuit
        self.sample_lines = sample_lines
        self.state_fields: tuple[str, ...] = tuple(state_fields)
        self.policy = members[0].policy() if len(members) == 1 else PolicyEnsemble([m.policy() for m in members])
        mean = target.mean_lines()
        self.mean_line: TargetLines = mean
        self.line_n, self.speed_profile = _start_line(mean, circuit)
        self.reset(1, rng=np.random.default_rng(0))

    def reset(self, batch: int, *, rng: np.random.Generator) -> None:
        self._rng = rng
        self.lines = self._draw(batch)
        self.laps_started = np.zeros(batch, dtype=np.int64)
        self.policy.reset(batch)
        self._features = LiveFeatures(
            batch, self._columns, preview_times=self.preview_times, v_min=self.v_min, fields=self.state_fields
        )
        self._prev = np.zeros((batch, 3))
        self._out = np.zeros((batch, 3))
        self._t_prev: float | None = None

    def _draw(self, size: int) -> TargetLines:
        if not self.sample_lines:
            return TargetLines(
                self.mean_line.s,
                self.mean_line.length,
                *(np.repeat(a, size, axis=0) for a in (self.mean_line.x, self.mean_line.y, self.mean_line.v)),
            )
        return self.target.sample(size, rng=self._rng)

    def _new_laps(self, cars: np.ndarray) -> None:
        """Fresh target lines for the cars that just crossed the start line."""
        fresh = self._draw(cars.size)
        x, y, v = self.lines.x.copy(), self.lines.y.copy(), self.lines.v.copy()
        x[cars], y[cars], v[cars] = fresh.x, fresh.y, fresh.v
        self.lines = TargetLines(self.lines.s, self.lines.length, x, y, v)

    def act(self, obs: Observation) -> FloatArray:
        crossed = obs.lap > self.laps_started
        if crossed.any():
            cars = np.flatnonzero(crossed)
            self.laps_started[cars] = obs.lap[cars]
            self._new_laps(cars)
        x = self._features(obs.state, obs.s, obs.n, self._prev, self.lines, obs.circuit)
        if self._t_prev is None or obs.t <= self._t_prev:  # a new run: the driver settles in first
            self.policy.reset(x.shape[0])
            for _ in range(WARM_UP_STEPS):
                self.policy.step(x)
        self._t_prev = obs.t
        commands(self.policy.step(x), self._out, self._prev)
        return self._out


def _start_line(mean: TargetLines, circuit: Circuit) -> tuple[FloatArray, SpeedProfile]:
    """The mean line as offsets at the circuit's knots and its speed profile from the start."""
    s_line, n_line = circuit.to_frenet(mean.x[0], mean.y[0])
    order = np.argsort(s_line)
    n = np.interp(circuit.s, s_line[order], n_line[order], period=circuit.length)
    v = mean.v[0]
    seg, dt = (a[0] for a in mean.steps())
    t = np.concatenate([[0.0], np.cumsum(dt)[:-1]])
    s = np.concatenate([[0.0], np.cumsum(seg)[:-1]])
    zeros = np.zeros_like(v)
    return n, SpeedProfile(s=s, v=v, t=t, lap_time=float(dt.sum()), ax=zeros, ay=zeros, closed=True)
