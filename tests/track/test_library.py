"""The built-in circuit library, track specs and the summary behind `promod track info`."""

import re

import numpy as np
import pytest
from track_helpers import brute_force_crossings

from promod.errors import TrackError
from promod.track import (
    BUILTIN_CIRCUITS,
    builtin,
    builtin_names,
    generate_circuit,
    load_track,
    save_csv,
    track_info,
    validate_centerline,
)

INFO_KEYS = {"name", "length_m", "n_points", "min_width_m", "max_width_m", "max_abs_curvature"}


def test_library_names_and_seeds():
    names = builtin_names()
    assert len(names) >= 12 and names == list(BUILTIN_CIRCUITS)
    assert all(re.fullmatch(r"[a-z]+", n) for n in names)
    assert len(set(BUILTIN_CIRCUITS.values())) == len(names)
    with pytest.raises(TypeError):
        BUILTIN_CIRCUITS["new"] = 1  # read-only mapping


def test_every_builtin_builds_and_is_valid(builtin_circuits):
    lengths = []
    for name, c in builtin_circuits.items():
        assert c.name == name
        assert 3000.0 <= c.length <= 7000.0
        width = c.w_left + c.w_right
        assert 10.0 <= width.min() and width.max() <= 16.0
        assert 1.0 / np.abs(c.curvature).max() >= 14.9
        validate_centerline(name, c.x, c.y, c.w_right, c.w_left)
        left, right = c.left_boundary[::4], c.right_boundary[::4]
        assert brute_force_crossings(left) == brute_force_crossings(right) == 0
        assert brute_force_crossings(left, right) == 0
        lengths.append(c.length)
    assert np.ptp(lengths) > 1000.0  # a spread of short and long laps
    directions = {np.sign(np.sum(c.curvature)) for c in builtin_circuits.values()}
    assert directions == {-1.0, 1.0}


def test_builtin_is_reproducible_and_cached(builtin_circuits):
    c = builtin("aldenmoor")
    assert c is builtin("aldenmoor")
    fresh = generate_circuit(BUILTIN_CIRCUITS["aldenmoor"], name="aldenmoor")
    np.testing.assert_array_equal(fresh.x, c.x)
    np.testing.assert_array_equal(fresh.w_left, c.w_left)


def test_unknown_builtin_lists_the_names():
    with pytest.raises(TrackError, match=r"no built-in circuit 'monza'; built-in circuits: aldenm"):
        builtin("monza")


def test_load_track_resolves_names_and_paths(tmp_path, circle):
    assert load_track("corvaine") is builtin("corvaine")
    path = save_csv(circle, tmp_path / "ring.csv")
    ring = load_track(str(path))
    assert ring.name == "ring" and ring.length == pytest.approx(circle.length, abs=1e-3)
    assert load_track(path).name == "ring"  # a Path works too
    with pytest.raises(
        TrackError,
        match=r"^'nowhere\.csv' is neither a built-in circuit nor an existing CSV file; "
        r"built-in circuits: aldenmoor, .*ostravel$",
    ):
        load_track("nowhere.csv")


def test_load_track_reports_file_errors(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("# x_m,y_m,w_tr_right_m,w_tr_left_m\n1,2,3\n")
    with pytest.raises(TrackError, match=r"bad\.csv line 2: expected 4"):
        load_track(str(bad))


def test_track_info(circle, builtin_circuits):
    info = track_info(circle)
    assert set(info) == INFO_KEYS
    assert info["name"] == "circle" and info["n_points"] == circle.n_points
    assert info["length_m"] == pytest.approx(2 * np.pi * 100.0, abs=1e-3)
    assert info["min_width_m"] == pytest.approx(12.0) and info["max_width_m"] == pytest.approx(12.0)
    assert info["max_abs_curvature"] == pytest.approx(0.01, rel=1e-4)
    for c in builtin_circuits.values():
        info = track_info(c)
        assert type(info["length_m"]) is float and type(info["n_points"]) is int
        assert 10.0 <= info["min_width_m"] <= info["max_width_m"] <= 16.0
