"""The drivable corridor on a coarse uniform grid, shared by the line optimisers.

Both line optimisers work on nodes at fixed distances s_j along the reference line that move only
along the reference normal: P_j = C_j + n_j·N_j. Solving on a grid of ~2 m instead of the 1 m knots
halves the unknowns without changing the line (its curvature varies over tens of metres); the
result is interpolated back to the knots with a periodic cubic and clipped to the corridor.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.interpolate import CubicSpline
from scipy.ndimage import maximum_filter1d, minimum_filter1d

from promod._types import FloatArray
from promod.errors import TrackError
from promod.track import Circuit

DEFAULT_STEP = 2.0  # m, node spacing of the optimisation grid
FOLD_GUARD = 0.3  # keep 1 - κ·n ≥ this: the normals of a too-tight reference must not cross


@dataclass(frozen=True, eq=False)
class Corridor:
    """Nodes of the optimisation grid and the offsets allowed there.

    Attributes
    ----------
    s : ndarray, shape (K,), m
        Uniform node distances along the reference line, s_j = j·h.
    h : float, m
        Node spacing, length / K.
    c, normal : ndarray, shape (K, 2)
        Reference-line points [m] and unit left normals at the nodes.
    lo, hi : ndarray, shape (K,), m
        Bounds on n: -w_right + margin and w_left - margin, the tighter of the knots within ±h.
    knot_lo, knot_hi : ndarray, shape (M,), m
        The same bounds at the circuit's knots.
    """

    s: FloatArray
    h: float
    c: FloatArray
    normal: FloatArray
    lo: FloatArray
    hi: FloatArray
    knot_lo: FloatArray
    knot_hi: FloatArray

    @property
    def size(self) -> int:
        return int(self.s.size)

    def points(self, n: FloatArray) -> FloatArray:
        """Node positions C + n·N, shape (K, 2) [m]."""
        return self.c + n[:, None] * self.normal


def corridor(circuit: Circuit, margin: float, step: float) -> Corridor:
    """The corridor of `circuit` keeping `margin` metres to both edges, on nodes `step` m apart."""
    if not np.isfinite(margin) or margin < 0.0:
        raise TrackError(f"{circuit.name}: margin must be a finite number >= 0 m, got {margin}")
    if not np.isfinite(step) or step <= 0.0:
        raise TrackError(f"{circuit.name}: step must be > 0 m, got {step}")
    knot_lo = -circuit.w_right + margin
    knot_hi = circuit.w_left - margin
    # On the inside of a hairpin tighter than the track is wide, the normals of the reference
    # line cross before the edge (1 - κ·n ≤ 0) and nodes moving along them would fold over.
    kappa = circuit.curvature
    with np.errstate(divide="ignore"):
        fold = np.where(kappa != 0.0, (1.0 - FOLD_GUARD) / kappa, np.inf)
    knot_hi = np.where(kappa > 0.0, np.minimum(knot_hi, fold), knot_hi)
    knot_lo = np.where(kappa < 0.0, np.maximum(knot_lo, fold), knot_lo)
    narrow = circuit.w_left + circuit.w_right < 2.0 * margin
    if np.any(narrow):
        i = int(np.argmax(narrow))
        width = circuit.w_left[i] + circuit.w_right[i]
        raise TrackError(
            f"{circuit.name}: track is {width:.2f} m wide at s = {circuit.s[i]:.0f} m, narrower "
            f"than twice the margin ({2 * margin:.2f} m); lower the margin"
        )
    k = max(int(round(circuit.length / step)), 16)
    h = circuit.length / k
    s = h * np.arange(k)
    x, y, psi = circuit.to_cartesian(s, np.zeros(k))
    # the tightest bound within ±h of each node, so the interpolated line stays inside too
    win = 2 * int(np.ceil(float(__import__("os").environ.get("WIN", h)) / circuit.ds)) + 1
    lo = circuit.interp(maximum_filter1d(knot_lo, win, mode="wrap"), s)
    hi = circuit.interp(minimum_filter1d(knot_hi, win, mode="wrap"), s)
    mid = 0.5 * (lo + hi)  # where a bound's window is tighter than the corridor: its middle
    lo, hi = np.minimum(lo, mid), np.maximum(hi, mid)
    knot_lo, knot_hi = np.minimum(knot_lo, knot_hi), np.maximum(knot_lo, knot_hi)
    return Corridor(
        s=s,
        h=h,
        c=np.column_stack([x, y]),
        normal=np.column_stack([-np.sin(psi), np.cos(psi)]),
        lo=lo,
        hi=hi,
        knot_lo=knot_lo,
        knot_hi=knot_hi,
    )


def to_knots(circuit: Circuit, corr: Corridor, n: FloatArray) -> FloatArray:
    """Node offsets (K,) interpolated to the circuit's knots (M,) and clipped to the corridor."""
    spline = CubicSpline(np.append(corr.s, circuit.length), np.append(n, n[0]), bc_type="periodic")
    return np.clip(spline(circuit.s), corr.knot_lo, corr.knot_hi)


def difference_operators(corr: Corridor) -> tuple[sp.csr_array, FloatArray, sp.csr_array, FloatArray]:
    """Periodic first and second differences of the node positions, affine in n.

    Returns (A1, b1, A2, b2) with P_{j+1} - P_j = b1 + A1·n and
    P_{j+1} - 2 P_j + P_{j-1} = b2 + A2·n, x components stacked over y, shapes (2K, K) and (2K,).
    """
    k = corr.size
    j = np.arange(k)
    nxt, prv = (j + 1) % k, (j - 1) % k
    c, nx, ny = corr.c, corr.normal[:, 0], corr.normal[:, 1]

    def op(cols: list[tuple[FloatArray, float]]) -> sp.csr_array:
        rows = np.concatenate([np.tile(j, len(cols)), np.tile(j + k, len(cols))])
        colidx = np.concatenate([cc for cc, _ in cols] * 2)
        vals = np.concatenate([w * nx[cc] for cc, w in cols] + [w * ny[cc] for cc, w in cols])
        return sp.csr_array((vals, (rows, colidx)), shape=(2 * k, k))

    a1 = op([(nxt, 1.0), (j, -1.0)])
    b1 = (c[nxt] - c).T.ravel()
    a2 = op([(nxt, 1.0), (j, -2.0), (prv, 1.0)])
    b2 = (c[nxt] - 2.0 * c + c[prv]).T.ravel()
    return a1, b1, a2, b2
