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
    LINE_HALF,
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
from promod.model.target_lines import TargetLines
from promod.model.target_trajectory import TargetTrajectory
from promod.sim import LapResult, simulate_laps
from promod.track import Circuit
from promod.vehicle import SingleTrack, VehicleParams

__all__ = [
    "AdaptConfig",
    "AdaptState",
    "IterationLog",
    "adapt",
    "simulate",
    "simulate_samples",
    "simulate_with_samples",
    "start_state",
    "summary",
]

#: Speed factors of adaptSpeed for the 1st, 2nd, … failure at the same corner (the paper needs
#: up to five iterations per turn; a steeper sequence gets there in fewer).
SPEED_FACTORS = (0.96, 0.92, 0.88, 0.84, 0.80, 0.76)
#: How far ahead [m] the policy sees its target line: its longest preview (2 s) at the top speed
#: of the circuits (≈ 75 m/s). A line move cannot make the car fail before it is in view.
PREVIEW_M = 150.0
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
        Laps on lines sampled from the target (the distribution ProMoD drives from), driven in
        one batch with the mean lap (a few cars cost little more than one); after a completed
        lap on the mean, each corner where one of them fails is adapted as a failure of the mean
        is, and nothing is sped up while any fails. 0: the mean alone.
    stop_when_settled : bool
        End early once `settle_laps` iterations in a row changed nothing (the mean lap would be
        the same again; the sampled laps, drawn anew each time, found nothing either: a few
        such rounds, not one, before a failure rate of a few percent is believed gone).
    settle_laps : int
    keep_spread : bool
        Conditioning shifts the target's distribution without narrowing it (`cond`).
    separate : bool
        A line fix moves only the line's mean, a speed fix only the speed's (`cond`).
    """

    bandwidth: float = DEFAULT_BANDWIDTH
    speed_factors: tuple[float, ...] = SPEED_FACTORS
    envelope_limit: bool = True
    scale_step: float = SCALE_STEP
    scale_max: float = SCALE_MAX
    envelope_points: int = 1
    envelope_tries: int = 2
    samples: int = 7
    stop_when_settled: bool = True
    settle_laps: int = 3
    keep_spread: bool = False
    separate: bool = True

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
        "envelope" (corners of envelope fixes), "envelope_s" (their places), "before"} (before:
        the target without them, to go back to if the next lap fails where they act, `_blame`).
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


class _MeanAndSamples(ProModDriver):
    """ProMoD with car 0 on the target's mean line and every other car on a sampled line."""

    def reset(self, batch: int, *, rng: np.random.Generator) -> None:
        if batch == 1:  # the mean line alone: nothing to draw (a draw factorizes Σ_w, ~0.3 s)
            self.sample_lines = False
            super().reset(batch, rng=rng)
            self.sample_lines = True
            return
        super().reset(batch, rng=rng)
        x, y, v = (a.copy() for a in (self.lines.x, self.lines.y, self.lines.v))
        x[0], y[0], v[0] = self.mean_line.x[0], self.mean_line.y[0], self.mean_line.v[0]
        self.lines = TargetLines(self.lines.s, self.lines.length, x, y, v)

    def _new_laps(self, cars: np.ndarray) -> None:
        """Nothing: a car that crossed the line has driven its one lap (a new draw would
        factorize Σ_w again, once per step on which some car finishes)."""


def simulate_with_samples(
    target: TargetTrajectory,
    members: Sequence[Bundle],
    circuit: Circuit,
    car: SingleTrack,
    size: int,
    *,
    rng: np.random.Generator,
) -> tuple[LapResult, list[LapResult]]:
    """`simulate` and `size` laps on sampled lines in one batch of 1 + size cars: the mean lap
    and the sampled ones (a batch of a few cars costs little more than one car)."""
    driver = _MeanAndSamples(list(members), target, circuit, sample_lines=True)
    laps = [car_laps[0] for car_laps in simulate_laps(car, driver, circuit, batch=1 + size, laps=1, rng=rng)]
    return laps[0], laps[1:]


def _sample_failures(laps: Sequence[LapResult], info: TrackInfo) -> list[LapResult]:
    """The failed sampled laps to adapt after, one per corner they failed in (the earliest
    failure there), corners where most failed first; [] when all completed."""
    failed = [lap for lap in laps if not lap.completed and np.isfinite(lap.failure_s)]
    by_corner: dict[int | None, list[LapResult]] = {}
    for lap in failed:
        c = failed_corner(lap, info)
        by_corner.setdefault(None if c is None else c.index, []).append(lap)
    order = sorted(by_corner, key=lambda k: (-len(by_corner[k]), -1 if k is None else k))
    return [min(by_corner[k], key=lambda lap: float(lap.failure_s)) for k in order]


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

    Per iteration ProMoD drives one flying lap on the mean of the current target, in one batch
    with `config.samples` laps on sampled lines (`simulate_with_samples`). A failed lap gives a
    line observation before the failed corner's apex (`analyse_driving_line`) and, when none is
    found or the car slid (`slip_check`), a lower target speed into that corner (`adapt_speed`;
    each further failure there lowers it more). When the mean lap completed, the sampled laps'
    failures are treated alike (one per corner they failed in); when all complete, smaller
    corridor excursions become line observations (`check_in_envelope`) and under-used straights
    get more target speed (`speed_scaling`). What a completed lap led to is taken back when the
    next lap fails where it acts (`_blame`); any other failure of that lap is adapted as usual.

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
        if lap_fn is None:
            lap, drawn = simulate_with_samples(target, members, circuit, car, config.samples, rng=seeds[k])
        else:
            lap, drawn = lap_fn(target, seeds[k]), None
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
            if drawn is not None:
                samples = drawn
            else:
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
        failures = [lap] if not lap.completed else _sample_failures(samples, info)
        fail_lap = failures[0] if failures else None
        pending, state.pending = state.pending, None
        if not lap.completed:
            c0 = failed_corner(lap, info)
            rec.corner = None if c0 is None else c0.index
        blamed_s: set[int] = set()
        blamed_e: set[int] = set()
        unexplained = []
        for f_lap in failures:
            corner = failed_corner(f_lap, info)
            if corner is None:
                continue
            bs, be = _blame(pending, corner, float(f_lap.failure_s), info) if pending is not None else ([], [])
            blamed_s |= set(bs)
            blamed_e |= set(be)
            if not (bs or be):
                unexplained.append((corner, f_lap))
        if blamed_s or blamed_e:  # what the last completed lap led to made this one fail: take it back
            target = pending["before"]
            tau = calc_mean_trajectory(target, circuit)
            for c, f in zip(pending["corners"], pending["factors"], strict=True):
                state.scaled[c] = state.scaled.get(c, 1.0) / f
            state.blocked |= blamed_s
            for c in blamed_e:
                state.envelope_tries[c] = config.envelope_tries
            rec.reverted = sorted(blamed_s | blamed_e)
        for corner, f_lap in unexplained:  # every other failed corner is adapted (Algorithm 2)
            state.attempts[corner.index] = state.attempts.get(corner.index, 0) + 1
            line = analyse_driving_line(f_lap, info, corridor, target, tau, circuit)
            if line is not None:
                target = cond(target, [line], keep_spread=config.keep_spread, separate=config.separate)
                rec.observations.append(line)
                tau = calc_mean_trajectory(target, circuit)
            slip = slip_check(f_lap, params)
            rec.slip = slip if rec.slip is None else (rec.slip or slip)
            if line is None or slip:
                f = _speed_factor(config, state.attempts[corner.index], tau, info, corner, envelope)
                obs = adapt_speed(target, tau, info, corner, float(f_lap.failure_s), f)
                target = cond(target, [obs], keep_spread=config.keep_spread, separate=config.separate)
                rec.observations.append(obs)
                tau = calc_mean_trajectory(target, circuit)
        if fail_lap is None:
            before = target
            env = [
                o
                for o in check_in_envelope(lap, info, corridor, target, tau, circuit, max_points=len(info.corners))
                if state.envelope_tries.get(o.info["corner"], 0) < config.envelope_tries
            ][: config.envelope_points]
            for obs in env:
                state.envelope_tries[obs.info["corner"]] = state.envelope_tries.get(obs.info["corner"], 0) + 1
                target = cond(target, [obs], keep_spread=config.keep_spread, separate=config.separate)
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
                target = cond(target, scaling, keep_spread=config.keep_spread, separate=config.separate)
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
                    "envelope_s": [o.s_ref for o in env],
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


def _blame(pending: dict[str, Any], corner: Corner, failure_s: float, info: TrackInfo) -> tuple[list[int], list[int]]:
    """What the last completed lap led to that a failure (of the mean lap or a sampled one, at
    `failure_s` in `corner`) takes back: (scaled straights, envelope fixes), each by the corner
    index it was logged at.

    A scaling of the straight after corner c is blamed for a failure from c's apex (where the
    faster straight begins) to 40 m past the next corner's exit (the corner it is braked for):
    more speed can only hurt where it is driven and where it is braked off, and a failure before
    c's apex was there without it. An envelope fix at corner c (its line move centred at
    s_fix, `LINE_HALF` either side) is blamed for a failure from where the policy first sees the
    move (`PREVIEW_M` before it) to 40 m past the next corner's exit.
    """
    n_c = len(info.corners)
    blamed_s = []
    for c in pending["corners"]:
        start, nxt = info.corners[c], info.corners[(c + 1) % n_c]
        if info.ahead(start.apex_s, failure_s) <= info.ahead(start.apex_s, nxt.exit_s) + 40.0:
            blamed_s.append(c)
    blamed_e = []
    envelope = pending.get("envelope", [])
    for c, s_fix in zip(envelope, pending.get("envelope_s", [info.corners[c].apex_s for c in envelope]), strict=True):
        start, nxt = s_fix - LINE_HALF - PREVIEW_M, info.corners[(c + 1) % n_c]
        if info.ahead(start, failure_s) <= info.ahead(start, nxt.exit_s) + 40.0:
            blamed_e.append(c)
    return blamed_s, blamed_e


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
