"""One setup of a sweep, driven by ProMoD: the unit of work a process-pool or Ray worker runs.

`run_setup(task)` is a pure function of its `SetupTask`, which is what lets a local pool and a
Ray cluster agree and a rerun skip finished setups.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import asdict, dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from promod._types import FloatArray
from promod.drivers.promod_driver import ProModDriver
from promod.errors import ConfigError
from promod.model.ensemble import load_model
from promod.model.target_trajectory import TargetTrajectory
from promod.sim import SimResult, simulate_laps
from promod.sweep.setups import SetupSpec, setup_params
from promod.track import Circuit
from promod.track.library import load_track
from promod.vehicle import SingleTrack, VehicleParams

__all__ = ["SetupTask", "corners_of", "run_setup"]

#: A corner is where the reference line's curvature exceeds this [1/m] (radius < 250 m)...
CORNER_CURVATURE = 1.0 / 250.0
#: ...over at least this length [m]; corners closer than `CORNER_GAP` [m] are one.
CORNER_MIN_LENGTH, CORNER_GAP = 15.0, 40.0


@dataclass(frozen=True, slots=True)
class SetupTask:
    """Everything one setup's run depends on (its `key` names the result).

    Attributes
    ----------
    index : int
        Position of the setup in the file (output order only; not part of the key).
    setup : SetupSpec
    model : str
        Resolved model path (bundle or ensemble directory).
    track : str
        Circuit spec (built-in name or CSV path).
    laps, adapt, seed : int
        Laps driven, feature-adaptation iterations first, and the seed of all randomness
        (the same for every setup: common random numbers, so setups differ by the car only).
    demos : str or None
        Demonstration dataset for the target.
    samples : int
        Lines drawn by the generalization.
    target : str or None
        A stored target instead (`TargetTrajectory.save` file, `promod adapt` or `promod
        generalize` directory). With neither `demos` nor `target`, the track is generalized.
    source_digest : str
        Hash of the demonstrations' manifest or the target file: a changed source, a new key.
    """

    index: int
    setup: SetupSpec
    model: str
    track: str
    laps: int
    adapt: int = 0
    seed: int = 0
    demos: str | None = None
    samples: int = 32
    target: str | None = None
    source_digest: str = ""

    @property
    def key(self) -> str:
        """A hash of everything but `index`: equal keys, equal results."""
        d = asdict(self)
        d.pop("index")
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def corners_of(circuit: Circuit) -> FloatArray:
    """Corners of the reference line, shape (C, 2): start and end s [m] of each stretch where
    |κ| > CORNER_CURVATURE (merged across gaps < CORNER_GAP, at least CORNER_MIN_LENGTH long;
    a corner across the start line is split there)."""
    hot = np.abs(np.asarray(circuit.curvature, dtype=float)) > CORNER_CURVATURE
    s, ds = np.asarray(circuit.s, dtype=float), float(circuit.ds)
    runs: list[list[float]] = []
    for i in np.flatnonzero(hot):
        if runs and s[i] - runs[-1][1] <= CORNER_GAP:
            runs[-1][1] = s[i] + ds
        else:
            runs.append([s[i], s[i] + ds])
    out = [r for r in runs if r[1] - r[0] >= CORNER_MIN_LENGTH]
    return np.array(out, dtype=float).reshape(-1, 2)


def _corner_min_speeds(trace, corners: FloatArray) -> list[float | None]:
    speed = np.hypot(trace.vx, trace.vy)
    out: list[float | None] = []
    for lo, hi in corners:
        inside = (trace.s >= lo) & (trace.s < hi)
        out.append(float(speed[inside].min()) if inside.any() else None)
    return out


@lru_cache(maxsize=4)
def _members(model: str):
    return load_model(model)


@lru_cache(maxsize=4)
def _circuit(track: str) -> Circuit:
    return load_track(track)


@lru_cache(maxsize=4)
def _experience(model: str):
    try:
        from promod.generalize import load_experience
    except ImportError:  # pragma: no cover - the package ships with promod.generalize
        raise ConfigError("track generalization (promod.generalize) is not available; pass --demos") from None
    return load_experience(model)


@lru_cache(maxsize=4)
def _demo_target(demos: str, driver: str, track: str) -> TargetTrajectory:
    from promod.data import Dataset
    from promod.model.demonstrations import demonstrated_target

    return demonstrated_target(Dataset.open(demos), driver, _circuit(track))[1]


@lru_cache(maxsize=4)
def _stored_target(path: str, track: str) -> TargetTrajectory:
    from pathlib import Path

    from promod.errors import ModelError

    p = Path(path)
    if (p / "generalization.json").is_file():
        from promod.generalize import Generalization

        target = Generalization.load(p).target
    else:
        from promod.adapt.artifact import load_target

        target = load_target(p)
    circuit = _circuit(track)
    if abs(target.length - circuit.length) > 1e-6 * circuit.length:
        raise ModelError(
            f"{path}: a target of {target.length:.1f} m does not fit {circuit.name!r} "
            f"({circuit.length:.1f} m); give the target of --track"
        )
    return target


def _target(task: SetupTask, params: VehicleParams, members) -> TargetTrajectory:
    circuit = _circuit(task.track)
    if task.target is not None:
        return _stored_target(task.target, task.track)
    if task.demos is not None:
        driver = members[0].extra.get("driver")
        if not driver:
            raise ConfigError(f"{task.model}: the model names no driver; its demonstrations cannot be chosen")
        return _demo_target(task.demos, str(driver), task.track)
    from promod.generalize import generalize_track

    experience = _experience(task.model)
    gen = generalize_track(
        circuit,
        experience,
        params,
        samples=task.samples,
        rng=np.random.default_rng(task.seed),
        envelope_fraction=experience.envelope_ceiling(),
    )
    return gen.target


def _adapted(task: SetupTask, target: TargetTrajectory, params: VehicleParams, members) -> TargetTrajectory:
    try:
        from promod.adapt import adapt, start_state
    except ImportError:  # pragma: no cover - the package ships with promod.adapt
        raise ConfigError("--adapt needs feature adaptation (promod.adapt), which this installation lacks") from None
    state = start_state(target)
    adapt(state, members, _circuit(task.track), params, iterations=task.adapt, rng=np.random.default_rng(task.seed + 1))
    return state.best if state.best is not None else state.target


def run_setup(task: SetupTask) -> dict[str, Any]:
    """Drive one setup; its rows (column lists) and timings, JSON-ready.

    Returns
    -------
    dict
        {"key", "rows": {"lap", "completed", "lap_time_s", "failure", "corner_min_speed_mps"},
        "laps", "wall_s", "drive_s"}; lap times None where a lap did not complete.

    `run_setup(task)` is a pure function of its `SetupTask` (a small frozen, picklable value): the
    same task gives the same rows on any worker. Per process, the model, circuit and driving
    experience are loaded once and kept.

    The target trajectory comes from the driver's demonstrations on the track (`--demos`,
    `model.demonstrations.demonstrated_target`) or, without them, from track generalization
    (Algorithm 1, `promod.generalize`) on the setup's own envelope; with `adapt` > 0, that many
    iterations of feature adaptation (Algorithm 2, `promod.adapt`) run on the setup first. Then one
    car drives `laps` flying laps (a line drawn per lap; the network's state runs on across laps).
    """
    t0 = time.perf_counter()
    params = setup_params(task.setup)
    members = _members(task.model)
    circuit = _circuit(task.track)
    target = _target(task, params, members)
    if task.adapt > 0:
        target = _adapted(task, target, params, members)
    driver = ProModDriver(members, target, circuit)
    t1 = time.perf_counter()
    result: SimResult = simulate_laps(
        SingleTrack(params), driver, circuit, batch=1, laps=task.laps, rng=np.random.default_rng(task.seed)
    )
    corners = corners_of(circuit)
    laps = result[0]
    rows = {
        "lap": list(range(task.laps)),
        "completed": [bool(lap.completed) for lap in laps],
        "lap_time_s": [float(lap.lap_time) if lap.completed else None for lap in laps],
        "failure": [None if lap.failure is None else lap.failure.name.lower() for lap in laps],
        "corner_min_speed_mps": [_corner_min_speeds(lap.trace, corners) for lap in laps],
    }
    done = time.perf_counter()
    return {"key": task.key, "rows": rows, "laps": task.laps, "wall_s": done - t0, "drive_s": done - t1}
