"""A kinematic bicycle as a test vehicle: exact arcs, so closed-loop results are analytic."""

import numpy as np
from numba import njit

FIELDS = ("x", "y", "yaw", "vx", "vy", "r", "ax", "ay", "gear")
X, Y, YAW, VX, VY, R, AX, AY, GEAR = range(len(FIELDS))


@njit(cache=True)
def _advance(state, inputs, dt, n_sub, wb, ratio, a_max, b_max, slide, out):
    for b in range(state.shape[0]):
        for j in range(state.shape[1]):
            out[b, j] = state[b, j]
        kappa = np.tan(inputs[b, 0] / ratio) / wb
        a = a_max * inputs[b, 1] - b_max * inputs[b, 2]
        for _ in range(n_sub):
            v = out[b, VX]
            v1 = max(v + a * dt, 0.0)
            d = 0.5 * (v + v1) * dt  # distance this substep (constant a)
            yaw0 = out[b, YAW]
            yaw1 = yaw0 + kappa * d
            if abs(kappa * d) > 1e-12:  # exact arc
                out[b, X] += (np.sin(yaw1) - np.sin(yaw0)) / kappa
                out[b, Y] -= (np.cos(yaw1) - np.cos(yaw0)) / kappa
            else:
                out[b, X] += d * np.cos(yaw0)
                out[b, Y] += d * np.sin(yaw0)
            out[b, YAW] = yaw1
            out[b, VX] = v1
            out[b, VY] = slide * v1
            out[b, R] = v1 * kappa
            out[b, AX] = (v1 - v) / dt
            out[b, AY] = v1 * v1 * kappa
            out[b, GEAR] = 1.0


class ToyVehicle:
    """state_fields/dt/initial_state/advance_into as the simulator needs; `slide` sets vy = slide·vx."""

    state_fields = FIELDS

    def __init__(self, *, dt=1e-3, wheelbase=3.0, steering_ratio=15.0, a_max=8.0, b_max=30.0, slide=0.0):
        self.dt, self.wheelbase, self.steering_ratio = dt, wheelbase, steering_ratio
        self.a_max, self.b_max, self.slide = a_max, b_max, slide

    def initial_state(self, speed, *, x, y, yaw):
        speed = np.atleast_1d(np.asarray(speed, dtype=float))
        st = np.zeros((speed.size, len(FIELDS)))
        st[:, X], st[:, Y], st[:, YAW], st[:, VX] = x, y, yaw, speed
        st[:, VY] = self.slide * speed
        st[:, GEAR] = 1.0
        return st

    def advance_into(self, state, inputs, n_substeps, out):
        _advance(
            state,
            inputs,
            self.dt,
            n_substeps,
            self.wheelbase,
            self.steering_ratio,
            self.a_max,
            self.b_max,
            self.slide,
            out,
        )

    def advance(self, state, inputs, n_substeps):
        out = np.empty_like(state)
        self.advance_into(state, inputs, n_substeps, out)
        return out

    def steer_for(self, kappa):
        """Steering-wheel angle [rad] for path curvature kappa [1/m]."""
        return self.steering_ratio * np.arctan(self.wheelbase * kappa)
