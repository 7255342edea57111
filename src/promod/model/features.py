"""The feature vector x = [x_LP, x_P] of Action Selection, for recorded laps and the live loop.

One implementation for both: a `CarState` (B cars, or the T samples of a recorded lap as the
batch) is built from a vehicle state array (`car_state_from_state`) or from a `LapData`
(`car_state_from_lap`), and `compute_features` turns it, with the cars' target lines, into
x = [x_LP, x_P] (Löckel et al., "ProMoD": Local Path Generation and Perception).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from promod._types import FloatArray
from promod.data import LapData
from promod.errors import ModelError
from promod.model import _feature_kernels as K
from promod.model.local_path import (
    DEFAULT_PREVIEW_TIMES,
    DEFAULT_V_MIN,
    _preview_array,
    check_target,
    check_v_min,
    local_path_names,
    run_features,
)
from promod.model.perception import PERCEPTION_NAMES
from promod.model.target_lines import TargetLines
from promod.track import Circuit
from promod.vehicle.layout import STATE_FIELDS

__all__ = [
    "CAR_FIELDS",
    "FEATURE_NAMES",
    "CarState",
    "LiveFeatures",
    "car_state_from_lap",
    "car_state_from_observation_arrays",
    "car_state_from_state",
    "compute_features",
    "feature_names",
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


def feature_names(preview_times: tuple[float, ...] = DEFAULT_PREVIEW_TIMES) -> tuple[str, ...]:
    """Column names of `compute_features`: `local_path_names` then `PERCEPTION_NAMES`."""
    return local_path_names(tuple(preview_times)) + PERCEPTION_NAMES


#: Columns of `compute_features` with the default preview times (0.3, 0.6, 1, 1.5, 2 s): 43.
#: x_LP: target_offset [m], target_heading [rad], target_dv [m/s]; per preview time T:
#: lat@Ts [m], heading@Ts [rad], curv@Ts [1/m], curv_req@Ts [1/m], dv@Ts [m/s]. x_P: speed,
#: vx, vy [m/s], yaw_rate [rad/s], ax, ay [m/s²], sideslip [rad], prev_steer [rad],
#: prev_throttle, prev_brake [0..1], gear, dist_left, dist_right [m], heading_track [rad],
#: track_curvature [1/m]. See `local_path_features` and `perception_features`.
FEATURE_NAMES: tuple[str, ...] = feature_names()


def compute_features(
    car: CarState,
    target: TargetLines,
    circuit: Circuit,
    *,
    preview_times: tuple[float, ...] = DEFAULT_PREVIEW_TIMES,
    v_min: float = DEFAULT_V_MIN,
    dtype: type = np.float64,
) -> FloatArray:
    """Features x = [x_LP, x_P] of B cars, shape (B, F), columns `feature_names(preview_times)`.

    Parameters
    ----------
    car : CarState
        B cars (live: `car_state_from_state`; recorded: `car_state_from_lap`).
    target : TargetLines
        One target line for all cars (batch 1) or one per car (batch B), on `circuit`.
    circuit : Circuit
    preview_times : tuple of float, s
        Preview times of the local path (see `local_path_features`).
    v_min : float, m/s
        Floor of the preview speed.
    dtype : numpy float type
        float64 (default) or float32 (computed in float64, then cast).

    Returns
    -------
    ndarray, shape (B, 3 + 5·len(preview_times) + 15)

    Raises
    ------
    ModelError
        Target batch neither 1 nor B; target length not the circuit's; bad preview times.
    """
    if not isinstance(car, CarState):
        raise ModelError(f"car must be a CarState, got {type(car).__name__}")
    geo, crows = check_target(car, target, circuit)
    p = _preview_array(preview_times if type(preview_times) is tuple else tuple(preview_times))
    n_lp = K.N_LP_NOW + K.N_PER_PREVIEW * p.size
    out = np.empty((car.packed.shape[0], n_lp + K.N_P))
    run_features(car, geo, p, check_v_min(v_min), crows, out, 0, n_lp)
    if dtype is np.float64 or np.dtype(dtype) == np.float64:
        return out
    if np.dtype(dtype) != np.float32:
        raise ModelError(f"dtype must be float64 or float32, got {dtype}")
    return out.astype(np.float32)


class LiveFeatures:
    """`compute_features` of B cars every control step, with the Python work done once.

    At batch 64 the features kernel takes ~50 µs, while building a `CarState`, checking target
    and circuit and selecting the policy's columns took as long again in numpy calls. This keeps
    the buffers and the checked kernel inputs, re-checks only when the lines or the circuit
    change, and runs one compiled call (`live_batch`: the same kernel as `compute_features`,
    so the same values) per step.

    Parameters
    ----------
    batch : int
        B, the number of cars.
    columns : ndarray of int, shape (K,)
        The columns of `compute_features` wanted (e.g. the policy's inputs).
    preview_times, v_min, fields
        As in `compute_features` and `car_state_from_state`.
    """

    def __init__(self, batch: int, columns: np.ndarray, *,
                 preview_times: tuple[float, ...] = DEFAULT_PREVIEW_TIMES,
                 v_min: float = DEFAULT_V_MIN, fields: tuple[str, ...] = STATE_FIELDS) -> None:  # fmt: skip
        missing = [f for f in _REQUIRED_STATE if f not in fields]
        if missing:
            raise ModelError(f"state fields {fields} lack {missing}")
        self._preview = _preview_array(tuple(preview_times))
        self._v_min = check_v_min(v_min)
        n_features = K.N_LP_NOW + K.N_PER_PREVIEW * self._preview.size + K.N_P
        self._columns = np.ascontiguousarray(columns, dtype=np.int64)
        if self._columns.ndim != 1 or np.any((self._columns < 0) | (self._columns >= n_features)):
            raise ModelError(f"columns must be indices below {n_features}, got {columns}")
        self._state_cols = np.array([fields.index(f) if f in fields else -1 for f in _FROM_STATE])
        self._n_state = len(fields)
        self._car = np.empty((batch, K.N_CAR))
        self._f = np.empty((batch, n_features))
        self._x = np.empty((batch, self._columns.size))
        self._target: TargetLines | None = None
        self._circuit: Circuit | None = None

    def __call__(self, state: FloatArray, s: FloatArray, n: FloatArray, prev_actions: FloatArray,
                 target: TargetLines, circuit: Circuit) -> FloatArray:  # fmt: skip
        """Features `columns` of B cars, shape (B, K), from the arguments of
        `car_state_from_state` and `compute_features`. The array is a buffer that the next
        call overwrites."""
        if target is not self._target or circuit is not self._circuit:
            self._bind(target, circuit)
        nb = self._car.shape[0]
        if (state.shape != (nb, self._n_state) or s.shape != (nb,) or n.shape != (nb,)
                or prev_actions.shape != (nb, 3)):  # fmt: skip
            raise ModelError(f"LiveFeatures of {nb} cars: state {state.shape}, s {s.shape}, "
                             f"n {n.shape}, prev_actions {prev_actions.shape}")  # fmt: skip
        geo, crows = self._geo, self._crows
        K.live_batch(state, self._state_cols, s, n, prev_actions, geo.rows, geo.ds, geo.length,
                     self._preview, self._v_min, crows.rows, crows.ds, crows.length,
                     self._columns, self._car, self._f, self._x)  # fmt: skip
        return self._x

    def _bind(self, target: TargetLines, circuit: Circuit) -> None:
        probe = CarState._from_packed(np.empty((self._car.shape[0], K.N_CAR)))
        self._geo, self._crows = check_target(probe, target, circuit)
        self._target, self._circuit = target, circuit
