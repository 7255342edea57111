"""`run_sweep`: every setup of a sweep on a local process pool or a Ray cluster, resumably.

Each setup's rows are kept as soon as it finishes, so an interrupted sweep keeps what it did
and a rerun skips the setups already done.
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing
import os
import sys
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from promod._io import atomic_file, write_json
from promod.errors import ConfigError, PromodError
from promod.model.library import resolve_model
from promod.sweep.runner import SetupTask, corners_of, run_setup
from promod.sweep.setups import SweepSetups, effective_value
from promod.track.library import load_track

__all__ = ["RAY_TASK_OPTIONS", "RESULTS_FILE", "read_results", "run_sweep", "start_ray_workers", "sweep_tasks"]

RESULTS_FILE = "results.parquet"
PARTS_DIR = "parts"
FORMAT, FORMAT_VERSION = "promod.sweep", 1

_PART_SCHEMA = pa.schema(
    [
        ("setup", pa.string()),
        ("parameters", pa.string()),
        ("lap", pa.int32()),
        ("completed", pa.bool_()),
        ("lap_time_s", pa.float64()),
        ("failure", pa.string()),
        ("corner_min_speed_mps", pa.list_(pa.float64())),
    ]
)


def _digest(path: Path) -> str:
    """Hash of what a source's results depend on: a file's bytes, a directory's manifest files."""
    h = hashlib.sha256()
    files = [path] if path.is_file() else sorted(p for p in path.glob("*.json") if p.is_file())
    for f in files:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    if path.is_dir() and (path / "target.npz").is_file():
        h.update((path / "target.npz").read_bytes())
    return h.hexdigest()[:16]


def sweep_tasks(
    setups: SweepSetups,
    *,
    model: str | None,
    track: str,
    laps: int,
    adapt: int = 0,
    seed: int = 0,
    demos: str | os.PathLike[str] | None = None,
    target: str | os.PathLike[str] | None = None,
    samples: int = 32,
) -> list[SetupTask]:
    """The tasks of a sweep, in the file's order (the model resolved to its path).

    The target comes from `target` (a stored one), else `demos`, else track generalization.
    """
    if laps < 1:
        raise ConfigError(f"--laps must be ≥ 1, got {laps}")
    if adapt < 0:
        raise ConfigError(f"--adapt must be ≥ 0, got {adapt}")
    if demos is not None and target is not None:
        raise ConfigError("--demos and --target both give the target: pass one")
    path = str(resolve_model(model))
    load_track(track)  # a bad track fails here, once, not in every worker
    source = None if (demos or target) is None else Path(demos or target).resolve()
    if source is not None and not source.exists():
        raise ConfigError(f"{'--demos' if demos else '--target'} {source}: no such file or directory")
    digest = "" if source is None else _digest(source)
    demo = None if demos is None else str(source)
    stored = None if target is None else str(source)
    return [
        SetupTask(i, s, path, track, laps, adapt, seed, demo, samples, stored, digest)
        for i, s in enumerate(setups.setups)
    ]


def _part_path(out: Path, task: SetupTask) -> Path:
    return out / PARTS_DIR / f"{task.key}.parquet"


def _write_part(out: Path, task: SetupTask, res: dict[str, Any]) -> None:
    rows = res["rows"]
    n = len(rows["lap"])
    table = pa.table(
        {"setup": [task.setup.name] * n, "parameters": [json.dumps(task.setup.parameters, sort_keys=True)] * n, **rows},
        schema=_PART_SCHEMA,
    )
    meta = {"key": task.key, "wall_s": res["wall_s"], "drive_s": res["drive_s"]}
    table = table.replace_schema_metadata({b"promod.sweep": json.dumps(meta).encode()})
    with atomic_file(_part_path(out, task), "wb") as fh:
        pq.write_table(table, fh)


#: Every worker computes on one thread: BLAS sums in a fixed order, so a setup's numbers do not
#: depend on the engine (pool, Ray, this process) or on how many threads a machine would give it.
ONE_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@contextmanager
def _environment(values: dict[str, str]):
    """`os.environ` with `values` set for the block (spawned workers inherit it), then restored."""
    old = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


_BLAS_THREAD_CALLS = (
    ("openblas_set_num_threads", "openblas_get_num_threads"),
    ("scipy_openblas_set_num_threads64_", "scipy_openblas_get_num_threads64_"),
    ("openblas_set_num_threads64_", "openblas_get_num_threads64_"),
)


def _blas_calls() -> list[tuple[Any, Any]]:
    """(set, get) thread-count functions of the OpenBLAS libraries loaded here (Linux; else none)."""
    import ctypes

    try:
        with open("/proc/self/maps", encoding="utf-8") as fh:
            paths = sorted({ln.split()[-1] for ln in fh if "openblas" in ln.lower() and "/" in ln})
    except OSError:
        return []
    calls = []
    for path in paths:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        calls += [(getattr(lib, s), getattr(lib, g)) for s, g in _BLAS_THREAD_CALLS if hasattr(lib, s)]
    return calls


@contextmanager
def _one_blas_thread():
    """This process's BLAS on one thread for the block (as in every worker), then as it was."""
    calls = _blas_calls()
    old = [get() for _, get in calls]
    for set_, _ in calls:
        set_(1)
    try:
        yield
    finally:
        for (set_, _), n in zip(calls, old, strict=True):
            set_(n)


def _worker_init() -> None:
    """A forked pool worker on one thread: its BLAS, and torch's pool (the parent imported torch
    before ONE_THREAD was set, so a fork inherits the parent's thread count)."""
    for set_, _ in _blas_calls():
        set_(1)
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(1)


#: How every sweep task runs on Ray: one CPU, one retry, one thread. `start_ray_workers` uses the
#: same runtime environment, so the workers it starts are those the sweep's tasks run on.
RAY_TASK_OPTIONS: dict[str, Any] = {"num_cpus": 1, "max_retries": 1, "runtime_env": {"env_vars": ONE_THREAD}}


def _connect_ray(address: str):
    """`ray`, connected to `address` (a ConfigError naming the way out otherwise); and whether
    this call connected (then the caller disconnects)."""
    try:
        import ray
    except ImportError:
        raise ConfigError("--address needs Ray: pip install ray") from None
    if ray.is_initialized():
        return ray, False
    try:
        ray.init(address=address, log_to_driver=False, logging_level="ERROR")
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise ConfigError(
            f"--address {address}: cannot connect to a Ray cluster ({exc}); start one with "
            "`ray start --head` or check the address"
        ) from None
    return ray, True


class _Rendezvous:
    """Counts the distinct worker processes that arrived (a Ray actor in `start_ray_workers`)."""

    def __init__(self) -> None:
        self.pids: set[int] = set()

    def arrive(self, pid: int) -> int:
        self.pids.add(pid)
        return len(self.pids)

    def count(self) -> int:
        return len(self.pids)


def _ready_worker(task: SetupTask, rendezvous, n: int, deadline: float) -> int:
    """Run `task` (imports promod, loads the model, circuit and target, maps the compiled
    kernels), then hold this worker until `n` workers have done so; its pid."""
    import ray

    run_setup(task)
    ray.get(rendezvous.arrive.remote(os.getpid()))
    while ray.get(rendezvous.count.remote()) < n and time.time() < deadline:
        time.sleep(0.02)
    return os.getpid()


def start_ray_workers(address: str, n: int, task: SetupTask, *, timeout: float = 300.0) -> list[int]:
    """Start `n` sweep workers on the Ray cluster at `address` and warm each with `task`; their pids.

    A Ray job's workers are started on its first tasks, and a worker's first setup pays for
    importing promod and torch and loading the model (~5 s here). Warming them with a sweep of a
    few short setups does not make sure that each worker ran one: the first worker may run them
    all while the second still starts, which then starts inside the next sweep's time. Here each
    warming task waits, after its setup, until `n` distinct workers have run theirs, so the `n`
    workers the next sweep of this job runs on are up and warm. Call it connected to the cluster
    (`ray.init`) and keep the connection for the sweep: workers belong to the job.

    Raises
    ------
    ConfigError
        More workers than the cluster has CPUs, or fewer than `n` up within `timeout` s (a
        cluster whose CPUs are busy).
    """
    ray, _ = _connect_ray(address)
    cpus = int(ray.cluster_resources().get("CPU", 0))
    if n > cpus:  # a waiting task lends its CPU back: more workers would start than can run at once
        raise ConfigError(f"Ray cluster {address} has {cpus} CPUs: it cannot run {n} sweep workers at once")
    deadline = time.time() + timeout
    rendezvous = ray.remote(num_cpus=0)(_Rendezvous).remote()
    try:
        ready = ray.remote(**RAY_TASK_OPTIONS)(_ready_worker)
        pids = ray.get([ready.remote(task, rendezvous, n, deadline) for _ in range(n)], timeout=timeout + 60)
    except ray.exceptions.GetTimeoutError:
        pids = []
    except ray.exceptions.RayTaskError as exc:  # the setup's own error: its one line
        if isinstance(exc.cause, PromodError):
            raise exc.cause from None
        raise
    finally:
        ray.kill(rendezvous)
    if len(set(pids)) < n:
        raise ConfigError(
            f"Ray cluster {address}: {len(set(pids))} of {n} sweep workers came up in {timeout:.0f} s; "
            "give the cluster more CPUs or ask for fewer workers"
        )
    return pids


def _ray_results(tasks: list[SetupTask], address: str, workers: int | None):
    ray, started = _connect_ray(address)
    try:
        remote = ray.remote(**RAY_TASK_OPTIONS)(run_setup)
        pending = {}
        queue = list(tasks)
        limit = workers or len(tasks)  # tasks in flight at once (the cluster schedules them on its CPUs)
        while queue or pending:
            while queue and len(pending) < limit:
                t = queue.pop(0)
                pending[remote.remote(t)] = t
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                task = pending.pop(ref)
                try:
                    res = ray.get(ref)
                except ray.exceptions.RayTaskError as exc:  # a setup's own error: its one line
                    if isinstance(exc.cause, PromodError):
                        raise exc.cause from None
                    raise
                yield task, res
    finally:
        if started:
            ray.shutdown()


def _pool_results(tasks: list[SetupTask], workers: int | None):
    n = max(1, min(workers or os.cpu_count() or 1, len(tasks)))
    # fork where there is one: a worker starts with promod imported (spawn re-imports torch and
    # the compiled kernels, ~10 s); its BLAS is set to one thread. Each keeps its model and
    # circuit loaded across the setups it runs.
    method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
    context = multiprocessing.get_context(method)
    with (
        _environment(ONE_THREAD),
        ProcessPoolExecutor(max_workers=n, mp_context=context, initializer=_worker_init) as pool,
    ):
        futures = {pool.submit(run_setup, t): t for t in tasks}
        for fut in as_completed(futures):
            yield futures[fut], fut.result()


def _serial_results(tasks: list[SetupTask]):
    for t in tasks:
        with _one_blas_thread():
            res = run_setup(t)
        yield t, res


def run_sweep(
    tasks: list[SetupTask],
    out: str | os.PathLike[str],
    *,
    swept: tuple[str, ...] = (),
    address: str | None = None,
    workers: int | None = None,
    plots: bool = True,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Run the setups not yet done, join every part into results.parquet, draw the plots.

    Parameters
    ----------
    tasks : list of SetupTask
        From `sweep_tasks`.
    out : path
        Sweep directory (created; parts, results, manifest and plots inside).
    swept : tuple of str
        Parameters that vary across setups (`SweepSetups.swept`): columns and plot axes.
    address : str or None
        A Ray cluster's address; None: a local process pool.
    workers : int or None
        Pool processes (None: the CPU count; 0: run in this process), or with Ray the most
        tasks in flight (None: all).
    plots : bool
        Draw sensitivity.png and ranking.png.
    progress : callable or None
        Called with (setups finished, setups to run).

    Returns
    -------
    dict
        JSON-ready figures: setups, run, skipped, laps_driven, wall_s, laps_per_s, engine,
        workers, out, results, plots, ranking.

    Each setup is one task (`runner.run_setup`). Its rows land in `OUT/parts/<key>.parquet` as soon
    as it finishes (atomically: a temporary name, then a rename), so an interrupted sweep keeps what
    it did and a rerun skips every setup whose part exists (the key hashes everything the result
    depends on: setup, model, track, laps, adaptation, seed, target source). At the end the parts
    are joined into `OUT/results.parquet` (atomically) and the sensitivity plots are drawn.

    Ray is the distributed engine (`address`: "auto", "HOST:PORT" or "ray://HOST:10001"); the
    parent only submits tasks and writes files, so workers need promod installed and the model and
    `--demos` paths readable, not the output directory.
    """
    out = Path(out)
    (out / PARTS_DIR).mkdir(parents=True, exist_ok=True)
    todo = [t for t in tasks if not _part_path(out, t).is_file()]
    engine = "ray" if address else ("serial" if workers == 0 else "pool")
    t0 = time.perf_counter()
    if todo:
        if engine == "ray":
            stream = _ray_results(todo, address, workers)
        elif engine == "serial":
            stream = _serial_results(todo)
        else:
            stream = _pool_results(todo, workers)
        for k, (task, res) in enumerate(stream, start=1):
            _write_part(out, task, res)
            if progress is not None:
                progress(k, len(todo))
    wall = time.perf_counter() - t0
    table = _join(out, tasks, swept)
    with atomic_file(out / RESULTS_FILE, "wb") as fh:
        pq.write_table(table, fh)
    circuit = load_track(tasks[0].track) if tasks else None
    first = tasks[0] if tasks else None
    manifest = {
        "format": FORMAT,
        "version": FORMAT_VERSION,
        "model": None if first is None else first.model,
        "track": None if first is None else first.track,
        "laps": None if first is None else first.laps,
        "adapt": None if first is None else first.adapt,
        "seed": None if first is None else first.seed,
        "demos": None if first is None else first.demos,
        "target": None if first is None else first.target,
        "setups": [
            {"name": t.setup.name, "base": t.setup.base, "parameters": t.setup.parameters, "key": t.key} for t in tasks
        ],
        "swept": list(swept),
        "corners_s_m": [] if circuit is None else corners_of(circuit).tolist(),
    }
    write_json(out / "manifest.json", manifest)
    drawn = []
    if plots and len(table):
        from promod.sweep.plots import plot_ranking, plot_sensitivity

        drawn = [
            str(plot_sensitivity(table, swept, out / "sensitivity.png")),
            str(plot_ranking(table, out / "ranking.png")),
        ]
    laps_driven = sum(t.laps for t in todo)
    return {
        "setups": len(tasks),
        "run": len(todo),
        "skipped": len(tasks) - len(todo),
        "laps_driven": laps_driven,
        "wall_s": wall,
        "laps_per_s": laps_driven / wall if todo and wall > 0 else None,
        "engine": engine,
        "workers": workers,
        "out": str(out),
        "results": str(out / RESULTS_FILE),
        "plots": drawn,
        "ranking": ranking(table),
    }


def _join(out: Path, tasks: list[SetupTask], swept: tuple[str, ...]) -> pa.Table:
    parts = [pq.read_table(_part_path(out, t)) for t in tasks]
    table = pa.concat_tables(parts) if parts else _PART_SCHEMA.empty_table()
    table = table.replace_schema_metadata(None)
    by_name = {t.setup.name: t.setup for t in tasks}
    setups = [by_name[n] for n in table.column("setup").to_pylist()]
    for name in swept:  # a setup that leaves the parameter alone has the base preset's value
        values = {s.name: effective_value(s, name) for s in by_name.values()}
        table = table.append_column(f"param:{name}", pa.array([values[s.name] for s in setups], type=pa.float64()))
    return table


def read_results(out: str | os.PathLike[str]) -> pa.Table:
    """The results table of a sweep directory."""
    path = Path(out) / RESULTS_FILE
    if not path.is_file():
        raise ConfigError(f"{out}: no {RESULTS_FILE}; run `promod sweep` first")
    return pq.read_table(path)


def ranking(table: pa.Table) -> list[dict[str, Any]]:
    """Setups by median lap time of their completed laps (fastest first; none completed last)."""
    names = table.column("setup").to_pylist()
    times = np.array([np.nan if t is None else t for t in table.column("lap_time_s").to_pylist()], dtype=float)
    out = []
    for name in dict.fromkeys(names):
        mine = times[[n == name for n in names]]
        done = mine[np.isfinite(mine)]
        q = np.percentile(done, [25, 50, 75]) if done.size else [np.nan] * 3
        out.append(
            {
                "setup": name,
                "laps": int(mine.size),
                "completed": int(done.size),
                "median_lap_time_s": None if not done.size else float(q[1]),
                "iqr_s": None if not done.size else float(q[2] - q[0]),
                "best_lap_time_s": None if not done.size else float(done.min()),
            }
        )
    return sorted(out, key=lambda r: (r["median_lap_time_s"] is None, r["median_lap_time_s"] or 0.0))
