"""A driving line as a circuit of its own.

Lines are computed as lateral offsets n(s) on a circuit's knots. Turned into a `Circuit` whose
reference line is the driving line itself (widths measured to the same track edges), a line gets
its own arc length, heading, curvature and Frenet projection, which is what a speed profile and a
line-tracking driver need.
"""

from __future__ import annotations

import numpy as np

from promod._types import FloatArray
from promod.errors import TrackError
from promod.track import Circuit, from_centerline


def line_as_circuit(circuit: Circuit, n: FloatArray, *, name: str | None = None) -> Circuit:
    """The closed line n(s) on `circuit` (n: shape (M,), m, left positive) as a Circuit.

    Widths of the result are the distances from the line to the circuit's left and right edges,
    so `n` on the returned circuit is again the offset within the same track.
    """
    n = np.asarray(n, dtype=float)
    if n.shape != circuit.s.shape:
        raise TrackError(f"{circuit.name}: line offsets need shape {circuit.s.shape}, got {n.shape}")
    x, y, _ = circuit.to_cartesian(circuit.s, n)
    return from_centerline(
        name or circuit.name,
        x,
        y,
        np.maximum(circuit.w_right + n, 0.05),
        np.maximum(circuit.w_left - n, 0.05),
        ds=circuit.ds,
        smoothing=0.0,
    )
