"""Driver feedback per corner: where a lap gains or loses time against a reference lap, and why.

What a race engineer reads off a data logger after a run, corner by corner: speeds, braking,
the time gained or lost and the car's balance (details in `corner_feedback`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from promod._types import FloatArray
from promod.adapt import Corner, TrackInfo, balance
from promod.errors import PromodError
from promod.sim.results import LapResult, Trace
from promod.vehicle import VehicleParams

__all__ = ["CornerFeedback", "PhaseBalance", "corner_feedback", "delta_time", "median_lap", "time_at_distance"]

#: Half length [m] of the apex phase around the apex; entry is before it, exit after it.
APEX_HALF_M = 10.0
#: Distance [m] before a corner's braking point where its brake point is searched from.
BRAKE_SEARCH_M = 200.0
#: Brake pedal above which the driver is braking [0, 1].
BRAKE_ON = 0.05
#: Mean understeer balance [rad at the road wheel] beyond which a phase is called understeer
#: (above) or oversteer (below minus it); between them the car is neutral. A clean lap at the
#: limit shows a few mrad.
BALANCE_NEUTRAL = 0.004


class FeedbackError(PromodError, ValueError):
    """Corner feedback cannot be computed from the laps given."""


@dataclass(frozen=True)
class PhaseBalance:
    """Balance of one corner phase.

    Attributes
    ----------
    understeer_mrad : float or None
        Mean of (δ − l·r/v) times the corner's direction [mrad at the road wheel]: > 0 the car
        turns less than it is steered (understeer), < 0 more (oversteer, counter-steer).
    slip_deg : float or None
        Mean absolute body slip angle |atan(vy/vx)| [deg].
    verdict : str
        "understeer", "oversteer" or "neutral" (`BALANCE_NEUTRAL`); "–" without samples.
    """

    understeer_mrad: float | None
    slip_deg: float | None
    verdict: str


@dataclass(frozen=True)
class CornerFeedback:
    """One corner of lap A (ProMoD) against lap B (the reference). Speeds m/s, distances m.

    `delta_time_s` > 0: lap A loses time in the corner (from its braking point to its exit).
    Brake points are reference-line s where the main braking begins (the run of braking samples
    with the most brake in all: a short tap on a straight before it is no brake point);
    `brake_point_delta_m` > 0: A brakes later than B.
    None where the lap has no sample (a failed lap before the corner) or does not brake.
    """

    corner: int
    direction: str
    brake_s_m: float
    apex_s_m: float
    exit_s_m: float
    entry_speed: float | None
    entry_speed_ref: float | None
    apex_speed: float | None
    apex_speed_ref: float | None
    exit_speed: float | None
    exit_speed_ref: float | None
    min_speed: float | None
    min_speed_ref: float | None
    brake_point_m: float | None
    brake_point_ref_m: float | None
    brake_point_delta_m: float | None
    peak_brake: float | None
    peak_brake_ref: float | None
    delta_time_s: float | None
    balance: dict[str, PhaseBalance]
    balance_ref: dict[str, PhaseBalance]

    def to_json(self) -> dict:
        return asdict(self)


def _unwrapped_s(trace: Trace, length: float) -> FloatArray:
    """The lap's distance from the start line [m], monotone (s wraps at `length` in the trace)."""
    ds = np.diff(trace.s)
    ds = (ds + 0.5 * length) % length - 0.5 * length
    s0 = (trace.s[0] + 0.5 * length) % length - 0.5 * length
    return np.maximum.accumulate(np.concatenate([[s0], s0 + np.cumsum(ds)]))


def time_at_distance(lap: LapResult, length: float, s: FloatArray) -> FloatArray:
    """Time [s] since the start line at which the lap passed reference-line distance s.

    s in [0, length]; NaN beyond where a failed lap ended.
    """
    tr = lap.trace
    if len(tr) < 2:
        return np.full(np.shape(s), np.nan)
    su, t = _unwrapped_s(tr, length), np.asarray(tr.t, dtype=float)
    if su[0] > 0.0:  # the lap's clock starts at the line crossing
        su, t = np.concatenate([[0.0], su]), np.concatenate([[0.0], t])
    if lap.completed and np.isfinite(lap.lap_time) and su[-1] < length:  # and stops at the next one
        su, t = np.append(su, length), np.append(t, lap.lap_time)
    out = np.interp(s, su, t)
    return np.where(np.asarray(s) > su[-1] + 1e-9, np.nan, out)


def delta_time(lap: LapResult, ref: LapResult, length: float, s: FloatArray) -> FloatArray:
    """Δt(s) = t_lap(s) − t_ref(s) [s]: > 0 where `lap` is behind `ref` (the logger's delta)."""
    return time_at_distance(lap, length, s) - time_at_distance(ref, length, s)


def median_lap(laps: Sequence[LapResult]) -> LapResult:
    """The completed lap whose time is the median (the lower middle one of an even count)."""
    done = sorted((lap for lap in laps if lap.completed), key=lambda lap: lap.lap_time)
    if not done:
        raise FeedbackError("corner feedback: no completed lap; drive more laps or adapt the target first")
    return done[(len(done) - 1) // 2]


def _ahead(a: float, b: float, length: float) -> float:
    return float((b - a) % length)


def _window(su: FloatArray, a: float, b: float, length: float) -> np.ndarray:
    """Mask of samples (unwrapped s) inside the lap-forward interval [a, b]."""
    return (np.mod(su, length) - a) % length <= _ahead(a, b, length)


def _at(su: FloatArray, values: FloatArray, s: float, length: float) -> float | None:
    """values at reference-line s of this lap (None when the lap never got there)."""
    s = float(s % length)
    if s > su[-1] + 1e-9 or s < su[0] - 1e-9:
        return None
    return float(np.interp(s, su, values))


def _phase(mask: np.ndarray, bal: FloatArray, slip: FloatArray, direction: int) -> PhaseBalance:
    if not mask.any():
        return PhaseBalance(None, None, "–")
    us = float(direction * np.mean(bal[mask]))
    verdict = "understeer" if us > BALANCE_NEUTRAL else "oversteer" if us < -BALANCE_NEUTRAL else "neutral"
    return PhaseBalance(1e3 * us, float(np.degrees(np.mean(np.abs(slip[mask])))), verdict)


def _one_lap(lap: LapResult, c: Corner, length: float, params: VehicleParams, prev_exit: float) -> dict:
    tr = lap.trace
    if len(tr) < 2:
        return {
            "entry": None,
            "apex": None,
            "exit": None,
            "min": None,
            "brake_point": None,
            "peak": None,
            "balance": {k: PhaseBalance(None, None, "–") for k in ("entry", "apex", "exit")},
        }
    su = _unwrapped_s(tr, length)
    corner = _window(su, c.entry_s, c.exit_s, length)
    search_from = c.brake_s - min(BRAKE_SEARCH_M, _ahead(prev_exit, c.brake_s, length))
    zone = _window(su, search_from, c.apex_s, length)
    braking = zone & (tr.brake > BRAKE_ON)
    brake_point = None
    if braking.any():  # where the main braking (the run of samples braking hardest in all) begins
        idx = np.flatnonzero(braking)
        order = idx[np.argsort((np.mod(su[idx], length) - search_from) % length, kind="stable")]
        runs = np.split(order, np.flatnonzero(np.diff(order) != 1) + 1)  # consecutive samples, driving order
        main = max(runs, key=lambda r: float(tr.brake[r].sum()))
        brake_point = float(np.mod(su[main[0]], length))
    bal = balance(tr, params)
    a_lo, a_hi = c.apex_s - APEX_HALF_M, c.apex_s + APEX_HALF_M
    phases = {
        "entry": corner & ~_window(su, a_lo, c.exit_s, length),
        "apex": corner & _window(su, a_lo, a_hi, length),
        "exit": corner & ~_window(su, c.entry_s, a_hi, length),
    }
    return {
        "entry": _at(su, tr.speed, c.entry_s, length),
        "apex": _at(su, tr.speed, c.apex_s, length),
        "exit": _at(su, tr.speed, c.exit_s, length),
        "min": float(tr.speed[corner].min()) if corner.any() else None,
        "brake_point": brake_point,
        "peak": float(tr.brake[zone].max()) if zone.any() else None,
        "balance": {k: _phase(m, bal, tr.sideslip, c.direction) for k, m in phases.items()},
    }


def _corner_delta(lap: LapResult, ref: LapResult, c: Corner, length: float) -> float | None:
    """Time lost [s] from the corner's braking point to its exit (across the line if it wraps)."""
    pts = np.array([c.brake_s, c.exit_s, 0.0, length])
    d = delta_time(lap, ref, length, pts)
    if c.brake_s <= c.exit_s:
        v = d[1] - d[0]
    else:
        v = (d[3] - d[0]) + (d[1] - d[2])
    return float(v) if np.isfinite(v) else None


def corner_feedback(lap: LapResult, ref: LapResult, info: TrackInfo, params: VehicleParams) -> list[CornerFeedback]:
    """Feedback per corner of `lap` against `ref` on the corners of `info`.

    Parameters
    ----------
    lap, ref : LapResult
        The lap judged (e.g. ProMoD's median lap, `median_lap`) and the yardstick (e.g. the
        reference driver's best lap); a failed `lap` gives None past where it ended.
    info : TrackInfo
        Corners in driving order (`promod.adapt.analyse_track`).
    params : VehicleParams
        The car (its wheelbase and steering ratio give the balance).

    Returns
    -------
    list of CornerFeedback
        One per corner of `info`, in driving order.

    Per corner, for ProMoD's lap against the reference driver's: entry, apex, exit and minimum
    speed, the brake point and the peak brake pressure, the time gained or lost in the corner (delta
    time: the difference of the two laps' time-at-distance over the corner), and the balance by phase
    (entry, apex, exit) from the yaw-rate and slip-angle response: understeer when the car turns less
    than it is steered. Corners are `promod.adapt.analyse_track`'s (braking point, entry, apex, exit
    of the mean target). s is the circuit's reference-line distance, periodic at the lap length; a
    lap's trace starts at the start line (s ≈ 0).
    """
    length = info.length
    out = []
    n = len(info.corners)
    for j, c in enumerate(info.corners):
        prev_exit = info.corners[j - 1].exit_s if n > 1 else c.brake_s - BRAKE_SEARCH_M
        a = _one_lap(lap, c, length, params, prev_exit)
        b = _one_lap(ref, c, length, params, prev_exit)
        bp = None
        if a["brake_point"] is not None and b["brake_point"] is not None:
            bp = float((a["brake_point"] - b["brake_point"] + 0.5 * length) % length - 0.5 * length)
        out.append(
            CornerFeedback(
                corner=c.index + 1,
                direction="left" if c.direction > 0 else "right",
                brake_s_m=float(c.brake_s),
                apex_s_m=float(c.apex_s),
                exit_s_m=float(c.exit_s),
                entry_speed=a["entry"],
                entry_speed_ref=b["entry"],
                apex_speed=a["apex"],
                apex_speed_ref=b["apex"],
                exit_speed=a["exit"],
                exit_speed_ref=b["exit"],
                min_speed=a["min"],
                min_speed_ref=b["min"],
                brake_point_m=a["brake_point"],
                brake_point_ref_m=b["brake_point"],
                brake_point_delta_m=bp,
                peak_brake=a["peak"],
                peak_brake_ref=b["peak"],
                delta_time_s=_corner_delta(lap, ref, c, length),
                balance=a["balance"],
                balance_ref=b["balance"],
            )
        )
    return out
