"""ASAM MDF (3 and 4) logs through asammdf, each channel with its own time stamps.

Channels at different rates come in as they were logged; units come from the mapping, since
loggers write the file's unit strings freely.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from promod.data.importers.grid import RawChannel, check_time
from promod.data.importers.mapping import LogMapping
from promod.errors import DataError

__all__ = ["read_mdf"]

HOLD_FIELDS = ("gear", "lap")


def read_mdf(file: Path, mapping: LogMapping) -> list[RawChannel]:
    """The mapped channels of an MDF log, raw values (no unit conversion yet).

    A channel name present in several groups is read from its first occurrence.

    Raises
    ------
    DataError
        asammdf missing, an unreadable file, a mapped channel missing or not numeric, bad time
        stamps (non-finite, not monotonic).

    Each channel comes with its own time stamps (its group's master channel, seconds since the
    measurement start), so channels at different rates come in as they were logged. The mapping's
    `[time]` table is unused here; units are the mapping's (the file's unit strings are not trusted:
    loggers write them freely).
    """
    try:
        from asammdf import MDF
    except ImportError:  # pragma: no cover - asammdf is a dependency
        raise DataError(f"{file}: reading MDF needs asammdf (pip install asammdf)") from None
    if not file.is_file():
        raise DataError(f"{file}: no such file")
    try:
        mdf = MDF(file)
    except Exception as exc:  # asammdf raises many types for a bad file
        raise DataError(f"{file}: not a readable MDF file: {str(exc).splitlines()[0]}") from None
    out = []
    with mdf:
        for field, ch in mapping.sources().items():
            where = mdf.whereis(ch.name)
            if not where:
                names = sorted(n for n in mdf.channels_db if n not in ("t", "time"))
                listed = ", ".join(repr(n) for n in names[:30])
                raise DataError(f"{file}: channel '{ch.name}' (mapped to {field}) not in the file; it has {listed}")
            group, index = where[0]
            sig = mdf.get(ch.name, group=group, index=index)
            try:
                values = np.asarray(sig.samples, dtype=float)
            except (TypeError, ValueError):
                raise DataError(f"{file}: channel '{ch.name}' ({field}) is not numeric") from None
            t = np.asarray(sig.timestamps, dtype=float)
            if values.shape != t.shape:
                raise DataError(f"{file}: channel '{ch.name}' ({field}) is not a scalar channel")
            check_time(t, str(file), f"{ch.name} (time stamps)")
            out.append(RawChannel(field, ch.name, t, values, hold=field in HOLD_FIELDS, max_gap_s=ch.max_gap_s))
    return out
