"""The common grid: exact on linear signals, gaps flagged exactly where the holes are."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose, assert_array_equal

from promod.data.importers.grid import RawChannel, resample
from promod.data.importers.units import G0, to_si
from promod.errors import DataError

MAX_GAP = 0.5


@settings(max_examples=60, deadline=None)
@given(
    steps=st.lists(st.floats(0.01, 1.2), min_size=2, max_size=60),
    t0=st.floats(-5.0, 5.0),
    a=st.floats(-100, 100),
    b=st.floats(-10, 10),
)
def test_linear_channel_and_its_holes(steps, t0, a, b):
    t = t0 + np.concatenate([[0.0], np.cumsum(steps)])
    ch = RawChannel("vx", "Speed", t, a + b * t)
    grid, values, gap = resample([ch], 50.0, MAX_GAP, "log.csv", gap_intervals=0.0)
    assert grid[0] == t[0] and grid[-1] <= t[-1] + 1e-9
    assert_allclose(np.diff(grid), 0.02, atol=1e-9)
    # brute force: a grid point is a gap iff it lies strictly inside an interval > MAX_GAP
    expect = np.array(
        [any(lo < g < hi and hi - lo > MAX_GAP for lo, hi in zip(t[:-1], t[1:], strict=True)) for g in grid]
    )
    assert_array_equal(gap, expect)
    v = values["vx"]
    assert np.all(np.isnan(v[gap]))
    assert_allclose(v[~gap], a + b * grid[~gap], atol=1e-9 * (1 + abs(a) + abs(b) * 20))


def test_multi_rate_span_and_hold():
    fast = RawChannel("vx", "Speed", np.arange(0.0, 10.0, 0.01), np.ones(1000))
    slow = RawChannel("gear", "Gear", np.array([0.5, 3.0, 6.0, 8.0]), np.array([2.0, 3.0, 4.0, 5.0]), hold=True)
    grid, values, gap = resample([fast, slow], 10.0, 5.0, "log.csv")
    assert grid[0] == 0.5 and grid[-1] == pytest.approx(8.0)  # where both channels have data
    assert set(values["gear"]) == {2.0, 3.0, 4.0, 5.0}
    assert_array_equal(values["gear"][grid < 3.0 - 1e-9], 2.0)  # held, never interpolated
    assert not gap.any()


def test_nan_values_are_missing_samples_and_duplicates_keep_the_first():
    t = np.array([0.0, 0.1, 0.1, 0.2, 0.3, 0.4])
    v = np.array([0.0, np.nan, 1.0, 2.0, 7.0, 4.0])  # t = 0.1: NaN, then 1.0 (first finite)
    grid, values, _ = resample([RawChannel("ax", "A", t, v)], 10.0, 0.5, "f")
    assert_allclose(values["ax"], [0.0, 1.0, 2.0, 7.0, 4.0])


def test_channel_spans_must_overlap():
    a = RawChannel("vx", "A", np.array([0.0, 1.0]), np.zeros(2))
    b = RawChannel("vy", "B", np.array([2.0, 3.0]), np.zeros(2))
    with pytest.raises(DataError, match="time spans do not overlap"):
        resample([a, b], 10.0, 0.5, "f")


@pytest.mark.parametrize(
    ("field", "unit", "value", "si"),
    [
        ("vx", "km/h", 36.0, 10.0),
        ("vx", "mph", 10.0, 4.4704),
        ("vx", "m/s", 3.0, 3.0),
        ("psi", "deg", 180.0, np.pi),
        ("r", "deg/s", 90.0, np.pi / 2),
        ("ay", "g", 2.0, 2 * G0),
        ("ax", "m/s²", 1.5, 1.5),
        ("throttle", "%", 50.0, 0.5),
        ("throttle", "0..1", 0.3, 0.3),
        ("brake", "bar", 30.0, 0.25),
        ("lat", "rad", np.pi / 4, 45.0),
    ],
)
def test_units(field, unit, value, si):
    assert to_si(field, np.array([value]), unit, brake_max_pressure_bar=120.0)[0] == pytest.approx(si)


def test_unknown_unit():
    with pytest.raises(ValueError, match=r"unknown unit 'bar' for throttle \(pedal\); known: '0\.\.1', '%'"):
        to_si("throttle", np.ones(2), "bar")
