"""Preparation and warm-up: approach the limit of a new track lap by lap on a growing envelope share.

The drivers of the paper's interview start well within the car's limits and go faster while laps
stay clean and get quicker; `WarmUpSchedule` says how the share moves, `run_schedule` runs it on
any lap function, `warm_up` with ProMoD in the closed loop.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from promod.drivers.promod_driver import ProModDriver
from promod.errors import ConfigError
from promod.generalize.experience import Experience
from promod.generalize.generalization import Generalization, generalize_track
from promod.generalize.speed import vehicle_envelope
from promod.lapsim.envelope import Envelope
from promod.model.bundle import Bundle
from promod.sim import simulate_laps
from promod.track import Circuit
from promod.vehicle import SingleTrack, VehicleModel, VehicleParams

__all__ = ["WarmUpLap", "WarmUpResult", "WarmUpSchedule", "prepare", "run_schedule", "warm_up"]


@dataclass(frozen=True)
class WarmUpSchedule:
    """How the envelope share moves from lap to lap (shares of the full envelope P).

    - a completed lap faster than the best so far (by `min_gain`): the share grows by `step`, up
      to `ceiling` (the share the driver used on its known tracks, `Experience.envelope_ceiling`)
      and never again to a share at which a lap failed (halfway there at most);
    - a completed lap that is not faster: one lap without improvement;
    - a failed lap: the share steps back by `back` (not below `floor`); it counts as a lap
      without improvement once some lap has completed;
    - the warm-up stops after `patience` laps in a row without improvement, or at `max_laps`.

    The share kept is the highest at which a lap completed, below every share that failed, whose
    fastest lap is within `lap_scatter` of the fastest lap of all (`floor` when none completed):
    the share the driver then races at. Not simply the share of the fastest single lap: one
    lap's time scatters by about half a percent (motor noise, the sampled line), as much as a
    step of the share is worth near the ceiling, so the fastest lap often lies one step lower by
    chance (Hockenheim: 92.84 s at 0.94, 93.0 s and 93.1 s at 0.946, then a median of 93.43 s
    over 16 laps at the 0.94 kept). A share whose laps are slower than that (the car slides) is
    not kept.

    Attributes
    ----------
    start : float
        Share of the first (preparation) lap.
    step : float
        Growth after a completed lap that improved.
    back : float
        Step back after a failed lap.
    ceiling, floor : float
        Bounds of the share.
    patience : int
        Laps in a row without improvement that end the warm-up.
    max_laps : int
        Most warm-up laps.
    min_gain : float
        Relative lap-time gain that counts as an improvement.
    lap_scatter : float
        Relative lap-time scatter of single laps: a higher share is kept when its fastest lap is
        within it of the fastest lap.
    """

    start: float = 0.85
    step: float = 0.03
    back: float = 0.06
    ceiling: float = 1.0
    floor: float = 0.6
    patience: int = 2
    max_laps: int = 12
    min_gain: float = 1e-3
    lap_scatter: float = 5e-3

    def __post_init__(self) -> None:
        if not (0.0 < self.floor <= self.start <= 1.5 and self.floor <= self.ceiling <= 1.5):
            raise ConfigError(
                f"warm-up: need 0 < floor ≤ start ≤ 1.5 and floor ≤ ceiling ≤ 1.5, got floor "
                f"{self.floor}, start {self.start}, ceiling {self.ceiling}"
            )
        if not (self.step > 0 and self.back > 0 and self.patience >= 1 and self.max_laps >= 1 and self.min_gain >= 0):
            raise ConfigError("warm-up: step and back must be > 0, patience and max_laps ≥ 1, min_gain ≥ 0")
        if not 0.0 <= self.lap_scatter < 0.1:
            raise ConfigError(f"warm-up: lap_scatter must be in [0, 0.1), got {self.lap_scatter}")

    def first(self) -> float:
        return min(self.start, self.ceiling)

    def next(self, fraction: float, completed: bool, improved: bool) -> float:
        """The share of the next lap after a lap at `fraction`."""
        if not completed:
            return max(self.floor, fraction - self.back)
        if improved:
            return min(self.ceiling, fraction + self.step)
        return fraction


@dataclass(frozen=True)
class WarmUpLap:
    """One warm-up lap: the share it ran at, whether it completed, its time [s] (NaN if not)."""

    envelope_fraction: float
    completed: bool
    lap_time_s: float

    def as_dict(self) -> dict:
        return {
            "envelope_fraction": float(self.envelope_fraction),
            "completed": bool(self.completed),
            "lap_time_s": float(self.lap_time_s) if math.isfinite(self.lap_time_s) else None,
        }


@dataclass(frozen=True)
class WarmUpResult:
    """The warm-up laps and the share kept (the highest that completed below every failure)."""

    laps: list[WarmUpLap] = field(default_factory=list)
    fraction: float = 1.0

    @property
    def completed(self) -> int:
        return sum(lap.completed for lap in self.laps)


def run_schedule(
    schedule: WarmUpSchedule,
    drive_lap: Callable[[float], tuple[bool, float]],
    progress: Callable[[WarmUpLap], None] | None = None,
) -> WarmUpResult:
    """Run the warm-up: `drive_lap(f)` drives one lap at share f and says (completed, lap time);
    `progress` is called with each lap as it is recorded (a progress bar).

    Returns
    -------
    WarmUpResult
    """
    f = schedule.first()
    laps: list[WarmUpLap] = []
    best_time, stale = np.inf, 0
    failed_at = np.inf  # the lowest share at which a lap failed
    while len(laps) < schedule.max_laps:
        completed, lap_time = drive_lap(f)
        lap_time = float(lap_time) if completed else float("nan")
        laps.append(WarmUpLap(f, bool(completed), lap_time))
        if progress is not None:
            progress(laps[-1])
        improved = bool(completed and lap_time < best_time * (1.0 - schedule.min_gain))
        if improved:
            best_time, stale = lap_time, 0
        elif completed or np.isfinite(best_time):
            stale += 1
        if not completed:
            failed_at = min(failed_at, f)
        if stale >= schedule.patience:
            break
        nxt = schedule.next(f, bool(completed), improved)
        if nxt >= failed_at:  # not back to where a lap failed: halfway there at most
            nxt = max(f, 0.5 * (f + failed_at)) if completed else nxt
            if nxt >= failed_at or abs(nxt - f) < 1e-3:
                nxt = f
        f = nxt
    ok = [lap for lap in laps if lap.completed and lap.envelope_fraction < failed_at]
    if ok:
        fastest = min(lap.lap_time_s for lap in ok)
        kept = max(lap.envelope_fraction for lap in ok if lap.lap_time_s <= fastest * (1.0 + schedule.lap_scatter))
    else:
        kept = schedule.floor
    return WarmUpResult(laps, float(kept))


def warm_up(
    generalization: Generalization,
    circuit: Circuit,
    members: list[Bundle],
    params: VehicleParams,
    *,
    schedule: WarmUpSchedule,
    rng: np.random.Generator,
    envelope: Envelope | None = None,
    vehicle: VehicleModel | None = None,
    progress: Callable[[WarmUpLap], None] | None = None,
) -> tuple[WarmUpResult, Generalization]:
    """The warm-up with ProMoD on `circuit`: one flying lap per share, on the generalized lines
    with that share's speeds. Returns the laps and the generalization at the share kept.

    `vehicle`: the car driven (e.g. an `FmuVehicle`; ProMoD reads its state fields); default the
    single-track model of `params`, whose envelope gives the speeds either way. `progress` is
    called after each lap (a progress bar)."""
    env = envelope if envelope is not None else vehicle_envelope(params)
    car = vehicle if vehicle is not None else SingleTrack(params)
    fields = tuple(car.state_fields)
    seeds = iter(rng.spawn(schedule.max_laps))
    targets: dict[float, Generalization] = {}

    def at(f: float) -> Generalization:
        key = round(f, 6)
        if key not in targets:
            targets[key] = generalization.with_envelope(circuit, f, envelope=env)
        return targets[key]

    def drive_lap(f: float) -> tuple[bool, float]:
        driver = ProModDriver(members, at(f).target, circuit, state_fields=fields)
        lap = simulate_laps(car, driver, circuit, batch=1, laps=1, rng=next(seeds)).laps[0][0]
        return bool(lap.completed), float(lap.lap_time)

    result = run_schedule(schedule, drive_lap, progress)
    return result, at(result.fraction)


def prepare(
    circuit: Circuit,
    experience: Experience,
    members: list[Bundle],
    params: VehicleParams,
    *,
    rng: np.random.Generator,
    warmup_rng: np.random.Generator,
    samples: int = 32,
    schedule: WarmUpSchedule | None = None,
    envelope: Envelope | None = None,
    vehicle: VehicleModel | None = None,
    progress: Callable[[WarmUpLap], None] | None = None,
) -> tuple[Generalization, WarmUpResult, Generalization]:
    """Preparation and warm-up on a new circuit: Algorithm 1 at the experience's ceiling (`rng`
    draws the lines), then `warm_up` (`schedule`, default `WarmUpSchedule` up to that ceiling;
    `warmup_rng`; `progress` after each lap). Returns the generalization, the warm-up and the
    generalization at the share kept, the target ProMoD then races on or adapts."""
    env = envelope if envelope is not None else vehicle_envelope(params)
    ceiling = experience.envelope_ceiling()
    gen = generalize_track(
        circuit, experience, params, samples=samples, rng=rng, envelope_fraction=ceiling, envelope=env
    )
    sched = schedule or WarmUpSchedule(ceiling=ceiling)
    warm, kept = warm_up(
        gen, circuit, members, params, schedule=sched, rng=warmup_rng, envelope=env, vehicle=vehicle, progress=progress
    )
    return gen, warm, kept
