"""CSV logs, wide or long format, read with pyarrow into the mapped channels.

Loggers write channels at different rates, so each channel keeps only the samples it has
(empty cells are not samples).
"""

from __future__ import annotations

import csv
from datetime import datetime
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pacsv

from promod._types import FloatArray
from promod.data.importers.grid import RawChannel, check_time
from promod.data.importers.mapping import LogMapping
from promod.errors import DataError

__all__ = ["read_csv"]

HOLD_FIELDS = ("gear", "lap")


def _header(file: Path, mapping: LogMapping) -> list[str]:
    try:
        with file.open(newline="", encoding="utf-8-sig") as fh:
            for _ in range(mapping.skip_rows):
                fh.readline()
            row = next(csv.reader([fh.readline()], delimiter=mapping.delimiter), [])
    except OSError as exc:
        raise DataError(f"{file}: cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise DataError(f"{file}: not a UTF-8 text file (is it a CSV log?)") from None
    names = [c.strip() for c in row]
    if not any(names):
        raise DataError(f"{file}: no header row of channel names (skip_rows = {mapping.skip_rows})")
    return names


def _unique(names: list[str]) -> list[str]:
    """Header names made unique (repeats of unmapped names get a suffix) for pyarrow."""
    seen: dict[str, int] = {}
    out = []
    for n in names:
        seen[n] = seen.get(n, 0) + 1
        out.append(n if seen[n] == 1 else f"{n}\x00{seen[n]}")
    return out


def _parse_time(col: pa.ChunkedArray, fmt: str, file: Path, channel: str) -> FloatArray:
    if fmt != "iso8601":
        t = col.to_numpy(zero_copy_only=False).astype(float)
        return t / 1000.0 if fmt == "milliseconds" else t
    stamps = []
    for i, text in enumerate(col.to_pylist()):
        try:
            stamps.append(datetime.fromisoformat(text.strip()))
        except (AttributeError, ValueError):
            raise DataError(
                f"{file}: time channel '{channel}': row {i} {text!r} is not an ISO-8601 time stamp"
            ) from None
    aware = {d.tzinfo is not None for d in stamps}
    if len(aware) > 1:
        raise DataError(f"{file}: time channel '{channel}': mixes stamps with and without UTC offset")
    if not stamps:
        return np.empty(0)
    t0 = stamps[0]
    return np.array([(d - t0).total_seconds() for d in stamps])


def read_csv(file: Path, mapping: LogMapping) -> list[RawChannel]:
    """The mapped channels of a CSV log, raw values (no unit conversion yet), NaN for empty cells.

    Raises
    ------
    DataError
        Unreadable file, a mapped channel or the time channel missing or ambiguous, a non-numeric
        cell, or bad time stamps (non-finite, not monotonic, not ISO-8601).

    The file: one header row of channel names, one row per time stamp, empty cells where a channel
    was not logged (channels at lower rates). Read with pyarrow; time stamps in seconds,
    milliseconds or ISO-8601 (all with or all without a UTC offset). A long-format CSV (the
    mapping's `[long]`: one row per time stamp, channel name and value) is pivoted: each mapped
    channel is the rows carrying its name, in file order.
    """
    names = _header(file, mapping)
    sources = mapping.sources()
    if mapping.long is not None:
        return _read_long(file, mapping, names)
    wanted = {"time": mapping.time.channel} | {f: ch.name for f, ch in sources.items()}
    for field, name in wanted.items():
        what = "the time channel" if field == "time" else f"mapped to {field}"
        if name not in names:
            listed = ", ".join(repr(n) for n in names[:30])
            raise DataError(f"{file}: channel '{name}' ({what}) not in the file; it has {listed}")
        if names.count(name) > 1:
            raise DataError(f"{file}: channel '{name}' ({what}) appears {names.count(name)} times")
    iso = mapping.time.format == "iso8601"
    types = {n: pa.float64() for n in wanted.values()}
    types[mapping.time.channel] = pa.string() if iso else pa.float64()
    table = _read_table(file, mapping, names, list(dict.fromkeys(wanted.values())), types)
    tname = mapping.time.channel
    t = _parse_time(table.column(tname), mapping.time.format, file, tname)
    check_time(t, str(file), mapping.time.channel)
    out = []
    for field, ch in sources.items():
        values = table.column(ch.name).to_numpy(zero_copy_only=False).astype(float)
        out.append(RawChannel(field, ch.name, t, values, hold=field in HOLD_FIELDS, max_gap_s=ch.max_gap_s))
    return out


def _read_table(file: Path, mapping: LogMapping, names: list[str], columns: list[str], types: dict) -> pa.Table:
    """The given columns of the CSV with the mapping's header rows and delimiter (one DataError line
    for a malformed file)."""
    try:
        return pacsv.read_csv(
            file,
            read_options=pacsv.ReadOptions(
                skip_rows=mapping.skip_rows + 1,
                column_names=_unique(names),
                skip_rows_after_names=mapping.skip_rows_after_header,
                encoding="utf8",
            ),
            parse_options=pacsv.ParseOptions(delimiter=mapping.delimiter),
            convert_options=pacsv.ConvertOptions(include_columns=columns, column_types=types, strings_can_be_null=True),
        )
    except (pa.ArrowInvalid, pa.ArrowTypeError) as exc:
        raise DataError(f"{file}: {str(exc).splitlines()[0]}") from None


def _read_long(file: Path, mapping: LogMapping, names: list[str]) -> list[RawChannel]:
    """The mapped channels of a long-format CSV (time, channel name, value on each row)."""
    long, tname = mapping.long, mapping.time.channel
    for role, name in (("the time channel", tname), ("long.name", long.name), ("long.value", long.value)):
        if name not in names:
            listed = ", ".join(repr(n) for n in names[:30])
            raise DataError(f"{file}: column '{name}' ({role}) not in the file; it has {listed}")
    iso = mapping.time.format == "iso8601"
    types = {tname: pa.string() if iso else pa.float64(), long.name: pa.string(), long.value: pa.string()}
    table = _read_table(file, mapping, names, list(dict.fromkeys((tname, long.name, long.value))), types)
    t_all = _parse_time(table.column(tname), mapping.time.format, file, tname)
    channel = np.asarray(pc.utf8_trim_whitespace(table.column(long.name)).to_pylist(), object)
    value = table.column(long.value).to_pylist()
    out = []
    for field, ch in mapping.sources().items():
        rows = np.flatnonzero(channel == ch.name)
        if rows.size == 0:
            have = sorted({c for c in channel if c is not None})
            listed = ", ".join(repr(n) for n in have[:30])
            raise DataError(
                f"{file}: channel '{ch.name}' (mapped to {field}) has no rows in "
                f"column '{long.name}'; it holds {listed}"
            )
        values = np.empty(rows.size)
        for i, r in enumerate(rows):
            text = value[r]
            try:
                values[i] = np.nan if text is None or not text.strip() else float(text)
            except ValueError:
                raise DataError(f"{file}: row {r}: channel '{ch.name}' value {text!r} is not a number") from None
        check_time(t_all[rows], str(file), f"{tname}' of channel '{ch.name}")
        out.append(RawChannel(field, ch.name, t_all[rows], values, hold=field in HOLD_FIELDS, max_gap_s=ch.max_gap_s))
    return out
