"""Minimum-curvature line: analytic rings, an oval, constraints, and its two linearisations."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from promod.errors import ConfigError, TrackError
from promod.lines import curvature_energy, min_curvature_line
from promod.track import circle_circuit

MARGIN = 0.75


def test_ring_line_is_the_outermost_allowed_circle(circle):
    line = min_curvature_line(circle, margin=MARGIN, linearisation="exact")
    # CCW ring: the left is the inside, so the largest radius is n = -(w_right - margin)
    assert_allclose(line.n, -(circle.w_right - MARGIN), atol=1e-6)  # IPM interior tolerance
    assert line.method == "mincurv" and line.margin == MARGIN


def test_tum_linearisation_picks_the_inner_circle(circle):
    """TUM's frozen-derivative model sees κ·(1 - nκ): on a ring its fixed point is the inside."""
    line = min_curvature_line(circle, margin=MARGIN, linearisation="tum")
    assert_allclose(line.n, circle.w_left - MARGIN, atol=1e-6)


def test_curvature_energy_of_a_ring_is_analytic(circle):
    line = min_curvature_line(circle, margin=MARGIN, linearisation="exact")
    r = 100.0 + circle.w_right[0] - MARGIN
    assert_allclose(curvature_energy(line, circle), 2 * np.pi / r, rtol=1e-5)  # ∫κ² ds = 2π/r
    assert_allclose(curvature_energy(np.zeros(circle.n_points), circle), 2 * np.pi / 100.0, rtol=1e-5)


def test_oval_line_keeps_the_margins_and_cuts_the_curvature(oval):
    line = min_curvature_line(oval, margin=MARGIN, linearisation="exact")
    assert line.clearance(oval).min() >= MARGIN - 1e-9
    assert curvature_energy(line, oval) < 0.9 * curvature_energy(np.zeros(oval.n_points), oval)  # 0.84
    # between parallel straights a bend's widest arc is the outside one, so the line rides the
    # outer margin through the bends and starts turning early, from the straights' inside
    assert line.n.min() == pytest.approx(-(oval.w_right.min() - MARGIN), abs=0.01)
    assert line.n.max() > 0.0


def test_exact_is_lower_than_tum_and_both_keep_margins(wavy_circuit):
    exact = min_curvature_line(wavy_circuit, linearisation="exact")
    tum = min_curvature_line(wavy_circuit, linearisation="tum")
    for line in (exact, tum):
        assert line.clearance(wavy_circuit).min() >= MARGIN - 1e-9
    assert curvature_energy(exact, wavy_circuit) <= curvature_energy(tum, wavy_circuit) * (1 + 1e-6)


def test_line_does_not_depend_on_the_grid(wavy_circuit):
    fine = min_curvature_line(wavy_circuit, step=2.0)
    coarse = min_curvature_line(wavy_circuit, step=3.0)
    assert np.sqrt(np.mean((fine.n - coarse.n) ** 2)) < 0.1  # m; the line varies over ~100 m


def test_bad_input_is_rejected(circle):
    with pytest.raises(ConfigError, match="iterations"):
        min_curvature_line(circle, iterations=0)
    with pytest.raises(ConfigError, match="linearisation"):
        min_curvature_line(circle, linearisation="frozen")
    with pytest.raises(TrackError, match="narrower than twice the margin"):
        min_curvature_line(circle_circuit(radius=50.0, width=3.0), margin=2.0)
