"""`promod bench`: the ProMoD closed-loop figure and the JSON it lands in."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from promod.cli import app
from promod.sim import check_driver
from promod.track import builtin
from promod.vehicle import SingleTrack, load_preset
from promod.workflows.bench import closed_loop_promod, synthetic_promod_driver

TRACK = "halvorsund"


def test_synthetic_promod_driver_is_a_driver():
    params, circuit = load_preset("av21"), builtin(TRACK)
    drv = synthetic_promod_driver(params, circuit)
    check_driver(drv, SingleTrack(params), circuit, batch=3)
    assert drv.policy.n_features == len(drv.bundle.feature_names) and drv.policy.hidden == 64


def test_closed_loop_promod_runs_every_car_the_whole_time():
    batch, steps = 3, 40
    res = closed_loop_promod(load_preset("av21"), builtin(TRACK), batch, steps, repeat=1)
    assert res["batch"] == batch and res["steps"] >= steps  # no car stopped early: all steps ran
    # the split is timed inside the same interval as the whole: parts never exceed it (one run)
    parts = [res[f"us_per_step_{k}"] for k in ("vehicle", "features", "policy")]
    assert all(p > 0 for p in parts) and res["us_per_step_other"] >= 0
    assert res["real_time_factor"] == pytest.approx(batch * 0.01 * 1e6 / res["us_per_step"], rel=0.05)
    assert np.isfinite(res["reset_s"]) and res["reset_s"] > 0


@pytest.mark.slow
def test_bench_quick_json_has_the_promod_closed_loop():
    res = CliRunner().invoke(app, ["bench", "--json", "--quick"])
    assert res.exit_code == 0, res.output
    info = json.loads(res.stdout)
    loop = info["closed_loop_promod"]
    assert loop["batch"] == 64 and loop["real_time_factor"] > 0
    split = {f"us_per_step_{k}" for k in ("vehicle", "features", "policy", "other")}
    assert {"us_per_step", "steps", *split} <= set(loop)
    shipped = info["closed_loop_promod_shipped"]  # the default model: an ensemble steps each member
    assert shipped["model"] == "smooth" and shipped["members"] >= 1 and shipped["real_time_factor"] > 0
