"""The baseline driver: tracks a driving line and its quasi-steady-state speed profile.

Not a human model: a deterministic controller that makes the pipeline run end to end and gives
the reference lap of a line. Its laws (`drivers/_kernels.py`, one compiled call per step for the
whole batch) read the car's own pedal and steering maps, identified once per car by short runs
of its model (`identify_car`, `drivers/_identify.py`), so it drives any `VehicleModel`.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from promod._types import FloatArray
from promod.drivers import _identify
from promod.drivers import _kernels as K
from promod.errors import ConfigError
from promod.lapsim.envelope import Envelope
from promod.lapsim.qss import SpeedProfile, lap_time_estimate
from promod.lines import line_as_circuit
from promod.lines.min_curvature import min_curvature_line
from promod.sim.driver import Observation
from promod.track import Circuit
from promod.vehicle import SingleTrack, VehicleParams
from promod.vehicle.protocol import VehicleModel

__all__ = ["BaselineDriver", "CarMaps", "identify_car"]

_AY_GRID = np.arange(0.0, 61.0, 1.0)  # m/s², rows of the steering map
_CACHE: dict[Any, CarMaps] = {}


class CarMaps:
    """A car's pedal and steering maps, identified on its model (see `drivers/_identify.py`).

    Attributes
    ----------
    pedal_speeds : ndarray (nv,), m/s
    a_throttle, a_brake : ndarray (nv, levels), m/s²
        Net acceleration at `_identify.THROTTLE_LEVELS` / `BRAKE_LEVELS`.
    steer_speeds : ndarray (ns,), m/s;  steer_ay : ndarray (na,), m/s²
    steer : ndarray (ns, na), rad
        Steady-state road-wheel angle that holds lateral acceleration steer_ay at each speed.
    lateral_capacity : ndarray (ns,), m/s²
        The largest steady lateral acceleration the sweep held at each speed.
    """

    def __init__(self, pedal_speeds, a_throttle, a_brake, steer_speeds, steer_ay, steer, lateral_capacity):
        self.pedal_speeds = np.ascontiguousarray(pedal_speeds, dtype=float)
        self.a_throttle = np.ascontiguousarray(a_throttle, dtype=float)
        self.a_brake = np.ascontiguousarray(a_brake, dtype=float)
        self.steer_speeds = np.ascontiguousarray(steer_speeds, dtype=float)
        self.steer_ay = np.ascontiguousarray(steer_ay, dtype=float)
        self.steer = np.ascontiguousarray(steer, dtype=float)
        self.lateral_capacity = np.ascontiguousarray(lateral_capacity, dtype=float)
        #: The maps as the compiled laws read them.
        self.kernel = K.Maps(
            self.steer_speeds,
            self.steer_ay,
            self.steer,
            self.pedal_speeds,
            _identify.THROTTLE_LEVELS,
            self.a_throttle,
            _identify.BRAKE_LEVELS,
            self.a_brake,
        )


def _model_key(model: VehicleModel) -> Any:
    params = getattr(model, "params", None)
    base = params.model_dump_json() if hasattr(params, "model_dump_json") else id(model)
    return (type(model).__name__, base, float(model.dt))


def identify_car(model: VehicleModel, *, top_speed: float = 90.0) -> CarMaps:
    """Pedal and steering maps of `model` up to `top_speed` (cached per model parameters)."""
    key = (_model_key(model), float(top_speed))
    if key in _CACHE:
        return _CACHE[key]
    pv = np.concatenate([[2.0, 5.0], np.arange(10.0, top_speed + 10.0, 10.0)])
    a_thr, a_brk = _identify.pedal_maps(model, pv)
    sv = np.concatenate([[8.0, 12.0, 16.0], np.arange(20.0, top_speed + 10.0, 10.0)])
    delta, ay, steady = _identify.steering_sweep(model, sv, (pv, a_thr, a_brk))
    table, capacity = _identify.steering_table(delta, ay, steady, _AY_GRID)
    maps = CarMaps(pv, a_thr, a_brk, sv, _AY_GRID, table, capacity)
    _CACHE[key] = maps
    return maps


def _default_line(circuit: Circuit) -> FloatArray:
    return np.asarray(min_curvature_line(circuit).n, dtype=float)


def _default_envelope(model: VehicleModel) -> Envelope:
    from promod.lapsim.envelope import envelope_from_vehicle

    return envelope_from_vehicle(model.params)


class BaselineDriver:
    """Line- and speed-profile-tracking driver for a batch of cars (a `StartingDriver`).

    It follows a line given as offsets n on the circuit (default: the minimum-curvature line)
    with a predictive preview steering law plus curvature feedforward through the car's
    steady-state steering map, and tracks the QSS speed profile of that line on a reduced
    envelope (`envelope.scaled(envelope_scale)`) through the car's pedal maps.

    Parameters
    ----------
    model_or_params : VehicleModel or VehicleParams
        The car (params are turned into `SingleTrack(params)`); its pedal and steering maps are
        identified on it once.
    circuit : Circuit
    line_n : ndarray (M,) or None, m
        The line to follow as offsets on the circuit's knots; None: `min_curvature_line`.
    envelope_scale : float
        Share of the envelope the speed profile uses (`envelope.scaled`); > 1 overspeeds.
    combine_exponent : float or None
        Superellipse exponent p of the combined (a_x, a_y) limit the profile uses, braking and
        accelerating, at most the envelope's own (None: the envelope's own shape, the default:
        `envelope_from_vehicle` fits both exponents to what the car can do, e.g. p ≈ 1.3 braking
        and 1.75 accelerating for the AV-21 with its fixed brake bias).
    envelope : Envelope or None
        The car's envelope; None: `envelope_from_vehicle(params)`.
    preview_time, min_preview : float (s, m)
        Preview length L = max(min_preview, preview_time·v) of the lateral law.
    damping : float
        Damping ratio ζ of the lateral error in the distance domain.
    lead_time : float, s
        How far ahead (in time) the curvature feedforward reads the line.
    predict_time : float, s
        The lateral and heading errors are predicted this far ahead (course turning at the yaw
        rate), which compensates the lag of the path behind the steering.
    slip_release : (float, float), rad
        Oversteer relief: when |sideslip| exceeds the first value (steady cornering needs about
        0.1 rad at the limit), throttle and brake are scaled down, to zero at first + second.
        (0, 0): off.
    integral_gain : float
        Weight of the lateral-error integral (removes understeer offset).
    yaw_gain : float
        Dimensionless loop gain of the yaw-rate damping (road-wheel angle per yaw-rate error,
        normalised by the car's steady yaw gain from the steering map).
    speed_preview : float, s
        The acceleration command reaches the profile's speed this far ahead (in time at the
        current speed): a = (v_ref(s + Δs)² − v²) / (2Δs), Δs = speed_preview·v.
    accel_feedforward : float
        Weight of the profile's own acceleration at s + Δs added to that command (0: none).
    """

    def __init__(
        self,
        model_or_params: VehicleModel | VehicleParams,
        circuit: Circuit,
        line_n: FloatArray | None = None,
        *,
        envelope_scale: float = 0.95,
        combine_exponent: float | None = None,
        envelope: Envelope | None = None,
        preview_time: float = 0.3,
        min_preview: float = 8.0,
        damping: float = 1.5,
        lead_time: float = 0.1,
        predict_time: float = 0.5,
        slip_release: tuple[float, float] = (0.12, 0.08),
        integral_gain: float = 0.3,
        yaw_gain: float = 0.3,
        speed_preview: float = 0.3,
        accel_feedforward: float = 0.0,
    ) -> None:
        model = SingleTrack(model_or_params) if isinstance(model_or_params, VehicleParams) else model_or_params
        self.model = model
        self.circuit = circuit
        self.envelope = envelope if envelope is not None else _default_envelope(model)
        self.envelope_scale = float(envelope_scale)
        n = _default_line(circuit) if line_n is None else np.asarray(line_n, dtype=float)
        if n.shape != circuit.s.shape:
            raise ConfigError(f"line_n must have shape {circuit.s.shape} (the circuit's knots), got {n.shape}")
        self.line_n: FloatArray = n
        self.line: Circuit = line_as_circuit(circuit, n)
        target = self.envelope.scaled(envelope_scale)
        if combine_exponent is not None:
            c = float(combine_exponent)
            target = replace(target, exponent=min(c, target.exponent), exponent_accel=min(c, target.accel_exponent))
        self.target_envelope: Envelope = target
        self.speed_profile: SpeedProfile = lap_time_estimate(self.line, target)
        self.maps = identify_car(model, top_speed=float(min(self.envelope.top_speed, self.envelope.v[-1])))
        fields = tuple(model.state_fields)
        self._cols = np.array([fields.index(f) for f in ("x", "y", "yaw", "vx", "vy", "r")], dtype=np.int64)
        g = np.zeros(K.N_GAINS)
        g[K.G_T_PREVIEW], g[K.G_L_MIN], g[K.G_ZETA] = preview_time, min_preview, damping
        g[K.G_T_LEAD], g[K.G_K_INT], g[K.G_INT_MAX] = lead_time, integral_gain, 0.01
        g[K.G_K_YAW], g[K.G_T_SPEED], g[K.G_K_SPEED] = yaw_gain, speed_preview, accel_feedforward
        g[K.G_RATIO], g[K.G_MAX_STEER] = float(model.steering_ratio), float(model.max_steer)
        g[K.G_T_PRED] = predict_time
        g[K.G_SLIP_0], g[K.G_SLIP_1] = slip_release[0], slip_release[1]
        g[K.G_WB] = float(model.wheelbase)
        self._gains = g
        self._line = K.kernel_line(self.line)
        self._profile = K.Profile(
            np.ascontiguousarray(self.speed_profile.v, dtype=float),
            np.ascontiguousarray(self.speed_profile.ax, dtype=float),
        )
        self.reset(1, rng=np.random.default_rng(0))

    def reset(self, batch: int, *, rng: np.random.Generator) -> None:
        """Forget the cars' positions on the line; the driver itself is deterministic."""
        self._batch = int(batch)
        self._s_line = np.full(batch, np.nan)
        self._e_int = np.zeros(batch)
        self._out = np.zeros((batch, 3))
        self._t_prev = None
        self._dt = 0.02
        self._mem = K.Memory(self._s_line, self._e_int)
        self._act = K.Specialised(K.act_batch)

    def act(self, obs: Observation) -> FloatArray:
        """Inputs (B, 3) for every car; the returned buffer is reused at the next call."""
        state, t, tp = obs.state, obs.t, self._t_prev
        if tp is None or t <= tp:  # a new run (or a check's replay): locate the cars on the line
            cols = self._cols
            self._s_line[:], _ = self.line.to_frenet(state[:, cols[0]], state[:, cols[1]])
            self._e_int[:] = 0.0
        else:
            self._dt = t - tp
        self._t_prev = t
        self._act(
            state, self._dt, self._cols, self._line, self.maps.kernel, self._profile, self._gains, self._mem, self._out
        )
        return self._out
