"""The corridor and the periodic B-spline that parametrises the offsets."""

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.interpolate import BSpline

from promod.errors import ConfigError, TrackError
from promod.lines._corridor import FOLD_GUARD, corridor, periodic_bspline_basis
from promod.track import circle_circuit


def test_basis_matches_scipy_periodic_bspline(rng):
    length, k = 120.0, 40
    h = length / k
    coef = rng.normal(size=k)
    s = rng.uniform(0.0, 2 * length, size=500)  # also past one lap
    ours = periodic_bspline_basis(s, length, k) @ coef
    # independent: scipy's cubic B-spline on knots extended periodically; control j peaks at j·h
    knots = h * (np.arange(k + 7) - 3.0)  # basis i peaks at knot i + 2 = (i - 1)·h
    spline = BSpline(knots, coef[(np.arange(k + 3) - 1) % k], 3, extrapolate="periodic")
    assert_allclose(ours, spline(np.mod(s, length)), atol=1e-12)


def test_basis_is_a_partition_of_unity(rng):
    s = rng.uniform(0.0, 500.0, size=300)
    basis = periodic_bspline_basis(s, 500.0, 167)
    assert_allclose(basis.sum(axis=1), 1.0, atol=1e-14)
    assert basis.min() >= 0.0


def test_corridor_keeps_margin_and_fold_guard(circle):
    corr = corridor(circle, margin=1.0, step=3.0)
    assert_allclose(corr.hi, circle.w_left - 1.0)
    assert_allclose(corr.lo, -circle.w_right + 1.0)
    tight = circle_circuit(radius=8.0, width=14.0)  # inside edge beyond the centre of the circle
    corr = corridor(tight, margin=0.5, step=2.0)
    assert np.all(corr.hi <= (1.0 - FOLD_GUARD) / tight.curvature + 1e-12)
    assert_allclose(corr.lo, -tight.w_right + 0.5)


def test_corridor_rejects_bad_input(circle):
    with pytest.raises(TrackError, match="narrower than twice the margin"):
        corridor(circle, margin=7.0, step=3.0)
    with pytest.raises(ConfigError, match="margin"):
        corridor(circle, margin=-1.0, step=3.0)
    with pytest.raises(ConfigError, match="step"):
        corridor(circle, margin=1.0, step=0.0)
