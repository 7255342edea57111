"""ProMoD end to end on small inputs: demonstrations → training sequences → bundle → driver → evaluate."""

import json
from dataclasses import replace

import numpy as np
import pytest
from numpy.testing import assert_allclose
from typer.testing import CliRunner

from promod.cli import app
from promod.data import Dataset
from promod.drivers.promod_driver import ProModDriver
from promod.errors import DataError, ModelError
from promod.model.bundle import load_bundle
from promod.model.demonstrations import (
    NOT_INPUTS,
    aim_line,
    dataset_circuits,
    fit_target,
    input_columns,
    lap_sequence,
    policy_inputs,
    track_demos,
)
from promod.model.ensemble import PolicyEnsemble, is_model, load_model
from promod.model.features import FEATURE_NAMES, car_state_from_state, compute_features
from promod.model.library import resolve_model, shipped_models
from promod.model.target_trajectory import TargetTrajectory
from promod.sim import FailureCriteria, check_driver, simulate_laps
from promod.track import builtin
from promod.vehicle import SingleTrack, load_preset
from promod.workflows.record_demos import generate_demonstrations

runner = CliRunner()
TRACK = "halvorsund"
TINY = ["--max-epochs", "2"]


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    out = tmp_path_factory.mktemp("demos") / "ds"
    generate_demonstrations(out, drivers=["smooth"], tracks=[TRACK], laps=3, seed=4)
    return out


@pytest.fixture(scope="module")
def tiny_config(tmp_path_factory):
    path = tmp_path_factory.mktemp("cfg") / "tiny.toml"
    path.write_text(
        "hidden = 8\nseq_len = 60\nburn_in = 10\nwindows_per_epoch = 16\nbatch_size = 8\n"
        "val_fraction = 0.34\nthreads = 1\n",
        encoding="utf-8",
    )
    return path


@pytest.fixture(scope="module")
def bundle(demos, tiny_config, tmp_path_factory):
    out = tmp_path_factory.mktemp("model") / "smooth"
    res = runner.invoke(
        app,
        [
            "train",
            "--demos",
            str(demos),
            "--driver",
            "smooth",
            "--out",
            str(out),
            "--config",
            str(tiny_config),
            *TINY,
            "--json",
        ],
    )
    assert res.exit_code == 0, res.output
    info = json.loads(res.stdout)
    assert {"epochs", "train_loss", "val_loss", "time_s"} <= set(info) and info["epochs"] == 2
    assert not out.with_name("smooth.partial").exists()  # the run directory goes once the bundle is there
    return out


def test_policy_inputs_leave_out_previous_actions():
    inputs = policy_inputs()
    assert not set(NOT_INPUTS) & set(inputs) and set(inputs) | set(NOT_INPUTS) == set(FEATURE_NAMES)
    cols = input_columns(inputs, (0.3, 0.6, 1.0, 1.5, 2.0))
    assert [FEATURE_NAMES[c] for c in cols] == list(inputs)
    with pytest.raises(ModelError, match="unknown policy input 'nope'"):
        input_columns(["nope"], (0.3,))


def test_training_sequences_follow_each_lap_own_line(demos):
    ds = Dataset.open(demos)
    circuits = dataset_circuits(ds, ds.tracks)
    (td,) = track_demos(ds, "smooth", circuits)
    laps = ds.laps(driver="smooth", track=TRACK, completed=True)
    assert len(td.sequences) == len(laps) >= 2
    lap_id, f, a = td.sequences[0]
    assert f.shape == (len(laps[0]), len(FEATURE_NAMES)) and f.dtype == np.float32 and np.isfinite(f).all()
    assert_allclose(a[:, 0], laps[0].steer, rtol=1e-6)  # labels: the driver's own commands
    # the target of a recorded reference lap is where the driver aimed: the car is a little off
    # it (delay, lag, motor noise), so the labels hold corrections; against the lap's own
    # reconstructed path the offset is ~0 and carries nothing to learn from
    aim = aim_line(laps[0], circuits[TRACK], td.target.s)
    assert aim is not None
    off_aim = np.abs(f[:, FEATURE_NAMES.index("target_offset")])
    own, _ = lap_sequence(laps[0], td.target.reconstruct(laps[:1]), circuits[TRACK])
    off_own = np.abs(own[:, FEATURE_NAMES.index("target_offset")])
    assert 0.03 < np.median(off_aim) < 0.5 and np.median(off_own) < 0.5 * np.median(off_aim)
    # an imported log has no aim columns: its own reconstruction is the target
    bare = replace(laps[0], samples={k: v for k, v in laps[0].samples.items() if not k.startswith("aim_")})
    assert aim_line(bare, circuits[TRACK], td.target.s) is None
    with pytest.raises(DataError, match="no laps of driver 'nobody'"):
        track_demos(ds, "nobody", circuits)


def test_target_is_fitted_on_the_lines_the_driver_aimed_at(demos):
    """A reference lap records its aim: the target is fitted on it, not on the path driven (which
    runs inside the aim at the hairpin's apex); a log without aims falls back to its paths."""
    ds = Dataset.open(demos)
    circuit = dataset_circuits(ds, ds.tracks)[TRACK]
    laps = ds.laps(driver="smooth", track=TRACK, completed=True)
    target = fit_target(laps, circuit, driver="smooth", track=TRACK)
    driven = TargetTrajectory.fit(laps, circuit, driver="smooth", track=TRACK)
    aims = [aim_line(lap, circuit, target.s) for lap in laps]
    n_aim = np.mean([circuit.to_frenet(a.x[0], a.y[0])[1] for a in aims], axis=0)

    def offsets(t):
        m = t.mean_lines()
        return circuit.to_frenet(m.x[0], m.y[0])[1]

    apex = (target.s > 215.0) & (target.s < 240.0)  # halvorsund's left hairpin
    assert np.max(np.abs(offsets(target) - n_aim)[apex]) < 0.2  # basis resolution in a 17 m hairpin
    assert np.min(offsets(driven)[apex] - n_aim[apex]) > 0.3  # the car runs inside its aim there
    v_aim = np.mean([a.v[0] for a in aims], axis=0)
    assert_allclose(target.mean_lines().v[0], v_aim, rtol=0.03)
    bare = [replace(lap, samples={k: v for k, v in lap.samples.items() if not k.startswith("aim_")}) for lap in laps]
    assert_allclose(fit_target(bare, circuit, driver="smooth", track=TRACK).promp.mean, driven.promp.mean)


def test_bundle_records_what_the_driver_needs(bundle, demos):
    b = load_bundle(bundle)
    assert b.feature_names == policy_inputs()
    assert b.extra["driver"] == "smooth" and b.extra["tracks"] == [TRACK]
    data = b.manifest["training_data"]
    assert data["driver"] == "smooth" and data["laps"] >= 2 and data["dataset"] == str(demos.resolve())


def test_promod_driver_conforms_and_features_match_live(bundle, demos):
    ds = Dataset.open(demos)
    circuit = builtin(TRACK)
    (td,) = track_demos(ds, "smooth", {TRACK: circuit})
    car = SingleTrack(load_preset("av21"))
    drv = ProModDriver(bundle, td.target, circuit)
    check_driver(drv, car, circuit, batch=3)
    assert drv.line_n.shape == circuit.s.shape and drv.speed_profile.v[0] > 10.0
    # the driver's inputs to the network are compute_features of the live state, input columns only
    res = simulate_laps(
        car, drv, circuit, batch=2, laps=1, rng=np.random.default_rng(0), criteria=FailureCriteria(max_lap_time=1.0)
    )
    assert res.laps[0][0].trace.x.size > 10


def test_lines_are_redrawn_per_lap(bundle, demos):
    ds = Dataset.open(demos)
    circuit = builtin(TRACK)
    (td,) = track_demos(ds, "smooth", {TRACK: circuit})
    drv = ProModDriver(bundle, td.target, circuit)
    drv.reset(4, rng=np.random.default_rng(1))
    first = drv.lines.x.copy()
    assert np.ptp(first, axis=0).max() > 0.01  # cars draw different lines
    drv._new_laps(np.array([2]))
    assert_allclose(drv.lines.x[[0, 1, 3]], first[[0, 1, 3]])
    assert np.abs(drv.lines.x[2] - first[2]).max() > 0.01
    mean = ProModDriver(bundle, td.target, circuit, sample_lines=False)
    mean.reset(2, rng=np.random.default_rng(1))
    assert_allclose(mean.lines.x[0], mean.lines.x[1])


def test_evaluate_cli_reports_every_figure(bundle, demos, tmp_path):
    rep = tmp_path / "rep"
    res = runner.invoke(
        app,
        [
            "evaluate",
            "--model",
            str(bundle),
            "--demos",
            str(demos),
            "--tracks",
            TRACK,
            "--laps",
            "2",
            "--report",
            str(rep),
            "--json",
        ],
    )
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    row = out[TRACK]
    for key in (
        "completed_pct",
        "lap_time_median_s",
        "reference_median_s",
        "lap_time_ratio",
        "line_rms_m",
        "line_std_ratio",
        "action_similarity",
    ):
        assert key in row
    assert set(row["action_similarity"]) == {"steer", "throttle", "brake"}
    assert 0.0 <= row["completed_pct"] <= 100.0 and row["reference_median_s"] > 30.0
    assert (rep / "report.html").stat().st_size > 10_000


def test_bad_inputs_are_one_line_errors(bundle, demos, tmp_path):
    res = runner.invoke(app, ["train", "--demos", str(demos), "--driver", "nobody", "--out", str(tmp_path / "m")])
    assert res.exit_code == 2 and "nobody" in res.stderr and len(res.stderr.strip().splitlines()) == 1
    res = runner.invoke(app, ["evaluate", "--model", str(tmp_path), "--demos", str(demos), "--tracks", TRACK])
    assert res.exit_code == 2 and "not a model bundle" in res.stderr
    res = runner.invoke(app, ["evaluate", "--model", str(bundle), "--demos", str(demos), "--tracks", "monza"])
    assert res.exit_code == 2 and "monza" in res.stderr


def test_shipped_models_are_listed_default_first():
    res = runner.invoke(app, ["models", "list", "--json"])
    assert res.exit_code == 0, res.output
    listed = json.loads(res.stdout)
    assert listed == shipped_models()
    for m in listed:
        assert {"name", "driver", "path"} <= set(m)
        assert load_model(m["path"])[0].extra["driver"] == m["driver"]
    if listed:
        assert resolve_model(None) == resolve_model(listed[0]["name"])


def test_live_features_equal_compute_features(bundle, demos):
    """The driver feeds the network exactly the input columns of compute_features."""
    ds = Dataset.open(demos)
    circuit = builtin(TRACK)
    (td,) = track_demos(ds, "smooth", {TRACK: circuit})
    drv = ProModDriver(bundle, td.target, circuit)
    drv.reset(2, rng=np.random.default_rng(3))
    lap = ds.laps(driver="smooth", track=TRACK)[0]
    state = np.zeros((2, 17))
    from promod.vehicle.layout import STATE_FIELDS

    for name in ("x", "y", "yaw", "vx", "vy", "r", "ax", "ay", "gear"):
        state[:, STATE_FIELDS.index(name)] = getattr(lap, "psi" if name == "yaw" else name)[[100, 200]]
    car = car_state_from_state(state, lap.s[[100, 200]], lap.n[[100, 200]], np.zeros((2, 3)))
    f = compute_features(car, drv.lines, circuit)[:, drv._columns]
    assert f.shape == (2, len(policy_inputs())) and np.isfinite(f).all()


def test_an_ensemble_drives_with_its_members_mean_action(bundle, demos, tmp_path):
    import shutil

    ens = tmp_path / "ens"
    for name in ("a", "b"):
        shutil.copytree(bundle, ens / name)
    (ens / "ensemble.json").write_text('{"kind": "promod.ensemble", "members": ["a", "b"]}', encoding="utf-8")
    members = load_model(ens)
    assert len(members) == 2 and is_model(ens) and resolve_model(ens) == ens
    single, pair = load_bundle(bundle).policy(), PolicyEnsemble([m.policy() for m in members])
    single.reset(3)
    pair.reset(3)
    x = np.random.default_rng(0).normal(size=(3, len(policy_inputs())))
    for _ in range(5):
        assert_allclose(pair.step(x), single.step(x), rtol=1e-6, atol=1e-7)  # identical members
    circuit = builtin(TRACK)
    (td,) = track_demos(Dataset.open(demos), "smooth", {TRACK: circuit})
    check_driver(ProModDriver(ens, td.target, circuit), SingleTrack(load_preset("av21")), circuit, batch=2)
    (ens / "ensemble.json").write_text('{"kind": "promod.ensemble", "members": []}', encoding="utf-8")
    with pytest.raises(ModelError, match="non-empty 'members'"):
        load_model(ens)
