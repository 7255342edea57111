"""Demonstration data: the schema, the Parquet store, the simulator adapter and log importers.

A dataset is a directory of hive-partitioned Parquet (driver, track) with a manifest, written
atomically (`write_dataset`, through `promod._io`) and read by selection (`Dataset.open(path)
.laps(...)`); the schema (one row per sample at control rate, SI units) is in `SCHEMA.md`.
"""

from promod._io import fsync_tree, replace_dir
from promod.data.adapters import lap_records_from_sim
from promod.data.importers import import_log, load_mapping, read_log
from promod.data.records import LapData, LapRecord
from promod.data.schema import (
    COLUMNS,
    FORMAT_VERSION,
    LAP_FIELDS,
    LAP_KEYS,
    SAMPLE_FIELDS,
    SCHEMA,
    conform_table,
    schema_markdown,
)
from promod.data.store import MANIFEST_NAME, Dataset, dataset_info, write_dataset

__all__ = [
    "COLUMNS",
    "FORMAT_VERSION",
    "LAP_FIELDS",
    "LAP_KEYS",
    "MANIFEST_NAME",
    "SAMPLE_FIELDS",
    "SCHEMA",
    "Dataset",
    "LapData",
    "LapRecord",
    "conform_table",
    "dataset_info",
    "fsync_tree",
    "import_log",
    "lap_records_from_sim",
    "load_mapping",
    "read_log",
    "replace_dir",
    "schema_markdown",
    "write_dataset",
]
