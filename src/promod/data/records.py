"""Laps in memory: `LapRecord` (what is written) and `LapData` (what is read, with resampling).

A lap is its metadata (the schema's lap fields) plus one float64 array per sample field, all of
shape (T,). `gear` is float64 with NaN for unknown, as in `promod.sim.Trace`; the flags `gap` and
`vx_derived` are bool.
Resampling puts a lap on a uniform grid in distance (for driving-line statistics over s) or time.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from types import MappingProxyType

import numpy as np
import pyarrow as pa

from promod._types import FloatArray
from promod.data.schema import BOOL_FIELDS, FLOAT_FIELDS, LAP_FIELDS, SAMPLE_FIELDS, SCHEMA
from promod.errors import DataError

__all__ = ["LapData", "LapRecord"]

_HOLD = ("gear",)  # piecewise constant: the previous sample's value is kept, never interpolated


@dataclass(frozen=True, eq=False)
class LapRecord:
    """One lap: metadata plus per-sample arrays, ready to be written.

    Attributes
    ----------
    session, driver, track, vehicle, setup_id : str
        Lap metadata (non-empty).
    lap : int
        Lap number, unique within (session, driver, track, vehicle, setup_id).
    completed : bool
        A clean lap from start line to start line.
    lap_time : float, s
        Finite and > 0 exactly when `completed`; NaN otherwise.
    track_length : float, m
        Period of `s` (the track's lap length); NaN when `s` is distance travelled.
    samples : mapping of str to ndarray, shape (T,)
        The schema's sample fields (`SAMPLE_FIELDS`): t [s] is required, finite and strictly
        increasing; a float field left out is all NaN, a flag (`gap`, `vx_derived`) left out is
        all False. Stored as read-only float64 copies (the flags as bool; null flags are False).
    """

    session: str
    driver: str
    track: str
    vehicle: str
    setup_id: str
    lap: int
    completed: bool
    lap_time: float
    track_length: float
    samples: Mapping[str, np.ndarray]

    def __post_init__(self) -> None:
        where = f"lap {self.lap} of {self.driver!r}/{self.track!r}/{self.session!r}"
        unknown = sorted(set(self.samples) - set(SAMPLE_FIELDS))
        if unknown:
            raise DataError(f"{where}: unknown sample fields {unknown}; known: {SAMPLE_FIELDS}")
        if "t" not in self.samples:
            raise DataError(f"{where}: samples need 't'")
        t = np.asarray(self.samples["t"], dtype=float)
        if t.ndim != 1 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
            raise DataError(f"{where}: 't' must be 1-D, finite and strictly increasing")
        out: dict[str, np.ndarray] = {}
        for name in SAMPLE_FIELDS:
            if name in self.samples:
                dtype = bool if name in BOOL_FIELDS else float
                a = np.array(self.samples[name], dtype=dtype)
                if a.shape != t.shape:
                    raise DataError(f"{where}: '{name}' has shape {a.shape}, 't' has {t.shape}")
            else:
                a = np.zeros(t.shape, bool) if name in BOOL_FIELDS else np.full(t.shape, np.nan)
            a.setflags(write=False)
            out[name] = a
        object.__setattr__(self, "samples", MappingProxyType(out))
        object.__setattr__(self, "lap", int(self.lap))
        object.__setattr__(self, "completed", bool(self.completed))
        object.__setattr__(self, "lap_time", float(self.lap_time))
        object.__setattr__(self, "track_length", float(self.track_length))

    def __len__(self) -> int:
        return int(self.samples["t"].shape[0])

    @property
    def key(self) -> tuple:
        """(driver, track, session, vehicle, setup_id, lap): identifies the lap in a dataset."""
        return (self.driver, self.track, self.session, self.vehicle, self.setup_id, self.lap)

    @property
    def meta(self) -> dict:
        """The lap fields as a dict (JSON-ready)."""
        return {name: getattr(self, name) for name in LAP_FIELDS}

    def to_table(self) -> pa.Table:
        """The lap as rows of `SCHEMA` (T rows)."""
        n = len(self)
        cols = {f: pa.array([getattr(self, f)] * n, SCHEMA.field(f).type) for f in LAP_FIELDS}
        for name in FLOAT_FIELDS:
            cols[name] = pa.array(self.samples[name], pa.float64())
        gear = self.samples["gear"]
        known = np.isfinite(gear)
        if np.any(known & (gear != np.round(gear))):
            raise DataError(f"lap {self.lap} of {self.driver!r}: 'gear' holds non-integer values")
        cols["gear"] = pa.array(np.where(known, gear, 0).astype(np.int16), mask=~known)
        for name in BOOL_FIELDS:
            cols[name] = pa.array(self.samples[name], pa.bool_())
        return pa.Table.from_pydict(cols, schema=SCHEMA)


class LapData(LapRecord):
    """A lap read from a dataset: a `LapRecord` with its arrays as attributes and resampling.

    Attributes `t, s, n, x, y, psi, vx, vy, r, ax, ay, steer, throttle, brake, gear, gap` are the
    sample arrays, shape (T,), in the schema's units (see `SCHEMA.md`).
    """

    def resample_time(self, dt: float) -> LapData:
        """The lap on a uniform time grid t = k·dt (k integer) inside [t[0], t[-1]].

        Aligning the grid to multiples of dt puts every lap on the same grid. Fields are linear in
        time (psi unwrapped first; s unwrapped with `track_length` and wrapped back when it is
        known); `gear` holds the previous sample's value; `gap` is True on a grid point whose two
        neighbouring samples include a gap sample.

        Parameters
        ----------
        dt : float, s
            Grid spacing, > 0.

        Returns
        -------
        LapData
            Same metadata, arrays of shape (K,).
        """
        if not dt > 0:
            raise DataError(f"resample_time: dt must be > 0 s, got {dt}")
        t = self.samples["t"]
        grid = _aligned_grid(t[0], t[-1], dt)
        s = self.samples["s"]
        period = self.track_length if np.isfinite(self.track_length) else None
        s_u = _unwrap_nan(s, period) if period else s
        out = _interp_all(self.samples, t, np.arange(len(t)), grid, {"s": s_u})
        if period:
            out["s"] = np.mod(out["s"], period)
        out["t"] = grid
        return replace(self, samples=out)

    def resample_distance(self, ds: float) -> LapData:
        """The lap on a uniform distance grid s = k·ds (k integer) inside the lap's s range.

        s is made continuous first: unwrapped with `track_length` when known (a lap that crosses
        s = 0 away from its start, e.g. an out lap), and held at its running maximum so that
        small backward moves (a car rolling back in the pits) do not fold the grid. Without a
        track length, s must not drop by more than half its range. The returned `s` is that
        continuous grid (it may exceed `track_length`; wrap it with ``s % track_length``); every
        other field, `t` included, is linear in s (`gear` held, `gap` as in `resample_time`).

        Parameters
        ----------
        ds : float, m
            Grid spacing, > 0.

        Returns
        -------
        LapData
            Same metadata, arrays of shape (K,).
        """
        if not ds > 0:
            raise DataError(f"resample_distance: ds must be > 0 m, got {ds}")
        s = self.samples["s"]
        idx = np.flatnonzero(np.isfinite(s))
        if idx.size < 2:
            raise DataError(f"lap {self.lap} of {self.driver!r}: < 2 samples with finite s")
        period = self.track_length if np.isfinite(self.track_length) else None
        s_u = _unwrap_nan(s, period)[idx] if period else s[idx]
        drop = np.max(np.maximum.accumulate(s_u) - s_u)
        if period is None and drop > 0.5 * (np.max(s_u) - np.min(s_u)):
            raise DataError(
                f"lap {self.lap} of {self.driver!r}: s falls by {drop:.1f} m (it wraps?) and the "
                "lap has no track_length to unwrap it"
            )
        s_m = np.maximum.accumulate(s_u)
        keep = np.concatenate([[True], np.diff(s_m) > 0])  # strictly increasing support
        s_m, idx = s_m[keep], idx[keep]
        grid = _aligned_grid(s_m[0], s_m[-1], ds)
        out = _interp_all(self.samples, s_m, idx, grid, {})
        out["s"] = grid
        return replace(self, samples=out)


def _sample_property(name: str) -> property:
    def get(self: LapData) -> np.ndarray:
        return self.samples[name]

    get.__doc__ = f"Sample array '{name}', shape (T,); see SCHEMA.md for its unit."
    return property(get)


for _name in SAMPLE_FIELDS:
    setattr(LapData, _name, _sample_property(_name))


def _aligned_grid(a: float, b: float, step: float) -> FloatArray:
    """Multiples of `step` in [a, b] (a few ulps of slack), at least one point."""
    k0 = np.ceil(a / step - 1e-9)
    k1 = np.floor(b / step + 1e-9)
    return np.arange(k0, max(k0, k1) + 1) * step + 0.0  # + 0.0: no -0.0


def _unwrap_nan(s: FloatArray, period: float) -> FloatArray:
    """s made continuous across its wraps at `period`; NaN entries stay NaN."""
    out = np.full_like(s, np.nan)
    fin = np.flatnonzero(np.isfinite(s))
    if fin.size:
        d = np.diff(s[fin])
        d = (d + 0.5 * period) % period - 0.5 * period
        out[fin] = s[fin[0]] + np.concatenate([[0.0], np.cumsum(d)])
    return out


def _interp_all(
    samples: Mapping[str, np.ndarray],
    coord: FloatArray,
    idx: np.ndarray,
    grid: FloatArray,
    override: Mapping[str, np.ndarray],
) -> dict[str, np.ndarray]:
    """Every sample field at `grid`, from samples `idx` whose coordinate is `coord` (increasing).

    Linear between the bracketing samples lo, hi (NaN if either is NaN and the grid point is not
    on lo); `_HOLD` fields take lo's value; gap is True if any original sample from lo to hi is.
    """
    m = coord.size
    j = np.searchsorted(coord, grid, side="right")
    lo = np.clip(j - 1, 0, m - 1)
    hi = np.clip(j, 0, m - 1)
    span = coord[hi] - coord[lo]
    on_lo = (span <= 0) | (grid <= coord[lo])
    w = np.where(on_lo, 0.0, (grid - coord[lo]) / np.where(span > 0, span, 1.0))
    out: dict[str, np.ndarray] = {}
    for name in FLOAT_FIELDS + _HOLD:
        v = override.get(name, samples[name])
        if name == "psi":
            v = _unwrap_nan(v, 2 * np.pi)
        v = v[idx]
        if name in _HOLD:
            out[name] = v[lo]
        else:
            out[name] = np.where(on_lo, v[lo], v[lo] + w * (v[hi] - v[lo]))
    a, b = idx[lo], np.where(on_lo, idx[lo], idx[hi])
    for name in BOOL_FIELDS:
        flags = np.concatenate([[0], np.cumsum(samples[name])])  # flags[i] = count before i
        out[name] = (flags[b + 1] - flags[a]) > 0
    return out
