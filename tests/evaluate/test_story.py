"""The story figures of the main job render from small synthetic inputs (the demo itself is slow)."""

import numpy as np
import pytest
from test_corner_feedback import INFO, _lap

from promod.adapt import Corner, MeanTrajectory, TrackInfo
from promod.evaluate.corner_feedback import corner_feedback, delta_time
from promod.evaluate.story import (
    adapted_corners,
    corner_change_figure,
    corner_delta_figure,
    delta_time_figure,
    lap_time_boxes,
    progress_figure,
)
from promod.vehicle import load_preset


def _png_ok(fig, tmp_path, name):
    p = tmp_path / f"{name}.png"
    fig.savefig(p, dpi=40)
    assert p.stat().st_size > 1000


def test_progress_boxes_delta_and_corner_figures(tmp_path):
    warm = [
        {"envelope_fraction": f, "completed": ok, "lap_time_s": t}
        for f, ok, t in ((0.85, True, 85.0), (0.88, False, None), (0.85, True, 84.8))
    ]
    its = [
        {"i": 0, "completed": False, "distance_m": 600.0, "lap_time_s": None, "observations": [{"kind": "line"}]},
        {"i": 1, "completed": True, "distance_m": 1000.0, "lap_time_s": 84.0, "observations": [{"kind": "scaling"}]},
    ]
    _png_ok(progress_figure(warm, its, 1000.0), tmp_path, "progress")
    _png_ok(lap_time_boxes([("a", [81.0, 81.2]), ("b", []), ("c", [82.0, 82.1, 82.3])], 82.1), tmp_path, "boxes")
    fast, slow = _lap(), _lap(slow_in_t1=5.0)
    s = np.arange(0.0, 1000.0, 5.0)
    d = delta_time(slow, fast, 1000.0, s)
    _png_ok(
        delta_time_figure(s, d, INFO, speed=np.full(s.shape, 40.0), speed_ref=np.full(s.shape, 41.0)), tmp_path, "delta"
    )
    _png_ok(corner_delta_figure(corner_feedback(slow, fast, INFO, load_preset("av21"))), tmp_path, "corners")


def _tau(circle, n, v):
    s = np.arange(0.0, circle.length, 2.0)
    x, y, _ = circle.to_cartesian(s, n)
    z = np.zeros_like(s)
    return MeanTrajectory(s, x, y, n, v, 2.0 / v, z + 0.01, circle.length)


@pytest.mark.parametrize("apex", [100.0, 2.0])  # the second window crosses the start line
def test_corner_change_figure_finds_and_draws_the_changed_corner(circle, tmp_path, apex):
    s = np.arange(0.0, circle.length, 2.0)
    u = (s - apex + 0.5 * circle.length) % circle.length - 0.5 * circle.length
    bump = np.exp(-((u / 20.0) ** 2))
    prior, post = _tau(circle, 0.0 * s, 40.0 + 0.0 * s), _tau(circle, 1.5 * bump, 40.0 - 3.0 * bump)
    c = Corner(
        0,
        (apex - 60.0) % circle.length,
        (apex - 20.0) % circle.length,
        apex,
        (apex + 30.0) % circle.length,
        (apex + 200.0) % circle.length,
        1,
        45.0,
        30.0,
    )
    info = TrackInfo((c,), circle.length)
    assert adapted_corners(prior, post, info) == [0]
    assert adapted_corners(prior, prior, info) == []
    t = np.arange(0.0, 15.7, 0.02)
    s_tr = np.mod(40.0 * t, circle.length)
    x, y, _ = circle.to_cartesian(s_tr, 0.5 + 0.0 * s_tr)
    trace = {"s": s_tr, "x": x, "y": y, "speed": 40.0 + 0.0 * s_tr}
    _png_ok(corner_change_figure(circle, prior, post, info, 0, before=trace, after=trace), tmp_path, "change")
