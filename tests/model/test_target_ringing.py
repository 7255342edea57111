"""The target's speed does not ring where a line's points crowd along it (a tight hairpin's apex)."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from promod.errors import ModelError
from promod.model.target_lines import TargetLines
from promod.model.target_trajectory import TargetTrajectory, smooth_line
from promod.promp import Basis
from promod.track import builtin

APEX = 1000.0  # m of s


@pytest.fixture(scope="module")
def crowded():
    """Four lines round a big circle with a 40 m/s speed dip at APEX, whose points crowd and
    spread along the line there as a line's do where the reference line turns tightly (Shanghai's
    T14: 0.7 m, then 2.6 m of line per 2 m of s)."""
    circuit = builtin("halvorsund")  # only its length and name matter
    length = circuit.length
    s = TargetTrajectory.grid(length)
    d = (s - APEX + length / 2) % length - length / 2
    rate = (
        1.0
        - 0.65 * np.clip(1.0 - np.abs(d + 4.0) / 8.0, 0, None)
        + 0.325 * np.clip(1.0 - np.abs(d - 8.0) / 8.0, 0, None)
    )
    sigma = np.concatenate([[0.0], np.cumsum(rate)[:-1]]) * (s[1] - s[0])  # arc length of point k
    arc = np.sum(rate) * (s[1] - s[0])
    radius = arc / (2 * np.pi)
    v = 60.0 - 40.0 * np.exp(-(((((sigma - APEX + arc / 2) % arc) - arc / 2) / 45.0) ** 2))  # smooth along the line
    dr, dv = np.array([0.0, 0.3, -0.3, 0.1]), np.array([0.0, 1.0, -1.0, 0.5])
    x = (radius + dr[:, None]) * np.cos(sigma / radius)
    y = (radius + dr[:, None]) * np.sin(sigma / radius)
    lines = TargetLines(s, length, x, y, v + dv[:, None])
    return circuit, lines, d


def _speed_error(target, lines):
    return target.mean_lines().v[0] / lines.v.mean(axis=0) - 1.0


def test_speed_follows_the_lines_near_a_crowded_apex(crowded):
    circuit, lines, d = crowded
    target = TargetTrajectory.fit_lines(lines, circuit, driver="d")
    r = np.abs(_speed_error(target, lines))
    assert r[np.abs(d) >= 100].max() < 0.005  # no ringing 100 m and more from the apex
    assert r[np.abs(d) >= 30].max() < 0.015
    assert r.max() < 0.03
    # the plain ridge fit rings: ~4 % at 100-400 m, ~10 % in the braking zone
    plain = np.abs(_speed_error(TargetTrajectory.fit_lines(lines, circuit, driver="d", smoothing=0.0), lines))
    assert plain[np.abs(d) >= 100].max() > 0.02 and plain.max() > 0.08
    # the lap time, the line and a positive definite covariance are kept
    _, dt = lines.steps()
    _, dt_fit = target.mean_lines().steps()
    assert dt_fit.sum() == pytest.approx(dt.sum(axis=1).mean(), rel=1e-4)
    m = target.mean_lines()
    radial = np.hypot(m.x[0], m.y[0]) - np.hypot(lines.x, lines.y).mean(axis=0)
    assert np.abs(radial).max() < 0.02
    np.linalg.cholesky(target.promp.cov)  # positive definite (the variance floor)


def test_smooth_line_moves_points_along_their_line_and_keeps_the_lap_time(crowded):
    circuit, lines, _ = crowded
    seg, dt = lines.steps()
    demos = np.stack([lines.x, lines.y, dt], axis=2)
    basis = Basis.with_spacing(circuit.length, 12.0)
    out = smooth_line(basis, demos, lines.s)
    assert out.shape == demos.shape and np.all(out[:, :, 2] > 0)
    assert_allclose(out[:, :, 2].sum(axis=1), dt.sum(axis=1), rtol=1e-12)
    assert_allclose(np.hypot(out[:, :, 0], out[:, :, 1]), np.hypot(lines.x, lines.y), atol=2e-3)  # on its line
    assert_allclose(smooth_line(basis, demos, lines.s, smoothing=0.0), demos, rtol=0)
    with pytest.raises(ModelError, match="smoothing"):
        smooth_line(basis, demos, lines.s, smoothing=-1.0)


def test_old_target_files_load_as_unsmoothed(crowded, tmp_path):
    import json

    circuit, lines, _ = crowded
    target = TargetTrajectory.fit_lines(lines, circuit, driver="d")
    assert target.smoothing > 0
    back = TargetTrajectory.load(target.save(tmp_path / "t.npz"))
    assert back.smoothing == target.smoothing
    with np.load(tmp_path / "t.npz") as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays["meta"]))
    del meta["smoothing"]  # a file saved before the smoothing existed
    arrays["meta"] = np.array(json.dumps(meta))
    np.savez(tmp_path / "old.npz", **arrays)
    old = TargetTrajectory.load(tmp_path / "old.npz")
    assert old.smoothing == 0.0
    assert_allclose(old.promp.mean, target.promp.mean, rtol=0)
