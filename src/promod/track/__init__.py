"""Circuits: loading, validation, generation, the reference line and Frenet (s, n) coordinates."""

from promod.track.circuit import Circuit, circle_circuit, from_centerline, wrap_ds

__all__ = ["Circuit", "circle_circuit", "from_centerline", "wrap_ds"]
