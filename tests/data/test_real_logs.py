"""Logs as real loggers write them: channels at their own rates and with holes, a speed channel
missing, gear with holes, long-format CSVs and receive-time bursts; each built here on the
known circle of data_helpers (the car at 30 m/s on R = 98 m, laps of 2π·98/30 s)."""

from __future__ import annotations

from datetime import timedelta

import numpy as np
import pytest
from data_helpers import LAP_TIME, R_CAR, SPEED, T0, THETA0, Log, circle_log, one_line_error, write_csv
from numpy.testing import assert_allclose, assert_array_equal

from promod.data import Dataset, import_log, read_log
from promod.data.importers.grid import RawChannel, resample_channels
from promod.track import circle_circuit

CIRCLE = circle_circuit(radius=100.0, width=12.0)
LINE = 'method = "line"'


def crossing_time(k: int) -> float:
    """Log time at which lap k + 1 begins (θ = 2πk; the log starts at θ0 < 0, in lap 0)."""
    return (2 * np.pi * k - THETA0) * R_CAR / SPEED


def at_rate(log: Log, name: str, rate_hz: float) -> Log:
    """`log` with channel `name` logged at `rate_hz` instead (same signal)."""
    t, v, u = log.channels[name]
    tn = np.arange(0.0, log.duration, 1.0 / rate_hz)
    vn = np.interp(tn, t, v) if name != "Gear" else v[np.searchsorted(t, tn, side="right") - 1]
    return Log({**log.channels, name: (tn, vn, u)}, log.duration)


def drop(log: Log, name: str, t_from: float, t_to: float) -> Log:
    """`log` with channel `name`'s samples in [t_from, t_to] removed."""
    t, v, u = log.channels[name]
    keep = (t < t_from) | (t > t_to)
    return Log({**log.channels, name: (t[keep], v[keep], u)}, log.duration)


def write_rows(log: Log, path, stamps: np.ndarray | None = None):
    """A wide CSV with one row per sample of one channel (other cells empty); with `stamps`,
    each sample is stamped with the first receive time at or after it (a bursty logger)."""
    rows = []
    names = list(log.channels)
    for i, name in enumerate(names):
        t, v, _ = log.channels[name]
        tr = t if stamps is None else stamps[np.searchsorted(stamps, t - 1e-12)]
        rows += [(float(a), i, repr(float(x))) for a, x in zip(tr, v, strict=True)]
    rows.sort(key=lambda r: r[0])  # stable: a channel's samples keep their order in a burst
    lines = [",".join(["Time"] + names)]
    for stamp, i, text in rows:
        cells = [""] * len(names)
        cells[i] = text
        lines.append(",".join([(T0 + timedelta(seconds=stamp)).isoformat(timespec="microseconds")] + cells))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def write_long(log: Log, path):
    """A long-format CSV: Time, Channel, Value on each row, in time order."""
    rows = [
        (float(a), name, repr(float(x))) for name, (t, v, _) in log.channels.items() for a, x in zip(t, v, strict=True)
    ]
    rows.sort(key=lambda r: r[0])
    lines = ["Time,Channel,Value"]
    lines += [f"{(T0 + timedelta(seconds=a)).isoformat(timespec='microseconds')},{n},{x}" for a, n, x in rows]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


# ---- the grid ------------------------------------------------------------------------------


def test_each_channel_at_its_own_rate():
    fast = RawChannel("x", "X", np.arange(0.0, 20.0, 0.2), np.arange(0.0, 20.0, 0.2))
    slow = RawChannel("vx", "Speed", np.arange(0.0, 20.0, 1.0), 3.0 * np.arange(0.0, 20.0, 1.0))
    grid, v, holes = resample_channels([fast, slow], 10.0, 0.5, "f")
    assert not holes["vx"].any()  # 1 s between samples of a 1 Hz channel is no hole
    assert_allclose(v["vx"], 3.0 * grid, atol=1e-9)
    grid, v, holes = resample_channels([fast, slow], 10.0, 0.5, "f", gap_intervals=0.0)
    assert holes["vx"].sum() > 0.8 * grid.size  # the old rule: every 1 s interval is a gap


def test_bursts_are_spread_back_at_the_channel_rate():
    k = np.arange(61)  # 20 full bursts and the first sample
    t_true = 0.1 * k
    stamps = 0.3 * np.ceil(k / 3)  # received three at a time: several rows per stamp
    ch = RawChannel("ax", "A", stamps, 2.0 + 0.5 * t_true)
    grid, v, holes = resample_channels([ch], 50.0, 0.5, "f")
    assert not holes["ax"].any()
    # each sample is known to lie in (previous stamp, its stamp] on a regular 0.1 s grid: the
    # midpoint of that interval, 0.05 s early here where every sample is stamped on receipt
    assert_allclose(v["ax"], 2.0 + 0.5 * (grid + 0.05), atol=1e-9)
    _, first, _ = resample_channels([ch], 50.0, 0.5, "f", bursts="first")
    assert np.max(np.abs(first["ax"] - (2.0 + 0.5 * grid))) > 0.05  # keeping one: 0.2 s off


def test_a_repeated_sample_is_not_a_burst():
    t = np.array([0.0, 0.1, 0.1, 0.2, 0.3])
    ch = RawChannel("ax", "A", t, np.array([0.0, 1.0, 1.0, 2.0, 3.0]))
    grid, v, _ = resample_channels([ch], 10.0, 0.5, "f")
    assert_allclose(v["ax"], [0.0, 1.0, 2.0, 3.0])


def test_span_of_the_positions_and_holes_outside_a_channel():
    pos = RawChannel("x", "X", np.linspace(0.0, 10.0, 51), np.zeros(51))
    late = RawChannel("vx", "V", np.linspace(4.0, 10.0, 61), np.ones(61))
    grid, v, holes = resample_channels([pos, late], 10.0, 0.5, "f", span=("x",))
    assert grid[0] == 0.0 and grid[-1] == pytest.approx(10.0)
    assert_array_equal(holes["vx"], grid < 4.0 - 1e-9)
    assert np.all(np.isnan(v["vx"][grid < 4.0 - 1e-9]))


def test_hold_channel_own_limit():
    t = np.array([0.0, 1.0, 12.0, 13.0])
    gear = RawChannel("gear", "G", t, np.array([3.0, 4.0, 5.0, 5.0]), hold=True)
    _, v, holes = resample_channels([gear], 10.0, 1.5, "f", gap_intervals=0.0)
    assert holes["gear"].sum() == 109  # 1 s < t < 12 s
    gear = RawChannel("gear", "G", t, gear.values, hold=True, max_gap_s=30.0)  # logged on change
    _, v, holes = resample_channels([gear], 10.0, 0.5, "f", gap_intervals=0.0)
    assert not holes["gear"].any() and set(v["gear"]) == {3.0, 4.0, 5.0}


# ---- whole logs ----------------------------------------------------------------------------


def test_speed_hole_is_derived_from_the_positions(tmp_path, write_mapping):
    a = crossing_time(1) + 3.0
    log = drop(at_rate(circle_log(laps=3.4, gps_hz=5.0), "Speed", 1.0), "Speed", a, a + 40.0)
    path = write_csv(log, tmp_path / "log.csv")
    out = import_log(path, write_mapping(laps=LINE), tmp_path / "ds", track=CIRCLE)
    assert out["laps"] == 3 and out["gap_laps"] == 0 and out["derived_speed_samples"] > 40 * 49
    laps = Dataset.open(tmp_path / "ds").laps()
    for lap in laps:
        assert_allclose(lap.vx, SPEED, rtol=2e-3)  # 5 Hz chords: 30·(1 − θ²/24), θ = 0.06
    lap3 = laps[3]  # inside the hole from start to end
    assert lap3.vx_derived.all() and not lap3.gap.any()
    assert not laps[2].vx_derived[laps[2].t < 2.0].any()  # the logged speed before the hole
    assert laps[2].vx_derived[laps[2].t > 4.0].all()


def test_no_speed_channel_at_all_is_derived_everywhere(tmp_path):
    log = circle_log()
    del log.channels["Speed"]
    from data_helpers import mapping_text

    text = mapping_text(laps=LINE).replace('vx = { name = "Speed", unit = "km/h" }\n', "")
    (tmp_path / "m.toml").write_text(text)
    records = read_log(write_csv(log, tmp_path / "log.csv"), tmp_path / "m.toml", track=CIRCLE)
    assert sum(r.completed for r in records) == 3
    for r in records:
        fin = np.isfinite(r.samples["vx"])
        assert r.samples["vx_derived"][fin].all()


def test_gear_holes_are_flagged_not_interpolated(tmp_path, write_mapping):
    log = circle_log()
    t, _, u = log.channels["Gear"]
    log.channels["Gear"] = (t, np.where(np.sin(t) > 0, 4.0, 3.0), u)  # shifts every ~3 s
    for c in (15.0, 35.0, 55.0):
        log = drop(log, "Gear", c, c + 3.0)
    records = read_log(write_csv(log, tmp_path / "log.csv"), write_mapping(laps=LINE), track=CIRCLE)
    assert sum(r.completed for r in records) == 3  # positions are continuous
    gear = np.concatenate([r.samples["gear"] for r in records])
    gap = np.concatenate([r.samples["gap"] for r in records])
    assert set(gear[np.isfinite(gear)]) == {3.0, 4.0}  # held, never between
    assert_array_equal(np.isnan(gear), gap)
    assert 3 * 2.9 / 0.02 < gap.sum() < 3 * 3.2 / 0.02


def test_position_hole_drops_the_lap(tmp_path, write_mapping):
    a = crossing_time(1) + 5.0
    log = drop(drop(circle_log(), "GPS_Lat", a, a + 2.0), "GPS_Lon", a, a + 2.0)
    records = read_log(write_csv(log, tmp_path / "log.csv"), write_mapping(laps=LINE), track=CIRCLE)
    assert [r.completed for r in records] == [False, True, False, True, False]
    assert records[2].samples["gap"].sum() > 1.9 / 0.02


def test_long_format_is_pivoted(tmp_path, write_mapping):
    log = circle_log()
    wide = read_log(write_csv(log, tmp_path / "wide.csv"), write_mapping(laps=LINE), track=CIRCLE)
    text = write_mapping(laps=LINE).read_text()
    text = text.replace("[position]", '[long]\nname = "Channel"\nvalue = "Value"\n\n[position]')
    (tmp_path / "long.toml").write_text(text)
    long = read_log(write_long(log, tmp_path / "long.csv"), tmp_path / "long.toml", track=CIRCLE)
    assert len(long) == len(wide)
    for a, b in zip(wide, long, strict=True):
        assert a.completed == b.completed
        assert_allclose(a.lap_time, b.lap_time, atol=1e-9, equal_nan=True)
        for f in ("s", "n", "vx", "steer", "throttle", "gear", "gap"):
            assert_allclose(a.samples[f], b.samples[f], atol=1e-9, err_msg=f)


def test_long_format_missing_channel(tmp_path, write_mapping):
    log = circle_log()
    del log.channels["YawRate"]
    text = write_mapping(laps=LINE).read_text()
    text = text.replace("[position]", '[long]\nname = "Channel"\nvalue = "Value"\n\n[position]')
    (tmp_path / "long.toml").write_text(text)
    with one_line_error(r"long\.csv: channel 'YawRate' \(mapped to r\) has no rows in column 'Channel'"):
        read_log(write_long(log, tmp_path / "long.csv"), tmp_path / "long.toml", track=CIRCLE)


def test_receive_time_bursts(tmp_path, write_mapping, rng):
    log = circle_log()
    stamps = np.cumsum(rng.uniform(0.3, 0.7, 400)) - 0.5  # uneven receive times
    records = read_log(write_rows(log, tmp_path / "log.csv", stamps), write_mapping(laps=LINE), track=CIRCLE)
    done = [r for r in records if r.completed]
    assert len(done) == 3 and not any(r.samples["gap"].any() for r in done)
    # a sample is stamped up to 0.7 s late; spread back, the crossings keep ≈ 0.1 s
    assert_allclose([r.lap_time for r in done], LAP_TIME, atol=0.25)
    for r in done:
        assert_allclose(r.samples["vx"], SPEED, rtol=1e-9)
        assert_allclose(r.samples["n"], 2.0, atol=0.05)


def test_real_looking_log_imports_every_lap(tmp_path, write_mapping, rng):
    """The target: 1 Hz speed with 40 s holes, 5 Hz positions, gear with 3 s holes, bursty
    receive-time stamps: every lap between two crossings imports, holes flagged."""
    log = circle_log(laps=8.0, rate_hz=10.0, gps_hz=5.0)
    t, _, u = log.channels["Throttle"]
    log.channels["Throttle"] = (t, 50.0 + 40.0 * np.sin(t), u)
    log = at_rate(log, "Speed", 1.0)
    log = drop(log, "Speed", 30.0, 70.0)
    log = drop(log, "Speed", 110.0, 150.0)
    for c in (12.0, 47.0, 90.0, 131.0):
        log = drop(log, "Gear", c, c + 3.0)
    stamps = np.cumsum(rng.uniform(0.3, 0.7, 500)) - 0.5
    path = write_rows(log, tmp_path / "log.csv", stamps)
    out = import_log(path, write_mapping(laps=LINE), tmp_path / "ds", track=CIRCLE)
    assert out["laps"] == 7 and out["partial_laps"] == 2  # 8 crossings: every lap between
    assert out["gap_laps"] >= 3 and out["derived_speed_samples"] > 2 * 38 * 50
    laps = Dataset.open(tmp_path / "ds").laps(completed=True)
    assert_allclose([lap.lap_time for lap in laps], LAP_TIME, atol=0.25)
    gear = np.concatenate([lap.gear for lap in laps])
    gap = np.concatenate([lap.gap for lap in laps])
    assert_array_equal(np.isnan(gear), gap)  # gear is the only channel with gaps
    assert 4 * 2.5 / 0.02 < gap.sum() < 4 * 4.5 / 0.02
    derived = np.concatenate([lap.vx_derived for lap in laps])
    vx = np.concatenate([lap.vx for lap in laps])
    # logged, or derived from 5 Hz fixes whose times the bursts blur by up to ±0.05 s
    assert np.median(np.abs(vx / SPEED - 1.0)) < 0.002 and np.max(np.abs(vx / SPEED - 1.0)) < 0.15
    assert 2 * 36 / 0.02 < derived.sum() < 2 * 44 / 0.02
