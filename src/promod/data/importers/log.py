"""Importing one telemetry log: read (per format) → SI → common grid → position → laps → dataset.

A real log becomes laps in the schema the reference driver's recordings use, so every command
reads both alike; the pipeline's steps are in `import_log`.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from promod._types import FloatArray
from promod.data.importers import laps as split
from promod.data.importers.csv_ import read_csv
from promod.data.importers.gps import geodetic_to_enu
from promod.data.importers.grid import RawChannel, resample_channels
from promod.data.importers.mapping import LogMapping, MetaMap, load_mapping
from promod.data.importers.mdf import read_mdf
from promod.data.importers.units import to_si
from promod.data.records import LapRecord
from promod.data.store import check_dataset_target, write_dataset
from promod.errors import DataError
from promod.track import Circuit, load_track, to_frenet

__all__ = ["READERS", "SUFFIXES", "import_log", "read_log"]

READERS = {"csv": read_csv, "mdf": read_mdf}
SUFFIXES = {".csv": "csv", ".txt": "csv", ".mf4": "mdf", ".mdf": "mdf", ".mf3": "mdf"}
PEDAL_SLACK = 0.05  # pedal values this far outside 0..1 are clipped; further is a unit error
MIN_COURSE_SPEED = 1.0  # m/s, below it a derived course (psi) is NaN
POSITION_FIELDS = ("x", "y", "lat", "lon")


def import_log(
    file: str | os.PathLike[str],
    mapping_path: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    *,
    track: str | os.PathLike[str] | Circuit | None = None,
    overwrite: bool = False,
    meta: Mapping[str, str] | None = None,
) -> dict[str, Any]:
    """Import a CSV or MDF log as a new dataset at `out_dir` (``promod demos import``).

    Parameters
    ----------
    file : path-like
        The log (.csv/.txt: CSV; .mf4/.mdf/.mf3: MDF; or the mapping's `format`).
    mapping_path : path-like
        The mapping TOML (see `promod.data.importers.mapping`).
    out_dir : path-like
        Dataset directory to write (atomically; see `write_dataset`).
    track : str, path-like or Circuit, optional
        Circuit for s, n (and lap splitting at s = 0): a built-in name, a CSV path or a Circuit.
    overwrite : bool
        Replace an existing dataset at `out_dir`.
    meta : mapping, optional
        Overrides of the mapping's `[meta]` (session, driver, track, vehicle, setup_id).

    Returns
    -------
    dict
        ``{"laps": completed laps, "lap_time_s": [their times, s], "partial_laps": n (out and
        in laps, laps with position holes), "gap_laps": n (laps with a flagged sample),
        "derived_speed_samples": n (`vx_derived`), "samples": rows, "path": str}``.

    Pipeline: the format's reader returns the mapped channels raw; units are converted (steering
    road-wheel angles × steering ratio, brake pressure / maximum pressure); pedal channels must lie in
    0..1 after conversion within ±0.05 (then clipped; beyond, the unit is wrong: `DataError`); all
    channels go onto the common grid over the positions' time span, each at its own rate
    (`grid.resample_channels`: holes beyond a channel's limit are NaN and flagged); lat/lon become
    tangent-plane x/y (`gps`); unmapped vx and psi are derived from the positions (speed and course
    over ground; psi NaN below 1 m/s), and so is vx inside the speed channel's holes (flagged
    `vx_derived`, not `gap`); s, n come from the track when one is given, else s is distance
    travelled since the lap began and n is NaN; the log is split into laps (`laps`). A lap is
    complete when bounded by two crossings with no hole in the positions; holes in other channels
    flag their samples (`gap`) and keep the lap. A lap with a position hole keeps its samples
    (flagged) with completed = False and lap_time NaN.
    """
    check_dataset_target(out_dir, overwrite)
    mapping = load_mapping(mapping_path)
    records = read_log(file, mapping, track=track, meta=meta)
    path = Path(file)
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    manifest = {
        "seeds": [],
        "vehicle": records[0].vehicle,
        "setup": records[0].setup_id,
        "source": {"file": path.name, "sha256": digest, "mapping": mapping.model_dump(mode="json")},
    }
    write_dataset(out_dir, records, manifest, overwrite=overwrite)
    done = [r for r in records if r.completed]
    return {
        "laps": len(done),
        "lap_time_s": [round(r.lap_time, 4) for r in done],
        "partial_laps": len(records) - len(done),
        "gap_laps": sum(bool(np.any(r.samples["gap"])) for r in records),
        "derived_speed_samples": sum(int(np.sum(r.samples["vx_derived"])) for r in records),
        "samples": sum(len(r) for r in records),
        "path": str(out_dir),
    }


def read_log(
    file: str | os.PathLike[str],
    mapping: LogMapping | str | os.PathLike[str],
    *,
    track: str | os.PathLike[str] | Circuit | None = None,
    meta: Mapping[str, str] | None = None,
) -> list[LapRecord]:
    """The laps of one log as `LapRecord`s (see `import_log`; the module docstring has the steps).

    Raises
    ------
    DataError
        Bad mapping or log (missing channel, bad time stamps, unknown unit, wrong pedal unit, a
        channel with no data, a gap with ``on_gap = "error"``), or no completed lap found.
    """
    path = Path(file)
    if not isinstance(mapping, LogMapping):
        mapping = load_mapping(mapping)
    fmt = mapping.format or SUFFIXES.get(path.suffix.lower())
    if fmt is None:
        raise DataError(f"{path}: unknown log format {path.suffix!r}; set format = 'csv' or 'mdf'")
    if not path.is_file():
        raise DataError(f"{path}: no such file")
    name = str(path)
    circuit = load_track(track) if isinstance(track, (str, os.PathLike)) else track
    if mapping.laps.method == "line" and mapping.laps.line is None and circuit is None:
        raise DataError(f"{name}: laps.method = 'line' needs a track (track=...) or laps.line")
    raw = [_to_si(ch, mapping, name) for ch in READERS[fmt](path, mapping)]
    lap_raw = next((ch for ch in raw if ch.field == "lap"), None)
    sm = mapping.sampling
    grid_in = [ch for ch in raw if ch.field != "lap"]
    t, v, holes = resample_channels(
        grid_in,
        sm.rate_hz,
        sm.max_gap_s,
        name,
        on_gap=sm.on_gap,
        gap_intervals=sm.gap_intervals,
        bursts=sm.bursts,
        span=POSITION_FIELDS,
    )
    x, y, origin = _positions(v, mapping, name)
    derived = _derive_motion(t, x, y, v)
    pos_gap = np.zeros(t.shape, bool)
    gap = np.zeros(t.shape, bool)
    for field, hole in holes.items():
        if field in POSITION_FIELDS:
            pos_gap |= hole
        gap |= hole & ~derived if field == "vx" else hole
    if circuit is not None:
        s, n = np.full_like(t, np.nan), np.full_like(t, np.nan)
        ok = np.isfinite(x) & np.isfinite(y)
        s[ok], n[ok] = to_frenet(circuit, x[ok], y[ok])
    if lap_raw is not None:
        crossings, ids = split.crossings_from_column(lap_raw, name)
    else:
        if mapping.laps.line is not None:
            line = _line_xy(mapping, origin, name)
            crossings = split.crossings_from_line(t, x, y, line)
        else:
            crossings = split.crossings_from_track(t, s, circuit.length)
        crossings = split.min_spacing(crossings, mapping.laps.min_lap_time_s)
        ids = list(range(crossings.size + 1))
    if circuit is None:  # distance travelled since the lap began
        step = np.hypot(np.diff(x), np.diff(y))
        dist = np.concatenate([[0.0], np.cumsum(np.nan_to_num(step))])
        n = np.full_like(t, np.nan)
    m = _meta(mapping.meta, meta, path, circuit)
    seg = np.searchsorted(crossings, t, side="right")
    records = []
    for k in range(crossings.size + 1):
        rows = np.flatnonzero(seg == k)
        if rows.size < 2:
            continue
        start = crossings[k - 1] if k > 0 else t[rows[0]]
        done = 0 < k < crossings.size and not np.any(pos_gap[rows])
        if circuit is None:
            s_lap = dist[rows] - np.interp(start, t, dist)
        else:
            s_lap = s[rows]
        samples = {f: v[f][rows] for f in v if f not in ("lat", "lon")}
        samples.update(
            t=t[rows] - start, s=s_lap, n=n[rows], x=x[rows], y=y[rows], gap=gap[rows], vx_derived=derived[rows]
        )
        records.append(
            LapRecord(
                **m,
                lap=ids[k],
                completed=done,
                lap_time=float(crossings[k] - crossings[k - 1]) if done else np.nan,
                track_length=circuit.length if circuit is not None else np.nan,
                samples=samples,
            )
        )
    if not any(r.completed for r in records):
        gaps = sum(bool(np.any(r.samples["gap"] & np.isnan(r.samples["x"]))) for r in records)
        if lap_raw is not None:
            how = f"lap changes in column '{mapping.laps.column}'"
        elif mapping.laps.line is not None:
            how = "start/finish line crossings"
        else:
            how = "crossings of the track's s = 0"
        raise DataError(
            f"{name}: no lap found: {crossings.size} {how}, no complete lap between two"
            + (f" ({gaps} laps have holes in the positions)" if gaps else "")
        )
    return records


def _to_si(ch: RawChannel, mapping: LogMapping, file: str) -> RawChannel:
    """A raw channel in SI (pedals checked and clipped, steer as steering-wheel angle)."""
    cm = mapping.sources()[ch.field]
    v = to_si(ch.field, ch.values, cm.unit, brake_max_pressure_bar=mapping.brake_max_pressure_bar)
    v = v * cm.scale + cm.offset
    if ch.field == "steer" and cm.angle == "road_wheel":
        v = v * mapping.steering_ratio
    if ch.field in ("throttle", "brake"):
        fin = v[np.isfinite(v)]
        if fin.size and (fin.min() < -PEDAL_SLACK or fin.max() > 1 + PEDAL_SLACK):
            raise DataError(
                f"{file}: channel '{ch.source}' ({ch.field}) spans "
                f"{fin.min():.4g}..{fin.max():.4g} after converting from {cm.unit!r}, not 0..1: "
                "check its unit"
            )
        v = np.clip(v, 0.0, 1.0)
    return RawChannel(ch.field, ch.source, ch.t, v, ch.hold)


def _positions(
    v: dict[str, FloatArray], mapping: LogMapping, file: str
) -> tuple[FloatArray, FloatArray, tuple[float, float] | None]:
    """x, y [m] on the grid (tangent plane for GPS) and the GPS origin (lat, lon) [deg]."""
    if not mapping.position.is_gps:
        return v["x"], v["y"], None
    lat, lon = v["lat"], v["lon"]
    origin = mapping.position.origin
    if origin is None:
        fixes = np.flatnonzero(np.isfinite(lat) & np.isfinite(lon))
        if fixes.size == 0:
            pos = mapping.position
            raise DataError(f"{file}: channels '{pos.lat.name}'/'{pos.lon.name}': no GPS fix")
        i = int(fixes[0])
        origin = (float(lat[i]), float(lon[i]))
    x, y = geodetic_to_enu(lat, lon, *origin)
    return x, y, origin


def _line_xy(mapping: LogMapping, origin, file: str) -> tuple[tuple[float, float], ...]:
    line = mapping.laps.line
    if mapping.laps.line_frame == "xy":
        return line
    if origin is None:
        raise DataError(f"{file}: laps.line_frame = 'latlon' needs lat/lon positions")
    x, y = geodetic_to_enu(np.array([p[0] for p in line]), np.array([p[1] for p in line]), *origin)
    return ((float(x[0]), float(y[0])), (float(x[1]), float(y[1])))


def _derive_motion(t: FloatArray, x: FloatArray, y: FloatArray, v: dict[str, FloatArray]) -> np.ndarray:
    """Fill unmapped vx (speed over ground) and psi (course over ground) from the positions, and
    vx where the speed channel is NaN (its holes). Returns where vx was derived, shape (K,)."""
    dx, dy = np.gradient(x, t), np.gradient(y, t)
    speed = np.hypot(dx, dy)
    vx = v.setdefault("vx", np.full_like(t, np.nan))
    derived = np.isnan(vx) & np.isfinite(speed)
    v["vx"] = np.where(derived, speed, vx)
    if "psi" not in v:
        course = np.where(speed >= MIN_COURSE_SPEED, np.arctan2(dy, dx), np.nan)
        fin = np.flatnonzero(np.isfinite(course))
        if fin.size:
            course[fin] = np.unwrap(course[fin])
        v["psi"] = course
    return derived


def _meta(base: MetaMap, over: Mapping[str, str] | None, path: Path, circuit) -> dict[str, str]:
    m = base.model_dump()
    unknown = set(over or {}) - set(m)
    if unknown:
        raise DataError(f"import meta: unknown keys {sorted(unknown)}; known: {sorted(m)}")
    m.update({k: val for k, val in (over or {}).items() if val is not None})
    m["session"] = m["session"] or path.stem
    m["track"] = m["track"] or (circuit.name if circuit is not None else "unknown")
    return m
