"""Sweep throughput: laps per second on a local pool and on a Ray cluster, and the 1→2 speed-up.

Behind `promod bench` (pool; Ray too outside --quick) and `benchmarks/sweep_throughput.py`.
"""

from __future__ import annotations

import os
import secrets
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from promod.errors import ConfigError, ModelError
from promod.sweep.engine import run_sweep, start_ray_workers, sweep_tasks
from promod.sweep.runner import SetupTask
from promod.sweep.setups import SetupSpec, SweepSetups

__all__ = ["bench_target", "local_ray_cluster", "sweep_throughput"]

TRACK = "halvorsund"


def bench_target(directory: Path, track: str = TRACK) -> Path:
    """A stored target on `track`: the baseline line with a few sideways shifts, 93 % of its speed."""
    from promod.gym import baseline_target
    from promod.model.target_lines import TargetLines
    from promod.model.target_trajectory import TargetTrajectory
    from promod.track.library import load_track
    from promod.vehicle import SingleTrack, load_preset

    circuit = load_track(track)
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
    return TargetTrajectory.fit_lines(lines, circuit, driver="bench").save(Path(directory) / "target.npz")


def _tasks(target: Path, setups: int, laps: int, seed: int) -> list[SetupTask]:
    grid = SweepSetups(
        tuple(
            SetupSpec(f"downforce_scale={d:g}", "av21", {"downforce_scale": float(d)})
            for d in np.linspace(0.8, 1.2, setups)
        ),
        ("downforce_scale",),
    )
    return sweep_tasks(grid, model=None, track=TRACK, laps=laps, target=target, seed=seed)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextmanager
def local_ray_cluster(num_cpus: int = 2, *, timeout: float = 180.0) -> Iterator[str]:
    """A one-node Ray cluster on 127.0.0.1 (`ray start --head --block`, no dashboard) for the block.

    Token authentication stays on (a fresh random token in a temporary file, also given to this
    process through RAY_AUTH_TOKEN_PATH). The cluster runs in its own process group, ended at the
    end; `ray stop` is not used, as it would end every Ray cluster on the machine.
    """
    ray_bin = shutil.which("ray")
    if ray_bin is None:
        raise ConfigError("the ray command is not on PATH: pip install ray")
    tmp = Path(tempfile.mkdtemp(prefix="promod-ray-"))
    token = tmp / "token"
    token.write_text(secrets.token_hex(32))
    env = dict(os.environ, RAY_AUTH_TOKEN_PATH=str(token), RAY_USAGE_STATS_ENABLED="0")
    address = f"127.0.0.1:{_free_port()}"
    temp_dir = f"/tmp/promod-ray-{secrets.token_hex(3)}"
    cmd = [
        ray_bin,
        "start",
        "--head",
        "--block",
        f"--port={address.split(':')[1]}",
        f"--num-cpus={num_cpus}",
        "--include-dashboard=false",
        "--node-ip-address=127.0.0.1",
        "--disable-usage-stats",
        f"--temp-dir={temp_dir}",
    ]
    old = os.environ.get("RAY_AUTH_TOKEN_PATH")
    os.environ["RAY_AUTH_TOKEN_PATH"] = str(token)
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + timeout
        while (
            subprocess.run(
                [ray_bin, "status", "--address", address], env=env, capture_output=True, timeout=60, check=False
            ).returncode
            != 0
        ):
            if proc.poll() is not None or time.monotonic() > deadline:
                raise ModelError(f"ray start --head did not come up on {address}; see `ray start --head` on its own")
            time.sleep(2.0)
        yield address
    finally:
        try:
            os.killpg(proc.pid, signal.SIGTERM)
            proc.wait(timeout=60)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        shutil.rmtree(temp_dir, ignore_errors=True)
        shutil.rmtree(tmp, ignore_errors=True)
        if old is None:
            os.environ.pop("RAY_AUTH_TOKEN_PATH", None)
        else:
            os.environ["RAY_AUTH_TOKEN_PATH"] = old


def _cpu_ticks() -> tuple[int, dict[int, int], set[int]]:
    """The machine's busy CPU ticks; each process's ticks (its own and its reaped children's);
    the pids of this process and its descendants (pool workers, a local Ray cluster it started,
    with the processes of its group). Zero and empty where there is no /proc."""
    try:
        with open("/proc/stat", encoding="ascii") as fh:
            user, nice, system, _idle, _iowait, irq, softirq = (int(v) for v in fh.readline().split()[1:8])
    except OSError:
        return 0, {}, set()
    ticks, parent, group = {}, {}, {}
    for name in os.listdir("/proc"):
        if not name.isdigit():
            continue
        try:
            with open(f"/proc/{name}/stat", encoding="ascii", errors="replace") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
        except OSError:  # ended meanwhile
            continue
        pid = int(name)
        parent[pid], group[pid], ticks[pid] = int(fields[1]), int(fields[2]), sum(int(v) for v in fields[11:15])
    ours, grew = {os.getpid()}, True
    while grew:
        more = {pid for pid, pp in parent.items() if pp in ours} - ours
        ours |= more
        grew = bool(more)
    # a Ray cluster's daemons leave their parent but keep the process group it was started in
    groups = {group[pid] for pid in ours if pid in group} - {os.getpgrp()}
    ours |= {pid for pid, g in group.items() if g in groups}
    return user + nice + system + irq + softirq, ticks, ours


def _other_cores(before: tuple[int, dict[int, int], set[int]], seconds: float) -> float | None:
    """Cores that processes other than this one and its descendants used since `before`: the
    machine's busy time less ours (a pool worker that ended is in our reaped ticks; one of ours
    that ended unreaped meanwhile, as Ray's auto-reaped workers, counts as another's)."""
    busy, ticks, ours = _cpu_ticks()
    if not before[1] or not ticks or seconds <= 0:
        return None
    mine = sum(t - before[1].get(pid, 0) for pid, t in ticks.items() if pid in ours)
    return max(0.0, (busy - before[0] - mine) / os.sysconf("SC_CLK_TCK") / seconds)


def sweep_throughput(
    *, workers: Sequence[int] = (1, 2), address: str | None = None, setups: int = 4, laps: int = 2, seed: int = 0
) -> dict[str, Any]:
    """Laps per second of one sweep at each worker count, and the speed-up from the first to the last.

    With `address`, on that Ray cluster (tasks in flight = workers), else on the local pool.
    `other_load_cores` says, per worker count, how many cores other processes of the machine
    used meanwhile (None without /proc): a speed-up is only what the cores left allowed.

    The sweep is a grid of `setups` downforce levels on halvorsund, `laps` laps each, driven on a
    stored target (the baseline line, no generalization), so the figure is the sweep's own cost: a
    worker fitting nothing but driving. Before each Ray sweep `engine.start_ray_workers` brings up
    its `w` workers in the same job, each warmed by a short setup (a Ray job's first task on a
    worker imports promod and torch, ~5 s); pool workers are forked (cheap) within the time.
    """
    tmp = Path(tempfile.mkdtemp(prefix="promod-sweep-bench-"))
    try:
        target = bench_target(tmp)
        tasks = _tasks(target, setups, laps, seed)
        rates: dict[str, float] = {}
        others: dict[str, float | None] = {}
        ray = None
        if address is not None:
            import ray

            ray.init(address=address, log_to_driver=False, logging_level="ERROR")
        try:
            for w in workers:
                if ray is not None:  # w workers of this job up, each warmed by a short setup
                    start_ray_workers(address, w, _tasks(target, 1, 1, seed + 1000)[0])
                before = _cpu_ticks()
                res = run_sweep(tasks, tmp / f"run{w}", address=address, workers=w, plots=False)
                rates[str(w)] = res["laps_driven"] / res["wall_s"]
                others[str(w)] = _other_cores(before, res["wall_s"])
        finally:
            if ray is not None:
                ray.shutdown()
        first, last = str(workers[0]), str(workers[-1])
        return {
            "engine": "ray" if address else "pool",
            "setups": setups,
            "laps_per_setup": laps,
            "laps_per_s": rates,
            "speedup": rates[last] / rates[first],
            "other_load_cores": others,
        }
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
