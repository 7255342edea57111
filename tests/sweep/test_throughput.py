"""The sweep throughput figures of `promod bench` (no timing asserts: shapes and consistency)."""

import pytest

from promod.sweep.throughput import sweep_throughput


@pytest.mark.slow
def test_pool_throughput_figures():
    res = sweep_throughput(workers=(1, 2), setups=2, laps=1)
    assert res["engine"] == "pool" and set(res["laps_per_s"]) == {"1", "2"}
    assert all(v > 0 for v in res["laps_per_s"].values())
    assert res["speedup"] == pytest.approx(res["laps_per_s"]["2"] / res["laps_per_s"]["1"])
