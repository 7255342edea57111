"""The closed loop through a crossover: the simulator's s follows the car, not the other pass."""

import numpy as np
import pytest
from toy_vehicle import ToyVehicle

from promod.sim import simulate_laps
from promod.track import figure_eight_circuit, wrap_ds

OFFSET = 4.0  # m left of the line: within 4 m of the crossing the other pass's line is nearer


class OffsetFollower:
    """Drives a kinematic car OFFSET metres left of the reference line, from the observation's
    own s and n (a wrong s at the crossing steers it off the track)."""

    def __init__(self, toy, line_n):
        self.toy, self.line_n = toy, line_n

    def reset(self, batch, *, rng):
        """Nothing to reset: the driver has no memory."""

    def act(self, obs):
        c = obs.circuit
        yaw = obs.state[:, 2]
        kappa = c.curvature_at(obs.s)
        heading_err = np.angle(np.exp(1j * (yaw - c.heading_at(obs.s))))
        path_kappa = kappa / (1.0 - OFFSET * kappa) - 0.02 * (obs.n - OFFSET) - 0.5 * heading_err
        return np.column_stack([self.toy.steer_for(path_kappa), np.zeros_like(yaw), np.zeros_like(yaw)])


@pytest.fixture(scope="module")
def eight():
    return figure_eight_circuit(radius=60.0, width=12.0)


def test_simulator_follows_the_car_through_the_crossover(eight):
    toy = ToyVehicle(a_max=0.0, b_max=0.0)  # constant speed
    driver = OffsetFollower(toy, np.full(eight.n_points, OFFSET))
    res = simulate_laps(
        toy, driver, eight, batch=2, laps=2, start_speed=np.array([15.0, 25.0]), rng=np.random.default_rng(0)
    )
    assert res.completed.all()
    for car, v in zip(res, (15.0, 25.0), strict=True):
        for lap in car:
            tr = lap.trace
            ds = wrap_ds(np.diff(tr.s), eight.length)
            # the car moves v·dt along a line OFFSET metres beside the reference line: s moves
            # between v·dt·(1 ± OFFSET/R) (R = 60 m on the circles), never jumps a level
            assert np.all(ds > 0.0) and np.all(ds < 1.2 * v / res.control_hz)
            assert np.max(np.abs(tr.n - OFFSET)) < 0.5
            assert np.sum(ds) == pytest.approx(eight.length, abs=1.0)
