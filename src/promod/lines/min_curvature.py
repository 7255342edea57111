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

from promod._types import FloatArray
from promod.lines._corridor import DEFAULT_STEP, Corridor, corridor, difference_operators
from promod.lines._qp import solve_qp
from promod.lines.line import DrivingLine
from promod.track import Circuit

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

    Minimises Σ_k κ_k² Δs_k over the circuit's knots, κ_k the line's curvature by central
    differences, subject to -w_right + margin ≤ n ≤ w_left - margin at every knot.

    Parameters
    ----------
    circuit : Circuit
    margin : float, m
        Distance kept from the line (the car's centre) to each track edge. The default 0.75 m is
        the clearance of TUMFTM's published racelines (the 23 racetrack-database lines keep
        0.75–0.80 m at their apexes, i.e. they were computed with width_opt = 1.5 m, not the
        3.4 m of global_racetrajectory_optimization's racecar.ini, which would mean 1.7 m).
        For a car, half its width (AV-21: 0.95 m) plus a safety distance is the physical choice.
    iterations : int
        QPs solved; each relinearises the curvature about the previous line (≥ 1; TUM's IQP).
    step : float, m
        Control-point spacing of the B-spline offsets n(s); 3 m as TUM's optimisation grid.

    Returns
    -------
    DrivingLine
        method "mincurv", n at the circuit's knots.
    """
    if int(iterations) < 1:
        raise ValueError(f"iterations must be >= 1, got {iterations}")
    corr = corridor(circuit, margin, step)
    _, _, a2, b2 = difference_operators(corr)
    g, h = corr.box()
    coef = np.zeros(corr.n_coef)
    for _ in range(int(iterations)):
        p, q = curvature_terms(corr, coef, a2, b2)
        scale = 1.0 / max(float(np.abs(p.diagonal()).max()), 1e-300)
        coef = solve_qp(p * scale, q * scale, g, h, x0=coef, what=f"{circuit.name} mincurv")
    n = np.clip(corr.offsets(coef), corr.lo, corr.hi)  # round-off only: the QP holds the bounds
    return DrivingLine(circuit.name, "mincurv", n, margin=float(margin))


def curvature_terms(
    corr: Corridor, coef: FloatArray, a2: sp.csr_array, b2: FloatArray
) -> tuple[sp.csr_array, FloatArray]:
    """(P, q) with ½ cᵀPc + qᵀc = Σ_k κ_k² Δs_k + const, κ linearised about the line `coef`.

    Δs_k is the line's own length per knot; κ_k = (P'_k × P''_k) / |P'_k|³ by central
    differences, with P' frozen at the line `coef` and P'' affine in the offsets (TUM's IQP).
    """
    n = corr.offsets(coef)
    b, a = _linear_curvature(corr, n, a2, b2)
    w = corr.ds * np.hypot(*_tangent(corr, n).T)  # Δs of the line at each knot
    bs = sp.csr_array(b @ corr.basis)
    bw = sp.diags_array(w) @ bs
    return sp.csr_array(2.0 * (bs.T @ bw)), 2.0 * (bw.T @ a)


def _tangent(corr: Corridor, n: FloatArray) -> FloatArray:
    """Central-difference derivative dP/ds of the knot positions, shape (M, 2)."""
    pts = corr.points(n)
    return (np.roll(pts, -1, axis=0) - np.roll(pts, 1, axis=0)) / (2.0 * corr.ds)


def _linear_curvature(
    corr: Corridor, n0: FloatArray, a2: sp.csr_array, b2: FloatArray
) -> tuple[sp.csr_array, FloatArray]:
    """κ ≈ B·n + a at the knots, with the line's first derivative frozen at n0.

    κ_k = (P'_k × P''_k) / |P'_k|³ with P'' = (P_{k+1} - 2P_k + P_{k-1}) / ds², affine in n.
    """
    t = _tangent(corr, n0)
    g3 = np.hypot(*t.T) ** 3 * corr.ds**2
    # cross(t, v) = t_x v_y - t_y v_x applied to the stacked (x over y) rows of a2, b2
    cross = sp.hstack([sp.diags_array(-t[:, 1] / g3), sp.diags_array(t[:, 0] / g3)], format="csr")
    return sp.csr_array(cross @ a2), np.asarray(cross @ b2).reshape(corr.n_knots)
