"""Target lines: what the Global Target Trajectory hands to Local Path Generation, per car.

A sampled (or reconstructed) driving line of each car with its speed profile, on a uniform grid of
the circuit's reference-line distance s (periodic at `length`). It is the one format between the
ProMP (`model.target_trajectory`) and the features (`model.local_path`): a ProMP sample, a
demonstration lap's own reconstruction and a conditioned line all arrive as `TargetLines`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from promod._types import FloatArray
from promod.errors import ModelError

__all__ = ["TargetLines"]


@dataclass(frozen=True, eq=False)
class TargetLines:
    """B target lines on a common grid of reference-line distance.

    Attributes
    ----------
    s : ndarray, shape (M,), m
        Uniform grid 0, ds, ..., length - ds of the circuit's reference-line distance.
    length : float, m
        Period of s (the circuit's length).
    x, y : ndarray, shape (B, M), m
        World position of each line at the grid points.
    v : ndarray, shape (B, M), m/s
        Target speed of each line at the grid points (> 0).
    """

    s: FloatArray
    length: float
    x: FloatArray
    y: FloatArray
    v: FloatArray

    def __post_init__(self) -> None:
        m = self.s.shape[0]
        if self.s.ndim != 1 or m < 8:
            raise ModelError(f"target lines: s must be a grid of at least 8 points, got shape {self.s.shape}")
        for key in ("x", "y", "v"):
            a = getattr(self, key)
            if a.ndim != 2 or a.shape[1] != m or a.shape[0] != self.x.shape[0]:
                raise ModelError(f"target lines: {key} must have shape (B, {m}), got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise ModelError(f"target lines: {key} has non-finite values")
        if np.any(self.v <= 0.0):
            raise ModelError("target lines: v must be > 0 everywhere")

    @property
    def batch(self) -> int:
        return self.x.shape[0]

    @property
    def ds(self) -> float:
        return self.length / self.s.shape[0]

    def steps(self) -> tuple[FloatArray, FloatArray]:
        """Chord length [m] from grid point k to k+1 of each line (periodic, the last closing to
        the first) and the time [s] it takes at the mean of its two end speeds, each (B, M)."""
        seg = np.hypot(np.roll(self.x, -1, axis=1) - self.x, np.roll(self.y, -1, axis=1) - self.y)
        return seg, seg / (0.5 * (self.v + np.roll(self.v, -1, axis=1)))

    def take(self, index: np.ndarray | list[int] | int) -> TargetLines:
        """The lines of the given cars (an int keeps a batch of one)."""
        idx = np.atleast_1d(np.asarray(index))
        return TargetLines(self.s, self.length, self.x[idx], self.y[idx], self.v[idx])
