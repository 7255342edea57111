"""BuildDrivingLine: one entry point for the line optimisers, chosen by name.

`driving_line(circuit, method=...)` lets the CLI and the workflows name a line ("mincurv", "elastic").
"""

from __future__ import annotations

from typing import Any

from promod.errors import ConfigError
from promod.lines.elastic_band import elastic_band
from promod.lines.line import METHODS, DrivingLine, Method
from promod.lines.min_curvature import min_curvature_line
from promod.track import Circuit


def driving_line(circuit: Circuit, method: Method = "mincurv", **kw: Any) -> DrivingLine:
    """A driving line on `circuit` by `method`: "mincurv" (`min_curvature_line`) or "elastic"
    (`elastic_band`); keyword arguments go to that function unchanged."""
    if method == "mincurv":
        return min_curvature_line(circuit, **kw)
    if method == "elastic":
        return elastic_band(circuit, **kw)
    raise ConfigError(f"driving line method must be one of {METHODS}, got {method!r}")
