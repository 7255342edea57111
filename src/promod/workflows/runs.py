"""The runs behind the CLI commands: line, lap-time estimate and closed-loop laps on one circuit.

Each returns plain figures (JSON-ready dicts) or library results; the CLI only prints them.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from promod.drivers.baseline import BaselineDriver
from promod.errors import ConfigError
from promod.evaluate.report import write_atomic
from promod.lapsim import SpeedProfile
from promod.lapsim import lap_time_estimate as qss_lap
from promod.lapsim.envelope import Envelope, envelope_from_vehicle
from promod.lines import METHODS, DrivingLine, as_circuit, driving_line
from promod.sim import LapResult, SimResult, simulate_laps
from promod.track import Circuit
from promod.vehicle import SingleTrack, VehicleModel, VehicleParams

DRIVERS = ("baseline",)


@dataclass(frozen=True, eq=False)
class LineEstimate:
    """A driving line, the circuit it forms and the QSS speed profile on it."""

    line: DrivingLine
    line_circuit: Circuit
    envelope: Envelope
    profile: SpeedProfile


def line_estimate(circuit: Circuit, params: VehicleParams, *, method: str = "mincurv") -> LineEstimate:
    """Compute the `method` line on `circuit` and its lap-time estimate with the full envelope."""
    if method not in METHODS:
        raise ConfigError(f"--method must be one of {', '.join(METHODS)}, got {method!r}")
    line = driving_line(circuit, method=method)
    line_circuit = as_circuit(line, circuit)
    envelope = envelope_from_vehicle(params)
    return LineEstimate(line, line_circuit, envelope, qss_lap(line_circuit, envelope))


#: Lines `promod laptime` estimates on: the circuit's own reference line, or a computed one.
LAPTIME_METHODS = ("centreline", *METHODS)


def lap_time_summary(circuit: Circuit, params: VehicleParams, *, method: str = "mincurv") -> dict:
    """Figures of `promod laptime`: QSS lap time and speed range on the `method` line.

    "centreline" is the circuit's own reference line: for a circuit built from driven laps
    without a road width (`promod track from-laps --centre mean-path`) that is the line actually
    driven; with `--width-m` it is the recovered middle of the road. A summary for printing;
    `promod.lapsim.lap_time_estimate` is the speed profile itself.
    """
    if method == "centreline":
        profile, length = qss_lap(circuit, envelope_from_vehicle(params)), circuit.length
    elif method in METHODS:
        est = line_estimate(circuit, params, method=method)
        profile, length = est.profile, est.line_circuit.length
    else:
        raise ConfigError(f"--method must be one of {', '.join(LAPTIME_METHODS)}, got {method!r}")
    return {
        "track": circuit.name,
        "line": method,
        "lap_time_s": profile.lap_time,
        "v_max_mps": float(profile.v.max()),
        "v_min_mps": float(profile.v.min()),
        "line_length_m": length,
    }


def write_line(circuit: Circuit, out: Path, *, method: str = "mincurv") -> dict:
    """Compute a line, write it as `x_m,y_m` rows to `out` (atomically); figures of `promod line`."""
    if method not in METHODS:
        raise ConfigError(f"--method must be one of {', '.join(METHODS)}, got {method!r}")
    t0 = time.perf_counter()
    line = driving_line(circuit, method=method)
    elapsed = time.perf_counter() - t0
    xy = line.xy(circuit)
    rows = "\n".join(f"{x:.4f},{y:.4f}" for x, y in xy)
    write_atomic(Path(out), "# x_m,y_m\n" + rows + "\n")
    length = float(np.sum(np.hypot(*np.diff(np.vstack([xy, xy[:1]]), axis=0).T)))
    return {"track": circuit.name, "method": method, "length_m": length, "time_s": elapsed, "out": str(out)}


def make_driver(name: str, params: VehicleParams | VehicleModel, circuit: Circuit, **kw) -> BaselineDriver:
    """A driver by its CLI name (for a car's parameters or for a vehicle model itself)."""
    if name == "baseline":
        return BaselineDriver(params, circuit, **kw)
    raise ConfigError(f"--driver must be one of {', '.join(DRIVERS)}, got {name!r}")


def drive_laps(
    circuit: Circuit,
    params: VehicleParams,
    *,
    driver: str = "baseline",
    laps: int = 3,
    batch: int = 1,
    seed: int = 0,
    progress=None,
    vehicle: VehicleModel | None = None,
) -> tuple[BaselineDriver, SimResult]:
    """Drive `laps` flying laps with `batch` cars; the driver (its line, target) and the result.

    `vehicle` (e.g. an `FmuVehicle`) replaces `SingleTrack(params)` as the car: the driver learns
    that car's pedal and steering maps, and takes its line's speed targets from `params`' envelope.
    """
    if vehicle is None:
        model, drv = SingleTrack(params), make_driver(driver, params, circuit)
    else:
        model, drv = vehicle, make_driver(driver, vehicle, circuit, envelope=envelope_from_vehicle(params))
    result = simulate_laps(
        model, drv, circuit, batch=batch, laps=laps, rng=np.random.default_rng(seed), progress=progress
    )
    return drv, result


def lap_summary(lap: LapResult) -> dict:
    """One lap as JSON figures: completed, lap_time_s, failure, failure_s."""
    return {
        "completed": bool(lap.completed),
        "lap_time_s": None if not np.isfinite(lap.lap_time) else float(lap.lap_time),
        "failure": None if lap.failure is None else lap.failure.name.lower(),
        "failure_s": None if not np.isfinite(lap.failure_s) else float(lap.failure_s),
    }
