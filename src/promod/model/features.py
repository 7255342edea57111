"""The feature vector x = [x_LP, x_P] of Action Selection, for recorded laps and the live loop.

One implementation for both, so that what the policy learns on is what it sees when it drives:
`compute_features` turns a `CarState` (`model/car_state.py`; re-exported here) and the cars'
target lines into x = [x_LP, x_P] (Löckel et al., "ProMoD": Local Path Generation and
Perception), and `LiveFeatures` runs the same kernel once per control step.
"""

from __future__ import annotations

import numpy as np

from promod._types import FloatArray
from promod.errors import ModelError
from promod.model import _feature_kernels as K
from promod.model.car_state import (
    _FROM_STATE,
    _REQUIRED_STATE,
    CAR_FIELDS,
    CarState,
    car_state_from_lap,
    car_state_from_observation_arrays,
    car_state_from_state,
)
from promod.model.local_path import (
    DEFAULT_PREVIEW_TIMES,
    DEFAULT_V_MIN,
    _preview_array,
    check_target_lines,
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
    geo, crows = check_target_lines(car, target, circuit)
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

    def __init__(
        self,
        batch: int,
        columns: np.ndarray,
        *,
        preview_times: tuple[float, ...] = DEFAULT_PREVIEW_TIMES,
        v_min: float = DEFAULT_V_MIN,
        fields: tuple[str, ...] = STATE_FIELDS,
    ) -> None:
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

    def __call__(
        self,
        state: FloatArray,
        s: FloatArray,
        n: FloatArray,
        prev_actions: FloatArray,
        target: TargetLines,
        circuit: Circuit,
    ) -> FloatArray:
        """Features `columns` of B cars, shape (B, K), from the arguments of
        `car_state_from_state` and `compute_features`. The array is a buffer that the next
        call overwrites."""
        if target is not self._target or circuit is not self._circuit:
            self._bind(target, circuit)
        nb = self._car.shape[0]
        if state.shape != (nb, self._n_state) or s.shape != (nb,) or n.shape != (nb,) or prev_actions.shape != (nb, 3):
            raise ModelError(
                f"LiveFeatures of {nb} cars: state {state.shape}, s {s.shape}, "
                f"n {n.shape}, prev_actions {prev_actions.shape}"
            )
        geo, crows = self._geo, self._crows
        K.live_batch(
            state,
            self._state_cols,
            s,
            n,
            prev_actions,
            geo.rows,
            geo.ds,
            geo.length,
            self._preview,
            self._v_min,
            crows.rows,
            crows.ds,
            crows.length,
            self._columns,
            self._car,
            self._f,
            self._x,
        )
        return self._x

    def _bind(self, target: TargetLines, circuit: Circuit) -> None:
        probe = CarState._from_packed(np.empty((self._car.shape[0], K.N_CAR)))
        self._geo, self._crows = check_target_lines(probe, target, circuit)
        self._target, self._circuit = target, circuit
