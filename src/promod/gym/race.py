"""`RaceEnv`: one car on one circuit as a Gymnasium environment (id ``promod/Race-v0``).

It observes what ProMoD's policy sees and ends episodes as `simulate_laps` ends laps, so a
Gymnasium agent drives the same task as the simulator's drivers.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from promod._types import FloatArray
from promod.drivers.baseline import BaselineDriver
from promod.errors import ConfigError
from promod.model.features import DEFAULT_PREVIEW_TIMES, DEFAULT_V_MIN, car_state_from_state, compute_features
from promod.model.features import feature_names as _feature_names
from promod.model.target_lines import TargetLines
from promod.model.target_trajectory import TargetTrajectory
from promod.sim import Failure, FailureCriteria, start_pose
from promod.sim.stepper import Stepper
from promod.track import Circuit
from promod.track.library import load_track
from promod.vehicle import SingleTrack, load_preset
from promod.vehicle.protocol import VehicleModel

__all__ = ["TERMINAL_FAILURES", "RaceEnv", "baseline_target"]

#: Failures that end the episode as a terminal state of the task; TIMEOUT is a truncation.
TERMINAL_FAILURES = frozenset({Failure.OFF_TRACK, Failure.SPIN, Failure.STALL, Failure.NUMERICAL})
_BIG = np.float32(1e6)  # observation bound: NaN entries (a feature the model lacks) become 0, ±inf ±this


def baseline_target(model: VehicleModel, circuit: Circuit) -> TargetLines:
    """The baseline driver's minimum-curvature line and its QSS speed profile as one target line,
    on `TargetTrajectory.grid` of the circuit (a deterministic target when no demonstrations exist)."""
    drv = BaselineDriver(model, circuit)
    s = TargetTrajectory.grid(float(circuit.length))
    n = np.interp(s, circuit.s, drv.line_n, period=circuit.length)
    x, y, _ = circuit.to_cartesian(s, n)
    s_line, _ = drv.line.to_frenet(x, y)
    prof = drv.speed_profile
    v = np.maximum(np.interp(s_line, prof.s, prof.v, period=drv.line.length), 1.0)
    return TargetLines(s, float(circuit.length), x[None], y[None], v[None])


def _line_n(lines: TargetLines, circuit: Circuit) -> FloatArray:
    """Offsets at the circuit's knots of the first line (where the car starts)."""
    s_line, n_line = circuit.to_frenet(lines.x[0], lines.y[0])
    order = np.argsort(s_line)
    return np.interp(circuit.s, s_line[order], n_line[order], period=circuit.length)


class RaceEnv(gymnasium.Env):
    """A car driving flying laps; Gymnasium's terminated/truncated kept as `Failure` keeps them.

    Parameters
    ----------
    track : str or Circuit
        A built-in circuit name, a TUMFTM CSV path, or a `Circuit`.
    vehicle : VehicleModel or None
        The car (default: `SingleTrack` of `preset`); any `VehicleModel`, e.g. an `FmuVehicle`.
    preset : str
        Vehicle preset when `vehicle` is None.
    target : TargetTrajectory, TargetLines or None
        The line the features are computed against. A `TargetTrajectory` draws a new line at each
        reset and each lap, from the environment's seeded generator (ProMoD's own behaviour); a
        `TargetLines` (batch 1) is fixed; None: `baseline_target` (minimum-curvature line).
    laps : int
        Laps after which the episode is truncated.
    max_time : float or None, s
        Time limit of one lap (a lap longer than this is a TIMEOUT, a truncation); None: 600 s.
    control_hz : float, Hz
        Rate of `step` (1/control_hz a whole number of model steps).
    off_track_margin : float, m
        As in `simulate_laps`.
    criteria : FailureCriteria or None
        Spin and stall thresholds (its `max_lap_time` is replaced by `max_time`).
    preview_times, v_min
        Feature options (`compute_features`).

    The observation is the car's state, its Frenet coordinates and ProMoD's features against a
    target line (`model.features.compute_features`: the same numbers the policy sees), the action
    the `Driver` protocol's inputs, the reward the progress along the reference line [m]. An episode
    ends as a lap in `simulate_laps` does (`sim.Stepper` runs the same bookkeeping): OFF_TRACK,
    SPIN, STALL and NUMERICAL terminate it; the lap limit and the time limit (TIMEOUT) truncate it.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        track: str | Circuit = "halvorsund",
        *,
        vehicle: VehicleModel | None = None,
        preset: str = "av21",
        target: TargetTrajectory | TargetLines | None = None,
        laps: int = 1,
        max_time: float | None = None,
        control_hz: float = 100.0,
        off_track_margin: float = 1.0,
        criteria: FailureCriteria | None = None,
        preview_times: tuple[float, ...] = DEFAULT_PREVIEW_TIMES,
        v_min: float = DEFAULT_V_MIN,
        render_mode: str | None = None,
    ) -> None:
        if render_mode is not None:
            raise ConfigError(f"RaceEnv: render_mode {render_mode!r} is not supported; use None")
        self.circuit = track if isinstance(track, Circuit) else load_track(track)
        self.vehicle = vehicle if vehicle is not None else SingleTrack(load_preset(preset))
        length = self.circuit.length
        if isinstance(target, TargetTrajectory | TargetLines) and abs(target.length - length) > 1e-6 * length:
            raise ConfigError(
                f"RaceEnv: target of length {target.length:.1f} m does not fit circuit "
                f"{self.circuit.name!r} ({self.circuit.length:.1f} m)"
            )
        if isinstance(target, TargetLines) and target.batch != 1:
            raise ConfigError(f"RaceEnv: a fixed target must be one line, got a batch of {target.batch}")
        self.target = target if target is not None else baseline_target(self.vehicle, self.circuit)
        if max_time is not None and not max_time > 0:
            raise ConfigError(f"RaceEnv: max_time must be > 0 s, got {max_time}")
        base = criteria or FailureCriteria()
        criteria = FailureCriteria(
            base.spin_sideslip, base.spin_min_speed, base.stall_speed, base.stall_time, max_lap_time=max_time
        )
        self.laps = int(laps)
        self._stepper = Stepper(
            self.vehicle,
            self.circuit,
            batch=1,
            laps=self.laps,
            control_hz=control_hz,
            off_track_margin=off_track_margin,
            criteria=criteria,
        )
        self.preview_times, self.v_min = tuple(float(t) for t in preview_times), float(v_min)
        self.feature_names = _feature_names(self.preview_times)
        self.state_fields = tuple(self.vehicle.state_fields)
        #: What each observation column is: the state fields, s and n, then the features.
        self.observation_names: tuple[str, ...] = (*self.state_fields, "s", "n", *self.feature_names)
        lock = float(self.vehicle.max_steer * self.vehicle.steering_ratio)
        self.action_space = spaces.Box(
            np.array([-lock, 0.0, 0.0], dtype=np.float32),
            np.array([lock, 1.0, 1.0], dtype=np.float32),
            dtype=np.float32,
        )
        self.observation_space = spaces.Box(-_BIG, _BIG, shape=(len(self.observation_names),), dtype=np.float32)
        self._lines: TargetLines | None = None
        self._prev = np.zeros((1, 3))
        self._lap = 0
        self._obs = None

    @property
    def sim_observation(self):
        """The simulator's `Observation` of the current step (a promod `Driver` can act on it)."""
        if self._obs is None:
            raise gymnasium.error.ResetNeeded("RaceEnv: no observation before reset")
        return self._obs

    @property
    def target_lines(self) -> TargetLines:
        """The target line the features are computed against this lap."""
        return self._lines

    def _draw(self) -> TargetLines:
        if isinstance(self.target, TargetTrajectory):
            return self.target.sample(1, rng=self.np_random)
        return self.target

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Put the car on the start line, on its target line, at the line's speed there.

        options: ``{"start_speed": m/s}`` overrides the speed.
        """
        super().reset(seed=seed)
        self._lines = self._draw()
        x0, y0, psi0, _ = start_pose(self.circuit, _line_n(self._lines, self.circuit))
        v0 = float((options or {}).get("start_speed", np.interp(0.0, self._lines.s, self._lines.v[0])))
        state = self.vehicle.initial_state(np.array([v0]), x=np.array([x0]), y=np.array([y0]), yaw=np.array([psi0]))
        self._obs = self._stepper.reset(state)
        self._prev = np.zeros((1, 3))
        self._lap = 0
        return self._observation(), self._info()

    def step(self, action):
        if self._obs is None:
            raise gymnasium.error.ResetNeeded("RaceEnv.step called before reset")
        u = np.asarray(action, dtype=np.float64).reshape(1, 3)
        before = float(self._obs.progress[0])
        self._obs = obs = self._stepper.step(u)
        self._prev = np.clip(u, self.action_space.low.astype(float), self.action_space.high.astype(float))
        reward = float(obs.progress[0] - before)  # metres along the reference line this step
        if int(obs.lap[0]) > self._lap:
            self._lap = int(obs.lap[0])
            if self._lap < self.laps:
                self._lines = self._draw()  # a new lap, a new target line
        failure = self._stepper.failures[0]
        terminated = failure in TERMINAL_FAILURES
        truncated = failure is Failure.TIMEOUT or self._lap >= self.laps
        return self._observation(), reward, bool(terminated), bool(truncated), self._info()

    def _observation(self) -> np.ndarray:
        obs = self._obs
        car = car_state_from_state(obs.state, obs.s, obs.n, self._prev, fields=self.state_fields)
        x = compute_features(car, self._lines, self.circuit, preview_times=self.preview_times, v_min=self.v_min)
        out = np.concatenate([obs.state[0], obs.s, obs.n, x[0]]).astype(np.float32)
        return np.clip(np.nan_to_num(out, nan=0.0), -_BIG, _BIG)

    def _info(self) -> dict[str, Any]:
        obs, failure = self._obs, self._stepper.failures[0]
        times = self._stepper.lap_times[0]
        return {
            "t": float(obs.t),
            "s": float(obs.s[0]),
            "n": float(obs.n[0]),
            "lap": int(obs.lap[0]),
            "progress": float(obs.progress[0]),
            "failure": None if failure is None else failure.name.lower(),
            "lap_times": [float(t) for t in times if np.isfinite(t)],
        }
