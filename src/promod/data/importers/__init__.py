"""Importing real telemetry: a module per log format, one mapping file, one pipeline.

`csv_` and `mdf` read a log's mapped channels (each with its own time stamps); `mapping` is the
TOML mapping from channel names to schema fields and units; `grid`, `gps` and `laps` turn the
channels into laps on the control-rate grid; `log` runs the pipeline (`read_log`, `import_log`).
"""

from promod.data.importers.gps import enu_to_geodetic, geodetic_to_enu
from promod.data.importers.log import READERS, SUFFIXES, import_log, read_log
from promod.data.importers.mapping import LogMapping, load_mapping
from promod.data.importers.units import UNITS

__all__ = [
    "READERS",
    "SUFFIXES",
    "UNITS",
    "LogMapping",
    "enu_to_geodetic",
    "geodetic_to_enu",
    "import_log",
    "load_mapping",
    "read_log",
]
