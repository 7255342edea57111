"""DAgger: a learner drives with an expert's share blended in; the expert's commands are the labels."""

import json
from dataclasses import replace

import numpy as np
import pytest
from numpy.testing import assert_allclose
from typer.testing import CliRunner

from promod.cli import app
from promod.data import Dataset
from promod.drivers.blend import BlendedDriver
from promod.drivers.reference import ReferenceDriver
from promod.model.demonstrations import (
    FAILED_TAIL_S,
    aim_line,
    dataset_circuits,
    track_demos,
)
from promod.sim import check_driver, simulate_laps
from promod.track import builtin
from promod.vehicle import SingleTrack, load_preset
from promod.workflows.record_demos import generate_demonstrations

runner = CliRunner()
TRACK = "halvorsund"


class Constant:
    """A driver that always answers the same inputs (and counts its calls)."""

    def __init__(self, action):
        self.action = np.asarray(action, dtype=float)
        self.calls = 0

    def reset(self, batch, *, rng):
        self.out = np.tile(self.action, (batch, 1))

    def act(self, obs):
        self.calls += 1
        return self.out


@pytest.fixture(scope="module")
def car():
    return SingleTrack(load_preset("av21"))


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    out = tmp_path_factory.mktemp("demos") / "ds"
    generate_demonstrations(out, drivers=["smooth"], tracks=[TRACK], laps=3, seed=4)
    return out


def test_the_car_gets_the_blend_and_both_drivers_see_every_step(car):
    circuit = builtin(TRACK)
    expert, learner = Constant([0.1, 1.0, 0.0]), Constant([-0.3, 0.0, 0.5])
    blend = BlendedDriver(expert, learner, 0.25)
    blend.reset(2, rng=np.random.default_rng(0))
    res = simulate_laps(car, blend, circuit, batch=2, laps=1, rng=np.random.default_rng(0), start_speed=20.0)
    tr = res.laps[0][0].trace
    assert_allclose(tr.steer[5:20], 0.25 * 0.1 + 0.75 * -0.3)
    assert_allclose(tr.throttle[5:20], 0.25) and assert_allclose(tr.brake[5:20], 0.375)
    assert expert.calls == learner.calls > 0
    with pytest.raises(ValueError, match=r"share must lie in \[0, 1\]"):
        BlendedDriver(expert, learner, 1.5)


def test_with_all_of_its_share_the_expert_drives_as_alone(car):
    circuit = builtin(TRACK)
    ref = ReferenceDriver("smooth", car, circuit)
    blend = BlendedDriver(ref, Constant([0.5, 0.0, 1.0]), 1.0)
    assert_allclose(blend.line_n, ref.line_n)  # cars start where the expert starts them
    check_driver(blend, car, circuit, batch=2)
    res = simulate_laps(car, blend, circuit, batch=2, laps=1, rng=np.random.default_rng(3))
    assert all(lap[0].completed for lap in res.laps)


def test_a_failed_lap_aims_at_the_mean_line_past_where_it_got(demos):
    ds = Dataset.open(demos)
    circuit = dataset_circuits(ds, [TRACK])[TRACK]
    (td,) = track_demos(ds, "smooth", {TRACK: circuit})
    lap = ds.laps(driver="smooth", track=TRACK, completed=True)[0]
    k = len(lap) // 2
    failed = replace(
        lap,
        completed=False,
        lap_time=float("nan"),
        samples={name: np.asarray(v)[:k] for name, v in lap.samples.items()},
    )
    mean = td.target.mean_lines()
    full = aim_line(lap, circuit, td.target.s)
    half = aim_line(failed, circuit, td.target.s, fill=mean)
    reached = (failed.s[-1] - failed.s[0]) % circuit.length
    rest = (td.target.s - failed.s[0]) % circuit.length > reached
    assert 0.3 < rest.mean() < 0.7
    assert_allclose(half.x[0, rest], mean.x[0, rest]) and assert_allclose(half.v[0, rest], mean.v[0, rest])
    inside = ~rest & ((td.target.s - failed.s[0]) % circuit.length < reached - 20.0)
    assert_allclose(half.x[0, inside], full.x[0, inside], atol=1e-6)


@pytest.mark.slow  # trains a bundle on DAgger laps: ~10 s
def test_dagger_laps_train_beside_the_demonstrations(demos, tmp_path):
    """`promod demos dagger` → a dataset of labelled learner laps; `promod train --demos --demos`."""
    tiny = tmp_path / "tiny.toml"
    tiny.write_text(
        "hidden = 8\nseq_len = 60\nburn_in = 10\nwindows_per_epoch = 16\nbatch_size = 8\n"
        "val_fraction = 0.34\nthreads = 1\n",
        encoding="utf-8",
    )
    model = tmp_path / "m0"
    res = runner.invoke(
        app,
        [
            "train",
            "--demos",
            str(demos),
            "--driver",
            "smooth",
            "--out",
            str(model),
            "--config",
            str(tiny),
            "--max-epochs",
            "1",
            "--json",
        ],
    )
    assert res.exit_code == 0, res.output
    base = json.loads(res.stdout)
    dagger = tmp_path / "dagger"
    res = runner.invoke(
        app,
        [
            "demos",
            "dagger",
            "--out",
            str(dagger),
            "--demos",
            str(demos),
            "--model",
            str(model),
            "--tracks",
            TRACK,
            "--laps",
            "4",
            "--expert-share",
            "0.6",
            "--seed",
            "2",
            "--json",
        ],
    )
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["laps"] >= 2
    ds = Dataset.open(dagger)
    assert ds.manifest["dagger"]["expert_share"] == 0.6 and ds.manifest["stint_laps"] == 2
    laps = ds.laps(driver="smooth", track=TRACK)
    assert all(lap.session.startswith(f"smooth@{TRACK}-learner") for lap in laps)
    assert all(np.isfinite(np.asarray(lap.aim_x)).all() for lap in laps)  # where the expert aimed, throughout
    # the labels are the expert's commands, not the blend the car got: the car's response to its
    # steering (yaw rate) follows the blend, which the labels alone do not explain
    circuit = dataset_circuits(ds, [TRACK])[TRACK]
    (td,) = track_demos(Dataset.open(demos), "smooth", {TRACK: circuit})
    (more,) = track_demos(ds, "smooth", {TRACK: circuit}, targets={TRACK: td.target})
    kept = {lap_id.split("/", 1)[1] for lap_id, _, _ in more.sequences}
    for lap in laps:
        key = f"{lap.session}/{lap.lap}"
        if lap.completed:
            assert key in kept
        elif key in kept:
            seq = next(f for lap_id, f, _ in more.sequences if lap_id.endswith(key))
            assert seq.shape[0] == int(np.sum(np.asarray(lap.t) <= lap.t[-1] - FAILED_TAIL_S))
    res = runner.invoke(
        app,
        [
            "train",
            "--demos",
            str(demos),
            "--demos",
            str(dagger),
            "--driver",
            "smooth",
            "--out",
            str(tmp_path / "m1"),
            "--config",
            str(tiny),
            "--max-epochs",
            "1",
            "--json",
        ],
    )
    assert res.exit_code == 0, res.output
    both = json.loads(res.stdout)
    assert both["laps"] == base["laps"] + len(more.sequences)
    manifest = json.loads((tmp_path / "m1" / "manifest.json").read_text(encoding="utf-8"))
    assert manifest["training_data"]["more_datasets"][0]["dagger"]["expert_share"] == 0.6
    res = runner.invoke(
        app,
        [
            "demos",
            "dagger",
            "--out",
            str(tmp_path / "x"),
            "--demos",
            str(demos),
            "--model",
            str(model),
            "--tracks",
            "monza",
        ],
    )
    assert res.exit_code == 2 and "monza" in res.stderr and len(res.stderr.strip().splitlines()) == 1
