"""ProMoD drives the FMU car: its features read the FmuVehicle's own state fields."""

import json
import math
import tomllib

import numpy as np
import pytest

from promod.drivers.promod_driver import ProModDriver
from promod.errors import ModelError
from promod.sim import Failure, FailureCriteria, check_driver, simulate_laps
from promod.vehicle.fmu import FmuVehicle
from promod.vehicle.fmu_example import EXAMPLE_MAPPING, build_example_fmu

TRACK = "halvorsund"  # the shortest built-in circuit (3.1 km)


@pytest.fixture(scope="module")
def fmu2(tmp_path_factory):
    pytest.importorskip("pythonfmu")
    return build_example_fmu(tmp_path_factory.mktemp("fmi2"), fmi_version=2)


@pytest.fixture(scope="module")
def target():
    """A small generalized target of the circuit (8 lines), at the warm-up's first share."""
    from promod.generalize import generalize_track, load_experience
    from promod.model.library import resolve_model
    from promod.track import load_track
    from promod.vehicle import load_preset

    circuit = load_track(TRACK)
    gen = generalize_track(
        circuit,
        load_experience(resolve_model(None)),
        load_preset("av21"),
        samples=8,
        rng=np.random.default_rng(0),
        envelope_fraction=0.85,
    )
    return circuit, gen.target


def test_promod_drives_the_fmu_car_for_300_steps(fmu2, target):
    """3 s of ProMoD on the FMU car (300 control steps): on track, at speed, ended by the time limit."""
    from promod.model.ensemble import load_model
    from promod.model.library import resolve_model

    circuit, tgt = target
    car = FmuVehicle(fmu2, tomllib.loads(EXAMPLE_MAPPING))
    try:
        members = load_model(resolve_model(None))
        with pytest.raises(ModelError, match="LiveFeatures"):  # the native layout does not fit the FMU's states
            simulate_laps(car, ProModDriver(members, tgt, circuit), circuit, rng=np.random.default_rng(0))
        driver = ProModDriver(members, tgt, circuit, state_fields=car.state_fields)
        assert car.state_fields != ProModDriver(members, tgt, circuit).state_fields
        check_driver(driver, car, circuit)
        res = simulate_laps(
            car, driver, circuit, criteria=FailureCriteria(max_lap_time=3.0), rng=np.random.default_rng(0)
        )
        lap = res.laps[0][0]
        assert lap.failure is Failure.TIMEOUT  # neither off the track nor spun
        trace = lap.trace
        prof = driver.speed_profile  # the mean line's speeds (over its own arc length, near s here)
        planned = np.interp(trace.s, prof.s, prof.v)
        assert np.all(np.isfinite(trace.vx)) and np.all(np.abs(trace.vx / planned - 1.0) < 0.1)
        assert trace.s.size >= 290
    finally:
        car.close()


def _strict(text: str):
    def refuse(name):
        raise ValueError(f"non-strict JSON constant {name}")

    return json.loads(text, parse_constant=refuse)


@pytest.mark.slow  # 6-15 s: generalize, a warm-up lap and a flying lap of the FMU car, a lap on a stored target
def test_drive_cli_promod_laps_the_fmu_car(fmu2, tmp_path):
    from typer.testing import CliRunner

    from promod.cli import app

    mapping = tmp_path / "map.toml"
    mapping.write_text(EXAMPLE_MAPPING)
    args = ["drive", TRACK, "--driver", "promod", "--vehicle-fmu", fmu2, "--fmu-mapping", mapping]
    res = CliRunner().invoke(app, [str(a) for a in args] + ["--laps", "1", "--warmup-laps", "1", "--json"])
    assert res.exit_code == 0, res.output
    out = _strict(res.output)
    assert len(out["laps"]) == 1 and len(out["warmup"]) == 1
    lap = out["laps"][0]
    assert lap["completed"] and 40.0 < lap["lap_time_s"] < 90.0
    assert math.isfinite(out["envelope_fraction"])
    # --target: a stored target (the baseline's line at 93 % of its speed), no warm-up
    from promod.sweep.throughput import bench_target

    target = bench_target(tmp_path)
    res = CliRunner().invoke(app, [str(a) for a in args] + ["--target", str(target), "--laps", "1", "--json"])
    assert res.exit_code == 0, res.output
    out = _strict(res.output)
    assert out["warmup"] == [] and out["envelope_fraction"] is None and out["laps"][0]["completed"]
