"""isCompleted, analyseDL, slipCheck and checkInEnvelope: what went wrong on a driven lap.

A lap is judged against the permissible corridor (`corridor_of`): where the car strayed from it
before the apex, the target line moves the other way; extreme slip before a failure says the
corner was too fast for any line.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from promod._types import FloatArray
from promod.adapt.track_analysis import Corner, MeanTrajectory, TrackInfo
from promod.adapt.variance import Observation, observation_variance
from promod.model.target_trajectory import TargetTrajectory
from promod.sim.results import LapResult, Trace
from promod.track import Circuit
from promod.vehicle import VehicleParams

__all__ = [
    "Corridor",
    "analyse_driving_line",
    "balance",
    "check_in_envelope",
    "corridor_of",
    "is_completed",
    "line_observation",
    "slip_check",
]

#: Half the car's width plus a little [m]: the CoG this far inside a border keeps the wheels on.
CAR_MARGIN = 1.0
#: The corridor is never narrower than the prior's band widened by this much [m] each side: a
#: reference driver's aims vary by a few centimetres only, and the car's own tracking error
#: (a few decimetres) is no excursion.
BAND_FLOOR = 0.5
#: Standard deviations of the prior's lateral spread that bound the corridor.
BAND_K = 2.0
#: Seconds before a failure where the car is already lost (sliding off, spinning): its path
#: there says nothing about the line it should have taken.
LOST_TAIL_S = 1.0
#: Least excursion [m] that makes a line observation after a failure, and on a completed lap.
MIN_EXCURSION_FAILED = 0.1
MIN_EXCURSION_COMPLETED = 0.5
#: Extra shift [m] beyond the excursion: the target moves so far that the car ends up inside.
EXTRA_SHIFT = 0.3
#: Half length [m] of a line move: full at the excursion, none this far before and after.
LINE_HALF = 60.0
#: Observation standard deviations: lateral position [m] (confident: the corridor is known) and
#: the relative step time kept where the line moves.
LINE_STD = 0.05
DT_KEEP_REL = 0.01
#: slipCheck thresholds: body sideslip [rad] and balance [rad at the road wheel] beyond what the
#: car shows at the limit in a clean lap (≈ 0.03-0.05 rad sideslip), over the last seconds before
#: the failure.
SLIP_SIDESLIP = 0.08
SLIP_BALANCE = 0.05
SLIP_WINDOW_S = 3.0


@dataclass(frozen=True, eq=False)
class Corridor:
    """The permissible corridor: lateral bounds lo < hi [m] (n > 0 left) on the grid s."""

    s: FloatArray
    lo: FloatArray
    hi: FloatArray
    length: float

    def at(self, s: FloatArray) -> tuple[FloatArray, FloatArray]:
        sp = np.append(self.s, self.length)
        s = np.mod(s, self.length)
        return (np.interp(s, sp, np.append(self.lo, self.lo[0])), np.interp(s, sp, np.append(self.hi, self.hi[0])))

    def excursion(self, s: FloatArray, n: FloatArray) -> FloatArray:
        """Signed distance [m] outside the corridor: > 0 beyond hi (left), < 0 beyond lo, else 0."""
        lo, hi = self.at(s)
        return np.where(n > hi, n - hi, np.where(n < lo, n - lo, 0.0))


def corridor_of(prior: TargetTrajectory, circuit: Circuit) -> Corridor:
    """The permissible corridor of a prior target: its ±`BAND_K`σ band widened to at least
    `BAND_FLOOR` beyond the mean, inside the borders less `CAR_MARGIN`.

    The band of the driving lines the target was built from stands in for the paper's "envelope
    of all demonstrations" (a generalized target has one too); the borders bound it.
    """
    n_mean, lo, hi = prior.corridor(circuit, k=BAND_K)
    lo = np.minimum(lo, n_mean - BAND_FLOOR)
    hi = np.maximum(hi, n_mean + BAND_FLOOR)
    w_left, w_right = circuit.widths(prior.s)
    lo = np.maximum(lo, -np.asarray(w_right) + CAR_MARGIN)
    hi = np.minimum(hi, np.asarray(w_left) - CAR_MARGIN)
    mid = 0.5 * (lo + hi)
    lo, hi = np.minimum(lo, mid - 0.05), np.maximum(hi, mid + 0.05)  # never empty
    return Corridor(prior.s.copy(), lo, hi, prior.length)


def is_completed(lap: LapResult) -> bool:
    """isCompleted: the car crossed the line at the end of the lap."""
    return bool(lap.completed)


def balance(trace: Trace, params: VehicleParams) -> FloatArray:
    """Balance [rad at the road wheel]: steering beyond what the car's turn needs kinematically.

    δ − l·r/v (road-wheel angle less wheelbase times the path curvature the yaw rate gives):
    > 0 understeer (the car turns less than it is steered), < 0 oversteer (counter-steer: the
    rear is beyond its limit). The paper's Fig. 12 balance plot.
    """
    v = np.maximum(trace.speed, 5.0)
    return trace.steer / params.steering.ratio - params.chassis.wheelbase * trace.r / v


def _before_failure(trace: Trace, tail_s: float) -> np.ndarray:
    return trace.t <= trace.t[-1] - tail_s if len(trace) else np.zeros(0, dtype=bool)


def _window(trace: Trace, info: TrackInfo, a: float, b: float) -> np.ndarray:
    """Mask of trace samples with s in the lap-forward interval [a, b]."""
    return (trace.s - a) % info.length <= info.ahead(a, b)


def line_observation(
    target: TargetTrajectory,
    tau: MeanTrajectory,
    corridor: Corridor,
    circuit: Circuit,
    s: float,
    excursion: float,
    kind: str,
    info: dict,
) -> Observation:
    """An observation that moves the mean line at s by −(excursion ± EXTRA_SHIFT), kept inside
    the corridor there, fading to no move `LINE_HALF` before and after (raised cosine).

    The move is observed at control points one basis spacing apart (with two unmoved anchors
    beyond each end), and the step time dt is kept at each: a single point moved many standard
    deviations of a few demonstrations away drags the line between it and the neighbouring
    corners wherever the demonstrations happened to correlate, metres off the track.
    """
    n_now = float(tau.at(tau.n, s))
    shift = -np.sign(excursion) * (abs(excursion) + EXTRA_SHIFT)
    lo, hi = (float(a[0]) for a in corridor.at(np.array([s])))
    shift = float(np.clip(n_now + shift, lo + 0.1, hi - 0.1)) - n_now
    sp = target.promp.basis.spacing
    k = int(np.ceil(LINE_HALF / sp))
    anchors = LINE_HALF + sp * np.array([1.0, 2.0])
    u = np.concatenate([np.linspace(-LINE_HALF, LINE_HALF, 2 * k + 1), -anchors, anchors])
    pts = np.mod(s + u, tau.length)
    bump = np.where(np.abs(u) <= LINE_HALF, 0.5 + 0.5 * np.cos(np.pi * u / LINE_HALF), 0.0)
    w_left, w_right = circuit.widths(pts)
    n_new = np.clip(
        tau.at(tau.n, pts) + shift * bump, CAR_MARGIN - np.asarray(w_right), np.asarray(w_left) - CAR_MARGIN
    )
    x, y, _ = circuit.to_cartesian(pts, n_new)
    dt = tau.at(tau.dt, pts)
    xy = np.full(pts.size, LINE_STD**2)
    ceiling = np.column_stack([xy, xy, (DT_KEEP_REL * dt) ** 2])
    var = observation_variance(target, pts, ("x", "y", "dt"), ceiling)
    what = {**info, "excursion_m": float(excursion), "n_from_m": n_now, "n_to_m": n_now + shift}
    return Observation(kind, pts, ("x", "y", "dt"), np.column_stack([x, y, dt]), var, s, what)


def analyse_driving_line(
    lap: LapResult,
    info: TrackInfo,
    corridor: Corridor,
    target: TargetTrajectory,
    tau: MeanTrajectory,
    circuit: Circuit,
) -> Observation | None:
    """analyseDL: the largest excursion from the corridor before the apex at or before the
    failure, as a line observation that moves the target back inside; None if there is none.

    The search runs from the failed corner's braking point to its apex, or to the failure when
    the car failed before the apex, leaving out the last `LOST_TAIL_S` before the failure.

    Parameters
    ----------
    lap : LapResult
        A failed lap (its trace and failure_s).
    info : TrackInfo
    corridor : Corridor
    target, tau : the target driven and its mean trajectory.
    circuit : Circuit
    """
    if lap.completed or not len(lap.trace) or not np.isfinite(lap.failure_s):
        return None
    corner = info.corner_at(lap.failure_s)
    if corner is None:
        return None
    tr = lap.trace
    end = (
        corner.apex_s
        if info.ahead(corner.brake_s, corner.apex_s) <= info.ahead(corner.brake_s, lap.failure_s)
        else lap.failure_s
    )
    mask = _window(tr, info, corner.brake_s, end) & _before_failure(tr, LOST_TAIL_S)
    if not mask.any():
        return None
    e = corridor.excursion(tr.s[mask], tr.n[mask])
    k = int(np.argmax(np.abs(e)))
    if abs(e[k]) < MIN_EXCURSION_FAILED:
        return None
    s = float(tr.s[mask][k])
    return line_observation(target, tau, corridor, circuit, s, float(e[k]), "line", {"corner": corner.index})


def slip_check(lap: LapResult, params: VehicleParams) -> bool:
    """slipCheck: extreme slip (|sideslip| > SLIP_SIDESLIP or |balance| > SLIP_BALANCE) in the
    `SLIP_WINDOW_S` before the failure: the corner was taken too fast, whatever the line."""
    tr = lap.trace
    if lap.completed or not len(tr):
        return False
    w = tr.t >= tr.t[-1] - SLIP_WINDOW_S
    fast = tr.speed[w] > 10.0
    if not fast.any():
        return False
    return bool(
        np.max(np.abs(tr.sideslip[w][fast])) > SLIP_SIDESLIP
        or np.max(np.abs(balance(tr, params)[w][fast])) > SLIP_BALANCE
    )


def check_in_envelope(
    lap: LapResult,
    info: TrackInfo,
    corridor: Corridor,
    target: TargetTrajectory,
    tau: MeanTrajectory,
    circuit: Circuit,
    *,
    max_points: int = 2,
) -> list[Observation]:
    """checkInEnvelope: on a completed lap, the largest excursions from the corridor (at least
    `MIN_EXCURSION_COMPLETED`, one per corner, at most `max_points`) as line observations."""
    tr = lap.trace
    if not lap.completed or not len(tr):
        return []
    e = corridor.excursion(tr.s, tr.n)
    found: dict[int, tuple[float, float]] = {}
    for c in info.corners:
        mask = _window(tr, info, c.brake_s, c.exit_s)
        if not mask.any():
            continue
        k = int(np.argmax(np.abs(e[mask])))
        ek = float(e[mask][k])
        if abs(ek) >= MIN_EXCURSION_COMPLETED:
            found[c.index] = (float(tr.s[mask][k]), ek)
    worst = sorted(found.items(), key=lambda kv: -abs(kv[1][1]))[:max_points]
    return [
        line_observation(target, tau, corridor, circuit, s, ek, "envelope", {"corner": ci}) for ci, (s, ek) in worst
    ]


def failed_corner(lap: LapResult, info: TrackInfo) -> Corner | None:
    """The corner a failed lap failed in (None for a completed lap)."""
    if lap.completed or not np.isfinite(lap.failure_s):
        return None
    return info.corner_at(lap.failure_s)
