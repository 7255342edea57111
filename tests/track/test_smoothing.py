"""The tube smoother of survey centrelines."""

import numpy as np
from numpy.testing import assert_allclose

from promod.track import from_centerline
from promod.track.smoothing import chord_parameter, smooth_closed_line


def noisy_circle(rng, radius=60.0, spacing=5.0, sigma=0.15):
    k = int(2 * np.pi * radius / spacing)
    th = np.linspace(0.0, 2 * np.pi, k, endpoint=False)
    pts = radius * np.column_stack([np.cos(th), np.sin(th)])
    return pts + rng.normal(0.0, sigma, pts.shape)


def test_chord_parameter():
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    assert_allclose(chord_parameter(square), [0.0, 1.0, 2.0, 3.0, 4.0])


def test_smoother_stays_in_its_tube(rng):
    pts = noisy_circle(rng)
    for tol in (0.3, 0.5, 1.0):
        line, dev = smooth_closed_line(pts, tolerance=tol)
        assert dev.max() <= 1.05 * tol + 1e-12
        assert line.shape == (int(np.ceil(chord_parameter(pts)[-1])), 2)
    # a tube narrower than the noise is only approached (8 reweighting rounds)
    _, dev = smooth_closed_line(pts, tolerance=0.1)
    assert dev.max() <= 1.25 * 0.1


def test_smoother_removes_noise_not_the_circle(rng):
    """Noise of 0.15 m on points 5 m apart: the interpolating spline's curvature is off by up to
    ±100 %; the smoothed line's by 25 % at most (ℓ = 5 m damps wavelengths below ~30 m)."""
    pts = noisy_circle(rng)
    w = np.full(pts.shape[0], 4.0)
    rough = from_centerline("rough", pts[:, 0], pts[:, 1], w, w, smoothing=0.0)
    smooth = from_centerline("smooth", pts[:, 0], pts[:, 1], w, w, smoothing=0.5)
    assert np.std(rough.curvature) > 5 * np.std(smooth.curvature)
    assert np.abs(rough.curvature - 1 / 60.0).max() > 0.5 / 60.0
    assert_allclose(smooth.curvature, 1 / 60.0, rtol=0.25)
    assert_allclose(np.hypot(smooth.x, smooth.y), 60.0, atol=0.3)  # radius kept (no shrink)


def test_smooth_input_is_kept(circle):
    """A smooth line moves by far less than the tube (steady arcs are not penalised)."""
    x, y = circle.x[::5], circle.y[::5]
    w = np.full(x.size, 6.0)
    again = from_centerline("again", x, y, w, w, smoothing=0.5)
    assert_allclose(np.hypot(again.x, again.y), 100.0, atol=1e-3)
