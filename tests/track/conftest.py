"""Fixtures for the track tests: every real circuit loaded once, every built-in circuit."""

import warnings
from pathlib import Path

import pytest

from promod.track import TrackWarning, builtin, builtin_names, load_csv

GRTO_TRACKS = Path(__file__).resolve().parents[2].parent / "shared/tracks/tumftm_grto/inputs/tracks"


@pytest.fixture(scope="session")
def track_files(shared_tracks) -> list[Path]:
    """The 23 TUMFTM circuits plus the few of tumftm_grto (skips without ../shared)."""
    return list(shared_tracks) + sorted(GRTO_TRACKS.glob("*.csv"))


@pytest.fixture(scope="session")
def real_circuits(track_files) -> dict:
    """name -> Circuit, loaded with the default smoothing (narrowing warnings are expected)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TrackWarning)
        return {p.stem: load_csv(p) for p in track_files}


@pytest.fixture(scope="session")
def builtin_circuits() -> dict:
    return {name: builtin(name) for name in builtin_names()}
