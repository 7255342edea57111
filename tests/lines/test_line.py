"""DrivingLine and the by-name entry point."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from promod.errors import ConfigError, TrackError
from promod.lines import (
    DrivingLine,
    as_circuit,
    driving_line,
    elastic_band,
    min_curvature_line,
)
from promod.track import Circuit


def test_driving_line_is_frozen_and_owns_its_offsets(circle):
    n = np.linspace(-1.0, 1.0, circle.n_points)
    line = DrivingLine(circle.name, "elastic", n)
    n[0] = 5.0
    assert line.n[0] == -1.0
    with pytest.raises(ValueError):
        line.n[0] = 0.0
    with pytest.raises(AttributeError):
        line.method = "mincurv"
    with pytest.raises(ConfigError, match="method"):
        DrivingLine(circle.name, "fastest", n)


def test_xy_clearance_and_as_circuit(circle):
    line = min_curvature_line(circle, linearisation="exact")
    xy = line.xy(circle)
    assert xy.shape == (circle.n_points, 2)
    assert_allclose(np.hypot(*xy.T), 100.0 + 6.0 - 0.75, atol=1e-5)  # the outer allowed circle
    assert_allclose(line.clearance(circle), 0.75, atol=1e-6)
    path = as_circuit(line, circle)
    assert isinstance(path, Circuit)
    assert_allclose(path.length, 2 * np.pi * (100.0 + 5.25), rtol=1e-4)
    with pytest.raises(TrackError, match="knots"):
        DrivingLine("other", "mincurv", np.zeros(7)).xy(circle)


def test_driving_line_dispatches_by_name(circle):
    assert_allclose(driving_line(circle).n, min_curvature_line(circle).n)
    assert_allclose(driving_line(circle, "elastic", bending=5e4).n, elastic_band(circle, bending=5e4).n)
    with pytest.raises(ConfigError, match="method"):
        driving_line(circle, "shortest")
