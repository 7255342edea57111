"""The stand-in DAgger teacher: the baseline controller on a target's mean line at its speeds."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from promod.drivers import BaselineDriver
from promod.drivers.blend import BlendedDriver
from promod.drivers.teacher import TargetTeacher
from promod.errors import ConfigError
from promod.model.target_lines import TargetLines
from promod.model.target_trajectory import TargetTrajectory
from promod.sim import check_driver, simulate_laps
from promod.track import builtin
from promod.vehicle import SingleTrack, load_preset
from promod.workflows.dagger import generate_dagger

TRACK = "ostravel"
PACE = 0.9  # the "driver's" speeds: this share of the baseline's own QSS profile


@pytest.fixture(scope="module")
def car():
    return SingleTrack(load_preset("av21"))


@pytest.fixture(scope="module")
def mean(car):
    """A target's mean line: the minimum-curvature line on the target's 2 m grid, at PACE of
    the baseline's speeds there."""
    circuit = builtin(TRACK)
    base = BaselineDriver(car, circuit)
    s = TargetTrajectory.grid(float(circuit.length))
    n = np.interp(s, circuit.s, base.line_n, period=circuit.length)
    x, y, _ = circuit.to_cartesian(s, n)
    v = PACE * np.interp(s, base.speed_profile.s, base.speed_profile.v, period=circuit.length)
    return TargetLines(s, float(circuit.length), x[None], y[None], v[None])


def test_it_drives_the_line_at_its_speeds_and_records_like_a_reference_driver(car, mean):
    circuit = builtin(TRACK)
    teacher = TargetTeacher(car, circuit, mean)
    check_driver(teacher, car, circuit, batch=2)
    assert np.abs(np.asarray(teacher.line.curvature)).max() < 0.2  # the 2 m grid's kinks smoothed out
    base = BaselineDriver(car, circuit)  # the same line: PACE of its speeds take 1 / PACE its time
    assert_allclose(teacher.speed_profile.lap_time, base.speed_profile.lap_time / PACE, rtol=0.005)
    teacher.record_aims = True
    res = simulate_laps(car, teacher, circuit, batch=1, laps=1, rng=np.random.default_rng(0))
    lap = res.laps[0][0]
    assert lap.completed, lap.failure
    assert 0.99 < lap.lap_time / teacher.speed_profile.lap_time < 1.03
    t = np.asarray(lap.trace.t)[::50]
    cmd, aim = teacher.commands(0, t), teacher.aims(0, t)
    assert_allclose(cmd[:, 0], np.asarray(lap.trace.steer)[::50])  # it drove alone: the trace's inputs
    s, n = circuit.to_frenet(aim[:, 0], aim[:, 1])
    assert_allclose(n, np.interp(s, mean.s, circuit.to_frenet(mean.x[0], mean.y[0])[1], period=mean.length), atol=0.05)
    assert np.all((aim[:, 2] > 0.8 * PACE * 20.0) & np.isfinite(aim[:, 2]))


def test_it_starts_the_blend_on_its_line_and_refuses_what_it_cannot_do(car, mean):
    circuit = builtin(TRACK)
    teacher = TargetTeacher(car, circuit, mean)
    blend = BlendedDriver(teacher, BaselineDriver(car, circuit), 0.5)
    assert_allclose(blend.line_n, teacher.line_n) and blend.speed_profile is teacher.speed_profile
    with pytest.raises(ConfigError, match="nothing recorded"):
        teacher.commands(0, np.array([0.0]))
    two = TargetLines(mean.s, mean.length, np.repeat(mean.x, 2, 0), np.repeat(mean.y, 2, 0), np.repeat(mean.v, 2, 0))
    with pytest.raises(ConfigError, match="one line"):
        TargetTeacher(car, circuit, two)
    with pytest.raises(ConfigError, match="--teacher 'nobody' is unknown"):
        generate_dagger(None, model="x", demos="y", tracks=[TRACK], laps=1, teacher="nobody")


@pytest.mark.slow  # records demonstrations, trains a tiny bundle, records DAgger laps: ~1 min
def test_dagger_with_the_baseline_teacher_labels_without_asking_the_driver(tmp_path):
    from promod.data import Dataset
    from promod.model.policy import PolicyConfig
    from promod.workflows.record_demos import generate_demonstrations
    from promod.workflows.training import train_driver

    demos, model, dagger = tmp_path / "ds", tmp_path / "m0", tmp_path / "dagger"
    generate_demonstrations(demos, drivers=["smooth"], tracks=["halvorsund"], laps=3, seed=4)
    tiny = PolicyConfig(hidden=8, seq_len=60, burn_in=10, windows_per_epoch=16, batch_size=8, val_fraction=0.34)
    train_driver(demos, "smooth", model, config=tiny.model_copy(update={"max_epochs": 1}))
    out = generate_dagger(
        dagger, model=model, demos=demos, tracks=["halvorsund"], laps=2, expert_share=0.6, seed=2, teacher="baseline"
    )
    assert out["laps"] >= 1
    ds = Dataset.open(dagger)
    assert ds.manifest["dagger"]["teacher"] == "baseline"
    for lap in ds.laps(driver="smooth", track="halvorsund"):
        assert np.isfinite(np.asarray(lap.aim_x)).all() and np.isfinite(np.asarray(lap.steer)).all()
