"""BuildDrivingLine: an elastic band around the closed track, from its boundaries alone.

The paper starts a new track's mean line from an elastic band (Quinlan & Khatib 1993; Gehrig &
Stein 2007): contraction straightens it, bending smooths it, the edges repel it. Its nodes are the
circuit's knots, moving only along the reference normal, and its equilibrium is found as a few
sparse convex QPs rather than by thousands of explicit force iterations (`elastic_band`).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from promod._types import FloatArray
from promod.errors import ConfigError
from promod.lines._corridor import DEFAULT_STEP, corridor, difference_operators
from promod.lines.line import DrivingLine
from promod.lines.min_curvature import (
    DEFAULT_ITERATIONS,
    DEFAULT_MARGIN,
    _check_iterations,
    curvature_objective,
    curvature_terms,
    sequential_qp,
)
from promod.track import Circuit

DEFAULT_CONTRACTION = 1.0  # weight of ∫|p'|² ds [m]
DEFAULT_BENDING = 1.0e4  # m², weight of ∫κ² ds [1/m]; √(bending/contraction) = 100 m
DEFAULT_REPULSION = 1.0e-3  # weight of -∫ ln d ds; the force at d from the margin is repulsion / d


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

    The band minimises

        E(n) = contraction·∫|p'|² ds + bending·∫κ² ds - repulsion·∫ [ln d_left + ln d_right] ds

    p(s) = C(s) + n(s)·N(s) is the band, κ its curvature and d_left, d_right its distances [m]
    beyond the hard margin to each edge. Contraction pulls the band towards the shortest path,
    which clips the apexes; bending pulls it towards the minimum-curvature line; the logarithmic
    repulsion is infinite at the margin, so the band keeps it everywhere, and pushes with force
    repulsion / d. Bending acts on the band's curvature (its second derivative across the band),
    not on the Cartesian p'': with nodes fixed in s the along-band part of p'' only measures
    uneven node spacing. The repulsion reaches across the whole track and pulls long straights
    towards the middle, so it is kept weak; the hard margin does the keeping. How the defaults
    were chosen: docs/history.md.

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
        Most QPs solved when bending > 0; each relinearises the curvature about the previous band
        (the energy is quadratic without bending: one QP).
    step : float, m
        Control-point spacing of the B-spline offsets n(s).

    Returns
    -------
    DrivingLine
        method "elastic", n at the circuit's knots.
    """
    for key, value in (("contraction", contraction), ("bending", bending), ("repulsion", repulsion)):
        if not np.isfinite(value) or value < 0.0:
            raise ConfigError(f"{key} must be a finite number >= 0, got {value}")
    if contraction == 0.0 and bending == 0.0:
        raise ConfigError("contraction and bending cannot both be 0: the band would have no shape")
    _check_iterations(iterations)
    corr = corridor(circuit, margin, step)
    (a1, b1), central, second = difference_operators(corr)
    a1s = sp.csr_array(a1 @ corr.basis)
    p_stretch = sp.csr_array((2.0 * contraction / corr.ds) * (a1s.T @ a1s))  # Σ|ΔP|² / ds
    q_stretch = (2.0 * contraction / corr.ds) * (a1s.T @ b1)

    def terms(coef: FloatArray) -> tuple[sp.csr_array, FloatArray]:
        if bending == 0.0:
            return p_stretch, q_stretch
        p_bend, q_bend = curvature_terms(corr, coef, central, second)
        return p_stretch + bending * p_bend, q_stretch + bending * q_bend

    def energy(coef: FloatArray) -> float:
        n = corr.offsets(coef)
        stretch = contraction / corr.ds * float(np.sum((a1 @ n + b1) ** 2))
        bend = bending * curvature_objective(corr, coef, central, second) if bending else 0.0
        if repulsion == 0.0:
            return stretch + bend
        with np.errstate(invalid="ignore", divide="ignore"):
            logs = np.log(n - corr.lo) + np.log(corr.hi - n)
        return stretch + bend - repulsion * corr.ds * float(np.sum(logs))

    coef = sequential_qp(
        corr,
        terms,
        energy,
        iterations=iterations if bending > 0.0 else 1,  # without bending the energy is quadratic
        barrier=repulsion * corr.ds,
        what=f"{circuit.name} elastic band",
    )
    n = np.clip(corr.offsets(coef), corr.lo, corr.hi)  # round-off only: the QP holds the bounds
    return DrivingLine(circuit.name, "elastic", n, margin=float(margin))
