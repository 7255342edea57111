"""What a simulated lap produced: the typed failure, the lap result and its trace.

A car off the track is a result, not an exception: every car and lap gets a `LapResult`, with
`failure` saying why a lap did not complete (Gymnasium keeps "terminated" apart from "truncated";
here a failure ends the car's run and `TIMEOUT` is the truncation).
"""

from __future__ import annotations

import enum
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, fields

import numpy as np

from promod._types import FloatArray

__all__ = ["TRACE_FIELDS", "Failure", "LapResult", "SimResult", "Trace"]


class Failure(enum.IntEnum):
    """Why a lap did not complete.

    OFF_TRACK: the centre of gravity beyond a track edge by more than the off-track margin (with
    the default ~1 m, all four wheels are off). SPIN: |sideslip| above the spin threshold, or the
    heading more than 90° from the track direction. STALL: speed below the stall speed for the
    stall time. NUMERICAL: a non-finite state. TIMEOUT: the lap took longer than the time limit.
    NOT_STARTED: the car failed on an earlier lap, so this lap was never driven.
    """

    OFF_TRACK = 1
    SPIN = 2
    STALL = 3
    NUMERICAL = 4
    TIMEOUT = 5
    NOT_STARTED = 6


#: Trace arrays in the order the simulator records them.
TRACE_FIELDS: tuple[str, ...] = (
    "t",
    "s",
    "n",
    "x",
    "y",
    "psi",
    "vx",
    "vy",
    "r",
    "ax",
    "ay",
    "steer",
    "throttle",
    "brake",
    "gear",
    "sideslip",
)


@dataclass(frozen=True, eq=False)
class Trace:
    """One lap of one car at control rate: sample k is the state at time t[k] and the action the
    driver chose from it (applied until t[k+1]).

    Attributes
    ----------
    t : ndarray, shape (T,), s
        Time since the car crossed the start line to begin this lap (the crossing is interpolated
        between control steps, so t[0] is in [0, 1/control_hz)).
    s, n : ndarray, shape (T,), m
        Frenet coordinates on the circuit's reference line (s wraps at the lap length; n > 0 left).
    x, y, psi : ndarray, shape (T,)
        Position [m] and yaw angle [rad].
    vx, vy, r : ndarray, shape (T,)
        Body-frame velocities [m/s] and yaw rate [rad/s].
    ax, ay : ndarray, shape (T,), m/s²
        Body-frame accelerations as the vehicle model reports them (nan if it does not).
    steer, throttle, brake : ndarray, shape (T,)
        The driver's inputs: steering-wheel angle [rad], throttle and brake pedal [0, 1].
    gear : ndarray, shape (T,)
        Engaged gear (as float; nan if the model has none).
    sideslip : ndarray, shape (T,), rad
        Body sideslip angle atan2(vy, vx).
    """

    t: FloatArray
    s: FloatArray
    n: FloatArray
    x: FloatArray
    y: FloatArray
    psi: FloatArray
    vx: FloatArray
    vy: FloatArray
    r: FloatArray
    ax: FloatArray
    ay: FloatArray
    steer: FloatArray
    throttle: FloatArray
    brake: FloatArray
    gear: FloatArray
    sideslip: FloatArray

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def speed(self) -> FloatArray:
        """Speed over ground [m/s], shape (T,)."""
        return np.hypot(self.vx, self.vy)

    @classmethod
    def empty(cls) -> Trace:
        """A trace with no samples (a lap that was never driven)."""
        return cls(**{f.name: np.empty(0) for f in fields(cls)})


@dataclass(frozen=True, eq=False)
class LapResult:
    """One lap of one car.

    Attributes
    ----------
    completed : bool
        The car crossed the line at the end of this lap.
    lap_time : float, s
        Start-line to start-line time; nan when not completed.
    failure : Failure or None
        Why the lap did not complete; None when it did.
    failure_s : float, m
        Circuit distance s where the failure was detected; nan if none (and for NOT_STARTED).
    trace : Trace
        The lap's samples at control rate (empty for NOT_STARTED).
    """

    completed: bool
    lap_time: float
    failure: Failure | None
    failure_s: float
    trace: Trace


@dataclass(frozen=True, eq=False)
class SimResult(Sequence[Sequence[LapResult]]):
    """Results of `simulate_laps`: `result[b][k]` is car b's lap k (a sequence of sequences).

    Attributes
    ----------
    laps : tuple of tuple of LapResult
        Per car, per lap.
    control_hz : float
        The rate the driver acted at (and the traces were sampled at).
    """

    laps: tuple[tuple[LapResult, ...], ...]
    control_hz: float

    def __getitem__(self, i):  # type: ignore[override]
        return self.laps[i]

    def __len__(self) -> int:
        return len(self.laps)

    def __iter__(self) -> Iterator[tuple[LapResult, ...]]:
        return iter(self.laps)

    @property
    def lap_times(self) -> FloatArray:
        """Lap times [s], shape (B, laps); nan where a lap did not complete."""
        return np.array([[lap.lap_time for lap in car] for car in self.laps], dtype=float)

    @property
    def completed(self) -> np.ndarray:
        """Completion mask, shape (B, laps), bool."""
        return np.array([[lap.completed for lap in car] for car in self.laps], dtype=bool)

    @property
    def failures(self) -> list[Failure | None]:
        """Per car the failure that ended its run, None if it completed every lap."""
        out: list[Failure | None] = []
        for car in self.laps:
            fail = next((lap for lap in car if lap.failure is not None), None)
            out.append(None if fail is None else fail.failure)
        return out
