"""A dataset as if imported from a logger: the same laps with the recorded aim columns emptied.

Used to measure the recipe without an expert (`promod demos strip-aims`, then `promod train`
with no DAgger round): a real driver's log records no aims.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import pyarrow as pa

from promod.data.store import Dataset, check_dataset_target, write_dataset

__all__ = ["AIM_COLUMNS", "strip_aims"]

#: The columns only a simulated reference driver can fill.
AIM_COLUMNS = ("aim_x", "aim_y", "aim_v")


def strip_aims(src: str | os.PathLike[str], out: str | os.PathLike[str], *, overwrite: bool = False) -> dict[str, Any]:
    """Write a copy of the dataset `src` at `out` with the aim columns null.

    Returns {"path", "laps", "completed", "aims_dropped": rows that had an aim}. The manifest
    is `src`'s, with "aims_dropped_from" naming `src`.

    A reference driver's laps record where it aimed (`aim_x`, `aim_y`, `aim_v`); a real driver's
    log cannot. With the aims null, every command treats the laps as a log does: targets are fitted
    on the driven paths (`model.demonstrations.fit_target`) and each training lap's features are
    computed against the lap's own ProMP reconstruction.
    """
    check_dataset_target(out, overwrite)  # refuse before reading
    dataset = Dataset.open(src)
    table = dataset.table()
    had = int(table.num_rows - table.column("aim_x").null_count)
    for name in AIM_COLUMNS:
        field = table.schema.field(name)
        table = table.set_column(table.schema.get_field_index(name), field, pa.nulls(table.num_rows, field.type))
    manifest = dict(dataset.manifest) | {"aims_dropped_from": str(Path(src).resolve())}
    path = write_dataset(out, table, manifest, overwrite=overwrite)
    laps = dataset.manifest.get("laps", {})
    return {"path": str(path), "laps": laps.get("total"), "completed": laps.get("completed"), "aims_dropped": had}
