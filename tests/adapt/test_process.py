"""Algorithm 2 end to end: a synthetic car on a fast target, the log, the artifact, resuming."""

import json

import numpy as np
import pytest

from promod.adapt import AdaptConfig, adapt, calc_mean_trajectory, start_state, summary
from promod.adapt.artifact import is_adaptation, load_adaptation, load_target, save_adaptation
from promod.errors import ModelError
from promod.sim.results import Failure
from promod.vehicle import load_preset

SLOW_CORNERS = {1: 0.93, 4: 0.93}  # the synthetic car's corner speed limit / the target's


def _car(tau0, info, synthetic_lap):
    """A synthetic car that leaves the track at the apex of a corner where the target speed
    exceeds its limit there, sliding first; elsewhere it drives the target exactly."""

    def lap(target, rng):
        tau = calc_mean_trajectory(target, tau0_circuit[0])
        for c in info.corners:
            limit = SLOW_CORNERS.get(c.index)
            k = int(round(c.apex_s / tau.ds)) % tau.s.size
            if limit is not None and tau.v[k] > limit * tau0.v[k] * 1.0001:
                return synthetic_lap(
                    tau,
                    end_s=c.apex_s,
                    failure=Failure.OFF_TRACK,
                    sideslip=lambda s, a=c.apex_s: 0.2 * np.exp(-0.5 * ((s - a) / 15.0) ** 2),
                )
        return synthetic_lap(tau)

    return lap


tau0_circuit = []


@pytest.fixture
def car(tau, info, circuit, synthetic_lap):
    tau0_circuit[:] = [circuit]
    return _car(tau, info, synthetic_lap)


def test_adaptation_completes_a_failing_lap_and_logs_every_iteration(target, circuit, info, car, tmp_path):
    config = AdaptConfig(envelope_limit=False, samples=2)
    state = start_state(target)
    samples = lambda t, size, rng: [car(t, rng) for _ in range(size)]  # noqa: E731 - the same car, deterministic
    adapt(
        state,
        [],
        circuit,
        load_preset("av21"),
        iterations=10,
        rng=np.random.default_rng(0),
        config=config,
        lap_fn=car,
        sample_fn=samples,
    )
    its = state.iterations
    assert not its[0].completed and its[0].failure == "off_track"
    first = next(r.i for r in its if r.completed)
    assert first <= 6
    per_corner = {c: sum(1 for r in its if r.corner == c) for c in SLOW_CORNERS}
    assert all(1 <= n <= 3 for n in per_corner.values()), per_corner
    assert its[first].samples == 2 and its[first].samples_completed == 2
    for r in its[:first]:
        assert r.slip and any(o.kind == "speed" for o in r.observations)
        assert r.failure_s_m is not None and 0 < r.distance_m < circuit.length
    out = summary(state, circuit.name, 1.0)
    assert set(out) == {
        "track",
        "iterations",
        "first_complete_iteration",
        "final_lap_time_s",
        "scaling_gain_s",
        "time_s",
    }
    assert out["first_complete_iteration"] == first and out["final_lap_time_s"] > 0
    assert set(out["iterations"][0]) == {
        "i",
        "completed",
        "failure",
        "failure_s_m",
        "lap_time_s",
        "distance_m",
        "observations",
    }
    assert all(set(o) == {"kind", "s_m"} for r in out["iterations"] for o in r["observations"])
    json.dumps(out, allow_nan=False)

    # the artifact: written whole, read back, resumed where it ended
    path = save_adaptation(tmp_path / "adapted", state, manifest={"track": circuit.name}, config=config)
    assert is_adaptation(path)
    log = json.loads((path / "log.json").read_text())
    assert log["iterations"][0]["observations"][0]["variance"]
    assert np.allclose(load_target(path).promp.mean, state.best.promp.mean)
    back, man = load_adaptation(path)
    assert man["track"] == circuit.name and len(back.iterations) == len(its)
    assert back.attempts == state.attempts and back.best_iteration == state.best_iteration
    assert np.allclose(back.target.promp.mean, state.target.promp.mean)
    adapt(
        back,
        [],
        circuit,
        load_preset("av21"),
        iterations=2,
        rng=np.random.default_rng(1),
        config=config,
        lap_fn=car,
        sample_fn=samples,
    )
    assert back.iterations[len(its)].i == len(its) and back.iterations[-1].completed
    assert not list(tmp_path.glob(".*"))  # no temporaries left behind


def test_a_directory_that_is_no_adaptation_is_refused(tmp_path, target):
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "other.txt").write_text("mine")
    with pytest.raises(ModelError, match="not an adaptation artifact"):
        save_adaptation(tmp_path / "x", start_state(target), manifest={}, config=AdaptConfig())
    with pytest.raises(ModelError, match="not an adaptation artifact"):
        load_target(tmp_path / "x")
