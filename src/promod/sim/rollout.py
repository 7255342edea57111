"""Closed-loop rollouts: B cars, one driver, one circuit, a number of flying laps.

The driver acts at control rate (50–100 Hz), the vehicle model sub-steps in between (1 kHz). Each
car starts on the start line at the driver's line offset and at its profile's speed there, so lap
1 is a flying lap; a car that fails (off track, spin, stall, non-finite state, timeout) stops, and
its later laps are reported as `Failure.NOT_STARTED`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from promod._types import FloatArray
from promod.errors import ConfigError
from promod.sim import _kernels as K
from promod.sim.driver import Driver, Observation
from promod.sim.results import TRACE_FIELDS, Failure, LapResult, SimResult, Trace
from promod.track import Circuit
from promod.vehicle.protocol import VehicleModel

__all__ = ["FailureCriteria", "simulate_laps", "start_pose"]

# Driver rate: the top of DESIGN's 50–100 Hz. At 50 Hz the baseline's yaw-rate feedback, acting
# on a car whose yaw responds within one 20 ms hold, settles into a 25 Hz steering limit cycle.
DEFAULT_CONTROL_HZ = 100.0
_REQUIRED = ("x", "y", "yaw", "vx", "vy", "r")
_OPTIONAL = ("ax", "ay", "gear")


@dataclass(frozen=True, slots=True)
class FailureCriteria:
    """Thresholds that end a car's run (besides leaving the track, see `off_track_margin`).

    Attributes
    ----------
    spin_sideslip : float, rad
        |atan2(vy, vx)| above this is a spin (race cars corner at a few degrees of sideslip).
    spin_min_speed : float, m/s
        Sideslip and heading are judged only above this speed.
    stall_speed : float, m/s
        Below this speed for `stall_time` seconds is a stall.
    stall_time : float, s
    max_lap_time : float or None, s
        A lap longer than this is a timeout; None: 2× the driver's speed-profile lap time + 30 s
        when it has one, else 600 s.
    """

    spin_sideslip: float = 0.5
    spin_min_speed: float = 5.0
    stall_speed: float = 1.0
    stall_time: float = 2.0
    max_lap_time: float | None = None

    def __post_init__(self) -> None:
        for name in ("spin_sideslip", "spin_min_speed", "stall_speed", "stall_time"):
            val = getattr(self, name)
            if not (np.isfinite(val) and val > 0.0):
                raise ConfigError(f"FailureCriteria.{name} must be a positive number, got {val}")
        if self.max_lap_time is not None and not self.max_lap_time > 0.0:
            raise ConfigError(f"FailureCriteria.max_lap_time must be > 0 s, got {self.max_lap_time}")


def start_pose(circuit: Circuit, line_n: FloatArray | None) -> tuple[float, float, float, float]:
    """Where a car on the line `line_n` (offsets at the knots, or None: the reference line)
    crosses the start line: x, y [m], heading of the line there [rad] and the offset n [m]."""
    if line_n is None:
        x, y, psi = circuit.to_cartesian(0.0, 0.0)
        return float(x), float(y), float(psi), 0.0
    line_n = np.asarray(line_n, dtype=float)
    if line_n.shape != circuit.s.shape:
        raise ConfigError(f"driver line_n has shape {line_n.shape}, circuit {circuit.name} has {circuit.s.shape}")
    m = circuit.n_points
    s3 = np.array([circuit.length - circuit.ds, 0.0, circuit.ds])
    n3 = line_n[[m - 1, 0, 1]]
    x, y, _ = circuit.to_cartesian(s3, n3)
    heading = float(np.arctan2(y[2] - y[0], x[2] - x[0]))
    return float(x[1]), float(y[1]), heading, float(n3[1])


def _state_index(model: VehicleModel) -> np.ndarray:
    fields = tuple(model.state_fields)
    missing = [f for f in _REQUIRED if f not in fields]
    if missing:
        raise ConfigError(f"vehicle model state_fields lack {missing}; need {_REQUIRED}")
    return np.array([fields.index(f) if f in fields else -1 for f in _REQUIRED + _OPTIONAL])


def _substeps(model: VehicleModel, control_hz: float) -> int:
    if not (np.isfinite(control_hz) and control_hz > 0):
        raise ConfigError(f"control_hz must be positive, got {control_hz}")
    ratio = 1.0 / (control_hz * float(model.dt))
    n_sub = int(round(ratio))
    if n_sub < 1 or abs(ratio - n_sub) > 1e-6 * ratio:
        raise ConfigError(f"control period 1/{control_hz} s is not a whole number of model steps dt={model.dt} s")
    return n_sub


def simulate_laps(
    model: VehicleModel,
    driver: Driver,
    circuit: Circuit,
    *,
    batch: int = 1,
    laps: int = 1,
    control_hz: float = DEFAULT_CONTROL_HZ,
    start_speed: float | FloatArray | None = None,
    off_track_margin: float = 1.0,
    criteria: FailureCriteria | None = None,
    rng: np.random.Generator,
    progress: Callable[[float], None] | None = None,
) -> SimResult:
    """Drive `laps` flying laps with `batch` cars at once and report every car's every lap.

    Parameters
    ----------
    model : VehicleModel
        The vehicle (e.g. `promod.vehicle.SingleTrack`); its `dt` sub-steps each control period.
    driver : Driver
        Acts on all cars every 1/control_hz s. If it has `line_n` and `speed_profile` (a
        `StartingDriver`), cars start on its line at its profile's speed.
    circuit : Circuit
        Laps are counted on its reference line from s = 0.
    batch, laps : int
        Number of cars and of laps per car.
    control_hz : float, Hz
        Driver rate; 1/control_hz must be a whole number of model steps.
    start_speed : float or ndarray (B,) or None, m/s
        Initial speed; None: the driver's speed profile at s = 0.
    off_track_margin : float, m
        A car whose centre of gravity is beyond an edge by more than this is off the track.
    criteria : FailureCriteria or None
        Spin, stall and timeout thresholds (defaults if None).
    rng : numpy.random.Generator
        Passed to `driver.reset`; the simulator itself draws nothing.
    progress : callable or None
        Called now and then with the fraction of the run done (0..1).

    Returns
    -------
    SimResult
        `result[b][k]` is the `LapResult` of car b, lap k.
    """
    if batch < 1 or laps < 1:
        raise ConfigError(f"batch and laps must be ≥ 1, got batch={batch}, laps={laps}")
    if not (np.isfinite(off_track_margin) and off_track_margin >= 0.0):
        raise ConfigError(f"off_track_margin must be ≥ 0 m, got {off_track_margin}")
    criteria = criteria or FailureCriteria()
    idx = _state_index(model)
    n_sub = _substeps(model, control_hz)
    dt = n_sub * float(model.dt)

    line_n = getattr(driver, "line_n", None)
    profile = getattr(driver, "speed_profile", None)
    x0, y0, psi0, n0 = start_pose(circuit, line_n)
    if start_speed is None:
        if profile is None:
            raise ConfigError("start_speed is needed: the driver has no speed_profile")
        start_speed = float(profile.v[0])
    v0 = np.broadcast_to(np.asarray(start_speed, dtype=float), (batch,)).copy()
    if not np.all(np.isfinite(v0) & (v0 >= 0.0)):
        raise ConfigError(f"start_speed must be finite and ≥ 0 m/s, got {start_speed}")
    max_lap = criteria.max_lap_time
    if max_lap is None:
        max_lap = 2.0 * profile.lap_time + 30.0 if profile is not None else 600.0

    state = np.ascontiguousarray(
        model.initial_state(v0, x=np.full(batch, x0), y=np.full(batch, y0), yaw=np.full(batch, psi0)),
        dtype=float,
    )
    new_state = np.empty_like(state)
    fcar = np.zeros((K.N_FCAR, batch))
    fcar[K.F_FAIL_S] = np.nan
    icar = np.zeros((K.N_ICAR, batch), dtype=np.int64)
    active = np.ones(batch, dtype=bool)
    K.project_many(
        circuit.cx,
        circuit.cy,
        circuit.ds,
        circuit.length,
        state[:, idx[0]].copy(),
        state[:, idx[1]].copy(),
        np.zeros(batch),
        fcar[K.F_S],
        fcar[K.F_N],
    )
    fcar[K.F_PROG] = (fcar[K.F_S] + 0.5 * circuit.length) % circuit.length - 0.5 * circuit.length
    lap_end_t = np.full((batch, laps), np.nan)
    lap_first = np.zeros((batch, laps + 1), dtype=np.int64)
    crit = np.array(
        [
            off_track_margin,
            criteria.spin_sideslip,
            criteria.spin_min_speed,
            criteria.stall_speed,
            criteria.stall_time,
            max_lap,
        ]
    )
    w_left = np.ascontiguousarray(circuit.w_left, dtype=float)
    w_right = np.ascontiguousarray(circuit.w_right, dtype=float)
    cx, cy, ds_knot, length = circuit.cx, circuit.cy, circuit.ds, circuit.length

    k_max = int(np.ceil(laps * max_lap / dt)) + 2
    expected = profile.lap_time if profile is not None else circuit.length / max(float(v0.mean()), 10.0)
    capacity = min(k_max, int(1.15 * laps * expected / dt) + 64)
    trace = np.empty((K.N_TRACE, batch, capacity))

    # read-only views handed to the driver
    views = []
    for arr in (state, fcar[K.F_S], fcar[K.F_N], icar[K.I_LAP], fcar[K.F_PROG], active):
        v = arr.view()
        v.flags.writeable = False
        views.append(v)
    o_state, o_s, o_n, o_lap, o_prog, o_active = views

    driver.reset(batch, rng=rng)
    act, advance_into = driver.act, model.advance_into
    total = laps * circuit.length
    report_every = max(int(round(2.0 / dt)), 1)
    k = 0
    for k in range(k_max):
        t = k * dt
        obs = Observation(o_state, o_s, o_n, t, circuit, o_lap, o_prog, o_active)
        u = act(obs)
        if k == 0:
            u = np.asarray(u)
            if u.shape != (batch, 3):
                raise ConfigError(f"driver.act returned shape {u.shape}, expected ({batch}, 3)")
        u = np.ascontiguousarray(u, dtype=np.float64)
        advance_into(state, u, n_sub, new_state)
        if k >= capacity:
            capacity = min(k_max, int(capacity * 1.5) + 64)
            grown = np.empty((K.N_TRACE, batch, capacity))
            grown[:, :, :k] = trace[:, :, :k]
            trace = grown
        n_active = K.update(
            k,
            t + dt,
            dt,
            state,
            new_state,
            u,
            idx,
            cx,
            cy,
            ds_knot,
            length,
            w_left,
            w_right,
            crit,
            laps,
            fcar,
            icar,
            active,
            lap_end_t,
            lap_first,
            trace,
        )
        if n_active == 0:
            break
        if progress is not None and k % report_every == 0:
            progress(min(float(np.mean(np.minimum(fcar[K.F_PROG], total))) / total, 1.0))
    # cars still active after k_max steps ran out of time (cannot normally happen: TIMEOUT)
    for b in np.flatnonzero(active):
        icar[K.I_FAIL, b] = K.TIMEOUT
        fcar[K.F_FAIL_S, b] = fcar[K.F_S, b]
    if progress is not None:
        progress(1.0)
    return _collect(trace, fcar, icar, lap_end_t, lap_first, laps, control_hz=1.0 / dt)


def _collect(trace, fcar, icar, lap_end_t, lap_first, laps, *, control_hz) -> SimResult:
    cars = []
    for b in range(fcar.shape[1]):
        reached = int(icar[K.I_LAP, b])
        fail = int(icar[K.I_FAIL, b])
        last = int(icar[K.I_LAST, b])
        lap_start = np.concatenate([[0.0], lap_end_t[b, :-1]])
        results = []
        for j in range(laps):
            if j < reached:
                lo, hi = lap_first[b, j], lap_first[b, j + 1]
                results.append(
                    LapResult(
                        True,
                        float(lap_end_t[b, j] - lap_start[j]),
                        None,
                        float("nan"),
                        _trace(trace, b, lo, hi, lap_start[j]),
                    )
                )
            elif j == reached and fail:
                lo, hi = lap_first[b, j], last + 1
                results.append(
                    LapResult(
                        False,
                        float("nan"),
                        Failure(fail),
                        float(fcar[K.F_FAIL_S, b]),
                        _trace(trace, b, lo, hi, lap_start[j]),
                    )
                )
            else:
                results.append(LapResult(False, float("nan"), Failure.NOT_STARTED, float("nan"), Trace.empty()))
        cars.append(tuple(results))
    return SimResult(laps=tuple(cars), control_hz=control_hz)


def _trace(trace, b, lo, hi, t0) -> Trace:
    cols = {name: np.array(trace[i, b, lo:hi]) for i, name in enumerate(TRACE_FIELDS)}
    cols["t"] = cols["t"] - t0
    return Trace(**cols)
