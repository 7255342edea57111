"""One round-trip suite for every log format: a logged car on a known circle, imported back.

Every test runs on a CSV and an MDF 4 file holding the same channels (xarray's
test_backends.py pattern); format-specific failure modes have their own tests at the end.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from data_helpers import (
    LAP_TIME,
    ORIGIN,
    R_CAR,
    RATIO,
    SPEED,
    THETA0,
    WHEELBASE,
    circle_log,
    one_line_error,
    truth,
    write_csv,
    write_mdf,
)
from numpy.testing import assert_allclose, assert_array_equal

from promod.data import Dataset, import_log, read_log
from promod.data.importers import enu_to_geodetic
from promod.track import circle_circuit, wrap_ds

FORMATS = ("csv", "mdf")
WRITERS = {"csv": write_csv, "mdf": write_mdf}
SUFFIX = {"csv": ".csv", "mdf": ".mf4"}
CIRCLE = circle_circuit(radius=100.0, width=12.0)  # s = 100·θ; the car runs at n = +2 m
LINE_SPLIT = 'method = "line"'


def crossing_time(k: int) -> float:
    """Log time at which the car crosses θ = 2πk."""
    return (2 * np.pi * k - THETA0) * R_CAR / SPEED


@pytest.fixture(params=FORMATS)
def fmt(request) -> str:
    return request.param


@pytest.fixture
def save(tmp_path, fmt):
    def save(log, name: str = "log"):
        return WRITERS[fmt](log, tmp_path / f"{name}{SUFFIX[fmt]}")

    return save


@pytest.mark.parametrize("split", ["column", "track"])
def test_import_recovers_the_circle(save, write_mapping, tmp_path, split):
    laps = 'method = "column"\ncolumn = "Lap"' if split == "column" else LINE_SPLIT
    out = import_log(save(circle_log()), write_mapping(laps=laps), tmp_path / "ds", track=CIRCLE)
    # column: a lap change is stamped at the first 20 Hz sample after the crossing
    tol = 0.051 if split == "column" else 1e-3
    assert out["laps"] == 3 and out["partial_laps"] == 2 and out["gap_laps"] == 0
    assert_allclose(out["lap_time_s"], LAP_TIME, atol=tol)
    json.dumps(out)
    data = Dataset.open(tmp_path / "ds")
    assert data.drivers == ["Test Driver"] and data.tracks == ["circle"]
    laps = data.laps()
    assert [lap.lap for lap in laps] == [0, 1, 2, 3, 4]
    assert [lap.completed for lap in laps] == [False, True, True, True, False]
    for lap in laps:
        assert_allclose(np.diff(lap.t), 0.02, atol=1e-9)  # the 50 Hz grid
        assert_allclose(lap.vx, SPEED, rtol=1e-12)  # km/h
        assert_allclose(lap.steer, RATIO * np.arctan(WHEELBASE / R_CAR), rtol=1e-12)  # deg, ×ratio
        assert_allclose(lap.ay, SPEED**2 / R_CAR, rtol=1e-12)  # g
        assert_allclose(lap.r, SPEED / R_CAR, rtol=1e-12)  # deg/s
        assert_allclose(lap.throttle - lap.brake, 0.40, atol=1e-12)  # %, bar: both 0.005·t
        assert_allclose(np.diff(lap.throttle) / np.diff(lap.t), 0.005, rtol=1e-6)
        assert_array_equal(lap.gear, 4.0)
        assert not lap.gap.any()
        # n: 10 Hz GPS interpolated on chords, sagitta (3 m)²/(8·98 m) ≈ 11 mm
        assert_allclose(lap.n, 100.0 - R_CAR, atol=0.015)
        assert lap.track_length == pytest.approx(CIRCLE.length)
    for lap in laps[1:4]:
        # t = 0 at the crossing: s = 100·θ with θ = v·t / R_CAR (s_lap(0) = 0)
        tol_t = 0.05 if split == "column" else 1e-4
        ds = wrap_ds(lap.s - 100.0 * SPEED * lap.t / R_CAR, CIRCLE.length)  # column: may wrap
        assert_allclose(ds, 0.0, atol=100 * SPEED / R_CAR * tol_t + 0.01)


def test_import_without_track_uses_distance_and_first_fix(save, write_mapping, tmp_path):
    log = circle_log()
    records = read_log(save(log), write_mapping(origin=False))
    assert [r.completed for r in records] == [False, True, True, True, False]
    first = records[0]
    assert first.samples["x"][0] == pytest.approx(0.0, abs=1e-6)  # the first fix is the origin
    # relative positions survive: the frame at the first fix is rotated by ≈ Δλ·sin φ ≈ 1e-5 rad
    x0, y0 = truth(np.array([0.0]))["x"][0], truth(np.array([0.0]))["y"][0]
    p = np.hypot(first.samples["x"] - 0.0, first.samples["y"] - 0.0)
    t_log = first.samples["t"]
    q = np.hypot(truth(t_log)["x"] - x0, truth(t_log)["y"] - y0)
    assert_allclose(p, q, atol=0.03)
    for r in records:
        assert np.isnan(r.track_length) and np.all(np.isnan(r.samples["n"]))
        s, t = r.samples["s"], r.samples["t"]
        assert_allclose(np.diff(s) / np.diff(t), SPEED, rtol=2e-3)  # distance travelled
    for r in records[1:4]:
        assert r.samples["s"][0] == pytest.approx(SPEED * r.samples["t"][0], abs=0.05)


@pytest.mark.parametrize("frame", ["xy", "latlon"])
def test_split_at_a_configured_line(save, write_mapping, tmp_path, frame):
    if frame == "xy":
        line = "line = [[90.0, 0.0], [110.0, 0.0]]"  # crosses the circle at θ = 0
    else:
        lat, lon = enu_to_geodetic(np.array([90.0, 110.0]), np.array([0.0, 0.0]), *ORIGIN)
        line = f'line = [[{lat[0]:.12f}, {lon[0]:.12f}], [{lat[1]:.12f}, {lon[1]:.12f}]]\nline_frame = "latlon"'
    records = read_log(save(circle_log()), write_mapping(laps=f"{LINE_SPLIT}\n{line}"))
    done = [r for r in records if r.completed]
    assert len(done) == 3
    assert_allclose([r.lap_time for r in done], LAP_TIME, atol=1e-3)
    assert [r.lap for r in records] == [0, 1, 2, 3, 4]


def test_sparse_multi_rate_log(save, write_mapping, tmp_path):
    # logged at 5 Hz, GPS at 2 Hz: every hole is 0.5 s, exactly the gap limit: still interpolated
    log = circle_log(rate_hz=5.0, gps_hz=2.0)
    records = read_log(save(log), write_mapping(laps=LINE_SPLIT), track=CIRCLE)
    done = [r for r in records if r.completed]
    assert len(done) == 3 and not any(r.samples["gap"].any() for r in records)
    assert_allclose([r.lap_time for r in done], LAP_TIME, atol=0.01)  # chords of 15 m
    assert_allclose(np.diff(done[0].samples["t"]), 0.02, atol=1e-9)


def test_long_dropout_is_flagged_and_the_lap_incomplete(save, write_mapping, tmp_path):
    a = 0.5 * (crossing_time(1) + crossing_time(2))  # inside lap 2
    log = circle_log().drop(a, a + 1.2)
    out = import_log(save(log), write_mapping(laps=LINE_SPLIT), tmp_path / "ds", track=CIRCLE)
    assert out["laps"] == 2 and out["gap_laps"] == 1
    lap2 = Dataset.open(tmp_path / "ds").laps(lap=2)[0]
    assert not lap2.completed and np.isnan(lap2.lap_time)
    hole = lap2.gap
    assert 1.1 / 0.02 <= hole.sum() <= 1.4 / 0.02  # the dropout plus the samples around it
    # every channel is NaN in its own hole; the 10 Hz GPS has the widest, so it spans the flag
    assert_array_equal(np.isnan(lap2.x), hole)
    assert np.any(np.isnan(lap2.vx)) and not np.any(np.isnan(lap2.vx) & ~hole)


def test_short_dropout_is_interpolated(save, write_mapping, tmp_path):
    a = 0.5 * (crossing_time(1) + crossing_time(2))
    log = circle_log().drop(a, a + 0.3)  # holes of 0.35 s (20 Hz) and 0.4 s (GPS) ≤ 0.5 s
    records = read_log(save(log), write_mapping(laps=LINE_SPLIT), track=CIRCLE)
    assert sum(r.completed for r in records) == 3
    assert not any(r.samples["gap"].any() for r in records)


def test_gap_error_mode(save, write_mapping):
    log = circle_log().drop(30.0, 31.2)
    with one_line_error(r"channel '\w+' \(\w+\) has no data for 1\.\d+ s from t = 29\.9"):
        read_log(save(log), write_mapping(on_gap="error"), track=CIRCLE)


# ---- bad input: one DataError line naming file, channel or field, and the problem -----------


def test_missing_mapped_channel(save, write_mapping, tmp_path):
    with one_line_error(r"log\.\w+: channel 'Speedo' \(mapped to vx\) not in the file"):
        import_log(save(circle_log()), write_mapping(speed="Speedo"), tmp_path / "ds")
    assert not (tmp_path / "ds").exists()


def test_channel_without_data(save, write_mapping):
    log = circle_log()
    log = log.with_values("Speed", np.full(log.channels["Speed"][0].size, np.nan))
    with one_line_error(r"channel 'Speed' \(vx\) has 0 finite values"):
        read_log(save(log), write_mapping())


def test_no_lap_found(save, write_mapping, tmp_path):
    with one_line_error(r"log\.\w+: no lap found: 1 crossings of the track's s = 0, no complete lap"):
        import_log(save(circle_log(laps=0.9)), write_mapping(laps=LINE_SPLIT), tmp_path / "ds", track=CIRCLE)
    assert not (tmp_path / "ds").exists()


def test_no_lap_found_by_column(save, write_mapping):
    with one_line_error(r"log\.\w+: no lap found: 1 lap changes in column 'Lap', no complete lap"):
        read_log(save(circle_log(laps=0.9)), write_mapping())


def test_unknown_unit(save, write_mapping):
    with one_line_error(r"mapping\.toml: channels\.vx\.unit: unknown unit 'furlong' for vx"):
        read_log(save(circle_log()), write_mapping(speed_unit="furlong"))


def test_wrong_pedal_unit(save, write_mapping):
    with one_line_error(
        r"channel 'Throttle' \(throttle\) spans 40\.\.74\.\d+ after converting from .0\.\.1., "
        r"not 0\.\.1: check its unit"
    ):
        read_log(save(circle_log()), write_mapping(throttle_unit="0..1"))


def test_duplicate_time_stamps_are_dropped(tmp_path, write_mapping):
    path = write_csv(circle_log(), tmp_path / "log.csv")
    ref = read_log(path, write_mapping(laps=LINE_SPLIT), track=CIRCLE)
    lines = path.read_text().splitlines()
    dup = lines[:500] + [lines[499]] + lines[500:]  # a repeated row (same stamp, same values)
    path.write_text("\n".join(dup) + "\n")
    again = read_log(path, write_mapping(laps=LINE_SPLIT), track=CIRCLE)
    for a, b in zip(ref, again, strict=True):
        assert_array_equal(a.samples["s"], b.samples["s"])


def test_non_monotonic_time(tmp_path, write_mapping):
    path = write_csv(circle_log(), tmp_path / "log.csv")
    lines = path.read_text().splitlines()
    lines[100], lines[101] = lines[101], lines[100]
    path.write_text("\n".join(lines) + "\n")
    with one_line_error(r"log\.csv: time channel 'Time' is not monotonic: row 100"):
        read_log(path, write_mapping())


def test_non_monotonic_mdf_time_stamps(tmp_path, write_mapping):
    log = circle_log()
    t, v, u = log.channels["Speed"]
    t = t.copy()
    t[[200, 201]] = t[[201, 200]]
    log.channels["Speed"] = (t, v, u)
    path = write_mdf(log, tmp_path / "log.mf4")
    with one_line_error(r"log\.mf4: time channel 'Speed \(time stamps\)' is not monotonic: row 201"):
        read_log(path, write_mapping())


def test_bad_iso_time_stamp(tmp_path, write_mapping):
    path = write_csv(circle_log(), tmp_path / "log.csv")
    text = path.read_text().splitlines()
    text[10] = "yesterday" + text[10][text[10].index(",") :]
    path.write_text("\n".join(text) + "\n")
    with one_line_error(r"time channel 'Time': row 9 'yesterday' is not an ISO-8601"):
        read_log(path, write_mapping())


def test_seconds_time_stamps(tmp_path, write_mapping):
    path = write_csv(circle_log(), tmp_path / "log.csv", iso=False)
    text = write_mapping(laps=LINE_SPLIT).read_text().replace('"iso8601"', '"seconds"')
    (tmp_path / "sec.toml").write_text(text)
    records = read_log(path, tmp_path / "sec.toml", track=CIRCLE)
    assert_allclose([r.lap_time for r in records if r.completed], LAP_TIME, atol=1e-3)


def test_non_numeric_cell(tmp_path, write_mapping):
    path = write_csv(circle_log(), tmp_path / "log.csv")
    path.write_text(path.read_text().replace(",108.0,", ",fast,", 1))
    with one_line_error(r"log\.csv: .*Speed.*fast|log\.csv: .*fast"):
        read_log(path, write_mapping())


def test_line_split_needs_a_track_or_a_line(save, write_mapping):
    with one_line_error(r"laps\.method = 'line' needs a track"):
        read_log(save(circle_log()), write_mapping(laps=LINE_SPLIT))


def test_existing_output_needs_overwrite(save, write_mapping, tmp_path):
    log, mapping = save(circle_log()), write_mapping()
    import_log(log, mapping, tmp_path / "ds")
    with one_line_error(r"ds: already exists; pass overwrite=True"):
        import_log(log, mapping, tmp_path / "ds")
    out = import_log(log, mapping, tmp_path / "ds", overwrite=True, meta={"driver": "B"})
    assert out["laps"] == 3 and Dataset.open(tmp_path / "ds").drivers == ["B"]


def test_unknown_format(tmp_path, write_mapping):
    path = tmp_path / "log.xyz"
    path.write_text("Time\n0\n")
    with one_line_error(r"log\.xyz: unknown log format '\.xyz'"):
        read_log(path, write_mapping())


def test_unreadable_mdf(tmp_path, write_mapping):
    path = tmp_path / "log.mf4"
    path.write_bytes(b"not an MDF file at all" * 10)
    with one_line_error(r"log\.mf4: not a readable MDF file"):
        read_log(path, write_mapping())
