"""The drivable corridor of a circuit and the line parametrisation the optimisers share.

Both optimisers move the knots only along the reference normal, P_k = C_k + n_k·N_k, with the
offsets a periodic cubic B-spline n = S·c (control points every `step` m): the line is C² by
construction and the unknowns are few, while the objective and the corridor constraints hold at
every knot, so nothing is interpolated or clipped afterwards.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from promod._types import FloatArray
from promod.errors import ConfigError, TrackError
from promod.track import Circuit

DEFAULT_STEP = 3.0  # m, control-point spacing: TUM's optimisation grid (stepsize_reg = 3.0 m)
FOLD_GUARD = 0.3  # keep 1 - κ·n ≥ this: the normals of a too-tight reference must not cross


@dataclass(frozen=True, eq=False)
class Corridor:
    """The offsets allowed at a circuit's knots and the B-spline that parametrises them.

    Attributes
    ----------
    c, normal : ndarray, shape (M, 2)
        Reference-line points [m] and unit left normals at the knots.
    lo, hi : ndarray, shape (M,), m
        Bounds on n: -w_right + margin and w_left - margin, tightened on the inside of corners
        whose radius is below the width (1 - κ·n ≥ FOLD_GUARD).
    basis : sparse array, shape (M, K)
        Periodic cubic B-spline basis at the knots: n = basis @ coef.
    ds, h : float, m
        Knot spacing and control-point spacing.
    """

    c: FloatArray
    normal: FloatArray
    lo: FloatArray
    hi: FloatArray
    basis: sp.csr_array
    ds: float
    h: float

    @property
    def n_knots(self) -> int:
        return int(self.c.shape[0])

    @property
    def n_coef(self) -> int:
        return int(self.basis.shape[1])

    def offsets(self, coef: FloatArray) -> FloatArray:
        """n at the knots, shape (M,) [m], for B-spline coefficients (K,)."""
        return self.basis @ coef

    def box(self) -> tuple[sp.csr_array, FloatArray]:
        """(G, h) with G·coef ≥ h ⇔ lo ≤ n ≤ hi at every knot."""
        return sp.vstack([self.basis, -self.basis], format="csr"), np.concatenate([self.lo, -self.hi])


def corridor(circuit: Circuit, margin: float, step: float) -> Corridor:
    """The corridor of `circuit` keeping `margin` metres to both edges, control points `step` apart."""
    margin, step = float(margin), float(step)
    if not np.isfinite(margin) or margin < 0.0:
        raise ConfigError(f"{circuit.name}: margin must be a finite number >= 0 m, got {margin}")
    if not np.isfinite(step) or step <= 0.0:
        raise ConfigError(f"{circuit.name}: step must be > 0 m, got {step}")
    width = circuit.w_left + circuit.w_right
    narrow = width < 2.0 * margin
    if np.any(narrow):
        i = int(np.argmax(narrow))
        raise TrackError(
            f"{circuit.name}: track is {width[i]:.2f} m wide at s = {circuit.s[i]:.0f} m, narrower "
            f"than twice the margin ({2 * margin:.2f} m); lower the margin"
        )
    lo = -circuit.w_right + margin
    hi = circuit.w_left - margin
    # On the inside of a corner tighter than the track is wide the normals of the reference line
    # cross before the edge (1 - κ·n ≤ 0), and nodes moving along them would fold over.
    kappa = np.asarray(circuit.curvature, dtype=float)
    with np.errstate(divide="ignore"):
        fold = (1.0 - FOLD_GUARD) / kappa
    hi = np.where(kappa > 0.0, np.minimum(hi, fold), hi)
    lo = np.where(kappa < 0.0, np.maximum(lo, fold), lo)
    mid = 0.5 * (lo + hi)  # only where the guard meets a one-sided margin: no room, keep the middle
    lo, hi = np.minimum(lo, mid), np.maximum(hi, mid)
    k = max(round(circuit.length / step), 8)
    return Corridor(
        c=np.column_stack([circuit.x, circuit.y]).astype(float),
        normal=np.asarray(circuit.normal, dtype=float),
        lo=lo,
        hi=hi,
        basis=periodic_bspline_basis(np.asarray(circuit.s, float), circuit.length, k),
        ds=circuit.ds,
        h=circuit.length / k,
    )


def periodic_bspline_basis(s: FloatArray, length: float, k: int) -> sp.csr_array:
    """Uniform periodic cubic B-spline basis, shape (len(s), k): control point j sits at j·length/k."""
    t = np.mod(s, length) / (length / k)
    j = np.floor(t).astype(np.int64)
    u = t - j
    weights = np.column_stack(
        [
            (1.0 - u) ** 3 / 6.0,
            (3.0 * u**3 - 6.0 * u**2 + 4.0) / 6.0,
            (-3.0 * u**3 + 3.0 * u**2 + 3.0 * u + 1.0) / 6.0,
            u**3 / 6.0,
        ]
    )
    cols = np.mod(j[:, None] + np.arange(-1, 3)[None, :], k)
    rows = np.repeat(np.arange(s.size), 4)
    return sp.csr_array((weights.ravel(), (rows, cols.ravel())), shape=(s.size, k))


Affine = tuple[sp.csr_array, FloatArray]


def difference_operators(corr: Corridor) -> tuple[Affine, Affine, Affine]:
    """Periodic differences of the knot positions P = C + n·N, each affine in n: (A, b) with A·n + b.

    Returns the forward difference P_{k+1} - P_k, the central difference P_{k+1} - P_{k-1} and
    the second difference P_{k+1} - 2 P_k + P_{k-1}; x components stacked over y, so each A has
    shape (2M, M) and each b shape (2M,).
    """
    m = corr.n_knots
    j = np.arange(m)
    nxt, prv = (j + 1) % m, (j - 1) % m
    c, nx, ny = corr.c, corr.normal[:, 0], corr.normal[:, 1]

    def op(cols: list[tuple[np.ndarray, float]]) -> sp.csr_array:
        rows = np.concatenate([np.tile(j, len(cols)), np.tile(j + m, len(cols))])
        idx = np.concatenate([cc for cc, _ in cols] * 2)
        vals = np.concatenate([w * nx[cc] for cc, w in cols] + [w * ny[cc] for cc, w in cols])
        return sp.csr_array((vals, (rows, idx)), shape=(2 * m, m))

    forward = op([(nxt, 1.0), (j, -1.0)]), (c[nxt] - c).T.ravel()
    central = op([(nxt, 1.0), (prv, -1.0)]), (c[nxt] - c[prv]).T.ravel()
    second = op([(nxt, 1.0), (j, -2.0), (prv, 1.0)]), (c[nxt] - 2.0 * c + c[prv]).T.ravel()
    return forward, central, second
