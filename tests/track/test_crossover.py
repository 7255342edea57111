"""Projections at a crossover follow their own level: a generated figure-eight, and Suzuka."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from promod.track import figure_eight_circuit, to_frenet, wrap_ds
from promod.track.frenet import PROJECT_WINDOW
from promod.track.geometry import polyline_crossings
from promod.track.io import validate_centerline

ROUND_OFF = 1e-6  # m: Newton stops at steps of 1e-10 m


@pytest.fixture(scope="module")
def eight():
    return figure_eight_circuit(radius=60.0, width=12.0)


def _crossings(circuit):
    """s of the two passes through the crossover, nearest the origin."""
    s = np.linspace(0.0, circuit.length, 20 * circuit.n_points, endpoint=False)
    x, y = circuit.position(s)
    r = np.hypot(x, y)
    first = s[np.argmin(np.where(s < 0.5 * circuit.length, r, np.inf))]
    second = s[np.argmin(np.where(s >= 0.5 * circuit.length, r, np.inf))]
    return first, second


def test_figure_eight_is_a_valid_crossover(eight):
    r = 60.0
    assert eight.length == pytest.approx((3 * np.pi + 4) * r, rel=1e-3)
    s1, s2 = _crossings(eight)
    assert s1 == pytest.approx((3 * np.pi / 4 + 1) * r, abs=0.5)
    assert s2 - s1 == pytest.approx((3 * np.pi / 2 + 2) * r, abs=0.5)
    pts = np.column_stack([eight.x, eight.y])
    assert polyline_crossings(pts).shape == (1, 2)
    validate_centerline("eight", eight.x, eight.y, eight.w_right, eight.w_left)


@pytest.mark.parametrize("offset", [-5.0, -3.0, 0.5, 3.0, 5.0])
def test_a_path_through_the_crossover_keeps_its_level(eight, offset):
    """Points of one pass a few metres off the line are nearer the other pass's line near the
    crossing (within |n| of it): unhinted, as a lap's aims are projected, s must still follow."""
    for s_cross in _crossings(eight):
        s = s_cross + np.linspace(-40.0, 40.0, 161)
        x, y, _ = eight.to_cartesian(s, offset)
        s2, n2 = to_frenet(eight, x, y)
        assert_allclose(wrap_ds(s2 - s, eight.length), 0.0, atol=ROUND_OFF)
        assert_allclose(n2, offset, atol=ROUND_OFF)
        # the same path backwards, and one with gaps, follow too
        s3, _ = to_frenet(eight, x[::-1], y[::-1])
        assert_allclose(wrap_ds(s3 - s[::-1], eight.length), 0.0, atol=ROUND_OFF)
        s4, _ = to_frenet(eight, x[::7], y[::7])
        assert_allclose(wrap_ds(s4 - s[::7], eight.length), 0.0, atol=ROUND_OFF)


def test_a_path_starting_on_the_crossover_takes_the_level_it_drives(eight):
    """A path whose first point is as near both passes starts on the one it then follows."""
    for s_cross in _crossings(eight):
        s = s_cross + np.linspace(-1.0, 60.0, 62)
        x, y, _ = eight.to_cartesian(s, 2.5)
        s2, _ = to_frenet(eight, x, y)
        assert_allclose(wrap_ds(s2 - s, eight.length), 0.0, atol=ROUND_OFF)


def test_scattered_points_are_each_their_nearest(eight, rng):
    """Points far apart are no path: each is projected from its nearest knot, as before."""
    s = rng.uniform(0.0, eight.length, 300)
    n = rng.uniform(-5.0, 5.0, 300)
    x, y, _ = eight.to_cartesian(s, n)
    s2, n2 = to_frenet(eight, x, y)
    x2, y2, _ = eight.to_cartesian(s2, n2)
    assert_allclose(np.hypot(x2 - x, y2 - y), 0.0, atol=ROUND_OFF)
    same = np.abs(wrap_ds(s2 - s, eight.length)) < ROUND_OFF
    assert same.mean() > 0.97  # the rest lies within |n| of the crossing, on the other pass
    for k in np.flatnonzero(~same):
        assert np.hypot(x[k], y[k]) < 5.0 * np.sqrt(2.0) and abs(n2[k]) <= abs(n[k]) + 1e-9


def test_a_hint_moves_s_at_most_the_window(eight):
    """With a hint, s stays within PROJECT_WINDOW of it: a car's s never jumps a level."""
    s1, s2 = _crossings(eight)
    x, y, _ = eight.to_cartesian(s1 + 1.0, 2.0)  # 1 m past the crossing, nearer the other pass
    s_a, n_a = to_frenet(eight, x, y, s_hint=s1 - 1.0)
    assert abs(wrap_ds(s_a - (s1 + 1.0), eight.length)) < ROUND_OFF and abs(n_a - 2.0) < ROUND_OFF
    s_b, _ = to_frenet(eight, x, y, s_hint=s2 - 1.0)  # hinted on the other pass: stays there
    assert abs(wrap_ds(s_b - s2, eight.length)) < 5.0
    far = s1 + 3 * PROJECT_WINDOW  # a hint much too far: the nearest point of its window
    s_c, _ = to_frenet(eight, x, y, s_hint=far)
    assert abs(wrap_ds(s_c - far, eight.length)) <= PROJECT_WINDOW + ROUND_OFF


def test_lap_of_suzuka_keeps_its_level(real_circuits):
    """Suzuka's bridge: a lap's points 2 m left of the line, unhinted, give the lap's own s."""
    circuit = real_circuits["Suzuka"]
    s = np.arange(0.0, circuit.length, 1.0)
    for offset in (-2.0, 2.0):
        x, y, _ = circuit.to_cartesian(s, offset)
        s2, n2 = circuit.to_frenet(x, y)
        assert_allclose(wrap_ds(s2 - s, circuit.length), 0.0, atol=ROUND_OFF)
        assert_allclose(n2, offset, atol=ROUND_OFF)
