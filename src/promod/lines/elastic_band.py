"""BuildDrivingLine: an elastic band around the closed track, from its boundaries alone.

The paper (Löckel et al., "Generate Mean Driving Trajectory") starts a new track's mean line from
an elastic band (Quinlan & Khatib 1993; Gehrig & Stein 2007): internal forces contract and
straighten the band, external forces push it away from the track edges. Here the band's nodes are
the circuit's knots, fixed in s and moving only along the reference normal, and its equilibrium is
the minimiser of the band's energy, found as a few sparse convex QPs rather than by thousands of
explicit force iterations, which the stiff bending term would need:

    E(n) = contraction·∫|p'|² ds + bending·∫κ² ds - repulsion·∫ [ln d_left + ln d_right] ds

p(s) = C(s) + n(s)·N(s) is the band, κ its curvature and d_left, d_right its distances [m] beyond
the hard margin to each edge. Contraction pulls the band towards the shortest path, which clips
the apexes; bending pulls it towards the minimum-curvature line; the logarithmic repulsion is
infinite at the margin, so the band keeps it everywhere, and pushes with force repulsion / d.
Bending acts on the band's curvature (its second derivative across the band), not on the
Cartesian p'': with nodes fixed in s the along-band part of p'' only measures uneven node spacing.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from promod.lines._corridor import DEFAULT_STEP, corridor, difference_operators
from promod.lines._qp import solve_qp
from promod.lines.line import DrivingLine
from promod.lines.min_curvature import DEFAULT_ITERATIONS, DEFAULT_MARGIN, curvature_terms
from promod.track import Circuit

DEFAULT_CONTRACTION = 1.0  # weight of ∫|p'|² ds [m]
DEFAULT_BENDING = 1000.0  # m², weight of ∫κ² ds [1/m]; √(bending/contraction) ≈ 32 m
DEFAULT_REPULSION = 0.01  # weight of -∫ ln d ds; the force at d from the margin is repulsion / d


def elastic_band(
    circuit: Circuit,
    *,
    margin: float = DEFAULT_MARGIN,
    contraction: float = DEFAULT_CONTRACTION,
    bending: float = DEFAULT_BENDING,
    repulsion: float = DEFAULT_REPULSION,
    iterations: int = DEFAULT_ITERATIONS,
    step: float = DEFAULT_STEP,
) -> DrivingLine:
    """The equilibrium of an elastic band on `circuit` (the paper's BuildDrivingLine).

    Parameters
    ----------
    circuit : Circuit
    margin : float, m
        Clearance from the band to both track edges, never violated (as `min_curvature_line`).
    contraction : float
        Weight of the stretch energy ∫|p'|² ds, which pulls the band towards the shortest path.
    bending : float, m²
        Weight of the bending energy ∫κ² ds, which pulls it towards least curvature;
        √(bending / contraction) is the length over which the band trades one for the other.
        0 gives the pure contraction band.
    repulsion : float
        Weight of the edge repulsion -∫ (ln d_left + ln d_right) ds, d in metres beyond the margin;
        0 leaves only the hard margin.
    iterations : int
        QPs solved when bending > 0; each relinearises the curvature about the previous band.
    step : float, m
        Control-point spacing of the B-spline offsets n(s).

    Returns
    -------
    DrivingLine
        method "elastic", n at the circuit's knots.
    """
    for key, value in (("contraction", contraction), ("bending", bending), ("repulsion", repulsion)):
        if not np.isfinite(value) or value < 0.0:
            raise ValueError(f"{key} must be a finite number >= 0, got {value}")
    if contraction == 0.0 and bending == 0.0:
        raise ValueError("contraction and bending cannot both be 0: the band would have no shape")
    if int(iterations) < 1:
        raise ValueError(f"iterations must be >= 1, got {iterations}")
    corr = corridor(circuit, margin, step)
    a1, b1, a2, b2 = difference_operators(corr)
    a1s = sp.csr_array(a1 @ corr.basis)
    p_stretch = (2.0 * contraction / corr.ds) * (a1s.T @ a1s)  # Σ |P_{k+1} - P_k|² / ds
    q_stretch = (2.0 * contraction / corr.ds) * (a1s.T @ b1)
    g, h = corr.box()
    coef = np.zeros(corr.n_coef)
    for _ in range(int(iterations) if bending > 0.0 else 1):
        p, q = p_stretch, q_stretch
        if bending > 0.0:
            p_bend, q_bend = curvature_terms(corr, coef, a2, b2)
            p, q = p + bending * p_bend, q + bending * q_bend
        scale = 1.0 / max(float(np.abs(p.diagonal()).max()), 1e-300)
        coef = solve_qp(
            p * scale,
            q * scale,
            g,
            h,
            x0=coef,
            barrier=repulsion * corr.ds * scale,
            what=f"{circuit.name} elastic band",
        )
    n = np.clip(corr.offsets(coef), corr.lo, corr.hi)  # round-off only: the QP holds the bounds
    return DrivingLine(circuit.name, "elastic", n, margin=float(margin))
