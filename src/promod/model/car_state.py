"""The car as the features see it: `CarState`, B cars (or a recorded lap's T samples) at one instant.

Local Path Generation, Perception and the feature glue all read the same fourteen fields; they
live here, below those modules, so that none of them imports its caller. A `CarState` is built
from a vehicle state array (`car_state_from_state`, the live loop) or a `LapData`
(`car_state_from_lap`, a recorded lap).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from promod._types import FloatArray
from promod.data import LapData
from promod.errors import ModelError
from promod.model import _feature_kernels as K
from promod.vehicle.layout import STATE_FIELDS

__all__ = [
    "CAR_FIELDS",
    "CarState",
    "car_state_from_lap",
    "car_state_from_observation_arrays",
    "car_state_from_state",
]

#: The fields of a `CarState`, in its packed order.
CAR_FIELDS: tuple[str, ...] = K.CAR_FIELDS
# vehicle state columns a CarState takes, by STATE_FIELDS name (yaw → psi)
_FROM_STATE = ("x", "y", "yaw", "vx", "vy", "r", "ax", "ay", "gear")
_REQUIRED_STATE = ("x", "y", "yaw", "vx", "vy", "r")


@dataclass(frozen=True, eq=False)
class CarState:
    """What the features need of B cars at one instant, each field shape (B,).

    Attributes
    ----------
    x, y : m
        CoG position.
    psi : rad
        Yaw, counter-clockwise from world x (wrapped or continuous).
    vx, vy : m/s
        Body-frame velocity, forward and to the left.
    r : rad/s
        Yaw rate, > 0 counter-clockwise.
    ax, ay : m/s²
        Body-frame accelerations (NaN if unknown).
    gear : -
        Engaged gear as float (NaN if unknown).
    s, n : m
        Frenet coordinates on the circuit's reference line (s in [0, length), n > 0 left).
    prev_steer : rad
        The driver's previous steering-wheel command (> 0 left), as the `Driver` returns it.
    prev_throttle, prev_brake : 0..1
        The driver's previous pedal commands.
    packed : ndarray, shape (B, 14)
        All fields side by side in `CAR_FIELDS` order (read-only; the fields are its columns).
    """

    x: FloatArray
    y: FloatArray
    psi: FloatArray
    vx: FloatArray
    vy: FloatArray
    r: FloatArray
    ax: FloatArray
    ay: FloatArray
    gear: FloatArray
    s: FloatArray
    n: FloatArray
    prev_steer: FloatArray
    prev_throttle: FloatArray
    prev_brake: FloatArray
    packed: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        arrays = [np.asarray(getattr(self, f), dtype=float) for f in CAR_FIELDS]
        shape = arrays[0].shape
        bad = [f for f, a in zip(CAR_FIELDS, arrays, strict=True) if a.shape != shape]
        if len(shape) != 1 or bad:
            raise ModelError(
                f"CarState: every field must have the same shape (B,); x has {shape}"
                + (f", {bad[0]} has {arrays[CAR_FIELDS.index(bad[0])].shape}" if bad else "")
            )
        packed = np.stack(arrays, axis=1)
        packed.setflags(write=False)
        object.__setattr__(self, "packed", packed)
        for k, name in enumerate(CAR_FIELDS):
            object.__setattr__(self, name, packed[:, k])

    @classmethod
    def _from_packed(cls, packed: FloatArray) -> CarState:
        """A CarState around a (B, 14) array it takes over; fields become views on first use."""
        obj = object.__new__(cls)
        packed.setflags(write=False)
        object.__setattr__(obj, "packed", packed)
        return obj

    def __getattr__(self, name: str) -> FloatArray:
        # only reached for fields a `_from_packed` state has not materialised yet
        if name in _CAR_INDEX and "packed" in self.__dict__:
            view = self.__dict__["packed"][:, _CAR_INDEX[name]]
            object.__setattr__(self, name, view)
            return view
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    @property
    def batch(self) -> int:
        return int(self.packed.shape[0])


_CAR_INDEX = {name: k for k, name in enumerate(CAR_FIELDS)}


@lru_cache(maxsize=16)
def _state_columns(fields: tuple[str, ...]) -> slice | np.ndarray | None:
    """Columns of the vehicle state for CAR_FIELDS[:9] (a slice when they are adjacent, as in
    `STATE_FIELDS`); None when ax, ay or gear is missing."""
    missing = [f for f in _REQUIRED_STATE if f not in fields]
    if missing:
        raise ModelError(f"state fields {fields} lack {missing}")
    if any(f not in fields for f in _FROM_STATE):
        return None
    idx = [fields.index(f) for f in _FROM_STATE]
    if idx == list(range(idx[0], idx[0] + len(idx))):
        return slice(idx[0], idx[0] + len(idx))
    return np.array(idx)


def car_state_from_state(
    state: FloatArray,
    s: FloatArray,
    n: FloatArray,
    prev_actions: FloatArray,
    *,
    fields: tuple[str, ...] = STATE_FIELDS,
) -> CarState:
    """The `CarState` of B cars from a vehicle state array and the observation's s, n.

    This is the live face: a driver calls it with ``obs.state, obs.s, obs.n`` and the actions it
    returned at its previous step (its own memory; at the first step, its choice, e.g. zeros).

    Parameters
    ----------
    state : ndarray, shape (B, n_state)
        Vehicle states, columns named by `fields` (x, y, yaw, vx, vy, r required; ax, ay, gear
        become NaN when absent).
    s, n : ndarray, shape (B,), m
        Frenet coordinates on the circuit's reference line.
    prev_actions : ndarray, shape (B, 3)
        Previous commands: steering-wheel angle [rad], throttle, brake [0, 1].
    fields : tuple of str
        The vehicle model's `state_fields` (default: `promod.vehicle.layout.STATE_FIELDS`).

    Returns
    -------
    CarState
    """
    state = np.asarray(state, dtype=float)
    if state.ndim != 2 or state.shape[1] != len(fields):
        raise ModelError(f"state must have shape (B, {len(fields)}), got {state.shape}")
    nb = state.shape[0]
    s, n, prev = np.asarray(s), np.asarray(n), np.asarray(prev_actions)
    if s.shape != (nb,) or n.shape != (nb,):
        raise ModelError(f"s and n must have shape ({nb},), got {s.shape} and {n.shape}")
    if prev.shape != (nb, 3):
        raise ModelError(f"prev_actions must have shape ({nb}, 3), got {prev.shape}")
    packed = np.empty((nb, K.N_CAR))
    cols = _state_columns(fields if type(fields) is tuple else tuple(fields))
    if cols is not None:
        packed[:, : K.C_S] = state[:, cols]
    else:
        for k, name in enumerate(_FROM_STATE):
            packed[:, k] = state[:, fields.index(name)] if name in fields else np.nan
    packed[:, K.C_S] = s
    packed[:, K.C_N] = n
    packed[:, K.C_PREV_STEER :] = prev
    return CarState._from_packed(packed)


#: Alias of `car_state_from_state` under the name of its arguments' source.
car_state_from_observation_arrays = car_state_from_state


def car_state_from_lap(lap: LapData) -> CarState:
    """The `CarState` of every sample of a recorded lap: the T samples become the batch.

    The previous commands of sample k are the lap's steer, throttle and brake at k − 1 (the
    first sample's own for k = 0), as a live driver sees the command it gave one control step
    earlier. `steer` is the steering-wheel angle (the schema's and the `Driver`'s convention).

    Raises
    ------
    ModelError
        The lap has no finite s (no track): project x, y onto the circuit first.
    """
    if not np.all(np.isfinite(lap.s)):
        raise ModelError(
            f"lap {lap.lap} of {lap.driver!r}: s is not finite everywhere; features need the car "
            "on the circuit's reference line (project x, y with Circuit.to_frenet)"
        )
    cols = {name: np.asarray(getattr(lap, name), dtype=float) for name in CAR_FIELDS[:11]}
    for name in ("steer", "throttle", "brake"):
        a = np.asarray(getattr(lap, name), dtype=float)
        cols[f"prev_{name}"] = np.concatenate([a[:1], a[:-1]])
    return CarState(**cols)
