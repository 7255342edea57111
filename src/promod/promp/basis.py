"""Gaussian radial basis functions over track distance s: the Φ and Ψ of a ProMP.

b_j(s) = exp(-(s - c_j)² / (2h)) with equally spaced centres c_j (Eq. (1), Löckel et al.); Φ holds
them at the grid points, Ψ is Φ repeated block-diagonally once per trajectory variable (Eq. (2)).
A periodic basis wraps s - c_j into [-L/2, L/2) (wrapped Gaussians), so a closed lap has no seam.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from promod._types import FloatArray
from promod.errors import ModelError

__all__ = ["Basis"]

#: exp(x) is exactly 0.0 in float64 for every x below this (the least subnormal is exp(-744.4)).
EXP_UNDERFLOW = -746.0


@dataclass(frozen=True, slots=True)
class Basis:
    """Equally spaced Gaussian RBFs over [0, length].

    Periodic: centres c_j = j·L/n_basis (j = 0 … n_basis-1) and s wraps at L, so b_j(0) = b_j(L).
    Open: centres ``linspace(0, L, n_basis)``. Each RBF has standard deviation `width` [m], i.e.
    the paper's constant width h = width² (Eq. (1)); the default width equals the centre spacing,
    so neighbouring RBFs cross at exp(-1/8) ≈ 0.88 of their peak and the Gram matrix stays
    well conditioned.

    Attributes
    ----------
    length : float, m
        Length L of the s interval (the lap length for a periodic basis), > 0.
    n_basis : int
        Number of RBFs N_BF (≥ 2; a periodic basis needs ≥ 4).
    width : float or None, m
        RBF standard deviation √h; None (default) means the centre spacing.
    periodic : bool
        Whether s wraps at `length`.
    """

    length: float
    n_basis: int
    width: float | None = None
    periodic: bool = True

    def __post_init__(self) -> None:
        if not (math.isfinite(self.length) and self.length > 0):
            raise ModelError(f"Basis: length must be finite and > 0 m, got {self.length}")
        if int(self.n_basis) != self.n_basis or self.n_basis < (4 if self.periodic else 2):
            raise ModelError(f"Basis: n_basis must be an integer ≥ {4 if self.periodic else 2}, got {self.n_basis}")
        object.__setattr__(self, "n_basis", int(self.n_basis))
        if self.width is None:
            object.__setattr__(self, "width", self.spacing)
        elif not (math.isfinite(self.width) and self.width > 0):
            raise ModelError(f"Basis: width must be finite and > 0 m, got {self.width}")
        object.__setattr__(self, "length", float(self.length))
        object.__setattr__(self, "width", float(self.width))

    @classmethod
    def with_spacing(
        cls,
        length: float,
        spacing: float = 30.0,
        *,
        width: float | None = None,
        periodic: bool = True,
    ) -> Basis:
        """A basis with centres about `spacing` metres apart (rounded to a whole count).

        Parameters
        ----------
        length : float, m
            Interval (lap) length.
        spacing : float, m
            Wanted distance between neighbouring centres, > 0 (the design notes suggest 20–50 m).
        width : float, optional, m
            RBF standard deviation; default the actual centre spacing.
        periodic : bool
            Wrap s at `length` (closed laps).
        """
        if not (math.isfinite(spacing) and spacing > 0):
            raise ModelError(f"Basis.with_spacing: spacing must be > 0 m, got {spacing}")
        if periodic:
            n = max(4, round(length / spacing))
        else:
            n = max(2, round(length / spacing) + 1)
        return cls(length, n, width, periodic)

    @property
    def spacing(self) -> float:
        """Distance between neighbouring centres [m]."""
        return self.length / (self.n_basis if self.periodic else self.n_basis - 1)

    @property
    def centres(self) -> FloatArray:
        """Centres c_j, shape (n_basis,), m."""
        return np.arange(self.n_basis) * self.spacing

    def offsets(self, s: FloatArray | float) -> FloatArray:
        """Signed distance s - c_j, shape (len(s), n_basis), m; periodic: wrapped into [-L/2, L/2)."""
        s = _as_s(s)
        if not self.periodic:
            return s[:, None] - self.centres[None, :]
        length = self.length
        d = np.mod(s, length)[:, None] - self.centres[None, :]
        # (d + L/2) % L - L/2 without the slow float modulo: d + L/2 lies in (-L/2, 3L/2), where
        # numpy's % is x + L below 0 (rounded; it may round to L, which it keeps), x - L (exact)
        # from L on and x itself between: the same values, bit for bit
        d += 0.5 * length
        below, above = d < 0.0, d >= length
        np.add(d, length, out=d, where=below)
        np.subtract(d, length, out=d, where=above)
        d -= 0.5 * length
        return d

    def at(self, s: FloatArray | float) -> FloatArray:
        """Basis matrix Φ_s: every RBF at every s.

        A periodic basis sums the nearest image and its two neighbours, b_j(s) = Σ_k
        g(d + kL) for k ∈ {-1, 0, 1} with d the wrapped offset, so the functions are smooth at
        s = L/2 from the centre too (the next images weigh less than exp(-(1.5 L / width)²/2)).

        Parameters
        ----------
        s : float or array_like, shape (n_s,), m

        Returns
        -------
        ndarray, shape (n_s, n_basis)
            Φ with Φ[i, j] = b_j(s_i) (Eq. (1)).
        """
        d = self.offsets(s)
        h = self.width**2
        q = -(d**2) / (2.0 * h)
        phi = np.zeros_like(q)
        np.exp(q, out=phi, where=q > EXP_UNDERFLOW)  # Eq. (1); exp is exactly 0 elsewhere
        if self.periodic and (0.5 * self.length) ** 2 / (2.0 * h) < -EXP_UNDERFLOW:
            for k in (-1.0, 1.0):  # the images are |d ± L| ≥ L/2 away: 0 on all but tiny laps
                phi += np.exp(-((d + k * self.length) ** 2) / (2.0 * h))
        return phi

    def block(self, s: FloatArray | float, n_vars: int) -> FloatArray:
        """Block-diagonal Ψ_s for `n_vars` trajectory variables (Eq. (2)).

        Variable-major: rows are all s for variable 0, then all s for variable 1, …; columns the
        n_basis weights of variable 0, then those of variable 1, ….

        Returns
        -------
        ndarray, shape (n_vars·n_s, n_vars·n_basis)
        """
        if int(n_vars) != n_vars or n_vars < 1:
            raise ModelError(f"Basis.block: n_vars must be a positive integer, got {n_vars}")
        return np.kron(np.eye(int(n_vars)), self.at(s))


def _as_s(s: FloatArray | float) -> FloatArray:
    """s as a finite 1-D float array (a scalar becomes shape (1,))."""
    a = np.asarray(s, dtype=float)
    if a.ndim > 1:
        raise ModelError(f"basis: s must be a scalar or 1-D array, got shape {a.shape}")
    a = np.atleast_1d(a)
    if not np.all(np.isfinite(a)):
        raise ModelError("basis: s has non-finite values")
    return a
