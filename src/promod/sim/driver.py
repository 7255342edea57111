"""The driver's side of the closed loop: what a driver sees (`Observation`) and does (`Driver`).

A driver controls a batch of B cars at once, at control rate: it is reset with the batch size and
an explicit random generator, then maps each observation to B inputs [steering-wheel angle rad,
throttle 0..1, brake 0..1]. Behaviour changes by wrapping a driver, not by flags.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from promod._types import FloatArray, IntArray

if TYPE_CHECKING:
    from promod.lapsim.qss import SpeedProfile
    from promod.track import Circuit

__all__ = ["Driver", "Observation", "StartingDriver"]


@dataclass(frozen=True, eq=False, slots=True)
class Observation:
    """What every driver sees at one control step, batch first.

    The arrays are read-only views of the simulator's live buffers: valid during the `act` call;
    a driver that keeps history copies what it keeps.

    Attributes
    ----------
    state : ndarray, shape (B, n_state)
        Vehicle states, columns named by the model's `state_fields`.
    s, n : ndarray, shape (B,), m
        Frenet coordinates of each car on the circuit's reference line (s in [0, length)).
    t : float, s
        Time since the start of the run.
    circuit : Circuit
        The circuit being driven.
    lap : ndarray, shape (B,), int64
        Index of the lap each car is on (0 for the first).
    progress : ndarray, shape (B,), m
        Distance along the reference line since the start (lap·length + s, continuous).
    active : ndarray, shape (B,), bool
        Cars still driving (a failed or finished car is frozen; its action is ignored).
    """

    state: FloatArray
    s: FloatArray
    n: FloatArray
    t: float
    circuit: Circuit
    lap: IntArray
    progress: FloatArray
    active: np.ndarray


@runtime_checkable
class Driver(Protocol):
    """A driver for a batch of cars."""

    def reset(self, batch: int, *, rng: np.random.Generator) -> None:
        """Start a run of `batch` cars; all randomness of the run comes from `rng`."""
        ...

    def act(self, obs: Observation) -> FloatArray:
        """Inputs for every car, shape (B, 3): steering-wheel angle [rad], throttle, brake [0, 1].

        The returned array may be a buffer the driver reuses at its next call.
        """
        ...


@runtime_checkable
class StartingDriver(Driver, Protocol):
    """A driver that also says where its cars start: on its line, at its profile's speed.

    `line_n` is the line's offset at the circuit's knots (shape (M,), m); `speed_profile` its
    speed over the line's own arc length from the start line (a `SpeedProfile`).
    """

    line_n: FloatArray
    speed_profile: SpeedProfile
