"""Frenet (s, n) projection and its inverse: analytic circle, round trips on every circuit."""

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from promod.track import builtin, to_cartesian, to_frenet, wrap_ds

ROUND_OFF = 1e-6  # m: Newton stops at steps of 1e-10 m; cubic evaluation round-off ~1e-12 m


def test_frenet_on_circle_is_analytic(circle):
    theta, r = np.linspace(-0.2, 6.0, 400), np.linspace(95.0, 105.0, 400)  # crosses s = 0
    s, n = to_frenet(circle, r * np.cos(theta), r * np.sin(theta))
    # the circle is a 314-gon's interpolating spline: radius exact to ~1e-7 m
    assert_allclose(wrap_ds(s - 100.0 * theta, circle.length), 0.0, atol=1e-6)
    assert_allclose(n, 100.0 - r, atol=1e-6)  # inside of a left turn: n > 0
    assert np.all((s >= 0) & (s < circle.length))


def test_to_cartesian_on_circle_is_analytic(circle):
    s = np.linspace(-50.0, 2 * circle.length, 300)  # any real s wraps
    n = np.linspace(-6.0, 6.0, 300)
    x, y, psi = to_cartesian(circle, s, n)
    theta = s / 100.0
    assert_allclose(x, (100.0 - n) * np.cos(theta), atol=1e-6)
    assert_allclose(y, (100.0 - n) * np.sin(theta), atol=1e-6)
    # heading of the 314-gon spline: ~1e-7 rad off the true tangent
    assert_allclose(np.angle(np.exp(1j * (psi - theta - np.pi / 2))), 0.0, atol=2e-7)


def test_shapes_broadcast(circle):
    x = np.full((3, 4), 100.0)
    s, n = to_frenet(circle, x, 0.0)
    assert s.shape == n.shape == (3, 4)
    xs, ys, psi = circle.to_cartesian(np.zeros((2, 1)), np.zeros((1, 5)))
    assert xs.shape == ys.shape == psi.shape == (2, 5)
    s0, n0 = circle.to_frenet(100.0, 0.0)
    assert s0.shape == () and abs(float(n0)) < 1e-9


def _round_trip_samples(circuit, rng, n_random=3000):
    """(s, n) inside the track: random, around s = 0 / length, and at the 5 tightest corners."""
    tight = np.argsort(-np.abs(circuit.curvature))[:5]
    s = np.concatenate(
        [
            rng.uniform(0.0, circuit.length, n_random),
            np.mod(rng.uniform(-3.0, 3.0, 400), circuit.length),
            np.mod(circuit.s[rng.choice(tight, 600)] + rng.uniform(-4.0, 4.0, 600), circuit.length),
        ]
    )
    w_left, w_right = circuit.widths(s)
    u = rng.uniform(-1.0, 1.0, s.size)
    return s, np.where(u > 0, u * w_left, u * w_right)


def _check_round_trip(circuit, rng):
    s, n = _round_trip_samples(circuit, rng)
    x, y, _ = circuit.to_cartesian(s, n)
    s2, n2 = circuit.to_frenet(x, y)
    # 1) the projection is a foot point that maps back to the same place, everywhere
    x2, y2, _ = circuit.to_cartesian(s2, n2)
    assert_allclose(np.hypot(x2 - x, y2 - y), 0.0, atol=ROUND_OFF)
    # 2) ... and it is (s, n) itself, except where another level of a crossover (bridge) is as
    #    near: there the found point must be on the track too, and a hint gives (s, n) back
    same = (np.abs(wrap_ds(s2 - s, circuit.length)) < ROUND_OFF) & (np.abs(n2 - n) < ROUND_OFF)
    other = ~same
    if other.any():
        assert other.mean() < 0.01, f"{circuit.name}: {other.sum()} points projected elsewhere"
        assert np.all(np.abs(wrap_ds(s2[other] - s[other], circuit.length)) > 100.0)
        w_left, w_right = circuit.widths(s2[other])
        assert np.all((n2[other] <= w_left + 1e-9) & (n2[other] >= -w_right - 1e-9))
    s3, n3 = circuit.to_frenet(x, y, s_hint=s + rng.uniform(-2.0, 2.0, s.size))
    assert_allclose(wrap_ds(s3 - s, circuit.length), 0.0, atol=ROUND_OFF)
    assert_allclose(n3, n, atol=ROUND_OFF)
    return int(other.sum())


def test_round_trip_on_every_real_circuit(real_circuits, rng):
    elsewhere = {name: _check_round_trip(c, rng) for name, c in real_circuits.items()}
    # only Suzuka has a crossover
    assert {name for name, k in elsewhere.items() if k} <= {"Suzuka"}


def test_round_trip_on_every_builtin_circuit(builtin_circuits, rng):
    for circuit in builtin_circuits.values():
        assert _check_round_trip(circuit, rng) == 0


def test_projection_is_the_nearest_point(real_circuits, rng):
    """Brute force: no point of the densely sampled line is nearer than the foot point."""
    circuit = real_circuits["Monza"]
    s, n = _round_trip_samples(circuit, rng, n_random=200)
    x, y, _ = circuit.to_cartesian(s, n)
    s2, n2 = circuit.to_frenet(x, y)
    fine = np.linspace(0.0, circuit.length, 20 * circuit.n_points, endpoint=False)
    lx, ly = circuit.position(fine)
    for k in range(0, s.size, 7):
        d = np.hypot(lx - x[k], ly - y[k]).min()
        assert abs(n2[k]) <= d + 1e-9


def test_frenet_is_continuous_across_start_finish(real_circuits):
    for circuit in real_circuits.values():
        s = np.linspace(-5.0, 5.0, 201)
        x, y, _ = circuit.to_cartesian(s, 1.5)
        s2, n2 = circuit.to_frenet(x, y)
        assert_allclose(wrap_ds(s2 - s, circuit.length), 0.0, atol=ROUND_OFF)
        assert_allclose(n2, 1.5, atol=ROUND_OFF)
        assert np.all((s2 >= 0) & (s2 < circuit.length))


def test_crossover_needs_the_hint(real_circuits):
    """At Suzuka's bridge both levels are near: the hint keeps the car on its own level."""
    circuit = real_circuits["Suzuka"]
    k = np.arange(0, circuit.n_points, 5)
    xy = np.column_stack([circuit.x[k], circuit.y[k]])
    d = np.linalg.norm(xy[:, None] - xy[None], axis=-1)
    apart = np.abs(wrap_ds(np.subtract.outer(circuit.s[k], circuit.s[k]), circuit.length))
    d[apart < 200.0] = np.inf
    i, j = np.unravel_index(np.argmin(d), d.shape)
    assert d[i, j] < 5.0  # the two levels cross here
    s_a, s_b = circuit.s[k[i]], circuit.s[k[j]]
    x, y, _ = circuit.to_cartesian(s_a, 0.5)
    s1, n1 = circuit.to_frenet(x, y, s_hint=s_a)
    s2, _ = circuit.to_frenet(x, y, s_hint=s_b)
    assert abs(wrap_ds(s1 - s_a, circuit.length)) < ROUND_OFF and abs(n1 - 0.5) < ROUND_OFF
    assert abs(wrap_ds(s2 - s_b, circuit.length)) < 20.0  # the same place, on the other level


@pytest.fixture(scope="module")
def generated():
    return builtin("aldenmoor")


@settings(max_examples=60, deadline=None)
@given(
    s=st.floats(-1e4, 1e4, allow_nan=False),
    u=st.floats(-1.0, 1.0, allow_nan=False),
)
@example(s=-1e-323, u=0.0)  # s / length underflows to -0.0: the wrap must still land in [0, L)
def test_round_trip_property(generated, s, u):
    c = generated
    w_left, w_right = c.widths(s)
    n = u * (w_left if u > 0 else w_right)
    x, y, _ = c.to_cartesian(s, n)
    s2, n2 = c.to_frenet(x, y)
    assert abs(wrap_ds(s2 - s, c.length)) < ROUND_OFF
    assert abs(n2 - n) < ROUND_OFF
    assert 0.0 <= s2 < c.length


@settings(max_examples=40, deadline=None)
@given(theta=st.floats(-10.0, 10.0), r=st.floats(94.0, 106.0))
def test_circle_property(circle, theta, r):
    s, n = circle.to_frenet(r * np.cos(theta), r * np.sin(theta))
    assert abs(wrap_ds(s - 100.0 * theta, circle.length)) < 1e-6
    assert abs(n - (100.0 - r)) < 1e-6
