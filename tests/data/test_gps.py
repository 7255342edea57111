"""GPS latitude/longitude ↔ local tangent plane, against the meridian arc and as a round trip."""

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import quad
from scipy.optimize import brentq

from promod.data.importers import enu_to_geodetic, geodetic_to_enu

A, F = 6378137.0, 1 / 298.257223563  # WGS84
E2 = F * (2 - F)
LAT0, LON0 = 48.2, 11.6


def meridian_arc(lat0: float, lat1: float) -> float:
    """Distance along the meridian [m] by quadrature of the meridional radius of curvature."""
    m = lambda phi: A * (1 - E2) / (1 - E2 * np.sin(phi) ** 2) ** 1.5  # noqa: E731
    return quad(m, np.radians(lat0), np.radians(lat1), epsabs=1e-9)[0]


@pytest.mark.parametrize("d", [100.0, 1000.0, 5000.0])
def test_documented_accuracy_along_the_meridian(d):
    lat = brentq(lambda la: meridian_arc(LAT0, la) - d, LAT0, LAT0 + 1.0, xtol=1e-13)
    east, north = geodetic_to_enu(lat, LON0, LAT0, LON0)
    assert abs(east) < 1e-6
    # the plane shortens a ground distance d by ≈ d³/(6R²): < 1 mm within 5 km (module docstring)
    assert 0 <= d - north < 1e-3
    assert d - north == pytest.approx(d**3 / (6 * 6371e3**2), rel=0.02, abs=1e-8)


def test_round_trip(rng):
    x, y = rng.uniform(-5000, 5000, 200), rng.uniform(-5000, 5000, 200)
    up = -(x**2 + y**2) / (2 * 6371e3)  # back down to the ellipsoid, where h = 0
    lat, lon = enu_to_geodetic(x, y, LAT0, LON0, up=up)
    east, north = geodetic_to_enu(lat, lon, LAT0, LON0)
    assert_allclose(east, x, atol=1e-4)
    assert_allclose(north, y, atol=1e-4)


def test_origin_maps_to_zero():
    assert_allclose(geodetic_to_enu(LAT0, LON0, LAT0, LON0), 0.0, atol=1e-9)
