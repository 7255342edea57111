"""Driving lines: elastic band (BuildDrivingLine) and minimum-curvature racing line.

A line is a `DrivingLine`: lateral offsets n on a circuit's knots (m, left positive), computed by
`min_curvature_line` (sparse sequential QP, as TUM's mincurv) or `elastic_band` (the paper's
BuildDrivingLine); `driving_line` picks one by name and `as_circuit` turns a line into a circuit
of its own.
"""

from promod.lines.build import driving_line
from promod.lines.elastic_band import elastic_band
from promod.lines.line import METHODS, DrivingLine, as_circuit, curvature_energy
from promod.lines.min_curvature import min_curvature_line
from promod.lines.path import line_as_circuit

__all__ = [
    "METHODS",
    "DrivingLine",
    "as_circuit",
    "curvature_energy",
    "driving_line",
    "elastic_band",
    "line_as_circuit",
    "min_curvature_line",
]
