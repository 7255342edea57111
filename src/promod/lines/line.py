"""A driving line: lateral offsets n(s) on a circuit's knots, and what can be read off it.

`DrivingLine` is what every line optimiser returns, so callers never depend on which one ran.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.interpolate import CubicSpline

from promod._types import FloatArray
from promod.errors import ConfigError, TrackError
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
            raise ConfigError(f"method must be one of {METHODS}, got {self.method!r}")
        n = np.array(self.n, dtype=float)  # a private copy, frozen like the dataclass
        if n.ndim != 1 or not np.all(np.isfinite(n)):
            raise ConfigError(f"{self.circuit_name}: n must be a finite 1-d array, got shape {n.shape}")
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

    Measured on the periodic cubic interpolating the line's points at the knots (parametrised by
    chord length), which is independent of either optimiser's grid and of the reference line.
    """
    n = line.n if isinstance(line, DrivingLine) else np.asarray(line, dtype=float)
    if n.shape != circuit.s.shape:
        raise TrackError(f"{circuit.name}: line offsets need shape {circuit.s.shape}, got {n.shape}")
    x, y, _ = circuit.to_cartesian(circuit.s, n)
    pts = np.column_stack([x, y])
    chord = np.hypot(*np.diff(np.vstack([pts, pts[:1]]), axis=0).T)
    u = np.concatenate([[0.0], np.cumsum(chord)])
    spline = CubicSpline(u, np.vstack([pts, pts[:1]]), bc_type="periodic")
    # 3-point Gauss-Legendre on each span: the integrand is smooth within a span
    gt, gw = np.polynomial.legendre.leggauss(3)
    q = 0.5 * (u[:-1, None] + u[1:, None]) + 0.5 * chord[:, None] * gt[None, :]
    d1, d2 = spline(q.ravel(), 1), spline(q.ravel(), 2)
    speed = np.hypot(d1[:, 0], d1[:, 1])
    kappa = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / speed**3
    return float(np.sum((kappa**2 * speed).reshape(q.shape) * (0.5 * chord[:, None] * gw[None, :])))
