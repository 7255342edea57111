"""The demonstration-data schema: one row per sample at control rate, lap metadata on every row.

Everything inside is SI (m, s, rad, m/s, rad/s, m/s²); importers convert at the edge. The schema
is written once, here: `COLUMNS` (name, Arrow type, unit, meaning), from which the pyarrow
`SCHEMA`, the lap-key and sample-field tuples and the markdown page (`SCHEMA.md`) all derive.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from promod.errors import DataError

__all__ = [
    "BOOL_FIELDS",
    "COLUMNS",
    "FORMAT_VERSION",
    "LAP_FIELDS",
    "LAP_KEYS",
    "SAMPLE_FIELDS",
    "SCHEMA",
    "Column",
    "conform_table",
    "schema_markdown",
]

#: Version of the on-disk layout (schema + manifest); bump on any incompatible change.
FORMAT_VERSION = 2


@dataclass(frozen=True, slots=True)
class Column:
    """One column of the schema: its name, Arrow type, unit and meaning."""

    name: str
    type: pa.DataType
    unit: str
    doc: str
    nullable: bool = False


COLUMNS: tuple[Column, ...] = (
    # lap metadata: constant within a lap
    Column("session", pa.string(), "-", "Session id (one log file, one simulation run or one car of it)."),
    Column("driver", pa.string(), "-", "Driver name; a hive partition key (`driver=NAME/`)."),
    Column("track", pa.string(), "-", "Circuit name; a hive partition key (`track=NAME/`)."),
    Column("vehicle", pa.string(), "-", "Vehicle preset or car name."),
    Column("setup_id", pa.string(), "-", "Setup id of the vehicle."),
    Column("lap", pa.int32(), "-", "Lap number, unique within (session, driver, track, vehicle, setup_id)."),
    Column(
        "completed", pa.bool_(), "-", "True for a clean lap, start line to start line with no gap in the positions."
    ),
    Column("lap_time", pa.float64(), "s", "Start-line to start-line time; NaN unless completed."),
    Column(
        "track_length",
        pa.float64(),
        "m",
        "Lap length of the track's reference line (the period of `s`); NaN when `s` is "
        "distance travelled (no track associated).",
    ),
    # samples
    Column(
        "t",
        pa.float64(),
        "s",
        "Time since the lap began (the start-line crossing, interpolated between samples; the "
        "log's first sample for a lap the log starts inside). Strictly increasing within a "
        "lap.",
    ),
    Column(
        "s",
        pa.float64(),
        "m",
        "Distance along the track's reference line, wrapping at `track_length`; without a "
        "track, distance travelled since the lap began.",
    ),
    Column(
        "n",
        pa.float64(),
        "m",
        "Lateral offset from the reference line, > 0 left of the driving direction; NaN without a track.",
    ),
    Column("x", pa.float64(), "m", "Position, east (GPS logs: local tangent plane, see importers)."),
    Column("y", pa.float64(), "m", "Position, north."),
    Column(
        "psi",
        pa.float64(),
        "rad",
        "Yaw angle, counter-clockwise from +x (continuous, not wrapped); course over ground "
        "when a log has no heading channel.",
    ),
    Column(
        "vx",
        pa.float64(),
        "m/s",
        "Body-frame longitudinal velocity (speed over ground when a log has no speed channel).",
    ),
    Column("vy", pa.float64(), "m/s", "Body-frame lateral velocity, > 0 to the left."),
    Column("r", pa.float64(), "rad/s", "Yaw rate, > 0 counter-clockwise."),
    Column("ax", pa.float64(), "m/s²", "Body-frame longitudinal acceleration."),
    Column("ay", pa.float64(), "m/s²", "Body-frame lateral acceleration, > 0 to the left."),
    Column("steer", pa.float64(), "rad", "Steering-wheel angle (road-wheel angle × steering ratio), > 0 to the left."),
    Column("throttle", pa.float64(), "0..1", "Throttle pedal position."),
    Column("brake", pa.float64(), "0..1", "Brake pedal (or brake pressure / configured maximum pressure)."),
    Column(
        "aim_x",
        pa.float64(),
        "m",
        "Where the driver aimed at this sample: the position of the lap's target line at the "
        "car's place (recorded by the reference drivers; NaN in imported logs).",
        nullable=True,
    ),
    Column("aim_y", pa.float64(), "m", "North coordinate of the aim (see `aim_x`).", nullable=True),
    Column("aim_v", pa.float64(), "m/s", "Target speed at the aim (see `aim_x`).", nullable=True),
    Column("gear", pa.int16(), "-", "Engaged gear; null when unknown (read back as NaN).", nullable=True),
    Column(
        "gap",
        pa.bool_(),
        "-",
        "True where a logged channel had no data within the importer's gap limit; the "
        "sample's values from that channel are NaN.",
    ),
    Column(
        "vx_derived",
        pa.bool_(),
        "-",
        "True where `vx` is the speed over ground derived from the positions (no speed "
        "channel, or a hole in it); null in datasets written before the column (read as "
        "false).",
        nullable=True,
    ),
)

#: The pyarrow schema of a dataset's rows (all columns, in this order).
SCHEMA: pa.Schema = pa.schema([pa.field(c.name, c.type, nullable=c.nullable) for c in COLUMNS])
#: Columns constant within one lap.
LAP_FIELDS: tuple[str, ...] = tuple(c.name for c in COLUMNS[:9])
#: Columns that identify a lap.
LAP_KEYS: tuple[str, ...] = ("driver", "track", "session", "vehicle", "setup_id", "lap")
#: Per-sample columns, the arrays of a `LapRecord`.
SAMPLE_FIELDS: tuple[str, ...] = tuple(c.name for c in COLUMNS[9:])
#: Sample columns stored as float64 (all but gear and the flags).
FLOAT_FIELDS: tuple[str, ...] = tuple(c.name for c in COLUMNS[9:] if pa.types.is_floating(c.type))
#: Per-sample flags (bool; a missing `vx_derived` reads as false).
BOOL_FIELDS: tuple[str, ...] = tuple(c.name for c in COLUMNS[9:] if pa.types.is_boolean(c.type))
_PEDALS = ("throttle", "brake")
_PEDAL_TOL = 1e-9  # round-off allowed outside [0, 1]


def schema_markdown() -> str:
    """The schema as a markdown page (the content of `promod/data/SCHEMA.md`)."""
    lines = [
        "# promod demonstration-data schema",
        "",
        f"Format version {FORMAT_VERSION}. One row per sample at control rate; the first nine "
        "columns are lap metadata, constant within a lap. SI units throughout. A dataset is a "
        "directory: `manifest.json` plus hive-partitioned Parquet files "
        "`driver=NAME/track=NAME/part-N.parquet` (partition values URL-encoded).",
        "",
        "| column | Arrow type | unit | meaning |",
        "|---|---|---|---|",
    ]
    for c in COLUMNS:
        null = ", nullable" if c.nullable else ""
        lines.append(f"| `{c.name}` | {c.type}{null} | {c.unit} | {c.doc} |")
    lines += [
        "",
        "Invariants checked on write: metadata strings non-empty; `t` finite and strictly "
        "increasing within a lap; floats finite or NaN (no ±inf); throttle and brake in [0, 1] "
        "or NaN; `completed` ⇔ `lap_time` finite and > 0; lap fields constant within a lap; "
        "lap keys unique.",
        "",
        "## Imported logs (`promod.data.importers`)",
        "",
        "- Channels are resampled onto a uniform grid at `sampling.rate_hz` (default 50 Hz) over "
        "the time in which every mapped channel has data. A grid point between two samples of a "
        "channel at most `sampling.max_gap_s` apart (default 0.5 s) is interpolated (linearly; "
        "gear holds the earlier value). Inside a longer hole the channel's value is "
        'NaN and the row\'s `gap` is true (or, with `on_gap = "error"`, the import fails). '
        "Each channel is read at its own rate: a hole within `sampling.gap_intervals` (2.5) of "
        "the channel's median sample interval is interpolated too (a 1 Hz channel is not in a "
        "gap between two of its samples), and a channel's own `max_gap_s` overrides the limit "
        "(a gear logged on change). The grid spans the positions' time; another channel is in a "
        "gap where it has no data. A lap with a hole in the positions is stored with "
        "`completed` = false and `lap_time` NaN; holes in other channels only flag their "
        "samples. Where the speed channel has a hole (or there is none), `vx` is the speed over "
        "ground from the positions and `vx_derived` is true.",
        "- Repairs: empty/NaN cells are missing samples; a repeated sample (same stamp, same "
        "value) is dropped; several values at one stamp (a logger stamping on receipt) are "
        "spread back from the stamp at the channel's sample interval (`sampling.bursts = "
        '"first"` keeps the first); pedal values within 0.05 outside 0..1 are clipped '
        "(further is an error).",
        "- Long-format CSV (`[long]` names the channel-name and value columns, `[time]` the time "
        "column): pivoted, each mapped channel from the rows carrying its name.",
        "- GPS: WGS84 latitude/longitude → east/north of the tangent plane at the first fix (or "
        "`position.origin`); the plane shortens a distance d from the origin by ≈ d³/(6R²) "
        "(< 1 mm within 5 km); ignoring altitude moves a point by ≈ Δh·d/R (≈ 2 cm for 50 m of "
        "climb 2 km away).",
        "- Laps: by a lap-number column (a lap starts at the first sample with its number; "
        "the first and last runs are partial), or by crossing the track's s = 0 or a configured "
        "line (crossing times interpolated). Only laps bounded by two crossings with continuous "
        "positions are completed. Without a track, `s` is distance travelled since the lap began and `n` is "
        "NaN; a log with no completed lap is an error.",
        "",
    ]
    return "\n".join(lines)


def conform_table(table: pa.Table, where: str = "table") -> pa.Table:
    """Check `table` against the schema and return it with exactly `SCHEMA`'s columns and types.

    Parameters
    ----------
    table : pyarrow.Table
        Rows in any column order, types castable to the schema's (e.g. int64 lap, float gear).
    where : str
        Names the source in error messages.

    Returns
    -------
    pyarrow.Table
        Columns in schema order, cast to the schema's types. Row order is kept.

    Raises
    ------
    DataError
        A missing or extra column, an uncastable type or a broken invariant (see `SCHEMA.md`).
    """
    names = set(table.column_names)
    missing = [c.name for c in COLUMNS if c.name not in names]
    extra = sorted(names - set(SCHEMA.names))
    if missing or extra:
        raise DataError(f"{where}: columns do not match the schema: missing {missing}, extra {extra}")
    cols = []
    for c in COLUMNS:
        col = table.column(c.name)
        if c.name == "gear" and pa.types.is_floating(col.type):
            arr = col.to_numpy(zero_copy_only=False).astype(float)
            fin = np.isfinite(arr)
            if np.any(fin & (arr != np.round(arr))):
                raise DataError(f"{where}: column 'gear' holds non-integer values")
            col = pa.array(np.where(fin, arr, 0).astype(np.int16), mask=~fin)
        try:
            col = col.cast(c.type)
        except (pa.ArrowInvalid, pa.ArrowNotImplementedError) as exc:
            msg = str(exc).splitlines()[0]
            where_col = f"{where}: column '{c.name}'"
            raise DataError(f"{where_col} cannot be read as {c.type}: {msg}") from None
        if not c.nullable and col.null_count:
            raise DataError(f"{where}: column '{c.name}' has {col.null_count} null values")
        cols.append(col)
    out = pa.Table.from_arrays(cols, schema=SCHEMA)
    _check_values(out, where)
    return out


def _lap_of_row(table: pa.Table, i: int) -> str:
    row = table.slice(int(i), 1).to_pylist()[0]
    return f"lap {row['lap']} of {row['driver']!r}/{row['track']!r}/{row['session']!r}"


def _check_values(table: pa.Table, where: str) -> None:
    """Row-wise invariants (lap-level ones are checked where laps are grouped)."""
    for name in ("session", "driver", "track", "vehicle", "setup_id"):
        lengths = np.asarray(pc.utf8_length(table.column(name)))
        if lengths.size and lengths.min() == 0:
            raise DataError(f"{where}: column '{name}' has empty strings; give every lap a name")
    for name in FLOAT_FIELDS + ("lap_time", "track_length"):
        bad = np.flatnonzero(np.isinf(table.column(name).to_numpy()))
        if bad.size:
            raise DataError(
                f"{where}, {_lap_of_row(table, bad[0])}: column '{name}' has infinite values (use NaN for unknown)"
            )
    if np.any(~np.isfinite(table.column("t").to_numpy())):
        raise DataError(f"{where}: column 't' must be finite")
    for name in _PEDALS:
        a = table.column(name).to_numpy()
        bad = np.flatnonzero(np.isfinite(a) & ((a < -_PEDAL_TOL) | (a > 1.0 + _PEDAL_TOL)))
        if bad.size:
            raise DataError(
                f"{where}, {_lap_of_row(table, bad[0])}: column '{name}' must be in [0, 1], got "
                f"{float(a[bad[0]])!r} ({bad.size} values outside)"
            )
    done = table.column("completed").to_numpy(zero_copy_only=False)
    lt = table.column("lap_time").to_numpy()
    bad = np.flatnonzero(done != (np.isfinite(lt) & (lt > 0)))
    if bad.size:
        i = bad[0]
        raise DataError(
            f"{where}, {_lap_of_row(table, i)}: 'lap_time' must be finite and > 0 exactly when "
            f"'completed' is true (got completed={bool(done[i])}, lap_time={float(lt[i])})"
        )
