"""FmuVehicle: FMI 2 and 3 co-simulation FMUs built here from Python (pythonfmu, pythonfmu3)."""

import math
import tomllib

import numpy as np
import pytest

from promod.errors import ConfigError, ModelError
from promod.sim import check_driver, simulate_laps
from promod.vehicle import check_vehicle_model
from promod.vehicle.fmu import FmuVehicle, load_fmu_mapping
from promod.vehicle.fmu_example import EXAMPLE_MAPPING, build_example_fmu

MAPPING = tomllib.loads(EXAMPLE_MAPPING)


def _build(tmp_path_factory, version: int):
    pytest.importorskip("pythonfmu" if version == 2 else "pythonfmu3")
    return build_example_fmu(tmp_path_factory.mktemp(f"fmi{version}"), fmi_version=version)


@pytest.fixture(scope="module", params=[2, 3], ids=["fmi2", "fmi3"])
def fmu_path(request, tmp_path_factory):
    return _build(tmp_path_factory, request.param)


@pytest.fixture(scope="module")
def fmu2(tmp_path_factory):
    return _build(tmp_path_factory, 2)


def _twin(state, u, h, steps):
    """The example FMU's physics written again in numpy: an independent route to its states."""
    x, y, yaw, v = state
    r = 0.0
    ratio, lock, wb, mass, power, f_max = 15.0, 0.279, 2.9718, 790.0, 0.92 * 353e3, 8150.0
    c_drag, c_roll = 0.5 * 1.225 * 0.8581 / 790.0, 0.012 * 9.80665
    out = []
    for _ in range(steps):
        delta = min(max(u[0] / ratio, -lock), lock)
        for _ in range(round(h / 1e-3)):
            brake = min(u[2] * 40.0, 15.4 + 0.00258 * v * v) * (v > 0)
            a = u[1] * min(f_max, power / max(v, 1.0)) / mass - brake - c_drag * v * v - c_roll * (v > 0)
            v_new = max(0.0, v + a * 1e-3)
            r_kin = v_new * math.tan(delta) / wb
            ay_max = 19.64 + 0.0014 * v_new * v_new
            if abs(v_new * r_kin) > ay_max:
                r_kin = math.copysign(ay_max / max(v_new, 1e-9), r_kin)
            r += (r_kin - r) * 1e-3 / 0.08
            yaw += r * 1e-3
            x += v_new * math.cos(yaw) * 1e-3
            y += v_new * math.sin(yaw) * 1e-3
            v = v_new
        out.append((x, y, yaw, v))
    return np.array(out)


def test_passes_check_vehicle_model(fmu_path):
    model = FmuVehicle(fmu_path, MAPPING)
    try:
        assert model.fmi_version == (3 if fmu_path.stem.endswith("3") else 2)
        check_vehicle_model(model, seconds=1.0)
    finally:
        model.close()


def test_states_match_an_independent_twin(fmu_path):
    model = FmuVehicle(fmu_path, MAPPING)
    u = np.array([[0.8, 0.6, 0.0], [-2.0, 0.0, 0.4]])  # cornering under power; beyond the lock, braking
    state = model.initial_state(np.array([30.0, 60.0]), x=np.array([0.0, 5.0]), y=1.0, yaw=np.array([0.2, -1.0]))
    trace = []
    for _ in range(50):
        state = model.advance(state, u, 10)
        trace.append(state.copy())
    trace = np.stack(trace, axis=1)
    for b, (x0, yaw0, v0) in enumerate([(0.0, 0.2, 30.0), (5.0, -1.0, 60.0)]):
        ref = _twin((x0, 1.0, yaw0, v0), u[b], 0.01, 50)
        np.testing.assert_allclose(trace[b, :, [0, 1, 2, 3]].T, ref, rtol=1e-12, atol=1e-9)  # round-off
    vx, gear = (trace[:, :, model.state_fields.index(f)] for f in ("vx", "gear"))
    shift = np.array([27.4, 42.7, 57.9, 71.7, 83.3])  # the av21's gears at its shift-up rpm [m/s]
    assert np.array_equal(gear, 1.0 + (vx[..., None] > shift).sum(axis=-1)) and set(gear[1]) >= {3.0, 4.0}
    model.close()


def test_simulate_laps_with_any_driver(fmu2, circle):
    """A driver that holds the circle's steady state laps it; check_driver accepts the FMU car."""
    model = FmuVehicle(fmu2, MAPPING)

    class Hold:
        def reset(self, batch, *, rng):
            self.u = np.tile([15.0 * math.atan(2.9718 / 100.0), 0.12, 0.0], (batch, 1))

        def act(self, obs):
            return self.u

    check_driver(Hold(), model, circle)
    result = simulate_laps(model, Hold(), circle, batch=2, laps=1, start_speed=30.0, rng=np.random.default_rng(0))
    assert result.completed.all()
    assert result.lap_times[0, 0] == result.lap_times[1, 0]  # cars of a batch are independent
    model.close()


def _mapping_file(tmp_path, text):
    p = tmp_path / "map.toml"
    p.write_text(text)
    return p


def test_missing_variable_is_one_config_error(fmu2, tmp_path):
    p = _mapping_file(tmp_path, EXAMPLE_MAPPING.replace('steer = "steer_wheel"', 'steer = "handwheel"'))
    with pytest.raises(ConfigError, match=r"\[inputs\] steer = 'handwheel': the FMU has no variable 'handwheel'"):
        FmuVehicle(fmu2, p)


def test_wrong_causality_is_one_config_error(fmu2, tmp_path):
    p = _mapping_file(tmp_path, EXAMPLE_MAPPING.replace('throttle = "throttle"', 'throttle = "vx"'))
    with pytest.raises(ConfigError, match=r"throttle = 'vx' has causality 'output'; it must be input"):
        FmuVehicle(fmu2, p)
    p = _mapping_file(tmp_path, EXAMPLE_MAPPING.replace('vx = "vx0"', 'vx = "vx"'))
    with pytest.raises(ConfigError, match=r"\[start\] vx = 'vx' has causality 'output'; it must be parameter"):
        FmuVehicle(fmu2, p)


def test_mapping_lacking_states_or_fields(fmu2, tmp_path):
    p = _mapping_file(tmp_path, EXAMPLE_MAPPING.replace('gear = "gear"\n', ""))
    with pytest.raises(ConfigError, match=r"\[states\] lacks \['gear'\]"):
        FmuVehicle(fmu2, p)
    p = _mapping_file(tmp_path, EXAMPLE_MAPPING.replace("wheelbase = 2.9718", ""))
    with pytest.raises(ConfigError, match="wheelbase: Field required"):
        load_fmu_mapping(p)
    const = EXAMPLE_MAPPING.replace('gear = "gear"', "gear = 1.0")  # a constant is a state too
    model = FmuVehicle(fmu2, _mapping_file(tmp_path, const))
    assert np.all(model.initial_state(10.0)[:, model.state_fields.index("gear")] == 1.0)
    model.close()
    assert len(str(ConfigError("x")).splitlines()) == 1


def test_not_an_fmu(tmp_path):
    bad = tmp_path / "car.fmu"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ModelError, match="not a readable FMU"):
        FmuVehicle(bad, MAPPING)


def _cli(args):
    from typer.testing import CliRunner

    from promod.cli import app

    return CliRunner().invoke(app, [str(a) for a in args])


def test_drive_cli_errors_are_one_line(fmu2, tmp_path):
    res = _cli(["drive", "halvorsund", "--vehicle-fmu", fmu2])
    assert res.exit_code == 2 and "--vehicle-fmu and --fmu-mapping go together" in res.output
    bad = _mapping_file(tmp_path, EXAMPLE_MAPPING.replace('brake = "brake"', 'brake = "pedal"'))
    res = _cli(["drive", "halvorsund", "--vehicle-fmu", fmu2, "--fmu-mapping", bad])
    assert res.exit_code == 2 and len(res.output.strip().splitlines()) == 1
    assert "[inputs] brake = 'pedal': the FMU has no variable 'pedal'" in res.output


@pytest.mark.slow
def test_drive_cli_laps_the_fmu_car(fmu2, tmp_path):
    """`promod drive --vehicle-fmu`: the baseline driver identifies the FMU car (~150k FMU steps)."""
    import json

    mapping = _mapping_file(tmp_path, EXAMPLE_MAPPING)
    res = _cli(["drive", "halvorsund", "--vehicle-fmu", fmu2, "--fmu-mapping", mapping, "--laps", 1, "--json"])
    assert res.exit_code == 0, res.output
    lap = json.loads(res.output)["laps"][0]
    assert lap["completed"] and 40.0 < lap["lap_time_s"] < 120.0
