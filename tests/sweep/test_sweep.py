"""promod sweep: results table, resuming, plots, and the same numbers on a pool and on Ray."""

import json

import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from promod.cli import app
from promod.sweep import RESULTS_FILE, corners_of, load_setups, run_sweep, sweep_tasks
from promod.track import builtin

TRACK = "halvorsund"


@pytest.fixture
def setups(tmp_path):
    p = tmp_path / "setups.toml"
    p.write_text("[grid]\ndownforce_scale = [0.8, 1.2]\n")
    return load_setups(p)


def _rows(out):
    return pq.read_table(out / RESULTS_FILE).to_pylist()


def test_serial_sweep_writes_results_resumes_and_plots(tmp_path, setups, stored_target):
    tasks = sweep_tasks(setups, model=None, track=TRACK, laps=1, target=stored_target)
    out = tmp_path / "sweep"
    res = run_sweep(tasks, out, swept=setups.swept, workers=0)
    assert res["run"] == 2 and res["skipped"] == 0 and res["laps_driven"] == 2
    rows = _rows(out)
    assert [r["setup"] for r in rows] == ["downforce_scale=0.8", "downforce_scale=1.2"]
    assert [r["param:downforce_scale"] for r in rows] == [0.8, 1.2]
    n_corners = len(corners_of(builtin(TRACK)))
    for r in rows:
        assert set(r) >= {"setup", "parameters", "lap", "completed", "lap_time_s", "failure", "corner_min_speed_mps"}
        assert len(r["corner_min_speed_mps"]) == n_corners
        assert r["completed"] == (r["lap_time_s"] is not None)
    assert all((out / name).stat().st_size > 0 for name in ("sensitivity.png", "ranking.png", "manifest.json"))
    assert not [p for p in out.rglob("*") if ".tmp-" in p.name]  # atomic writes leave no temporaries
    # a rerun skips everything; a lost part is driven again, with the same numbers
    again = run_sweep(tasks, out, swept=setups.swept, workers=0, plots=False)
    assert again["run"] == 0 and again["skipped"] == 2 and _rows(out) == rows
    next((out / "parts").glob("*.parquet")).unlink()
    third = run_sweep(tasks, out, swept=setups.swept, workers=0, plots=False)
    assert third["run"] == 1 and _rows(out) == rows
    # another seed is another sweep: nothing skipped
    other = sweep_tasks(setups, model=None, track=TRACK, laps=1, target=stored_target, seed=1)
    assert {t.key for t in other}.isdisjoint(t.key for t in tasks)


def test_local_pool_gives_the_serial_numbers(tmp_path, setups, stored_target):
    tasks = sweep_tasks(setups, model=None, track=TRACK, laps=1, target=stored_target)[:1]
    pool = run_sweep(tasks, tmp_path / "pool", swept=setups.swept, workers=1, plots=False)
    serial = run_sweep(tasks, tmp_path / "serial", swept=setups.swept, workers=0, plots=False)
    assert pool["engine"] == "pool" and serial["engine"] == "serial"
    a, b = _rows(tmp_path / "pool"), _rows(tmp_path / "serial")
    assert a == b  # BLAS on one thread in both: the same bits


@pytest.mark.slow
def test_ray_cluster_matches_the_local_pool(tmp_path, setups, stored_target, ray_cluster):
    tasks = sweep_tasks(setups, model=None, track=TRACK, laps=2, target=stored_target)
    ray = run_sweep(tasks, tmp_path / "ray", swept=setups.swept, address=ray_cluster, plots=False)
    pool = run_sweep(tasks, tmp_path / "pool", swept=setups.swept, workers=2, plots=False)
    assert pool["engine"] == "pool" and ray["engine"] == "ray" and ray["run"] == 2
    assert _rows(tmp_path / "ray") == _rows(tmp_path / "pool")  # one thread per worker: the same bits


def test_cli_sweep_json_and_errors(tmp_path, stored_target):
    p = tmp_path / "setups.toml"
    p.write_text('[[setups]]\nname = "base"\n')
    out = tmp_path / "s"
    args = [
        "sweep",
        "--setups",
        p,
        "--track",
        TRACK,
        "--target",
        stored_target,
        "--laps",
        1,
        "--out",
        out,
        "--workers",
        0,
        "--json",
    ]
    res = CliRunner().invoke(app, [str(a) for a in args])
    assert res.exit_code == 0, res.output
    info = json.loads(res.stdout)
    assert info["setups"] == 1 and info["ranking"][0]["setup"] == "base" and info["engine"] == "serial"
    assert np.isfinite(info["wall_s"])
    p.write_text('[[setups]]\nname = "bad"\nparameters = { brake_bias = 2.0 }\n')
    res = CliRunner().invoke(app, [str(a) for a in args])
    assert res.exit_code == 2 and "setup 'bad'" in res.stderr and len(res.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_adapt_iterations_run_before_the_laps(tmp_path, setups, stored_target):
    """--adapt 2: feature adaptation on the setup first (a new key, and the laps drive its target)."""
    plain = sweep_tasks(setups, model=None, track=TRACK, laps=1, target=stored_target)[:1]
    adapted = sweep_tasks(setups, model=None, track=TRACK, laps=1, adapt=2, target=stored_target)[:1]
    assert plain[0].key != adapted[0].key
    run_sweep(plain, tmp_path / "plain", workers=0, plots=False)
    run_sweep(adapted, tmp_path / "adapted", workers=0, plots=False)
    manifest = json.loads((tmp_path / "adapted" / "manifest.json").read_text())
    assert manifest["adapt"] == 2
    assert _rows(tmp_path / "plain") != _rows(tmp_path / "adapted")
