"""Resampling laps on distance and time grids, against analytic signals."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from promod.data import LapData
from promod.errors import DataError


def lap(t, *, track_length=np.nan, **samples) -> LapData:
    return LapData(
        session="s",
        driver="d",
        track="k",
        vehicle="v",
        setup_id="x",
        lap=1,
        completed=False,
        lap_time=np.nan,
        track_length=track_length,
        samples={"t": t, **samples},
    )


@pytest.fixture
def irregular(rng):
    """Irregular time stamps over 0.013..10 s (gaps of 5–35 ms)."""
    return 0.013 + np.cumsum(rng.uniform(0.005, 0.035, 400))


def test_resample_time_linear_signals_are_exact(irregular):
    t = irregular
    data = lap(t, s=25.0 * t + 3.0, vx=np.full(t.size, 25.0), throttle=t / t[-1])
    out = data.resample_time(0.05)
    k = np.round(out.t / 0.05)
    assert_allclose(out.t, k * 0.05, atol=1e-12)  # aligned to multiples of dt
    assert out.t[0] >= t[0] and out.t[-1] <= t[-1] and out.t[0] - t[0] < 0.05
    assert_allclose(out.s, 25.0 * out.t + 3.0, rtol=1e-12)
    assert_allclose(out.throttle, out.t / t[-1], rtol=1e-12)
    assert_array_equal(out.vx, 25.0)
    assert np.all(np.isnan(out.ax))  # unknown stays unknown
    assert out.meta == data.meta


def test_resample_time_smooth_signal_within_interpolation_error(irregular):
    t = irregular
    out = lap(t, x=np.cos(t)).resample_time(0.02)
    h = np.max(np.diff(t))
    assert_allclose(out.x, np.cos(out.t), atol=h**2 / 8 * 1.0 + 1e-12)  # |x''| ≤ 1


def test_resample_distance_analytic(irregular):
    t = irregular
    v = 20.0 + 2.0 * t  # accelerating: s = 20 t + t², t(s) = -10 + √(100 + s)
    s = 20.0 * t + t**2
    out = lap(t, s=s, vx=v, gear=np.where(t < 5.0, 3.0, 4.0)).resample_distance(0.5)
    assert_allclose(out.s, np.round(out.s / 0.5) * 0.5, atol=1e-12)
    assert_allclose(np.diff(out.s), 0.5, atol=1e-9)
    # linear interpolation in s errs by ≤ h²/8·max|f''|: t(s) = √(100 + s) − 10 has
    # |t''| ≤ ¼·100^-3/2, v(s) = 2√(100 + s) twice that
    h = np.max(np.diff(s))
    t_exact = -10.0 + np.sqrt(100.0 + out.s)
    assert_allclose(out.t, t_exact, atol=h**2 / 8 * 0.25e-3 + 1e-12)
    assert_allclose(out.vx, 20.0 + 2.0 * t_exact, atol=h**2 / 8 * 0.5e-3 + 1e-12)
    # gear is held, never interpolated
    assert set(np.unique(out.gear)) == {3.0, 4.0}
    switch = np.flatnonzero(np.diff(out.gear))[0]
    assert out.t[switch] < 5.0 <= out.t[switch + 1] + np.max(np.diff(t))


def test_resample_distance_unwraps_with_track_length():
    t = np.arange(0.0, 8.0, 0.02)
    s = np.mod(25.0 * t + 80.0, 100.0)  # crosses s = 0 at t = 0.8 s
    data = lap(t, s=s, track_length=100.0)
    out = data.resample_distance(1.0)
    assert_allclose(out.s, np.arange(80.0, 80.0 + 25.0 * t[-1] + 1e-9, 1.0))
    assert_allclose(out.t, (out.s - 80.0) / 25.0, atol=1e-12)
    back = data.resample_time(0.1)
    assert_allclose(np.mod(back.s - (25.0 * back.t + 80.0) + 50.0, 100.0) - 50.0, 0.0, atol=1e-9)
    assert np.all((back.s >= 0) & (back.s < 100.0))


def test_resample_distance_without_track_length_refuses_wrapped_s():
    t = np.arange(0.0, 8.0, 0.02)
    with pytest.raises(DataError, match=r"s falls by 9\d\.\d m \(it wraps\?\) and the lap has no track_length"):
        lap(t, s=np.mod(25.0 * t + 80.0, 100.0)).resample_distance(1.0)


def test_resample_distance_holds_small_backward_moves():
    t = np.arange(0.0, 4.0, 0.02)
    s = 10.0 * t
    s[100:105] = s[99] - 0.05  # rolls back 5 cm for 0.1 s
    out = lap(t, s=s).resample_distance(0.5)
    assert np.all(np.diff(out.s) > 0) and np.all(np.diff(out.t) > 0)


def test_psi_is_unwrapped_before_interpolation():
    t = np.arange(0.0, 10.0, 0.1)
    psi = np.angle(np.exp(1j * 2.0 * t))  # wraps at ±π
    out = lap(t, psi=psi).resample_time(0.05)
    assert_allclose(out.psi, 2.0 * out.t, atol=1e-9)


def test_gap_flag_spreads_to_neighbouring_grid_points():
    t = np.arange(0.0, 2.0, 0.1)
    gap = np.zeros(t.size, bool)
    gap[10] = True  # the sample at t = 1.0
    out = lap(t, gap=gap).resample_time(0.025)
    flagged = out.t[out.gap]
    assert flagged.min() > 0.9 - 1e-9 and flagged.max() < 1.1 + 1e-9
    assert out.gap.sum() == 7  # 0.925 … 1.075


def test_bad_spacing():
    data = lap(np.arange(5.0), s=np.arange(5.0))
    with pytest.raises(DataError, match="dt must be > 0 s"):
        data.resample_time(0.0)
    with pytest.raises(DataError, match="ds must be > 0 m"):
        data.resample_distance(-1.0)
