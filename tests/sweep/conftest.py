"""Sweep fixtures: a stored target (fast, no generalization) and a local Ray cluster on loopback."""

import os
import secrets
import shutil
import signal
import socket
import subprocess
import time

import numpy as np
import pytest

from promod.gym import baseline_target
from promod.model.target_lines import TargetLines
from promod.model.target_trajectory import TargetTrajectory
from promod.track import builtin
from promod.vehicle import SingleTrack, load_preset

TRACK = "halvorsund"


@pytest.fixture(scope="session")
def stored_target(tmp_path_factory):
    """A target on halvorsund: the baseline line shifted by a few random offsets, saved (.npz)."""
    circuit = builtin(TRACK)
    fixed = baseline_target(SingleTrack(load_preset("av21")), circuit)
    gen = np.random.default_rng(5)
    shift = gen.normal(0.0, 0.3, (6, 1))
    _, _, psi = circuit.to_cartesian(fixed.s, np.zeros_like(fixed.s))
    lines = TargetLines(
        fixed.s,
        fixed.length,
        fixed.x - shift * np.sin(psi),
        fixed.y + shift * np.cos(psi),
        0.93 * fixed.v * (1.0 + 0.01 * gen.normal(size=(6, 1))),
    )
    target = TargetTrajectory.fit_lines(lines, circuit, driver="test")
    return target.save(tmp_path_factory.mktemp("target") / "target.npz")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def ray_cluster(tmp_path_factory):
    """`ray start --head --block` on 127.0.0.1 with 2 CPUs (no dashboard), in its own process
    group; the group is ended at the end whatever happens (no `ray stop`: that would end every
    Ray cluster of the machine, not just this one).

    Token authentication stays on: the token is a fresh random one in a temporary file, given to
    the cluster and to this test process through RAY_AUTH_TOKEN_PATH.
    """
    pytest.importorskip("ray")
    ray_bin = shutil.which("ray")
    if ray_bin is None:
        pytest.skip("the ray command is not on PATH")
    tmp = tmp_path_factory.mktemp("ray")
    token = tmp / "token"
    token.write_text(secrets.token_hex(32))
    env = dict(os.environ, RAY_AUTH_TOKEN_PATH=str(token), RAY_USAGE_STATS_ENABLED="0")
    port = _free_port()
    address = f"127.0.0.1:{port}"
    temp_dir = f"/tmp/promod-ray-{secrets.token_hex(3)}"  # short: Ray's socket paths have a length limit
    start = [
        ray_bin,
        "start",
        "--head",
        "--block",
        f"--port={port}",
        "--num-cpus=2",
        "--include-dashboard=false",
        "--node-ip-address=127.0.0.1",
        "--disable-usage-stats",
        f"--temp-dir={temp_dir}",
    ]
    old = os.environ.get("RAY_AUTH_TOKEN_PATH")
    os.environ["RAY_AUTH_TOKEN_PATH"] = str(token)
    proc = subprocess.Popen(
        start, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    try:
        deadline = time.monotonic() + 180.0
        while True:
            status = subprocess.run(
                [ray_bin, "status", "--address", address], env=env, capture_output=True, timeout=60, check=False
            )
            if status.returncode == 0:
                break
            if proc.poll() is not None or time.monotonic() > deadline:
                pytest.skip(f"ray start --head did not come up on {address}")
            time.sleep(2.0)
        yield address
    finally:
        try:
            os.killpg(proc.pid, signal.SIGTERM)  # ray start --block ends the processes it started
            proc.wait(timeout=60)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        shutil.rmtree(temp_dir, ignore_errors=True)
        if old is None:
            os.environ.pop("RAY_AUTH_TOKEN_PATH", None)
        else:
            os.environ["RAY_AUTH_TOKEN_PATH"] = old
