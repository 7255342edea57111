"""Driving lines: elastic band (BuildDrivingLine) and minimum-curvature racing line."""

from promod.lines.path import line_as_circuit

__all__ = ["line_as_circuit"]
