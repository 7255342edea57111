"""Sweep workers: one thread in a forked pool worker; Ray workers started and warmed before a sweep."""

import multiprocessing
import sys
from concurrent.futures import ProcessPoolExecutor

import pytest

from promod.errors import ConfigError
from promod.sweep import run_sweep, sweep_tasks
from promod.sweep.engine import ONE_THREAD, _environment, _worker_init, start_ray_workers
from promod.sweep.setups import SetupSpec, SweepSetups

TRACK = "halvorsund"


def _threads() -> int:
    return sys.modules["torch"].get_num_threads()


def test_forked_pool_worker_runs_torch_on_one_thread():
    torch = pytest.importorskip("torch")
    if "fork" not in multiprocessing.get_all_start_methods():
        pytest.skip("no fork here")
    before = torch.get_num_threads()
    context = multiprocessing.get_context("fork")
    with (
        _environment(ONE_THREAD),
        ProcessPoolExecutor(max_workers=1, mp_context=context, initializer=_worker_init) as pool,
    ):
        assert pool.submit(_threads).result() == 1
    assert torch.get_num_threads() == before  # the parent keeps its own


def _tasks(target, n, seed=0):
    grid = SweepSetups(tuple(SetupSpec(f"m{i}", "av21", {"mass": 790.0 + i}) for i in range(n)), ("mass",))
    return sweep_tasks(grid, model=None, track=TRACK, laps=1, target=target, seed=seed)


@pytest.mark.slow  # a Ray cluster and three warm-up setups
def test_start_ray_workers_brings_up_distinct_warm_workers(tmp_path, stored_target, ray_cluster):
    import ray

    ray.init(address=ray_cluster, log_to_driver=False, logging_level="ERROR")
    try:
        warm = _tasks(stored_target, 1, seed=7)[0]
        pids = start_ray_workers(ray_cluster, 2, warm)
        assert len(set(pids)) == 2
        tasks = _tasks(stored_target, 2)
        res = run_sweep(tasks, tmp_path / "ray", swept=("mass",), address=ray_cluster, workers=2, plots=False)
        assert res["run"] == 2 and res["engine"] == "ray"
        with pytest.raises(ConfigError, match="has 2 CPUs: it cannot run 3 sweep workers"):
            start_ray_workers(ray_cluster, 3, warm)
    finally:
        ray.shutdown()
