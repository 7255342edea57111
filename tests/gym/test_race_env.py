"""promod/Race-v0: Gymnasium's env_checker, seeded resets, reward = progress, termination kinds."""

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import promod.gym
from promod.drivers.baseline import BaselineDriver
from promod.gym import ENV_ID, RaceEnv, baseline_target
from promod.model.target_lines import TargetLines
from promod.model.target_trajectory import TargetTrajectory
from promod.sim import simulate_laps
from promod.track import builtin
from promod.vehicle import SingleTrack, load_preset


@pytest.fixture(scope="module")
def circuit():
    return builtin("halvorsund")


@pytest.fixture(scope="module")
def model():
    return SingleTrack(load_preset("av21"))


@pytest.fixture(scope="module")
def fixed(circuit, model):
    return baseline_target(model, circuit)


@pytest.fixture(scope="module")
def trajectory(circuit, fixed):
    """A target distribution: the baseline line shifted sideways by a few random offsets."""
    gen = np.random.default_rng(3)
    shift = gen.normal(0.0, 0.5, (6, 1))
    _, _, psi = circuit.to_cartesian(fixed.s, np.zeros_like(fixed.s))
    x = fixed.x - shift * np.sin(psi)
    y = fixed.y + shift * np.cos(psi)
    v = fixed.v * (1.0 + 0.01 * gen.normal(size=(6, 1)))
    lines = TargetLines(fixed.s, fixed.length, x, y, v)
    return TargetTrajectory.fit_lines(lines, circuit, driver="test")


def test_registered_and_passes_env_checker(circuit, model, fixed, trajectory):
    assert ENV_ID in gymnasium.registry and promod.gym.RaceEnv is RaceEnv
    env = gymnasium.make(ENV_ID, track=circuit, vehicle=model, target=fixed)
    check_env(env.unwrapped, skip_render_check=True)
    check_env(RaceEnv(circuit, vehicle=model, target=trajectory), skip_render_check=True)


def test_observation_layout(circuit, model, fixed):
    env = RaceEnv(circuit, vehicle=model, target=fixed)
    obs, info = env.reset(seed=0)
    assert obs.shape == (len(env.observation_names),) and obs.dtype == np.float32
    names = env.observation_names
    assert names[: len(model.state_fields)] == model.state_fields
    assert obs[names.index("s")] == pytest.approx(info["s"]) and obs[names.index("n")] == pytest.approx(info["n"])
    assert "target_offset" in names and "dist_left" in names


def test_seeded_reset_draws_the_same_line(circuit, model, trajectory):
    env = RaceEnv(circuit, vehicle=model, target=trajectory)
    a, _ = env.reset(seed=7)
    la = env.target_lines.x.copy()
    b, _ = env.reset(seed=7)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(la, env.target_lines.x)
    env.reset(seed=8)
    assert not np.array_equal(la, env.target_lines.x)


def test_full_throttle_ends_off_track_and_rewards_are_progress(circuit, model, fixed):
    env = RaceEnv(circuit, vehicle=model, target=fixed)
    env.reset(seed=0)
    total, terminated, truncated = 0.0, False, False
    for _ in range(5000):
        _, r, terminated, truncated, info = env.step(np.array([0.0, 1.0, 0.0], dtype=np.float32))
        total += r
        if terminated or truncated:
            break
    assert terminated and not truncated and info["failure"] == "off_track"
    assert total == pytest.approx(info["progress"], abs=1e-9)  # reward: metres along the line


def test_time_limit_truncates(circuit, model, fixed):
    env = RaceEnv(circuit, vehicle=model, target=fixed, max_time=0.5)
    env.reset(seed=0, options={"start_speed": 20.0})
    for _ in range(100):
        *_, terminated, truncated, info = env.step(np.array([0.0, 0.3, 0.0], dtype=np.float32))
        if terminated or truncated:
            break
    assert truncated and not terminated and info["failure"] == "timeout"
    assert info["t"] == pytest.approx(0.5, abs=0.011)


def test_baseline_driver_laps_the_env_like_simulate_laps(circuit, model, fixed):
    """A promod Driver acting on the env's observations: one lap, truncated at the lap limit,
    lap time as in simulate_laps (the start differs only by the line's resampling on the grid)."""
    driver = BaselineDriver(model, circuit)
    ref = simulate_laps(model, driver, circuit, laps=1, rng=np.random.default_rng(0))[0][0]
    env = RaceEnv(circuit, vehicle=model, target=fixed)
    env.reset(seed=0, options={"start_speed": float(driver.speed_profile.v[0])})
    driver.reset(1, rng=np.random.default_rng(0))
    total = 0.0
    for _ in range(20000):
        _, r, terminated, truncated, info = env.step(driver.act(env.sim_observation).astype(np.float32))
        total += r
        if terminated or truncated:
            break
    assert truncated and not terminated and info["failure"] is None and info["lap"] == 1
    assert total == pytest.approx(circuit.length, abs=3.0)  # one lap, less the start's offset
    # float32 actions and a start 0.01 m off: the same lap time to well under 0.5 %
    assert info["lap_times"][0] == pytest.approx(ref.lap_time, rel=5e-3)


def test_env_drives_any_vehicle_model_an_fmu(circuit, fixed, tmp_path):
    """The environment takes any VehicleModel: the example FMU car passes env_checker too."""
    import tomllib

    pytest.importorskip("pythonfmu")
    from promod.vehicle.fmu import FmuVehicle
    from promod.vehicle.fmu_example import EXAMPLE_MAPPING, build_example_fmu

    car = FmuVehicle(build_example_fmu(tmp_path), tomllib.loads(EXAMPLE_MAPPING))
    try:
        env = RaceEnv(circuit, vehicle=car, target=fixed)
        check_env(env, skip_render_check=True)
        obs, _ = env.reset(seed=0)
        assert env.observation_names[: len(car.state_fields)] == car.state_fields
        _, reward, *_ = env.step(np.array([0.0, 0.5, 0.0], dtype=np.float32))
        assert reward > 0.0  # the car moves along the track
    finally:
        car.close()
