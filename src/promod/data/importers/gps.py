"""GPS latitude/longitude ↔ a local metric frame: the east-north tangent plane at an origin.

Logs give positions in WGS84 degrees; circuits and the schema are in metres (x = east, y = north).
"""

from __future__ import annotations

import numpy as np

from promod._types import FloatArray

__all__ = ["enu_to_geodetic", "geodetic_to_enu"]

_A = 6378137.0  # m, WGS84 semi-major axis
_F = 1.0 / 298.257223563  # WGS84 flattening
_E2 = _F * (2.0 - _F)  # first eccentricity squared


def _ecef(lat: FloatArray, lon: FloatArray, h: FloatArray) -> tuple[FloatArray, ...]:
    phi, lam = np.radians(lat), np.radians(lon)
    n = _A / np.sqrt(1.0 - _E2 * np.sin(phi) ** 2)
    return (
        (n + h) * np.cos(phi) * np.cos(lam),
        (n + h) * np.cos(phi) * np.sin(lam),
        (n * (1.0 - _E2) + h) * np.sin(phi),
    )


def geodetic_to_enu(
    lat: FloatArray, lon: FloatArray, lat0: float, lon0: float, h: FloatArray | float = 0.0
) -> tuple[FloatArray, FloatArray]:
    """East and north of points in the tangent plane at (lat0, lon0, h = 0).

    Parameters
    ----------
    lat, lon : array_like, deg
        WGS84 latitude and longitude, same shape.
    lat0, lon0 : float, deg
        Origin of the frame.
    h : array_like or float, m
        Ellipsoidal height of the points (0 when the log has none).

    Returns
    -------
    x, y : ndarray, m
        East and north of the origin.

    Points go WGS84 geodetic → Earth-centred (ECEF) → east/north/up at the origin (the first fix
    unless a mapping gives one), exactly; x = east, y = north, up dropped. Accuracy against distances
    on the ground: the tangent plane shortens a distance d from the origin by about d³/(6R²)
    (< 1 mm within 5 km, R ≈ 6371 km); logging no altitude (h = 0 assumed) moves a point by about
    Δh·d/R horizontally (≈ 2 cm for 50 m of elevation change 2 km from the origin).
    """
    lat, lon = np.broadcast_arrays(np.asarray(lat, float), np.asarray(lon, float))
    x, y, z = _ecef(lat, lon, np.asarray(h, float))
    x0, y0, z0 = _ecef(np.float64(lat0), np.float64(lon0), np.float64(0.0))
    dx, dy, dz = x - x0, y - y0, z - z0
    phi, lam = np.radians(lat0), np.radians(lon0)
    east = -np.sin(lam) * dx + np.cos(lam) * dy
    north = -np.sin(phi) * np.cos(lam) * dx - np.sin(phi) * np.sin(lam) * dy + np.cos(phi) * dz
    return east, north


def enu_to_geodetic(
    x: FloatArray, y: FloatArray, lat0: float, lon0: float, up: FloatArray | float = 0.0
) -> tuple[FloatArray, FloatArray]:
    """Latitude and longitude [deg] of tangent-plane points (x east, y north, `up` [m]).

    The inverse of `geodetic_to_enu` for points given with their `up` coordinate; with up = 0 a
    point lies on the plane, d²/(2R) above the ellipsoid. ECEF → geodetic by Bowring's method
    with three refinements (sub-millimetre at the Earth's surface).
    """
    x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
    up = np.asarray(up, float)
    phi, lam = np.radians(lat0), np.radians(lon0)
    x0, y0, z0 = _ecef(np.float64(lat0), np.float64(lon0), np.float64(0.0))
    ex = x0 - np.sin(lam) * x - np.sin(phi) * np.cos(lam) * y + np.cos(phi) * np.cos(lam) * up
    ey = y0 + np.cos(lam) * x - np.sin(phi) * np.sin(lam) * y + np.cos(phi) * np.sin(lam) * up
    ez = z0 + np.cos(phi) * y + np.sin(phi) * up
    p = np.hypot(ex, ey)
    lat = np.arctan2(ez, p * (1.0 - _E2))
    for _ in range(3):
        n = _A / np.sqrt(1.0 - _E2 * np.sin(lat) ** 2)
        h = p / np.cos(lat) - n
        lat = np.arctan2(ez, p * (1.0 - _E2 * n / (n + h)))
    return np.degrees(lat), np.degrees(np.arctan2(ey, ex))
