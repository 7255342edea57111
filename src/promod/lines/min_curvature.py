"""Minimum-curvature racing line: a short sequence of box-constrained sparse QPs in the offsets.

As TUM's global_racetrajectory_optimization "mincurv" (Heilmeier et al. 2019, Vehicle System
Dynamics 58(10)): the curvature is linearised in the lateral offsets n, Σ κ² Δs minimised within
the corridor, and the linearisation redone about the new line a few times (TUM's "IQP").
`min_curvature_line` tells the two linearisations apart.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import Literal

import numpy as np
import scipy.sparse as sp

from promod._types import FloatArray
from promod.errors import ConfigError
from promod.lines._corridor import (
    DEFAULT_STEP,
    Affine,
    Corridor,
    corridor,
    difference_operators,
)
from promod.lines._qp import solve_qp
from promod.lines.line import DrivingLine
from promod.track import Circuit

Linearisation = Literal["exact", "tum"]

DEFAULT_MARGIN = 0.75  # m, see `min_curvature_line`
DEFAULT_ITERATIONS = 10  # QPs at most; the iteration stops before, see `sequential_qp`
TOL_MOVE = 1e-2  # m: stop when the line moves less than this ...
TOL_ENERGY = 1e-6  # ... or its objective falls by less than this fraction
_BACKTRACK = 6  # halvings of a step that would raise the objective


def min_curvature_line(
    circuit: Circuit,
    *,
    margin: float = DEFAULT_MARGIN,
    iterations: int = DEFAULT_ITERATIONS,
    linearisation: Linearisation = "tum",
    step: float = DEFAULT_STEP,
) -> DrivingLine:
    """The closed line of least Σ κ² Δs that keeps `margin` to both track edges.

    Two linearisations are offered. "exact": κ and Δs are linearised completely (Gauss-Newton),
    with a backtracking step, so the iteration converges to a true minimum of ∫κ² ds. "tum" (the
    default, the standard formulation race engineers compare against): as TUM's opt_min_curv,
    the line's first derivative is frozen and only the second derivative moves with n. This
    model underestimates the curvature on the inside of a corner (κ·(1 - nκ) instead of
    κ / (1 - nκ)), so its lines hug the inside (on a ring it picks the inner circle); it
    reproduces TUMFTM's published racelines to a few decimetres, and its ∫κ² ds is within ~1 %
    (median; 5 % worst) of the exact minimum.

    κ_k is the line's curvature at knot k by central differences and Δs_k its length there; the
    offsets are a periodic cubic B-spline with control points every `step` metres and satisfy
    -w_right + margin ≤ n ≤ w_left - margin at every knot.

    Parameters
    ----------
    circuit : Circuit
    margin : float, m
        Distance kept from the line (the car's centre) to each track edge. The default 0.75 m is
        the clearance of TUMFTM's published racelines: over the 23 racetrack-database circuits
        their distance to the nearer edge peaks sharply at 0.75–0.80 m, so they were computed
        with a width_opt of 1.5 m, not the 3.4 m of global_racetrajectory_optimization's
        racecar.ini (a 1.7 m margin, which puts the apexes ~0.9 m further out than theirs).
        With a 1.9 m wide car (AV-21) 0.75 m puts 0.2 m of tyre over the edge line, as drivers do
        on kerbs; for a whole car inside plus a safety distance pass 0.95 m + safety.
    iterations : int
        Most QPs solved (≥ 1); each relinearises about the previous line, and the iteration
        stops early once the line moves less than 1 cm or ∫κ² ds falls by less than 1e-6 of it.
    linearisation : {"exact", "tum"}
        "exact" minimises the true ∫κ² ds (Gauss-Newton); "tum" freezes the line's first
        derivative as TUM's opt_min_curv does (see above).
    step : float, m
        Control-point spacing of the B-spline offsets n(s); the line does not depend on it
        below ~4 m (the curvature lives on tens of metres), the run time does.

    Returns
    -------
    DrivingLine
        method "mincurv", n at the circuit's knots.
    """
    _check_iterations(iterations)
    if linearisation not in ("exact", "tum"):
        raise ConfigError(f"linearisation must be 'exact' or 'tum', got {linearisation!r}")
    corr = corridor(circuit, margin, step)
    _, central, second = difference_operators(corr)
    if linearisation == "exact":
        terms = partial(curvature_terms, corr, central=central, second=second)
        objective = partial(curvature_objective, corr, central=central, second=second)
    else:  # a fixed-point iteration: there is no objective that it descends
        terms, objective = partial(frozen_curvature_terms, corr, central=central, second=second), None
    coef = sequential_qp(corr, terms, objective, iterations=iterations, what=f"{circuit.name} mincurv")
    n = np.clip(corr.offsets(coef), corr.lo, corr.hi)  # round-off only: the QP holds the bounds
    return DrivingLine(circuit.name, "mincurv", n, margin=float(margin))


def sequential_qp(
    corr: Corridor,
    terms: Callable[[FloatArray], tuple[sp.csr_array, FloatArray]],
    objective: Callable[[FloatArray], float] | None,
    *,
    iterations: int,
    barrier: float = 0.0,
    what: str,
) -> FloatArray:
    """Minimise by QPs in the B-spline coefficients within the corridor.

    `terms(coef)` gives the local quadratic model (P, q) about `coef`; with an `objective`, a
    step that raises it is halved until it does not (the box is convex, so every point between
    two feasible lines is feasible). `barrier` weights -Σ ln(distance to the bounds) per knot,
    in the units of the objective. The iteration stops when the line moves less than TOL_MOVE
    or the objective falls by less than TOL_ENERGY of itself: what is left then is a drift of
    centimetres along a straight, where the curvature energy is flat to ~1e-7.
    """
    g, h = corr.box()
    coef = np.zeros(corr.n_coef)
    current = None if objective is None else objective(coef)
    for _ in range(int(iterations)):
        p, q = terms(coef)
        scale = 1.0 / max(float(np.abs(p.diagonal()).max()), 1e-300)
        new = solve_qp(p * scale, q * scale, g, h, x0=coef, barrier=barrier * scale, what=what)
        settled = False
        if objective is not None:
            value = objective(new)
            if current is not None and np.isfinite(current):  # the start may be off the corridor
                for _ in range(_BACKTRACK):
                    if value <= current:
                        break
                    new = 0.5 * (coef + new)
                    value = objective(new)
                settled = 0.0 <= current - value < TOL_ENERGY * abs(value)
            current = value
        moved = float(np.abs(corr.offsets(new - coef)).max())
        coef = new
        if moved < TOL_MOVE or settled:
            break
    return coef


def curvature_terms(
    corr: Corridor, coef: FloatArray, central: Affine, second: Affine
) -> tuple[sp.csr_array, FloatArray]:
    """(P, q) with ½ cᵀPc + qᵀc ≈ Σ_k κ_k² Δs_k + const, linearised about the line `coef`.

    κ_k = (P'_k × P''_k) / |P'_k|³ by central differences and Δs_k = |P'_k|·ds, so the sum is
    Σ ρ_k² with ρ_k = √ds (P'_k × P''_k) / |P'_k|^{5/2}; ρ is linearised in n completely
    (Gauss-Newton).
    """
    d1, d2, jac_d1, jac_d2 = _derivatives(corr, coef, central, second)
    m = corr.n_knots
    speed2 = d1[0] ** 2 + d1[1] ** 2
    root = np.sqrt(corr.ds) / speed2**1.25
    rho = root * (d1[0] * d2[1] - d1[1] * d2[0])
    diag = sp.diags_array
    cross = diag(d2[1]) @ jac_d1[:m] - diag(d2[0]) @ jac_d1[m:] + diag(d1[0]) @ jac_d2[m:] - diag(d1[1]) @ jac_d2[:m]
    dot = diag(d1[0]) @ jac_d1[:m] + diag(d1[1]) @ jac_d1[m:]
    jac = diag(root) @ cross - diag(2.5 * rho / speed2) @ dot
    js = sp.csr_array(jac @ corr.basis)
    r0 = rho - js @ coef  # ρ ≈ js·c + r0
    return sp.csr_array(2.0 * (js.T @ js)), 2.0 * (js.T @ r0)


def frozen_curvature_terms(
    corr: Corridor, coef: FloatArray, central: Affine, second: Affine
) -> tuple[sp.csr_array, FloatArray]:
    """(P, q) for Σ κ_k² Δs_k with P' and Δs frozen at the line `coef`: TUM's linearisation."""
    d1, _, _, jac_d2 = _derivatives(corr, coef, central, second)
    _, b2 = second
    speed = np.hypot(d1[0], d1[1])
    g3 = speed**3
    # κ = (P' × P'') / |P'|³ with P'' = (b2 + A2·n) / ds² affine in n
    left = sp.hstack([sp.diags_array(-d1[1] / g3), sp.diags_array(d1[0] / g3)], format="csr")
    b = sp.csr_array(left @ jac_d2 @ corr.basis)
    a = left @ (b2 / corr.ds**2)
    bw = sp.diags_array(speed * corr.ds) @ b
    return sp.csr_array(2.0 * (b.T @ bw)), 2.0 * (bw.T @ a)


def curvature_objective(corr: Corridor, coef: FloatArray, central: Affine, second: Affine) -> float:
    """Σ_k κ_k² Δs_k of the line `coef` [1/m], by the same differences as `curvature_terms`."""
    d1, d2, _, _ = _derivatives(corr, coef, central, second)
    speed2 = d1[0] ** 2 + d1[1] ** 2
    kappa = (d1[0] * d2[1] - d1[1] * d2[0]) / speed2**1.5
    return float(np.sum(kappa**2 * np.sqrt(speed2)) * corr.ds)


def _derivatives(
    corr: Corridor, coef: FloatArray, central: Affine, second: Affine
) -> tuple[FloatArray, FloatArray, sp.csr_array, sp.csr_array]:
    """P' and P'' at the knots (each shape (2, M): x row, y row) and their Jacobians in n."""
    (ac, bc), (a2, b2) = central, second
    m, ds = corr.n_knots, corr.ds
    n = corr.offsets(coef)
    d1 = ((ac @ n + bc) / (2.0 * ds)).reshape(2, m)
    d2 = ((a2 @ n + b2) / ds**2).reshape(2, m)
    return d1, d2, sp.csr_array(ac / (2.0 * ds)), sp.csr_array(a2 / ds**2)


def _check_iterations(iterations: int) -> None:
    if int(iterations) != iterations or iterations < 1:
        raise ConfigError(f"iterations must be an integer >= 1, got {iterations}")
