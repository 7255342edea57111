"""Perception: the features x_P a driver takes from the car and its surroundings.

Besides the planned path, a driver feels the car (speeds, yaw rate, accelerations, sideslip, the
commands just given, the gear) and sees the track around it (distance to both edges, heading to
the track, how the track bends here) (Löckel et al., "ProMoD: Perception").
"""

from __future__ import annotations

import weakref
from typing import NamedTuple

import numpy as np

from promod._types import FloatArray
from promod.model import _feature_kernels as K
from promod.model.car_state import CarState
from promod.track import Circuit

__all__ = ["PERCEPTION_NAMES", "CircuitRows", "circuit_rows", "perception_features"]

#: Columns of `perception_features`.
PERCEPTION_NAMES: tuple[str, ...] = (
    "speed",  # m/s, speed over ground hypot(vx, vy)
    "vx",  # m/s, body-frame forward velocity
    "vy",  # m/s, body-frame lateral velocity, > 0 left
    "yaw_rate",  # rad/s, > 0 counter-clockwise
    "ax",  # m/s², body-frame longitudinal acceleration
    "ay",  # m/s², body-frame lateral acceleration, > 0 left
    "sideslip",  # rad, atan2(vy, max(vx, 0.5 m/s))
    "prev_steer",  # rad, steering-wheel angle last commanded, > 0 left
    "prev_throttle",  # 0..1, throttle last commanded
    "prev_brake",  # 0..1, brake last commanded
    "gear",  # -, engaged gear (NaN if unknown)
    "dist_left",  # m, to the left track edge: w_left(s) - n
    "dist_right",  # m, to the right track edge: w_right(s) + n
    "heading_track",  # rad, yaw - reference-line heading at s, in (-π, π]
    "track_curvature",  # 1/m, reference-line curvature at s, > 0 turning left
)


def perception_features(car: CarState, circuit: Circuit) -> FloatArray:
    """Perception features x_P of B cars on `circuit`.

    Vehicle quantities pass through as the car state holds them (NaN where a model or log lacks
    them, e.g. gear); track quantities are read at the car's s on the reference line (widths
    linear between knots, as `Circuit.widths`; heading and curvature of the cubic, as
    `Circuit.heading_at` / `curvature_at`). n > 0 is left of the driving direction.

    Parameters
    ----------
    car : CarState
        B cars.
    circuit : Circuit

    Returns
    -------
    ndarray, shape (B, 15)
        Columns `PERCEPTION_NAMES`.
    """
    out = np.empty((car.batch, K.N_P))
    run_perception(car, circuit, out, 0)
    return out


_CACHE: weakref.WeakKeyDictionary[Circuit, CircuitRows] = weakref.WeakKeyDictionary()
# stands in for the target lines when only perception is computed (never read)
_NO_TARGET = np.zeros((1, 8, K.N_ROW))
_NO_TARGET.setflags(write=False)
_NO_PREVIEW = np.zeros(0)
_NO_PREVIEW.setflags(write=False)


class CircuitRows(NamedTuple):
    """A circuit in the kernels' row layout: rows (M, 12) (cubic and widths), ds and length [m]."""

    rows: FloatArray
    ds: float
    length: float


def circuit_rows(circuit: Circuit) -> CircuitRows:
    """The circuit's cubic and widths in the kernels' row layout, cached per circuit."""
    entry = _CACHE.get(circuit)
    if entry is None:
        rows = np.empty((circuit.n_points, K.N_ROW))
        K.build_circuit_rows(
            *(np.ascontiguousarray(a, dtype=float) for a in (circuit.cx, circuit.cy, circuit.w_left, circuit.w_right)),
            rows,
        )
        rows.setflags(write=False)
        entry = CircuitRows(rows, float(circuit.ds), float(circuit.length))
        _CACHE[circuit] = entry
    return entry


def run_perception(car: CarState, circuit: Circuit, out: FloatArray, col0: int) -> None:
    """Kernel call of `perception_features` into out[:, col0:col0 + 15]."""
    rows, ds, length = circuit_rows(circuit)
    K.features_batch(car.packed, _NO_TARGET, 1.0, length, _NO_PREVIEW, 1.0, rows, ds, length, out, -1, col0)
