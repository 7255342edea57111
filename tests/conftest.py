"""Shared fixtures: a seeded rng, a small analytic circuit, the shared real circuits, and a
JIT-less interpreter for the compiled kernels' twin tests."""

import os
import subprocess
import sys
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


@pytest.fixture(scope="session")
def interpreted():
    """`run(code, stdin=None, timeout=300) -> stdout`: Python code in a fresh interpreter with
    numba's JIT off (NUMBA_DISABLE_JIT=1), so a twin test compares a compiled kernel with its
    pure-Python self; a failing run fails the test with the tail of its stderr."""

    def run(code: str, *, stdin: str | None = None, timeout: float = 300.0) -> str:
        done = subprocess.run(
            [sys.executable, "-c", code],
            input=stdin,
            capture_output=True,
            text=True,
            env=os.environ | {"NUMBA_DISABLE_JIT": "1"},
            timeout=timeout,
            check=False,
        )
        if done.returncode != 0:
            pytest.fail(f"the JIT-less run failed:\n{done.stderr[-2000:]}")
        return done.stdout

    return run
