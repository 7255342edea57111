"""BuildDrivingLine on a track: Algorithm 1's mean line x'(s), y'(s), φ(s), κ'(s) and μ_w^κ'.

An elastic band from the boundaries alone (`promod.lines.elastic_band`), its curvature projected
on a periodic RBF basis by ridge regression; μ_w^dy' = 0 by definition, the band is the mean. The
same construction on every known track makes their dy and κ comparable with a new track's.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.linalg as sla

from promod._types import FloatArray
from promod.lines import elastic_band, line_as_circuit
from promod.promp import Basis
from promod.track import Circuit

__all__ = ["DEFAULT_SPACING", "MeanLine", "build_driving_line"]

#: Basis-centre spacing [m] of the (dy, κ) ProMPs: the same as the target trajectory's, so a
#: corner (50–300 m) spans 4–25 basis functions and a window of them describes its shape.
DEFAULT_SPACING = 12.0
#: Ridge ε of the curvature and offset weights (units of ΦᵀΦ, about the knots per RBF).
RIDGE = 1e-6


#: Spacing [m] of the grid the mean line is evaluated on: the target trajectory's (2 m), fine
#: against the 12 m basis and half the work of the band's 1 m knots.
GRID_DS = 2.0


@dataclass(frozen=True, eq=False)
class MeanLine:
    """The elastic-band mean line of a track and its curvature ProMP mean.

    Attributes
    ----------
    circuit : Circuit
        The track.
    n : ndarray, shape (M,), m
        The band's offsets at the circuit's knots (> 0 left).
    line : Circuit
        The band as a circuit of its own (`line_as_circuit`), parametrised by its arc length.
    basis : Basis
        Periodic RBF basis over the band's length, centres `spacing` metres apart.
    s : ndarray, shape (K,), m
        Uniform grid of the band's arc length (about GRID_DS apart) the line is evaluated on.
    x, y, phi, kappa : ndarray, shape (K,)
        x'(s), y'(s) [m], heading φ(s) [rad] and curvature κ'(s) [1/m] at `s`.
    mu_kappa : ndarray, shape (n_basis,), 1/m
        μ_w^κ': ridge weights of κ'(s).
    """

    circuit: Circuit
    n: FloatArray
    line: Circuit
    basis: Basis
    s: FloatArray
    x: FloatArray
    y: FloatArray
    phi: FloatArray
    kappa: FloatArray
    mu_kappa: FloatArray

    @cached_property
    def design(self) -> FloatArray:
        """Φ_s: the basis at the grid `s`, shape (K, n_basis), computed once."""
        return self.basis.at(self.s)

    def fit_weights(self, values: FloatArray) -> FloatArray:
        """Ridge weights (Eq. (3)) of values on the grid `s`, (K,) → (n_basis,) or (B, K) → (B, n_basis)."""
        phi = self.design
        v = np.asarray(values, dtype=float)
        gram = phi.T @ phi + RIDGE * np.eye(self.basis.n_basis)
        w = sla.cho_solve(sla.cho_factor(gram, lower=True), phi.T @ np.atleast_2d(v).T).T
        return w[0] if v.ndim == 1 else w

    @cached_property
    def circuit_s(self) -> FloatArray:
        """The circuit's reference-line distance s of each grid point of the band [m], shape (K,)."""
        s_c, _ = self.circuit.to_frenet(self.x, self.y)
        return np.asarray(s_c, dtype=float)

    def circuit_s_at(self, s_line: FloatArray | float) -> FloatArray:
        """Circuit s [m] of band arc lengths `s_line` (periodic, interpolated between grid points)."""
        length = self.circuit.length
        d = (np.diff(self.circuit_s) + 0.5 * length) % length - 0.5 * length  # unwrap across s = 0
        su = self.circuit_s[0] + np.concatenate([[0.0], np.cumsum(d)])
        grid = np.append(self.s, self.line.length)
        vals = np.append(su, su[0] + length)
        return np.mod(np.interp(np.mod(s_line, self.line.length), grid, vals), length)

    def kappa_at_centres(self) -> FloatArray:
        """The fitted curvature Φ μ_w^κ' at the basis centres [1/m]: the corner shape that
        windows are compared by (smoother than the raw κ', the same on every track)."""
        return self.basis.at(self.basis.centres) @ self.mu_kappa


def build_driving_line(circuit: Circuit, *, spacing: float = DEFAULT_SPACING, **band) -> MeanLine:
    """BuildDrivingLine and RidgeRegression of Algorithm 1 on `circuit`.

    Parameters
    ----------
    circuit : Circuit
        The track, from its boundaries only.
    spacing : float, m
        Basis-centre spacing of μ_w^κ' (and of the dy weights compared with it).
    **band
        Keyword arguments of `promod.lines.elastic_band` (margin, bending, ...).

    Returns
    -------
    MeanLine
    """
    n = np.asarray(elastic_band(circuit, **band).n, dtype=float)
    line = line_as_circuit(circuit, n, name=circuit.name)
    basis = Basis.with_spacing(line.length, spacing, periodic=True)
    k = max(8, round(line.length / GRID_DS))
    s = np.arange(k) * (line.length / k)
    x, y = line.position(s)
    mean = MeanLine(
        circuit,
        n,
        line,
        basis,
        s,
        np.asarray(x),
        np.asarray(y),
        np.asarray(line.heading_at(s)),
        np.asarray(line.curvature_at(s)),
        np.zeros(basis.n_basis),
    )
    object.__setattr__(mean, "mu_kappa", mean.fit_weights(mean.kappa))
    return mean
