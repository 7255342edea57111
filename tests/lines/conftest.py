"""Fixtures for the line tests: analytic circuits built from exact centrelines."""

import numpy as np
import pytest

from promod.track import from_centerline


def stadium(straight: float = 300.0, radius: float = 60.0, width: float = 12.0, spacing: float = 2.0):
    """A counter-clockwise stadium: two straights joined by semicircles, constant width."""
    arc = np.pi * radius
    total = 2 * straight + 2 * arc
    s = np.arange(0.0, total, spacing)
    x, y = np.empty_like(s), np.empty_like(s)
    for i, d in enumerate(s):
        if d < straight:  # bottom straight, heading +x
            x[i], y[i] = d, -radius
        elif d < straight + arc:  # right semicircle
            th = -np.pi / 2 + (d - straight) / radius
            x[i], y[i] = straight + radius * np.cos(th), radius * np.sin(th)
        elif d < 2 * straight + arc:  # top straight, heading -x
            x[i], y[i] = straight - (d - straight - arc), radius
        else:  # left semicircle
            th = np.pi / 2 + (d - 2 * straight - arc) / radius
            x[i], y[i] = radius * np.cos(th), radius * np.sin(th)
    half = np.full(s.size, width / 2)
    return from_centerline("stadium", x, y, half, half, smoothing=0.0)


def wavy(length_scale: float = 150.0, width: float = 10.0):
    """A closed, left-and-right-turning circuit (r(θ) = R(1 + 0.3 cos 3θ)), constant width."""
    th = np.linspace(0.0, 2 * np.pi, 900, endpoint=False)
    r = length_scale * (1.0 + 0.3 * np.cos(3 * th))
    half = np.full(th.size, width / 2)
    return from_centerline("wavy", r * np.cos(th), r * np.sin(th), half, half, smoothing=0.0)


@pytest.fixture(scope="session")
def oval():
    return stadium()


@pytest.fixture(scope="session")
def wavy_circuit():
    return wavy()
