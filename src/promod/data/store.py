"""The Parquet store: a dataset directory with a manifest, written atomically, read by selection.

An interrupted write never leaves a half dataset, and a reader loads only the drivers and
tracks it selects (the files are partitioned by both; layout in `write_dataset`).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any
from urllib.parse import quote, unquote

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.dataset as pads
import pyarrow.parquet as pq

from promod import __version__
from promod._io import atomic_dir, dumps_json, refuse_existing
from promod.data.records import LapData, LapRecord
from promod.data.schema import (
    FORMAT_VERSION,
    LAP_FIELDS,
    LAP_KEYS,
    SAMPLE_FIELDS,
    SCHEMA,
    conform_table,
)
from promod.errors import DataError

__all__ = ["MANIFEST_NAME", "Dataset", "check_dataset_target", "dataset_info", "write_dataset"]

MANIFEST_NAME = "manifest.json"
_PARTITIONING = pads.partitioning(pa.schema([("driver", pa.string()), ("track", pa.string())]), flavor="hive")
_COMPUTED = ("format_version", "generator", "created_utc", "drivers", "tracks", "laps")
_MAX_SEGMENT = 200  # bytes of an encoded partition directory name (file systems allow 255)


def check_dataset_target(path: str | os.PathLike[str], overwrite: bool) -> Path:
    """Check that a dataset may be written at `path`; returns it as a Path.

    Raises `DataError` if `path` exists and `overwrite` is false, or if it exists and is not a
    promod dataset (a directory with a manifest, or an empty directory): nothing else is replaced.
    Writers call it before any work, so a refusal costs nothing.
    """
    return refuse_existing(path, overwrite, kind="promod dataset", is_kind=_is_dataset, error=DataError)


def _is_dataset(path: Path) -> bool:
    return path.is_dir() and (path / MANIFEST_NAME).is_file()


def write_dataset(
    path: str | os.PathLike[str],
    laps: Iterable[LapRecord] | pa.Table,
    manifest: dict[str, Any],
    *,
    overwrite: bool = False,
) -> Path:
    """Write laps as a dataset directory at `path`, atomically.

    Parameters
    ----------
    path : path-like
        The dataset directory to create (its parent is created if needed).
    laps : iterable of LapRecord, or pyarrow.Table
        The laps, or rows castable to `SCHEMA` (checked by `conform_table`).
    manifest : dict
        JSON-serialisable provenance: give at least ``seeds`` (list or dict; ``[]`` if none),
        ``vehicle`` (preset name) and ``setup`` (setup id or overrides), which default to
        ``[]``, None and None. The keys format_version, generator, created_utc, drivers, tracks
        and laps (counts: total, completed and per driver and track) are computed and override
        any given.
    overwrite : bool
        Replace an existing dataset at `path` (atomically; see the module docstring).

    Returns
    -------
    Path
        `path`.

    Raises
    ------
    DataError
        The target exists (without overwrite) or is not a dataset; no laps; a broken schema
        invariant; duplicate laps; a manifest that is not JSON-serialisable. Nothing is written.

    Layout: ``PATH/manifest.json`` and hive-partitioned Parquet files
    ``PATH/driver=NAME/track=NAME/part-N.parquet`` (partition values URL-encoded), rows in `SCHEMA`
    sorted by lap. A dataset is built in a hidden sibling ``.NAME.tmp-XXXX`` and renamed into place,
    manifest last, so an interrupted write never leaves a half dataset; replacing an existing one
    (``overwrite=True``) swaps the two directories in one ``renameat2(RENAME_EXCHANGE)`` on Linux,
    else by two renames (a crash between them leaves the old dataset at ``.NAME.old-XXXX``).
    """
    path = check_dataset_target(path, overwrite)
    table = _collect(laps)
    full = _full_manifest(table, manifest, path)
    with atomic_dir(path) as tmp:
        _write_parquet(table, tmp)
        _write_manifest(tmp, full)
    return path


class Dataset:
    """A dataset directory opened for reading (see `Dataset.open`).

    Attributes
    ----------
    path : Path
    manifest : dict
        The parsed manifest.json.
    """

    def __init__(self, path: Path, manifest: dict[str, Any], arrow: pads.Dataset) -> None:
        self.path = path
        self.manifest = manifest
        self._arrow = arrow

    @classmethod
    def open(cls, path: str | os.PathLike[str]) -> Dataset:
        """Open the dataset at `path`; `DataError` if it is missing, unreadable or too new."""
        path = Path(path)
        mpath = path / MANIFEST_NAME
        if not mpath.is_file():
            raise DataError(f"{path}: not a promod dataset (no {MANIFEST_NAME})")
        try:
            manifest = json.loads(mpath.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise DataError(f"{mpath}: unreadable manifest: {exc}") from None
        if not isinstance(manifest, dict):
            raise DataError(f"{mpath}: expected a JSON object, got {type(manifest).__name__}")
        version = manifest.get("format_version")
        if not isinstance(version, int) or version > FORMAT_VERSION:
            raise DataError(
                f"{mpath}: format_version {version!r} is not supported (this promod reads "
                f"≤ {FORMAT_VERSION}); upgrade promod"
            )
        for key in ("drivers", "tracks"):
            names = manifest.get(key)
            if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
                raise DataError(
                    f"{mpath}: '{key}' must be a list of names, got {names!r}; "
                    "the manifest is damaged: regenerate the dataset"
                )
        try:
            arrow = pads.dataset(
                path,
                format="parquet",
                partitioning=_PARTITIONING,
                ignore_prefixes=[".", "_", MANIFEST_NAME],
            )
        except (pa.ArrowException, OSError) as exc:
            raise DataError(f"{path}: unreadable dataset: {_first_line(exc)}") from None
        _check_parts(path, mpath, manifest, arrow.files)
        return cls(path, manifest, arrow)

    def __repr__(self) -> str:
        return f"Dataset({str(self.path)!r}, drivers={self.drivers}, tracks={self.tracks})"

    @property
    def drivers(self) -> list[str]:
        """Driver names, sorted."""
        return list(self.manifest["drivers"])

    @property
    def tracks(self) -> list[str]:
        """Track names, sorted."""
        return list(self.manifest["tracks"])

    def table(
        self,
        driver: str | Sequence[str] | None = None,
        track: str | Sequence[str] | None = None,
        lap: int | Sequence[int] | None = None,
        completed: bool | None = None,
        *,
        columns: Sequence[str] | None = None,
    ) -> pa.Table:
        """Selected rows in `SCHEMA` (or the given `columns`), sorted by lap key and t."""
        expr = None
        for name, value in (("driver", driver), ("track", track), ("lap", lap)):
            if value is not None:
                values = [value] if isinstance(value, (str, int, np.integer)) else list(value)
                term = pc.field(name).isin(values)
                expr = term if expr is None else expr & term
        if completed is not None:
            term = pc.field("completed") == bool(completed)
            expr = term if expr is None else expr & term
        names = list(columns) if columns is not None else SCHEMA.names
        # a dataset of an older format lacks the nullable columns added since (the aims): null
        have = set(self._arrow.schema.names)
        absent = [n for n in names if n not in have and SCHEMA.field(n).nullable]
        try:
            table = self._arrow.to_table(columns=[n for n in names if n not in absent], filter=expr)
            for n in absent:
                table = table.append_column(SCHEMA.field(n), pa.nulls(table.num_rows, SCHEMA.field(n).type))
            table = table.select(names).cast(pa.schema([SCHEMA.field(n) for n in names]))
        except (pa.ArrowException, OSError, ValueError) as exc:  # a part changed since open
            raise DataError(f"{self.path}: unreadable dataset: {_first_line(exc)}") from None
        order = [(k, "ascending") for k in LAP_KEYS + ("t",) if k in names]
        return table.sort_by(order) if order else table

    def laps(
        self,
        driver: str | Sequence[str] | None = None,
        track: str | Sequence[str] | None = None,
        lap: int | Sequence[int] | None = None,
        completed: bool | None = None,
    ) -> list[LapData]:
        """The selected laps (each argument: one value, a sequence of values or None for all),
        sorted by driver, track, session, vehicle, setup_id and lap."""
        table = self.table(driver, track, lap, completed)
        bounds = _lap_bounds(table)
        cols = {n: _as_numpy(table.column(n)) for n in SCHEMA.names}
        out = []
        for a, b in zip(bounds[:-1], bounds[1:], strict=True):
            meta = {n: _scalar(cols[n][a]) for n in LAP_FIELDS}
            out.append(LapData(**meta, samples={n: cols[n][a:b] for n in SAMPLE_FIELDS}))
        return out


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _check_parts(path: Path, mpath: Path, manifest: dict[str, Any], files: Sequence[str]) -> None:
    """Every Parquet part readable and in SCHEMA's columns, every (driver, track) of the manifest
    with its part: `DataError` naming the file and the problem otherwise."""
    required = [f.name for f in SCHEMA if not f.nullable]
    found: set[tuple[str, str]] = set()
    for name in files:
        file = Path(name)
        try:
            schema = pq.read_schema(file)
        except (pa.ArrowException, OSError) as exc:
            why = _first_line(exc).rsplit("': ", 1)[-1].split(". ")[0]  # arrow names the file
            raise DataError(
                f"{file}: not a readable Parquet part ({why}); the dataset is damaged: regenerate it"
            ) from None
        # partition columns live in the directory names, not in the file
        missing = [n for n in required if n not in schema.names and n not in ("driver", "track")]
        if missing:
            raise DataError(
                f"{file}: not a promod dataset part (no column {', '.join(missing[:3])}"
                f"{', ...' if len(missing) > 3 else ''}); regenerate the dataset"
            )
        keys = dict(seg.split("=", 1) for seg in file.parent.relative_to(path).parts if "=" in seg)
        found.add((unquote(keys.get("driver", "")), unquote(keys.get("track", ""))))
    laps = manifest.get("laps")
    by = laps.get("by_driver_track") if isinstance(laps, dict) else None
    by = by if isinstance(by, dict) else {}
    expected = [(d, t) for d, row in by.items() if isinstance(row, dict) for t in row]
    for drv, trk in expected:
        if (drv, trk) not in found:
            part = path / quote(f"driver={drv}", safe="=") / quote(f"track={trk}", safe="=")
            raise DataError(
                f"{part}: missing; {mpath.name} lists laps of driver {drv!r} on {trk!r} "
                "but no Parquet part holds them: regenerate the dataset"
            )


def dataset_info(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Summary of a dataset as JSON-ready values (for ``promod demos info --json``).

    Returns
    -------
    dict
        ``{"drivers": [...], "tracks": [...], "laps": n, "completed": n, "lap_time_s":
        {driver: {track: {"laps": n_completed, "median": s, "iqr_pct": %, "best_pct": %}}}}``
        over completed laps: iqr_pct is the inter-quartile range of lap times as % of the
        median, best_pct is (median − best) / median · 100. None where a pair has no completed lap.
    """
    data = Dataset.open(path)
    table = data.table(columns=list(LAP_FIELDS))
    bounds = _lap_bounds(table)[:-1]
    names = ("driver", "track", "completed", "lap_time")
    laps = {n: _as_numpy(table.column(n))[bounds] for n in names}
    stats: dict[str, dict[str, dict[str, Any]]] = {}
    for drv in data.drivers:
        for trk in data.tracks:
            sel = (laps["driver"] == drv) & (laps["track"] == trk)
            if not np.any(sel):
                continue
            times = laps["lap_time"][sel & laps["completed"].astype(bool)]
            stats.setdefault(drv, {})[trk] = _lap_time_stats(times)
    return {
        "drivers": data.drivers,
        "tracks": data.tracks,
        "laps": int(bounds.size),
        "completed": int(np.sum(laps["completed"])),
        "lap_time_s": stats,
    }


def _lap_time_stats(times: np.ndarray) -> dict[str, Any]:
    if times.size == 0:
        return {"laps": 0, "median": None, "iqr_pct": None, "best_pct": None}
    med = float(np.median(times))
    q25, q75 = np.percentile(times, [25.0, 75.0])
    return {
        "laps": int(times.size),
        "median": round(med, 4),
        "iqr_pct": round(float(q75 - q25) / med * 100.0, 4),
        "best_pct": round((med - float(np.min(times))) / med * 100.0, 4),
    }


def _scalar(value: Any) -> Any:
    """A numpy scalar as the Python value (str, int, float, bool)."""
    return value.item() if hasattr(value, "item") else value


def _as_numpy(col: pa.ChunkedArray) -> np.ndarray:
    if pa.types.is_integer(col.type) and col.null_count:
        return pc.cast(col, pa.float64()).fill_null(np.nan).to_numpy()
    if col.type == pa.int16():
        return col.to_numpy().astype(float)
    return col.to_numpy(zero_copy_only=False)


def _lap_bounds(table: pa.Table) -> np.ndarray:
    """Row indices where laps start in a table sorted by LAP_KEYS, plus len(table)."""
    n = table.num_rows
    if n == 0:
        return np.zeros(1, dtype=np.int64)
    change = np.zeros(max(n - 1, 0), dtype=bool)
    for key in LAP_KEYS:
        a = table.column(key).to_numpy(zero_copy_only=False)
        change |= a[1:] != a[:-1]
    return np.concatenate([[0], np.flatnonzero(change) + 1, [n]]).astype(np.int64)


def _collect(laps: Iterable[LapRecord] | pa.Table) -> pa.Table:
    """All laps as one table in SCHEMA, sorted by lap key (t order within a lap kept), checked."""
    if isinstance(laps, pa.Table):
        table = conform_table(laps)
    else:
        parts, seen = [], set()
        for rec in laps:
            if not isinstance(rec, LapRecord):
                what = type(rec).__name__
                raise DataError(f"write_dataset: expected LapRecord items, got {what}")
            if rec.key in seen:
                raise DataError(f"write_dataset: duplicate lap {rec.key}")
            seen.add(rec.key)
            parts.append(rec.to_table())
        if not parts:
            raise DataError("write_dataset: no laps to write")
        table = conform_table(pa.concat_tables(parts), "laps")
    if table.num_rows == 0:
        raise DataError("write_dataset: no laps to write")
    for key in ("driver", "track"):
        for value in pc.unique(table.column(key)).to_pylist():
            if len(quote(f"{key}={value}", safe="=")) > _MAX_SEGMENT:
                raise DataError(f"write_dataset: {key} name {value[:40]!r}... is too long")
    table = table.take(pc.sort_indices(table, [(k, "ascending") for k in LAP_KEYS]))
    _check_laps(table)
    return table


def _check_laps(table: pa.Table) -> None:
    """Within each lap: t strictly increasing, lap fields constant (rows sorted by lap key)."""
    bounds = _lap_bounds(table)
    inner = np.ones(table.num_rows - 1, dtype=bool)
    inner[bounds[1:-1] - 1] = False  # pairs straddling two laps
    t = table.column("t").to_numpy()
    bad = np.flatnonzero(inner & (np.diff(t) <= 0))
    if bad.size:
        row = table.slice(int(bad[0]), 1).to_pylist()[0]
        key = tuple(row[k] for k in LAP_KEYS)
        raise DataError(f"lap {key}: t is not strictly increasing at t = {row['t']} s (or duplicate lap)")
    for name in ("completed", "lap_time", "track_length"):
        a = table.column(name).to_numpy(zero_copy_only=False)
        differs = (a[1:] != a[:-1]) & ~(_isnan(a[1:]) & _isnan(a[:-1]))
        if np.any(inner & differs):
            raise DataError(f"column '{name}' changes within a lap; it must be constant per lap")


def _isnan(a: np.ndarray) -> np.ndarray:
    return np.isnan(a) if a.dtype.kind == "f" else np.zeros(a.shape, bool)


def _full_manifest(table: pa.Table, manifest: dict[str, Any], path: Path) -> dict[str, Any]:
    if not isinstance(manifest, dict):
        raise DataError(f"{path}: manifest must be a dict, got {type(manifest).__name__}")
    bounds = _lap_bounds(table)[:-1]
    drv, trk = (table.column(k).to_numpy(zero_copy_only=False)[bounds] for k in ("driver", "track"))
    done = table.column("completed").to_numpy(zero_copy_only=False)[bounds]
    by: dict[str, dict[str, dict[str, int]]] = {}
    for d, t, c in zip(drv, trk, done, strict=True):
        entry = by.setdefault(d, {}).setdefault(t, {"laps": 0, "completed": 0})
        entry["laps"] += 1
        entry["completed"] += int(c)
    full = {"seeds": [], "vehicle": None, "setup": None}
    full.update({k: v for k, v in manifest.items() if k not in _COMPUTED})
    full.update(
        format_version=FORMAT_VERSION,
        generator={"name": "promod", "version": __version__},
        created_utc=datetime.now(UTC).isoformat(timespec="seconds"),
        drivers=sorted(set(drv)),
        tracks=sorted(set(trk)),
        laps={"total": int(bounds.size), "completed": int(done.sum()), "by_driver_track": by},
    )
    try:
        dumps_json(full)
    except (TypeError, ValueError) as exc:
        raise DataError(f"{path}: manifest is not JSON-serialisable: {exc}") from None
    return full


def _write_parquet(table: pa.Table, directory: Path) -> None:
    pads.write_dataset(
        table,
        directory,
        format="parquet",
        partitioning=_PARTITIONING,
        basename_template="part-{i}.parquet",
        existing_data_behavior="overwrite_or_ignore",
        max_partitions=1 << 20,
        use_threads=False,
    )


def _write_manifest(directory: Path, manifest: dict[str, Any]) -> None:
    text = dumps_json(manifest, indent=2, sort_keys=True)
    (directory / MANIFEST_NAME).write_text(text + "\n", encoding="utf-8")
