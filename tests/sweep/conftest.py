"""Sweep fixtures: a stored target (fast, no generalization) and a local Ray cluster on loopback."""

import shutil

import pytest

from promod.errors import ModelError
from promod.sweep.throughput import bench_target, local_ray_cluster


@pytest.fixture(scope="session")
def stored_target(tmp_path_factory):
    """A target on halvorsund: the baseline line shifted by a few random offsets, saved (.npz)."""
    return bench_target(tmp_path_factory.mktemp("target"))


@pytest.fixture(scope="session")
def ray_cluster():
    """`promod.sweep.throughput.local_ray_cluster`: `ray start --head --block` on 127.0.0.1 with
    2 CPUs, in its own process group, ended at the end (never `ray stop`, which would end every
    Ray cluster of the machine); token authentication on, with a fresh random token. One for the
    session: a Ray client keeps the first token it read, so a second cluster would refuse it."""
    pytest.importorskip("ray")
    if shutil.which("ray") is None:
        pytest.skip("the ray command is not on PATH")
    try:
        with local_ray_cluster(2) as address:
            yield address
    except ModelError as exc:
        pytest.skip(str(exc))
