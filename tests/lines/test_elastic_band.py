"""Elastic band: the analytic ring equilibrium, the role of each force, constraints."""

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.optimize import minimize_scalar

from promod.errors import ConfigError
from promod.lines import curvature_energy, elastic_band, min_curvature_line

MARGIN = 0.75


def test_ring_equilibrium_is_analytic(circle):
    """On a ring of radius R a band at radius r has E = 2π·c·r²/R + 2π·b/r: r³ = b·R / (2c)."""
    r_star = 102.0
    bending = 2.0 * r_star**3 / 100.0
    band = elastic_band(circle, contraction=1.0, bending=bending, repulsion=0.0, margin=MARGIN)
    assert_allclose(band.n, 100.0 - r_star, atol=5e-3)  # central differences: O(ds²/R²) in r


def test_ring_equilibrium_with_repulsion(circle):
    bending, rep, lo, hi = 2.0e4, 0.5, -(6.0 - MARGIN), 6.0 - MARGIN
    band = elastic_band(circle, contraction=1.0, bending=bending, repulsion=rep, margin=MARGIN)

    def energy(n):  # per lap: 2π[c r²/R + b/r] - rep·2πR·[ln(n - lo) + ln(hi - n)], r = R - n
        r = 100.0 - n
        return 2 * np.pi * (r**2 / 100.0 + bending / r) - rep * 2 * np.pi * 100.0 * (np.log(n - lo) + np.log(hi - n))

    ref = minimize_scalar(energy, bounds=(lo + 1e-9, hi - 1e-9), method="bounded", options={"xatol": 1e-10}).x
    assert lo + 0.1 < ref < hi - 0.1  # the repulsion holds the band off the margin
    assert_allclose(band.n, ref, atol=5e-3)


def test_pure_contraction_clips_the_apexes(oval):
    band = elastic_band(oval, bending=0.0, repulsion=0.0, margin=MARGIN)
    # the shortest path hugs the inside (left, CCW) at the bends' apexes
    assert band.n.max() == pytest.approx(oval.w_left.min() - MARGIN, abs=0.05)


def test_bending_lowers_the_curvature_energy(wavy_circuit):
    contraction = elastic_band(wavy_circuit, bending=0.0)
    band = elastic_band(wavy_circuit)
    mincurv = min_curvature_line(wavy_circuit, linearisation="exact")
    e_contraction, e_band, e_min = (curvature_energy(x, wavy_circuit) for x in (contraction, band, mincurv))
    assert e_min <= e_band * (1 + 1e-6) < e_contraction
    assert e_band < 1.5 * e_min


def test_band_keeps_the_margin(oval, wavy_circuit):
    for circuit in (oval, wavy_circuit):
        for kw in ({}, {"bending": 0.0}, {"repulsion": 0.0}):
            band = elastic_band(circuit, margin=MARGIN, **kw)
            assert band.clearance(circuit).min() >= MARGIN - 1e-9
            assert band.method == "elastic"


def test_bad_weights_are_rejected(circle):
    with pytest.raises(ConfigError, match="bending"):
        elastic_band(circle, bending=-1.0)
    with pytest.raises(ConfigError, match="both be 0"):
        elastic_band(circle, bending=0.0, contraction=0.0)
    with pytest.raises(ConfigError, match="repulsion"):
        elastic_band(circle, repulsion=float("nan"))
