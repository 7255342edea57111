"""The sweep throughput figures of `promod bench` (no timing asserts: shapes and consistency)."""

import os
import subprocess
import sys

import pytest

from promod.sweep.throughput import _cpu_ticks, _other_cores, sweep_throughput


@pytest.mark.slow
def test_pool_throughput_figures():
    res = sweep_throughput(workers=(1, 2), setups=2, laps=1)
    assert res["engine"] == "pool" and set(res["laps_per_s"]) == {"1", "2"}
    assert all(v > 0 for v in res["laps_per_s"].values())
    assert res["speedup"] == pytest.approx(res["laps_per_s"]["2"] / res["laps_per_s"]["1"])
    assert set(res["other_load_cores"]) == {"1", "2"}
    assert all(v is None or v >= 0 for v in res["other_load_cores"].values())


def test_other_load_leaves_out_this_process_and_its_children():
    if not os.path.isdir("/proc"):
        pytest.skip("no /proc")
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        busy, ticks, ours = _cpu_ticks()
        assert {os.getpid(), child.pid} <= ours and os.getpid() in ticks and busy > 0
        assert _other_cores((busy, ticks, ours), 0.5) >= 0.0
    finally:
        child.kill()
        child.wait()
