"""Minimum-curvature racing line: a sequence of box-constrained QPs in the lateral offsets.

As TUM's global_racetrajectory_optimization "mincurv" (Heilmeier et al. 2019, Vehicle System
Dynamics 58(10)): the line's curvature is linearised in the offsets n — the second derivative of
the line is linear in n, its first derivative is frozen at the previous iterate — and Σ κ² Δs is
minimised subject to -w_right + margin ≤ n ≤ w_left - margin; the linearisation is then redone
about the new line (the "IQP") a few times.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from promod.lines._corridor import (
    DEFAULT_STEP,
    Corridor,
    corridor,
    difference_operators,
    to_knots,
)
from promod.lines._qp import solve_qp
from promod.lines.line import DrivingLine
from promod.track import Circuit
from promod._types import FloatArray

DEFAULT_MARGIN = 0.75  # m, see `min_curvature_line`
DEFAULT_ITERATIONS = 3


def min_curvature_line(
    circuit: Circuit,
    *,
    margin: float = DEFAULT_MARGIN,
    iterations: int = DEFAULT_ITERATIONS,
    step: float = DEFAULT_STEP,
) -> DrivingLine:
    """The closed line of least summed squared curvature that keeps `margin` to both edges.

    Parameters
    ----------
    circuit : Circuit
    margin : float, m
        Distance kept from the line (the car's centre) to each track edge.
    iterations : int
        QPs solved; each relinearises the curvature about the previous line (≥ 1).
    step : float, m
        Node spacing of the optimisation grid; the line is interpolated back to the knots.

    Returns
    -------
    DrivingLine
        method "mincurv", n at the circuit's knots.
    """
    if int(iterations) < 1:
        raise ValueError(f"iterations must be >= 1, got {iterations}")
    corr = corridor(circuit, margin, step)
    _, _, a2, b2 = difference_operators(corr)
    k = corr.size
    n = np.clip(np.zeros(k), corr.lo, corr.hi)
    box = sp.vstack([sp.identity(k), -sp.identity(k)], format="csr")  # lo ≤ n ≤ hi
    h = np.concatenate([corr.lo, -corr.hi])
    for _ in range(int(iterations)):
        b, a = _linear_curvature(corr, n, a2, b2)
        w = corr.h * np.hypot(*_tangent(corr, n).T) if not __import__("os").environ.get("UNIF") else np.full(k, corr.h)
        bw = sp.diags_array(w) @ b
        p = 2.0 * (b.T @ bw)
        q = 2.0 * (bw.T @ a)
        scale = 1.0 / max(float(np.abs(p.diagonal()).max()), 1e-300)
        n = solve_qp(p * scale, q * scale, box, h, x0=n, what=f"{circuit.name} mincurv")
    return DrivingLine(circuit.name, "mincurv", to_knots(circuit, corr, n), margin=float(margin))


def _tangent(corr: Corridor, n: FloatArray) -> FloatArray:
    """Central-difference derivative dP/ds of the node positions, shape (K, 2)."""
    pts = corr.points(n)
    return (np.roll(pts, -1, axis=0) - np.roll(pts, 1, axis=0)) / (2.0 * corr.h)


def _linear_curvature(
    corr: Corridor, n0: FloatArray, a2: sp.csr_array, b2: FloatArray
) -> tuple[sp.csr_array, FloatArray]:
    """κ ≈ B·n + a: curvature at the nodes with the line's first derivative frozen at n0.

    κ_j = (P'_j × P''_j) / |P'_j|³ with P'' = (P_{j+1} - 2P_j + P_{j-1}) / h², affine in n.
    """
    k = corr.size
    t = _tangent(corr, n0)
    g3 = np.hypot(*t.T) ** 3 * corr.h**2
    # cross(t, v) = t_x v_y - t_y v_x applied to the stacked (x over y) rows of a2, b2
    left = sp.hstack([sp.diags_array(-t[:, 1] / g3), sp.diags_array(t[:, 0] / g3)], format="csr")
    b = left @ a2
    a = left @ b2
    return sp.csr_array(b), np.asarray(a).reshape(k)
