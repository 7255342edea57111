"""Circuits: loading, validation, generation, the reference line and Frenet (s, n) coordinates."""

from promod.track.circuit import (
    DEFAULT_DS,
    DEFAULT_SMOOTHING,
    Circuit,
    TrackWarning,
    circle_circuit,
    figure_eight_circuit,
    from_centerline,
    wrap_ds,
)
from promod.track.frenet import to_cartesian, to_frenet
from promod.track.generate import generate_circuit
from promod.track.io import load_csv, save_csv, validate_centerline
from promod.track.library import (
    BUILTIN_CIRCUITS,
    builtin,
    builtin_names,
    load_track,
    track_info,
)

__all__ = [
    "BUILTIN_CIRCUITS",
    "DEFAULT_DS",
    "DEFAULT_SMOOTHING",
    "Circuit",
    "TrackWarning",
    "builtin",
    "builtin_names",
    "circle_circuit",
    "figure_eight_circuit",
    "from_centerline",
    "generate_circuit",
    "load_csv",
    "load_track",
    "save_csv",
    "to_cartesian",
    "to_frenet",
    "track_info",
    "validate_centerline",
    "wrap_ds",
]
