"""Shared fixtures: a seeded rng, a small analytic circuit, and the shared real circuits."""

from pathlib import Path

import numpy as np
import pytest

from promod.track import circle_circuit

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
SHARED_TRACKS = SHARED / "tracks" / "tumftm" / "tracks"
SHARED_RACELINES = SHARED / "tracks" / "tumftm" / "racelines"


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261214)


@pytest.fixture(scope="session")
def circle():
    """Counter-clockwise circle, R = 100 m, 12 m wide: s = R·θ, n = R - r."""
    return circle_circuit(radius=100.0, width=12.0)


@pytest.fixture(scope="session")
def shared_tracks() -> list[Path]:
    """The 23 real TUMFTM circuits in ../shared; skips cleanly when ../shared is absent."""
    if not SHARED_TRACKS.is_dir():
        pytest.skip("../shared/tracks is not available")
    return sorted(SHARED_TRACKS.glob("*.csv"))
