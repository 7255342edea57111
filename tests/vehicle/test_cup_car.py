"""The cup_car preset (GR86 Cup / Cayman GT4 Cup class), measured by driving it in closed loop.

Ranges (public figures, see the preset): top speed 215-245 km/h (the road car: 226 km/h); no
downforce, so the quasi-steady lateral limit is flat with speed, 1.3-1.5 g on R-compound tires;
straight braking 1.1-1.45 g. The envelope (`envelope_from_vehicle`) agrees with the closed loop
as the AV-21's does (tests/lapsim/test_envelope.py).
"""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from promod.lapsim.envelope import envelope_from_vehicle
from promod.vehicle import SingleTrack, load_preset
from promod.vehicle.layout import G0
from promod.vehicle.maneuvers import braking_test, cornering_limit, steer_ramp, top_speed_run

SPEEDS = np.array([15.0, 25.0, 35.0, 45.0])


@pytest.fixture(scope="module")
def cup():
    return load_preset("cup_car")


@pytest.fixture(scope="module")
def model(cup):
    return SingleTrack(cup)


@pytest.fixture(scope="module")
def env(cup):
    return envelope_from_vehicle(cup)


def test_preset_is_the_class(cup):
    assert 1250.0 <= cup.chassis.mass <= 1350.0
    assert cup.aero.cla_front == cup.aero.cla_rear == 0.0
    rpm = np.asarray(cup.powertrain.torque_curve_rpm)
    power = np.asarray(cup.powertrain.torque_curve_nm) * rpm * np.pi / 30.0
    assert 160e3 <= power.max() <= 180e3


def test_lateral_limit_flat_and_near_1_4_g(model, env):
    ramp = steer_ramp(model, SPEEDS) / G0
    assert np.all((1.3 <= ramp) & (ramp <= 1.5)), ramp
    assert ramp.max() - ramp.min() < 0.08  # no downforce (the AV-21 gains 0.55 g from 30 to 70 m/s)
    lat = env.lateral(SPEEDS)
    closed = cornering_limit(model, SPEEDS, 0.85 * lat, 1.15 * lat, speed_tol=0.003)
    assert_allclose(lat, closed, rtol=0.05)


def test_braking_and_top_speed_agree_with_the_envelope(model, env):
    res = braking_test(model, 40.0)
    assert 1.1 <= res.best / G0 <= 1.45
    assert res.locked[-1] and res.decel[-1] < res.best  # no ABS: full pedal locks and brakes less
    assert env.decel(40.0) == pytest.approx(res.best, rel=0.03)
    top = top_speed_run(model)
    assert 215.0 <= top * 3.6 <= 245.0
    assert env.top_speed == pytest.approx(top, rel=0.01)


@pytest.mark.slow
def test_qss_on_a_circuit_built_from_its_own_laps(tmp_path):
    """The reference driver's cup-car laps on kestrevale, the circuit built back from them: the
    QSS lap time on the line driven lies 1-5 % under the laps' median (a driver is a little
    slower than the quasi-steady limit)."""
    from typer.testing import CliRunner

    from promod.cli import app
    from promod.data import Dataset
    from promod.data.circuit_from_laps import write_circuit_from_laps
    from promod.track import load_csv
    from promod.workflows.runs import lap_time_summary

    res = CliRunner().invoke(
        app,
        [
            "demos",
            "generate",
            "--drivers",
            "smooth",
            "--preset",
            "cup_car",
            "--tracks",
            "kestrevale",
            "--laps",
            "3",
            "--out",
            str(tmp_path / "d"),
        ],
    )
    assert res.exit_code == 0, res.output
    times = [lap.lap_time for lap in Dataset.open(tmp_path / "d").laps(completed=True)]
    assert len(times) == 3
    write_circuit_from_laps(tmp_path / "d", tmp_path / "k.csv")
    qss = lap_time_summary(load_csv(tmp_path / "k.csv"), load_preset("cup_car"), method="centreline")
    assert 0.95 * np.median(times) < qss["lap_time_s"] < 0.99 * np.median(times)
