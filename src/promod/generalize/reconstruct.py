"""Sampling and Reconstruct: lines x*, y* from dy* ~ N(μ_w^dy', Σ_w^dy') around the mean line.

x* = x' − sin φ · dy*, y* = y' + cos φ · dy*; the lines are then put on the circuit's own grid of
reference-line distance, the grid of every `TargetTrajectory`.
"""

from __future__ import annotations

import numpy as np

from promod._types import FloatArray
from promod.generalize.driving_line import RIDGE, MeanLine
from promod.promp import ProMP

__all__ = ["dy_promp", "lines_on_grid", "reconstruct", "sample_dy", "to_grid"]


def reconstruct(x: FloatArray, y: FloatArray, phi: FloatArray, dy: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The line dy [m] left of the mean line (x', y', heading φ [rad]) in the plane.

    Parameters
    ----------
    x, y, phi : ndarray, shape (M,)
        The mean line's points [m] and heading [rad].
    dy : ndarray, shape (M,) or (B, M), m
        Lateral offsets (> 0 left).

    Returns
    -------
    x*, y* : ndarray, the shape of dy, m
    """
    dy = np.asarray(dy, dtype=float)
    return x - np.sin(phi) * dy, y + np.cos(phi) * dy


def dy_promp(mean_line: MeanLine, cov: FloatArray, mean: FloatArray | None = None) -> ProMP:
    """The ProMP N(μ_w^dy', Σ_w^dy') over dy on the mean line's basis (μ = 0 by default)."""
    nb = mean_line.basis.n_basis
    mu = np.zeros(nb) if mean is None else np.asarray(mean, dtype=float)
    return ProMP(mean_line.basis, ("dy",), mu, cov, RIDGE)


def sample_dy(promp: ProMP, mean_line: MeanLine, size: int, *, rng: np.random.Generator) -> FloatArray:
    """dy*(s) = Φ_s w* at the mean line's grid for `size` draws w* ~ N(μ, Σ), shape (size, K)."""
    return promp.sample(size, rng=rng) @ mean_line.design.T


def lines_on_grid(
    mean_line: MeanLine, dy: FloatArray, s_grid: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Reconstructed lines at the circuit's grid `s_grid`.

    Each line is reconstructed at the mean line's grid, projected on the circuit's reference
    line and interpolated (periodic) at `s_grid`; x, y are then the points n left of the
    reference line there, so that grid point k of every line lies on the same normal.

    Returns
    -------
    x, y, n : ndarray, shape (B, len(s_grid)), m
        The lines at the circuit's grid.
    s_circuit : ndarray, shape (B, K), m
        The circuit's s of each line's points at the mean line's grid (to put other values of
        those points on the circuit's grid, `to_grid`).
    """
    circuit = mean_line.circuit
    dy = np.atleast_2d(np.asarray(dy, dtype=float))
    xs, ys = reconstruct(mean_line.x, mean_line.y, mean_line.phi, dy)
    hint = np.broadcast_to(mean_line.circuit_s, xs.shape).ravel()
    s_c, n_c = circuit.to_frenet(xs.ravel(), ys.ravel(), s_hint=hint)
    s_c, n_c = np.asarray(s_c).reshape(xs.shape), np.asarray(n_c).reshape(xs.shape)
    n = to_grid(s_c, n_c, s_grid, circuit.length)
    x, y, _ = circuit.to_cartesian(np.broadcast_to(s_grid, n.shape), n)
    return np.asarray(x), np.asarray(y), n, s_c


def to_grid(s_from: FloatArray, values: FloatArray, s_grid: FloatArray, length: float) -> FloatArray:
    """Values (B, K) of points at s_from (B, K) interpolated (periodic) at `s_grid`, (B, len(s_grid))."""
    s_from, values = np.atleast_2d(s_from), np.atleast_2d(values)
    out = np.empty((values.shape[0], np.size(s_grid)))
    for b in range(values.shape[0]):
        order = np.argsort(s_from[b])
        out[b] = np.interp(s_grid, s_from[b][order], values[b][order], period=length)
    return out
