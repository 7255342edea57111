"""A recovery teacher that is not the driver: the baseline controller on a target's mean line.

A team with only its driver's logs has no expert to ask about the states a learner reaches
(DAgger). `TargetTeacher` stands in: the baseline controller on the target's mean line at its
speeds, recorded like a reference driver, so that recovery comes from a controller and the style
from the driver's laps (measured: it does not serve yet, bundles/README.md).
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicSpline

from promod._types import FloatArray
from promod.drivers import _kernels as K
from promod.drivers.baseline import BaselineDriver
from promod.drivers.reference import StepLog, logged_at
from promod.errors import ConfigError
from promod.lapsim.qss import SpeedProfile
from promod.model.target_lines import TargetLines
from promod.sim.driver import Observation
from promod.track import Circuit
from promod.vehicle.protocol import VehicleModel

__all__ = ["TEACHER_GAINS", "TargetTeacher"]

#: The baseline's gains the teacher drives with by default: twice the yaw damping and an earlier
#: oversteer relief, so that it holds a driver's braking through fast S-bends (eskerfall T-last,
#: ironmere: the default gains slide off there at the driver's speeds, these complete all 12
#: training circuits, 0.2-1.1 % over the driver's median lap).
TEACHER_GAINS = {"yaw_gain": 0.6, "slip_release": (0.06, 0.06)}


class TargetTeacher(BaselineDriver):
    """The baseline driver on a target's mean line (batch 1 `TargetLines`) at its speeds.

    Parameters
    ----------
    model : VehicleModel
        The car driven.
    circuit : Circuit
    mean : TargetLines
        The line to follow, batch 1 (`TargetTrajectory.mean_lines()`): x, y [m] and speed v
        [m/s] on the target's grid s along the circuit.
    speed_cap : float or None
        The speeds are at most the line's QSS profile at this share of the envelope (where the
        target asks for more than the controller can hold); None: the target's speeds.
    **gains
        `BaselineDriver`'s control-law parameters (default `TEACHER_GAINS`).

    With `record_aims` set, every step's aim (the mean line's point and speed at the car's s on
    the circuit) and commands are kept, for `aims` and `commands` (what DAgger records as labels).
    """

    #: Keep every step's aim and commands (`aims`, `commands`).
    record_aims: bool = False

    def __init__(
        self, model: VehicleModel, circuit: Circuit, mean: TargetLines, *, speed_cap: float | None = 1.0, **gains
    ) -> None:
        if mean.x.shape[0] != 1:
            raise ConfigError(f"TargetTeacher follows one line; got a batch of {mean.x.shape[0]}")
        self._grid = np.asarray(mean.s, dtype=float)
        self._mean = np.stack([mean.x[0], mean.y[0], mean.v[0]], axis=1)
        s_mean, n_mean, v_mean = _dense_frenet(circuit, self._grid, float(mean.length), self._mean)
        line_n = np.interp(circuit.s, s_mean, n_mean, period=circuit.length)
        super().__init__(model, circuit, line_n, envelope_scale=speed_cap or 1.0, **(TEACHER_GAINS | gains))
        # the target's speeds at the line's knots replace the QSS profile the baseline tracks
        s_knots, _ = circuit.to_frenet(np.asarray(self.line.x), np.asarray(self.line.y))
        v = np.interp(s_knots, s_mean, v_mean, period=circuit.length)
        if speed_cap is not None:  # at most the QSS profile on the line at that share of the envelope
            v = np.minimum(v, self.speed_profile.v)
        ds = float(self.line.ds)
        dt = 2.0 * ds / (v + np.roll(v, -1))
        s = np.arange(v.size) * ds
        t = np.concatenate([[0.0], np.cumsum(dt)[:-1]])
        ax = (np.roll(v, -1) ** 2 - np.roll(v, 1) ** 2) / (4.0 * ds)
        ay = v**2 * np.asarray(self.line.curvature, dtype=float)
        self.speed_profile = SpeedProfile(s=s, v=v, t=t, lap_time=float(dt.sum()), ax=ax, ay=ay, closed=True)
        self._profile = K.Profile(np.ascontiguousarray(v), np.ascontiguousarray(ax))
        self._log: StepLog = []

    def reset(self, batch: int, *, rng: np.random.Generator) -> None:
        super().reset(batch, rng=rng)
        self._log = []

    def act(self, obs: Observation) -> FloatArray:
        out = super().act(obs)
        if self.record_aims:
            s = np.asarray(obs.s, dtype=float)
            length = float(obs.circuit.length)
            aim = np.stack([np.interp(s, self._grid, self._mean[:, k], period=length) for k in range(3)], axis=1)
            self._log.append((float(obs.t), aim, out.copy()))
        return out

    def aims(self, car: int, t: FloatArray) -> FloatArray:
        """Where car `car` aimed at run times t [s], shape (len(t), 3): x, y [m], speed [m/s]."""
        return logged_at(self._log, car, t, 1)

    def commands(self, car: int, t: FloatArray) -> FloatArray:
        """The teacher's commands (len(t), 3) to car `car` at run times t [s]."""
        return logged_at(self._log, car, t, 2)


#: Points per metre of the mean line's spline read back on the circuit: the grid's 2 m points
#: joined by straight segments put a kink at every point, which the line's curvature (the
#: baseline's feedforward) turns into a wiggle of ±0.02 /m.
DENSE_PER_M = 4


def _dense_frenet(circuit: Circuit, grid: FloatArray, length: float, xyv: FloatArray):
    """s, n [m] on the circuit and v [m/s] of the line x, y, v (columns of `xyv` on `grid`),
    through a periodic cubic spline, sorted by s."""
    knots = np.append(grid, grid[0] + length)
    closed = np.vstack([xyv, xyv[:1]])
    spline = CubicSpline(knots, closed, axis=0, bc_type="periodic")
    dense = spline(grid[0] + np.arange(round(length * DENSE_PER_M)) / DENSE_PER_M)
    s, n = circuit.to_frenet(dense[:, 0], dense[:, 1])
    order = np.argsort(s)
    return s[order], n[order], dense[order, 2]
