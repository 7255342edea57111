"""A driving line: lateral offsets n(s) on a circuit's knots, and what can be read off it."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from promod._types import FloatArray
from promod.errors import TrackError
from promod.lines.path import line_as_circuit
from promod.track import Circuit

Method = Literal["mincurv", "elastic"]
METHODS: tuple[str, ...] = ("mincurv", "elastic")


@dataclass(frozen=True, eq=False)
class DrivingLine:
    """A closed line on a circuit, as offsets from its reference line at the knots.

    Attributes
    ----------
    circuit_name : str
        Name of the circuit the line was computed on.
    method : {"mincurv", "elastic"}
        The optimiser that produced it.
    n : ndarray, shape (M,), m
        Lateral offset at each knot of the circuit, positive to the left (read-only).
    margin : float, m
        The clearance to both track edges the line was constrained to keep.
    """

    circuit_name: str
    method: Method
    n: FloatArray
    margin: float = 0.0

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {self.method!r}")
        n = np.array(self.n, dtype=float)  # a private copy, frozen like the dataclass
        if n.ndim != 1 or not np.all(np.isfinite(n)):
            raise ValueError(f"{self.circuit_name}: n must be a finite 1-d array, got shape {n.shape}")
        n.setflags(write=False)
        object.__setattr__(self, "n", n)

    def _check(self, circuit: Circuit) -> None:
        if circuit.s.shape != self.n.shape:
            raise TrackError(
                f"{self.circuit_name} line has {self.n.size} offsets but circuit {circuit.name} has "
                f"{circuit.n_points} knots; compute the line on this circuit"
            )

    def xy(self, circuit: Circuit) -> FloatArray:
        """The line's points at the circuit's knots, shape (M, 2) [m]."""
        self._check(circuit)
        x, y, _ = circuit.to_cartesian(circuit.s, self.n)
        return np.column_stack([x, y])

    def clearance(self, circuit: Circuit) -> FloatArray:
        """Distance from the line to the nearer track edge at each knot, shape (M,) [m]."""
        self._check(circuit)
        return np.minimum(circuit.w_left - self.n, circuit.w_right + self.n)


def as_circuit(line: DrivingLine, circuit: Circuit, *, name: str | None = None) -> Circuit:
    """The line as a circuit of its own (reference line = the driving line; same track edges)."""
    line._check(circuit)
    return line_as_circuit(circuit, np.asarray(line.n), name=name)


def curvature_energy(line: DrivingLine | FloatArray, circuit: Circuit) -> float:
    """∫ κ² ds over one lap of the line [1/m], κ the line's own curvature.

    Measured on the line as a circuit (its interpolating periodic cubic at the knots), which is
    independent of either optimiser's discretisation.
    """
    n = line.n if isinstance(line, DrivingLine) else np.asarray(line, dtype=float)
    path = line_as_circuit(circuit, np.asarray(n))
    return float(np.sum(path.curvature**2) * path.ds)
