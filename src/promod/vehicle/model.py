"""The default race-car model: dynamic single-track with four tires (two-track loads).

Planar body (vx, vy, r) with a tire at each corner, each with its own load from weight, downforce
and quasi-static load transfer; MF-simple tires with load sensitivity and combined slip; engine,
sequential gearbox, open rear differential; brakes with a fixed bias and no ABS; traction control
the only assist. Stable from standstill at 1 kHz (`SingleTrack` tells the integrator's why).
"""

from __future__ import annotations

import numpy as np

from promod._types import FloatArray
from promod.errors import DataError
from promod.vehicle._kernels import SHIFT_TIMER_CAP, advance_batch, advance_batch_parallel
from promod.vehicle.layout import (
    ENGINE_SPEED,
    GEAR,
    N_INPUT,
    N_STATE,
    OMEGA_FL,
    OMEGA_FR,
    OMEGA_RL,
    OMEGA_RR,
    SHIFT_TIMER,
    STATE_FIELDS,
    TC_FACTOR,
    VX,
    YAW,
    X,
    Y,
    params_to_array,
)
from promod.vehicle.params import VehicleParams
from promod.vehicle.physics import gear_ratio, initial_gear

__all__ = ["SingleTrack"]

#: With `parallel=True`, batches at least this large run on all cores (numba prange).
PARALLEL_MIN_BATCH = 64


def _as_batch(a: FloatArray, width: int, name: str) -> FloatArray:
    a = np.asarray(a, dtype=np.float64)
    if a.ndim == 1 and a.shape[0] == width:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != width:
        raise DataError(f"{name} must have shape (B, {width}), got {a.shape}")
    return np.ascontiguousarray(a)


class SingleTrack:
    """Dynamic single-track race car with left/right tires per axle (the default `VehicleModel`).

    Integrator (1 kHz substeps inside compiled code). The stiff part is wheel spin: the slip
    stiffness seen by a wheel, R²·∂Fx/∂κ/(I·v), reaches ~10⁴ 1/s near standstill, beyond explicit
    Euler at 1 ms. So (a) slips use the denominator max(|vx|, v_low) with v_low = 2 m/s, which
    turns the tire into a bounded linear damper at rest (no 0/0; at most ~400 1/s on the body);
    (b) each wheel advances by linearly implicit Euler on its slip velocity Rω − v, with the slip
    stiffness and the traction control's slope in the Jacobian (stable for that mode at any
    speed) and the wheel-centre acceleration as forcing: implicit in the slip rather than in ω,
    the quasi-steady state is exact (implicit-in-ω Euler adds a "numerical inertia" dt·|J|);
    brakes act as Coulomb friction that stops but never reverses a wheel, so locking is exact;
    (c) the body advances by semi-implicit Euler (velocities, then pose with the new
    velocities). Its remaining modes (yaw, sideslip, body-slip, |λ| ≲ 400 1/s) give |λ·dt| < 0.5
    at 1 ms. Against a 0.125 ms reference, positions after 4 s of launch, slalom and braked
    cornering agree to < 0.5 % of the distance driven (tests/vehicle). RK4 would cost four
    evaluations of four combined-slip tires per substep (the tires are ~80 % of the kernel time)
    for no stability gain.

    Parameters
    ----------
    params : VehicleParams
        Validated parameters, e.g. `load_preset("av21")`.
    dt : float, s
        Physics substep, ≤ 1e-3 (≥ 1 kHz): the integrator's tested stable, accurate range.
    parallel : bool
        Split batches of ≥ PARALLEL_MIN_BATCH cars over threads. Off by default: on a 2-core
        machine it halves the time of a large batch when the cores are idle, but is several
        times slower when other processes compete for them (threads wait on each other).
    """

    state_fields: tuple[str, ...] = STATE_FIELDS

    def __init__(self, params: VehicleParams, dt: float = 1e-3, *, parallel: bool = False) -> None:
        if not 0.0 < dt <= 1e-3 * (1 + 1e-12):
            raise DataError(f"SingleTrack: dt must be in (0, 0.001] s (≥ 1 kHz), got {dt}")
        self.params = params
        self.dt = float(dt)
        self._p = params_to_array(params)
        self.parallel = bool(parallel)

    @property
    def steering_ratio(self) -> float:
        """Steering-wheel angle per road-wheel angle [-]."""
        return self.params.steering.ratio

    @property
    def max_steer(self) -> float:
        """Road-wheel angle limit [rad]."""
        return self.params.steering.max_road_wheel_angle

    @property
    def wheelbase(self) -> float:
        """Axle distance [m]."""
        return self.params.chassis.wheelbase

    def initial_state(
        self,
        speed: FloatArray | float,
        *,
        x: FloatArray | float = 0.0,
        y: FloatArray | float = 0.0,
        yaw: FloatArray | float = 0.0,
    ) -> FloatArray:
        """States of cars driving straight at `speed` [m/s], wheels rolling, in a suitable gear.

        speed : shape (B,) or float (then B = 1); x, y [m], yaw [rad] broadcast against it.
        Returns shape (B, N_STATE). The gear is the lowest below the upshift speed, as the
        automatic gearbox would hold it under full throttle.
        """
        v = np.atleast_1d(np.asarray(speed, dtype=np.float64))
        if v.ndim != 1 or not np.all(np.isfinite(v)) or np.any(v < 0):
            raise DataError(f"initial_state: speed must be finite, ≥ 0, shape (B,), got {v!r}")
        s = np.zeros((v.shape[0], N_STATE))
        s[:, X], s[:, Y], s[:, YAW] = np.broadcast_arrays(x, y, yaw, v)[:3]
        s[:, VX] = v
        omega = v / self.params.tire.radius
        for k in (OMEGA_FL, OMEGA_FR, OMEGA_RL, OMEGA_RR):
            s[:, k] = omega
        s[:, GEAR] = [initial_gear(w, self._p) for w in omega]
        launch = self.params.powertrain.launch_rpm * np.pi / 30.0
        s[:, ENGINE_SPEED] = np.maximum(omega * np.array([gear_ratio(g, self._p) for g in s[:, GEAR]]), launch)
        s[:, SHIFT_TIMER] = SHIFT_TIMER_CAP
        s[:, TC_FACTOR] = 1.0
        return s

    def advance(self, state: FloatArray, inputs: FloatArray, n_substeps: int) -> FloatArray:
        """New states after n_substeps·dt [s] with inputs held; shapes (B, N_STATE), (B, 3).

        inputs[:, 0] steering-wheel angle [rad] (positive left), [:, 1] throttle, [:, 2] brake
        [0, 1] (clipped). A non-finite state is how trouble shows; nothing raises inside.
        """
        state = _as_batch(state, N_STATE, "state")
        inputs = _as_batch(inputs, N_INPUT, "inputs")
        if inputs.shape[0] != state.shape[0]:
            raise DataError(f"inputs have batch {inputs.shape[0]} but state has batch {state.shape[0]}")
        if int(n_substeps) != n_substeps or n_substeps < 0:
            raise DataError(f"n_substeps must be an integer ≥ 0, got {n_substeps}")
        out = np.empty_like(state)
        self.advance_into(state, inputs, int(n_substeps), out)
        return out

    def advance_into(self, state: FloatArray, inputs: FloatArray, n_substeps: int, out: FloatArray) -> None:
        """`advance` without validation, writing `out` (may be `state`): the simulator's hot call.

        state, out : C-contiguous float64 (B, N_STATE); inputs : float64 (B, 3).
        """
        if self.parallel and state.shape[0] >= PARALLEL_MIN_BATCH:
            advance_batch_parallel(state, inputs, self._p, self.dt, n_substeps, out)
        else:
            advance_batch(state, inputs, self._p, self.dt, n_substeps, out)

    def __repr__(self) -> str:
        return f"SingleTrack({self.params.name!r}, dt={self.dt})"
