"""Local Path Generation: preview features x_LP of the target line a few seconds ahead.

A human driver plans the path ahead continuously (Löckel et al., "ProMoD: Local Path
Generation"): from the car's state and its sampled target line this module computes preview
features (where the line lies ahead in the car's frame, how it turns, what speed it asks for)
and constrained polynomials (the curvature a smooth path to each preview point must start with).
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

from promod._types import FloatArray
from promod.errors import ModelError
from promod.model import _feature_kernels as K
from promod.model.car_state import CarState
from promod.model.perception import CircuitRows, circuit_rows
from promod.model.target_lines import TargetLines

if TYPE_CHECKING:
    from promod.track import Circuit

__all__ = [
    "DEFAULT_PREVIEW_TIMES",
    "DEFAULT_V_MIN",
    "TargetGeometry",
    "local_path_features",
    "local_path_names",
    "target_geometry",
]

#: Preview times T_i [s] of the default feature set.
DEFAULT_PREVIEW_TIMES: tuple[float, ...] = (0.3, 0.6, 1.0, 1.5, 2.0)
#: Floor of the speed that turns a preview time into a distance [m/s].
DEFAULT_V_MIN = 5.0
_LENGTH_RTOL = 1e-6


@dataclass(frozen=True, eq=False)
class TargetGeometry:
    """Target lines prepared for the kernels: periodic cubics in s with their arc length.

    Each line's x(s), y(s) is the periodic cubic interpolant of its grid points in the reference
    distance s (as scipy's periodic `CubicSpline`; segment k covers [k·ds, (k+1)·ds)), its own
    arc length is integrated per segment (5-point Gauss-Legendre), its speed is linear between
    grid points.

    Attributes
    ----------
    rows : ndarray, shape (B, M, 12)
        Per segment: x and y coefficients (highest power first, as `Circuit.cx`), arc length
        from s = 0 at both segment ends [m], target speed at both ends [m/s] (read-only).
    ds, length : float, m
        Grid spacing and period of s.
    """

    rows: FloatArray
    ds: float
    length: float

    @property
    def batch(self) -> int:
        return int(self.rows.shape[0])

    @property
    def arc_length(self) -> FloatArray:
        """Lap length of each line along itself, shape (B,) [m]."""
        return self.rows[:, -1, K.R_ARC1].copy()


_CACHE: weakref.WeakKeyDictionary[TargetLines, TargetGeometry] = weakref.WeakKeyDictionary()


def target_geometry(target: TargetLines) -> TargetGeometry:
    """The kernels' form of `target` (periodic cubic splines and arc lengths), cached.

    Built once per `TargetLines` object (about 1 ms per line of 4 km) and kept while the
    object lives, so a closed loop that keeps its target lines pays it once. TargetLines are
    treated as immutable: write into their arrays and the cache goes stale (make a new object).
    """
    geo = _CACHE.get(target)
    if geo is None:
        geo = _build_geometry(target)
        _CACHE[target] = geo
    return geo


def _build_geometry(target: TargetLines) -> TargetGeometry:
    nb, m = target.x.shape
    rows = np.empty((nb, m, K.N_ROW))
    x, y, v = (np.ascontiguousarray(a, dtype=float) for a in (target.x, target.y, target.v))
    shortest = K.build_target_rows(x, y, v, float(target.ds), rows)
    if not shortest > 0.0:
        raise ModelError("target lines: a line has repeated points (no arc length between grid points)")
    rows.setflags(write=False)
    return TargetGeometry(rows, float(target.ds), float(target.length))


@lru_cache(maxsize=32)
def _preview_array(preview_times: tuple[float, ...]) -> FloatArray:
    p = np.asarray(preview_times, dtype=float)
    if p.ndim != 1 or p.size == 0 or not np.all(np.isfinite(p) & (p > 0.0)):
        raise ModelError(f"preview_times must be a non-empty sequence of times > 0 s, got {preview_times}")
    p.setflags(write=False)
    return p


def check_v_min(v_min: float) -> float:
    """v_min as a float, checked finite and >= 0 m/s."""
    v = float(v_min)
    if not (np.isfinite(v) and v >= 0.0):
        raise ModelError(f"v_min must be a finite speed >= 0 m/s, got {v_min}")
    return v


def local_path_names(preview_times: tuple[float, ...] = DEFAULT_PREVIEW_TIMES) -> tuple[str, ...]:
    """Column names of `local_path_features` for these preview times.

    At the car: ``target_offset`` [m] (the target line's perpendicular offset from the car, > 0:
    the line is to the left), ``target_heading`` [rad] (line heading − car yaw, wrapped),
    ``target_dv`` [m/s] (target speed there − the car's speed). Per preview time T (``@{T}s``):
    ``lat`` [m] (preview point's lateral position in the body frame, > 0 left), ``heading``
    [rad] (line heading there − yaw), ``curv`` [1/m] (line curvature, > 0 turning left),
    ``curv_req`` [1/m] (initial curvature of the constrained path polynomial), ``dv`` [m/s]
    (target speed there − the car's speed).
    """
    names = ["target_offset", "target_heading", "target_dv"]
    for t in _preview_array(tuple(preview_times)):
        names += [f"{key}@{t:g}s" for key in ("lat", "heading", "curv", "curv_req", "dv")]
    return tuple(names)


def check_target_lines(car: CarState, target: TargetLines, circuit: Circuit) -> tuple[TargetGeometry, CircuitRows]:
    """Validate that `target` fits the batch of `car` and the circuit; both in kernel form."""
    if not isinstance(target, TargetLines):
        raise ModelError(f"target must be TargetLines, got {type(target).__name__}")
    nb, bt = car.packed.shape[0], target.x.shape[0]
    if bt != 1 and bt != nb:
        raise ModelError(f"target lines: batch {bt} does not fit {nb} cars; give one line for all or one per car")
    crows = circuit_rows(circuit)
    if abs(target.length - crows.length) > _LENGTH_RTOL * crows.length:
        raise ModelError(
            f"target lines: length {target.length:.3f} m is not the circuit's "
            f"{crows.length:.3f} m ({circuit.name!r}); build them on this circuit's reference line"
        )
    return target_geometry(target), crows


def local_path_features(
    car: CarState,
    target: TargetLines,
    circuit: Circuit,
    *,
    preview_times: tuple[float, ...] = DEFAULT_PREVIEW_TIMES,
    v_min: float = DEFAULT_V_MIN,
) -> FloatArray:
    """Local-path features x_LP of B cars following their target lines.

    The car is located on its target line by the foot point of its position (Newton's method
    started at the car's s; the target line is a periodic cubic in the reference distance s).
    From there each preview point lies d_i = max(vx, v_min)·T_i ahead along the target line's
    own arc length, continuing across the start line (s wraps at `circuit.length`). At each
    preview point: its lateral position in the body frame, the line's heading relative to the
    car's yaw, the line's curvature, the target speed minus the car's speed, and the constrained
    polynomial: a quartic y(x) in the car's course frame (x along the velocity; y(0) = y'(0) = 0)
    that meets the preview point with its position, heading and curvature; the feature is its
    curvature at the car, y''(0), the curvature a smooth path to that point must start with
    (compare with the car's own r/vx). Its forward reach is at least 1 m and its end heading is
    clamped to ±1.3 rad, so a car facing away from its line gets finite, saturated values.
    Column names and units: `local_path_names`. Signs: n, lateral offsets and curvature > 0 to
    the left; angles are in (-π, π].

    Parameters
    ----------
    car : CarState
        B cars.
    target : TargetLines
        One line for every car (batch 1) or one per car (batch B), on `circuit`'s s grid.
    circuit : Circuit
    preview_times : tuple of float, s
        Preview times T_i (> 0).
    v_min : float, m/s
        Floor of the speed that turns T_i into distance.

    Returns
    -------
    ndarray, shape (B, 3 + 5·len(preview_times))

    Raises
    ------
    ModelError
        Target batch neither 1 nor B, target length not the circuit's, bad preview times or
        v_min.
    """
    geo, crows = check_target_lines(car, target, circuit)
    p = _preview_array(tuple(preview_times))
    out = np.empty((car.batch, K.N_LP_NOW + K.N_PER_PREVIEW * p.size))
    run_features(car, geo, p, check_v_min(v_min), crows, out, 0, -1)
    return out


def run_features(
    car: CarState,
    geo: TargetGeometry,
    preview: FloatArray,
    v_min: float,
    crows: CircuitRows,
    out: FloatArray,
    lp_col: int,
    p_col: int,
) -> None:
    """The one kernel call behind the features, on checked inputs: local path into out[:, lp_col:]
    and, unless p_col < 0, perception into out[:, p_col:]."""
    K.features_batch(
        car.packed,
        geo.rows,
        geo.ds,
        geo.length,
        preview,
        v_min,
        crows.rows,
        crows.ds,
        crows.length,
        out,
        lp_col,
        p_col,
    )
