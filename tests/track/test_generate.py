"""The circuit generator: reproducible, in range, simple, and with a real mix of corners."""

import numpy as np
import pytest
from numpy.testing import assert_array_equal
from track_helpers import brute_force_crossings, corners, menger_curvature, straights

from promod.errors import TrackError
from promod.track import generate_circuit, validate_centerline, wrap_ds

SEEDS = [0, 7, 42, 1234, 99991]


@pytest.fixture(scope="module")
def generated():
    return {seed: generate_circuit(seed) for seed in SEEDS}


def test_same_seed_same_circuit(generated):
    again = generate_circuit(42)
    c = generated[42]
    for key in ("x", "y", "w_left", "w_right", "curvature", "cx"):
        assert_array_equal(getattr(again, key), getattr(c, key))
    assert again.name == "generated-42"
    assert generate_circuit(42, name="x").name == "x"
    assert generated[7].length != c.length


def test_lengths_and_widths_in_range(generated):
    for c in generated.values():
        assert 3000.0 <= c.length <= 7000.0
        width = c.w_left + c.w_right
        assert width.min() >= 10.0 and width.max() <= 16.0
        assert c.ds <= 1.0


def test_length_range_is_respected():
    for seed in (1, 2):
        c = generate_circuit(seed, length_range=(4500.0, 5500.0))
        assert 4500.0 <= c.length <= 5500.0
    with pytest.raises(TrackError, match="length_range"):
        generate_circuit(0, length_range=(3000.0, 2000.0))


def test_no_edge_or_line_crosses_itself(generated):
    """Independent check: every pair of segments (3 m long) by orientation tests."""
    for c in generated.values():
        k = slice(None, None, 3)
        centre = np.column_stack([c.x, c.y])[k]
        left, right = c.left_boundary[k], c.right_boundary[k]
        assert brute_force_crossings(centre) == 0
        assert brute_force_crossings(left) == 0
        assert brute_force_crossings(right) == 0
        assert brute_force_crossings(left, right) == 0


def test_separate_parts_keep_their_distance(generated):
    """Brute force: edges of parts of the lap far apart along s are ≥ 8 m apart."""
    for c in generated.values():
        k = np.arange(0, c.n_points, 4)
        pts = np.column_stack([c.x[k], c.y[k]])
        half = 0.5 * (c.w_left + c.w_right)[k]
        d = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
        along = np.abs(wrap_ds(np.subtract.outer(c.s[k], c.s[k]), c.length))
        far = along > 2.0 * d  # not neighbours on one stretch (nor the two sides of a hairpin)
        gap = d - half[:, None] - half[None, :]
        assert gap[far].min() >= 8.0


def test_radius_fits_the_car_and_the_width(generated):
    for c in generated.values():
        k = np.abs(c.curvature)
        assert 1.0 / k.max() >= 15.0 - 0.1  # cubic refit of the designed arcs: ±0.5 %
        inside = np.where(c.curvature > 0, c.w_left, c.w_right)
        assert np.all(inside + 3.0 <= 1.0 / np.maximum(k, 1e-12))
        # independent curvature from three-point circles agrees
        menger = menger_curvature(np.column_stack([c.x, c.y]))
        assert np.abs(menger).max() <= 1.0 / 15.0 * 1.01


def test_corner_mix(generated):
    """Counted from the curvature alone: hairpins, slow corners, fast sweepers, chicanes."""
    for c in generated.values():
        found = corners(c.curvature, c.ds)
        hairpins = [q for q in found if q["min_radius"] < 30.0 and abs(q["turn"]) > np.deg2rad(120)]
        slow = [q for q in found if q["min_radius"] < 60.0 and abs(q["turn"]) > np.deg2rad(60)]
        sweepers = [q for q in found if q["min_radius"] > 140.0 and abs(q["turn"]) > np.deg2rad(20)]
        assert len(hairpins) >= 1
        assert len(slow) >= 2
        assert len(sweepers) >= 2
        # a chicane: two opposite bends of ≥ 20° within 60 m of each other
        big = [q for q in found if abs(q["turn"]) > np.deg2rad(20)]
        chicane = any(
            np.sign(a["turn"]) != np.sign(b["turn"]) and 0.0 <= b["start"] - a["end"] <= 60.0
            for a, b in zip(big, big[1:], strict=False)
        )
        assert chicane
        # right and left corners; the longest straight is a real one
        assert any(q["turn"] > 0.3 for q in found) and any(q["turn"] < -0.3 for q in found)
        assert 400.0 <= max(straights(c.curvature, c.ds)) <= 1200.0
        assert len(found) >= 8


def test_both_directions_occur(generated):
    turns = [np.sum(c.curvature) * c.ds for c in generated.values()]
    assert all(abs(abs(t) - 2 * np.pi) < 0.01 for t in turns)
    many = [np.sign(np.sum(generate_circuit(s).curvature)) for s in range(10, 22)]
    assert 1.0 in many and -1.0 in many


def test_generated_circuits_pass_file_validation(generated):
    for c in generated.values():
        validate_centerline(c.name, c.x, c.y, c.w_right, c.w_left)
