"""Algorithm 2, the adaptation process: drive a lap, find what went wrong, condition the target.

The policy network is never retrained or changed, only the target trajectory it follows; every
iteration is logged (`IterationLog`) and `AdaptState` holds what adaptation resumes from.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from promod.adapt.lap_analysis import (
    Corridor,
    analyse_driving_line,
    balance,
    check_in_envelope,
    corridor_of,
    failed_corner,
    is_completed,
    slip_check,
)
from promod.adapt.speed import SCALE_MAX, SCALE_STEP, adapt_speed, speed_scaling
from promod.adapt.track_analysis import Corner, MeanTrajectory, TrackInfo, analyse_track, calc_mean_trajectory
from promod.adapt.variance import DEFAULT_BANDWIDTH, Observation, cond, process_variance
from promod.drivers.promod_driver import ProModDriver
from promod.errors import ModelError
from promod.lapsim.envelope import Envelope, envelope_from_vehicle
from promod.lapsim.qss import lateral_limit
from promod.model.bundle import Bundle
from promod.model.target_trajectory import TargetTrajectory
from promod.sim import LapResult, simulate_laps
from promod.track import Circuit
from promod.vehicle import SingleTrack, VehicleParams

__all__ = ["AdaptConfig", "AdaptState", "IterationLog", "adapt", "simulate", "start_state", "summary"]

#: Speed factors of adaptSpeed for the 1st, 2nd, … failure at the same corner (the paper needs
#: up to five iterations per turn; a steeper sequence gets there in fewer).
SPEED_FACTORS = (0.96, 0.92, 0.88, 0.84, 0.80, 0.76)
#: History arrays kept per iteration for the report (float32 traces, the mean target).
TRACE_KEYS = ("t", "s", "n", "x", "y", "speed", "steer", "throttle", "brake", "sideslip", "balance")


@dataclass(frozen=True)
class AdaptConfig:
    """Settings of the adaptation process.

    Attributes
    ----------
    bandwidth : float, m
        Taper support radius k of processVariance.
    speed_factors : tuple of float
        adaptSpeed factor for the k-th failure at one corner (the last repeats).
    envelope_limit : bool
        Let the car's performance envelope (lapsim) make the first speed step larger where the
        target's corner speed exceeds the car's lateral limit.
    scale_step, scale_max : float
        speedScaling factor per completed lap and its cap per straight.
    envelope_points : int
        At most this many checkInEnvelope observations per completed lap.
    envelope_tries : int
        At most this many checkInEnvelope observations per corner in all.
    samples : int
        After a completed lap on the mean, this many laps on lines sampled from the target (the
        distribution ProMoD drives from); a corner where one of them fails is adapted as a
        failure of the mean is, and nothing is sped up while any fails. 0: the mean alone.
    stop_when_settled : bool
        End early once `settle_laps` iterations in a row changed nothing (the mean lap would be
        the same again; the sampled laps, drawn anew each time, found nothing either: a few
        such rounds, not one, before a failure rate of a few percent is believed gone).
    settle_laps : int
    """

    bandwidth: float = DEFAULT_BANDWIDTH
    speed_factors: tuple[float, ...] = SPEED_FACTORS
    envelope_limit: bool = True
    scale_step: float = SCALE_STEP
    scale_max: float = SCALE_MAX
    envelope_points: int = 1
    envelope_tries: int = 2
    samples: int = 4
    stop_when_settled: bool = True
    settle_laps: int = 3

    def to_json(self) -> dict[str, Any]:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


@dataclass
class IterationLog:
    """One iteration: the lap driven and what was conditioned after it.

    Attributes
    ----------
    i : int
    completed : bool
    failure : str or None
        Failure kind (off_track, spin, stall, numerical, timeout).
    failure_s_m : float or None, m
    lap_time_s : float or None, s
    distance_m : float, m
        Distance along the reference line covered (the lap length when completed).
    corner : int or None
        The corner (TrackInfo index) the lap failed in.
    slip : bool or None
        slipCheck's verdict on a failed lap.
    observations : list of Observation
        Applied after this lap, in order.
    reverted : list of int
        Corners whose envelope fix, or whose straight's scaling, after the last completed lap
        this lap's failure took back.
    wall_s : float, s
        Time of the iteration: lap(s), analysis, conditioning.
    samples, samples_completed : int
        Laps driven on sampled lines after a completed lap on the mean, and how many completed.
    sample_failures : list of dict
        {"corner", "failure", "s_m"} of each sampled lap that failed.
    """

    i: int
    completed: bool
    failure: str | None
    failure_s_m: float | None
    lap_time_s: float | None
    distance_m: float
    corner: int | None = None
    slip: bool | None = None
    observations: list[Observation] = field(default_factory=list)
    reverted: list[int] = field(default_factory=list)
    wall_s: float = 0.0
    samples: int = 0
    samples_completed: int | None = None
    sample_failures: list[dict[str, Any]] = field(default_factory=list)

    def to_json(self, full: bool = True) -> dict[str, Any]:
        """The issue's per-iteration record; `full` adds what the log keeps besides."""
        out = {
            "i": self.i,
            "completed": self.completed,
            "failure": self.failure,
            "failure_s_m": self.failure_s_m,
            "lap_time_s": self.lap_time_s,
            "distance_m": self.distance_m,
            "observations": [o.to_json() if full else {"kind": o.kind, "s_m": o.s_ref} for o in self.observations],
        }
        if full:
            out |= {
                "corner": self.corner,
                "slip": self.slip,
                "reverted": self.reverted,
                "wall_s": self.wall_s,
                "samples": self.samples,
                "samples_completed": self.samples_completed,
                "sample_failures": self.sample_failures,
            }
        return out

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> IterationLog:
        return cls(
            d["i"],
            d["completed"],
            d["failure"],
            d["failure_s_m"],
            d["lap_time_s"],
            d["distance_m"],
            d.get("corner"),
            d.get("slip"),
            [Observation.from_json(o) for o in d["observations"]],
            list(d.get("reverted", [])),
            float(d.get("wall_s", 0.0)),
            int(d.get("samples", 0)),
            d.get("samples_completed"),
            list(d.get("sample_failures", [])),
        )


@dataclass
class AdaptState:
    """Everything the adaptation resumes from.

    Attributes
    ----------
    prior : TargetTrajectory
        The start target with its covariance processed (processVariance): the corridor, the
        track analysis and the report's "before" come from it.
    target : TargetTrajectory
        The target the next iteration drives.
    best : TargetTrajectory or None
        The result (what `promod drive --target` drives): the target of the latest completed
        lap whose sampled laps all completed too (see `_best_key`).
    best_iteration : int or None
    iterations : list of IterationLog
    attempts : dict corner index → failures there so far
    scaled : dict corner index → speed factor applied so far to the straight after it
    blocked : set of corner indices whose straight is not scaled again
    envelope_tries : dict corner index → checkInEnvelope observations there so far (at most
        `AdaptConfig.envelope_tries` each: an excursion the line cannot cure is the policy's)
    pending : dict or None
        What the last completed lap led to: {"iteration", "corners", "factors" (scaled straights),
        "envelope" (corners of envelope fixes), "before"} (before: the target without them, to go
        back to if the next lap fails at those corners or after those straights).
    history : list of dict
        Per iteration the driven trace and the mean target driven (arrays, for the report).
    """

    prior: TargetTrajectory
    target: TargetTrajectory
    best: TargetTrajectory | None = None
    best_iteration: int | None = None
    iterations: list[IterationLog] = field(default_factory=list)
    attempts: dict[int, int] = field(default_factory=dict)
    scaled: dict[int, float] = field(default_factory=dict)
    blocked: set[int] = field(default_factory=set)
    envelope_tries: dict[int, int] = field(default_factory=dict)
    pending: dict[str, Any] | None = None
    history: list[dict[str, np.ndarray]] = field(default_factory=list)


def start_state(target: TargetTrajectory, *, bandwidth: float = DEFAULT_BANDWIDTH) -> AdaptState:
    """A fresh adaptation of `target`: its covariance processed, nothing driven yet."""
    prior = process_variance(target, bandwidth=bandwidth)
    return AdaptState(prior=prior, target=prior)


def simulate(
    target: TargetTrajectory, members: Sequence[Bundle], circuit: Circuit, car: SingleTrack, *, rng: np.random.Generator
) -> LapResult:
    """simulate: one flying lap of ProMoD on the target's mean line (the network unchanged)."""
    driver = ProModDriver(list(members), target, circuit, sample_lines=False)
    return simulate_laps(car, driver, circuit, batch=1, laps=1, rng=rng)[0][0]


def simulate_samples(
    target: TargetTrajectory,
    members: Sequence[Bundle],
    circuit: Circuit,
    car: SingleTrack,
    size: int,
    *,
    rng: np.random.Generator,
) -> list[LapResult]:
    """`size` flying laps of ProMoD, each on a line sampled from the target (one batch)."""
    driver = ProModDriver(list(members), target, circuit, sample_lines=True)
    return [car_laps[0] for car_laps in simulate_laps(car, driver, circuit, batch=size, laps=1, rng=rng)]


def _worst_sample(laps: Sequence[LapResult], info: TrackInfo) -> LapResult | None:
    """The failed sampled lap to adapt after: one at the corner most of them failed in (the
    earliest such failure); None when all completed."""
    failed = [lap for lap in laps if not lap.completed and np.isfinite(lap.failure_s)]
    if not failed:
        return None
    corners = [failed_corner(lap, info) for lap in failed]
    counts: dict[int, int] = {}
    for c in corners:
        if c is not None:
            counts[c.index] = counts.get(c.index, 0) + 1
    if not counts:
        return failed[0]
    top = max(counts, key=lambda k: counts[k])
    return min(
        (lap for lap, c in zip(failed, corners, strict=True) if c is not None and c.index == top),
        key=lambda lap: float(lap.failure_s),
    )


def _distance(lap: LapResult, length: float) -> float:
    if lap.completed:
        return float(length)
    tr = lap.trace
    if not len(tr):
        return 0.0
    ds = np.diff(tr.s)
    ds = (ds + 0.5 * length) % length - 0.5 * length
    return float(np.clip(np.sum(ds) + (tr.s[0] + 0.5 * length) % length - 0.5 * length, 0.0, length))


def _speed_factor(
    config: AdaptConfig, attempt: int, tau: MeanTrajectory, info: TrackInfo, corner: Corner, envelope: Envelope | None
) -> float:
    """The adaptSpeed factor for the `attempt`-th failure (1-based) at `corner`: the configured
    sequence, lower where the target's corner speed is beyond the car's lateral limit."""
    seq = config.speed_factors
    f = seq[min(attempt, len(seq)) - 1]
    if envelope is None:
        return f
    a, b = corner.entry_s, corner.exit_s
    idx = np.flatnonzero((tau.s - a) % tau.length <= info.ahead(a, b))
    if idx.size:
        v_lim = lateral_limit(np.abs(tau.kappa[idx]), envelope)
        ratio = float(np.max(tau.v[idx] / v_lim))
        if ratio > 1.0:
            f = min(f, 0.98 / ratio)
    return float(max(f, 0.5))


def _record(lap: LapResult, tau: MeanTrajectory, params: VehicleParams) -> dict[str, np.ndarray]:
    tr = lap.trace
    cols = {
        "t": tr.t,
        "s": tr.s,
        "n": tr.n,
        "x": tr.x,
        "y": tr.y,
        "speed": tr.speed,
        "steer": tr.steer,
        "throttle": tr.throttle,
        "brake": tr.brake,
        "sideslip": tr.sideslip,
        "balance": balance(tr, params) if len(tr) else np.zeros(0),
    }
    out = {f"trace_{k}": np.asarray(v, dtype=np.float32) for k, v in cols.items()}
    out |= {
        "target_x": tau.x.astype(np.float32),
        "target_y": tau.y.astype(np.float32),
        "target_n": tau.n.astype(np.float32),
        "target_v": tau.v.astype(np.float32),
    }
    return out


def adapt(
    state: AdaptState,
    members: Sequence[Bundle],
    circuit: Circuit,
    params: VehicleParams,
    *,
    iterations: int,
    rng: np.random.Generator,
    config: AdaptConfig | None = None,
    progress: Callable[[int, IterationLog], None] | None = None,
    lap_fn: Callable[[TargetTrajectory, np.random.Generator], LapResult] | None = None,
    sample_fn: Callable[[TargetTrajectory, int, np.random.Generator], list[LapResult]] | None = None,
) -> AdaptState:
    """Run `iterations` more iterations of Algorithm 2 on `state` (changed in place, returned).

    Per iteration ProMoD drives one flying lap on the mean of the current target (`simulate`). A
    failed lap gives a line observation before the failed corner's apex (`analyse_driving_line`)
    and, when none is found or the car slid (`slip_check`), a lower target speed into that corner
    (`adapt_speed`; each further failure there lowers it more). A completed lap is followed by
    `config.samples` laps on sampled lines, whose failures are treated alike; when all complete,
    smaller corridor excursions become line observations (`check_in_envelope`) and under-used
    straights get more target speed (`speed_scaling`). What a completed lap led to is taken back
    when the next lap fails at those corners or after those straights.

    Parameters
    ----------
    state : AdaptState
        `start_state(target)` for a new adaptation, or a loaded artifact's to resume.
    members : sequence of Bundle
        The ProMoD model (one bundle or an ensemble's members); never changed.
    circuit : Circuit
        The target's track.
    params : VehicleParams
        The car driven (it may differ from the demonstrations').
    iterations : int
        Laps to drive at most (fewer when `config.stop_when_settled` and nothing changes).
    rng : numpy.random.Generator
        Seeds each lap's simulation (ProMoD on the mean line draws nothing; kept for samples).
    config : AdaptConfig, optional
    progress : callable(i, IterationLog), optional
        Called after each iteration.
    lap_fn : callable(target, rng) -> LapResult, optional
        Drives the lap instead of `simulate` (ProMoD on the mean line): a test's synthetic car.
    sample_fn : callable(target, size, rng) -> list of LapResult, optional
        Drives the sampled laps instead of `simulate_samples`.
    """
    config = config or AdaptConfig()
    if iterations < 1:
        raise ModelError(f"adapt: iterations must be ≥ 1, got {iterations}")
    if abs(state.target.length - circuit.length) > 1e-6 * circuit.length:
        raise ModelError(
            f"adapt: the target of {state.target.track!r} ({state.target.length:.1f} m) does not fit "
            f"circuit {circuit.name!r} ({circuit.length:.1f} m)"
        )
    car = SingleTrack(params)
    envelope = envelope_from_vehicle(params) if config.envelope_limit else None
    corridor: Corridor = corridor_of(state.prior, circuit)
    info: TrackInfo = analyse_track(calc_mean_trajectory(state.prior, circuit))  # 𝓘^track
    seeds = rng.spawn(iterations)
    calm = 0  # consecutive iterations that changed nothing
    for k in range(iterations):
        t0 = time.perf_counter()
        i = len(state.iterations)
        target = state.target
        tau = calc_mean_trajectory(target, circuit)
        lap = simulate(target, members, circuit, car, rng=seeds[k]) if lap_fn is None else lap_fn(target, seeds[k])
        rec = IterationLog(
            i,
            is_completed(lap),
            None if lap.failure is None else lap.failure.name.lower(),
            float(lap.failure_s) if np.isfinite(lap.failure_s) else None,
            float(lap.lap_time) if lap.completed else None,
            _distance(lap, circuit.length),
        )
        state.history.append(_record(lap, tau, params))
        samples: list[LapResult] = []
        if lap.completed and config.samples > 0:
            srng = np.random.default_rng(seeds[k].integers(2**63))
            samples = (
                simulate_samples(target, members, circuit, car, config.samples, rng=srng)
                if sample_fn is None
                else sample_fn(target, config.samples, srng)
            )
            rec.samples, rec.samples_completed = len(samples), sum(s.completed for s in samples)
            for s in samples:
                if not s.completed and s.failure is not None:
                    c = failed_corner(s, info)
                    rec.sample_failures.append(
                        {
                            "corner": None if c is None else c.index,
                            "failure": s.failure.name.lower(),
                            "s_m": float(s.failure_s) if np.isfinite(s.failure_s) else None,
                        }
                    )
        if lap.completed:
            rec.lap_time_s = float(lap.lap_time)
            if state.best_iteration is None or _best_key(rec) > _best_key(state.iterations[state.best_iteration]):
                state.best, state.best_iteration = target, i
        fail_lap = lap if not lap.completed else _worst_sample(samples, info)
        pending, state.pending = state.pending, None
        corner = failed_corner(fail_lap, info) if fail_lap is not None else None
        if not lap.completed:
            rec.corner = None if corner is None else corner.index
        blamed_s: list[int] = []
        blamed_e: list[int] = []
        if pending is not None and corner is not None:
            n_c = len(info.corners)
            blamed_s = [c for c in pending["corners"] if corner.index in (c, (c + 1) % n_c)]
            blamed_e = [c for c in pending.get("envelope", []) if corner.index in ((c - 1) % n_c, c, (c + 1) % n_c)]
        if blamed_s or blamed_e:  # what the last completed lap led to made this one fail: take it back
            target = pending["before"]
            for c, f in zip(pending["corners"], pending["factors"], strict=True):
                state.scaled[c] = state.scaled.get(c, 1.0) / f
            state.blocked |= set(blamed_s)
            for c in blamed_e:
                state.envelope_tries[c] = config.envelope_tries
            rec.reverted = sorted(set(blamed_s) | set(blamed_e))
        elif fail_lap is not None:
            if corner is not None:
                state.attempts[corner.index] = state.attempts.get(corner.index, 0) + 1
                line = analyse_driving_line(fail_lap, info, corridor, target, tau, circuit)
                if line is not None:
                    target = cond(target, [line])
                    rec.observations.append(line)
                rec.slip = slip_check(fail_lap, params)
                if line is None or rec.slip:
                    tau = calc_mean_trajectory(target, circuit)
                    f = _speed_factor(config, state.attempts[corner.index], tau, info, corner, envelope)
                    obs = adapt_speed(target, tau, info, corner, float(fail_lap.failure_s), f)
                    target = cond(target, [obs])
                    rec.observations.append(obs)
        else:
            before = target
            env = [
                o
                for o in check_in_envelope(lap, info, corridor, target, tau, circuit, max_points=len(info.corners))
                if state.envelope_tries.get(o.info["corner"], 0) < config.envelope_tries
            ][: config.envelope_points]
            for obs in env:
                state.envelope_tries[obs.info["corner"]] = state.envelope_tries.get(obs.info["corner"], 0) + 1
                target = cond(target, [obs])
                rec.observations.append(obs)
            tau = calc_mean_trajectory(target, circuit) if env else tau
            scaling = speed_scaling(
                target,
                tau,
                lap,
                info,
                scaled=state.scaled,
                blocked=state.blocked,
                step=config.scale_step,
                cap=config.scale_max,
            )
            if scaling:
                target = cond(target, scaling)
                rec.observations += scaling
            corners = [o.info["corner"] for o in scaling]
            factors = [o.info["factor"] for o in scaling]
            for c, f in zip(corners, factors, strict=True):
                state.scaled[c] = state.scaled.get(c, 1.0) * f
            if env or scaling:
                state.pending = {
                    "iteration": i,
                    "corners": corners,
                    "factors": factors,
                    "envelope": [o.info["corner"] for o in env],
                    "before": before,
                }
        state.target = target
        rec.wall_s = time.perf_counter() - t0
        state.iterations.append(rec)
        if progress is not None:
            progress(i, rec)
        settled = lap.completed and not rec.observations and fail_lap is None and not rec.reverted
        calm = calm + 1 if settled else 0
        if config.stop_when_settled and calm >= config.settle_laps:
            break
    return state


def _best_key(rec: IterationLog) -> tuple[bool, int, float]:
    """Which completed lap's target is the result: the latest whose sampled laps all completed
    (the most adapted target that held; each is driven once, so a faster one from before a fix
    is no better evidenced), else the most sampled laps completed, then the fastest."""
    clean = rec.samples_completed is not None and rec.samples_completed == rec.samples
    return (clean, rec.i if clean else (rec.samples_completed or 0), 0.0 if clean else -(rec.lap_time_s or np.inf))


def summary(state: AdaptState, track: str, time_s: float) -> dict[str, Any]:
    """The issue's JSON: {track, iterations, first_complete_iteration, final_lap_time_s,
    scaling_gain_s, time_s}.

    first_complete_iteration is the first iteration whose lap completed (0: the first lap did),
    None if none did. final_lap_time_s is the lap time on the mean of the result's target (the
    latest completed lap whose sampled laps completed too, `_best_key`). scaling_gain_s is what
    the kept speed scalings gained: the sum, over the laps after a completed lap that scaled
    (and that completed and took nothing back), of the lap time before less the lap time after;
    0.0 when nothing was scaled, None without a completed lap.
    """
    its = state.iterations
    first = next((r.i for r in its if r.completed), None)
    final = None if state.best_iteration is None else its[state.best_iteration].lap_time_s
    gain = None
    if first is not None:
        gain = 0.0
        for a, b in zip(its, its[1:], strict=False):
            if any(o.kind == "scaling" for o in a.observations) and b.completed and not b.reverted:
                gain += a.lap_time_s - b.lap_time_s
    return {
        "track": track,
        "iterations": [r.to_json(full=False) for r in its],
        "first_complete_iteration": first,
        "final_lap_time_s": final,
        "scaling_gain_s": gain,
        "time_s": time_s,
    }
