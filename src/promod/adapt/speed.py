"""adaptSpeed and speedScaling: target speed lowered before a failure, raised on straights.

Both observe the step time dt over a window at control points one basis spacing apart, with a
smooth factor profile, so the profile keeps its shape (see `factor_profile`, `adapt_speed`).
"""

from __future__ import annotations

import numpy as np

from promod._types import FloatArray
from promod.adapt.track_analysis import Corner, MeanTrajectory, TrackInfo
from promod.adapt.variance import Observation, observation_variance
from promod.errors import ConfigError
from promod.model.target_trajectory import TargetTrajectory
from promod.sim.results import LapResult

__all__ = ["adapt_speed", "factor_profile", "speed_scaling", "straight_needs_scaling"]

#: Ramp lengths [m] of adaptSpeed's window: into the lowered speed before the braking point
#: (the peak speed is lowered, so braking starts earlier), and back out after the corner.
RAMP_IN = 120.0
RAMP_OUT = 60.0
#: Past the failure (or the corner exit, whichever is later) the speed stays lowered this far [m].
HOLD_PAST = 20.0
#: Observation standard deviations: line kept [m], step time relative to its new value.
KEEP_XY_STD = 0.02
DT_REL_STD = 0.002
#: speedScaling: the factor per completed lap, its cap per straight, and the throttle test
#: (full throttle: pedal ≥ FULL; not at full: less than FULL_SHARE of the samples at full;
#: fluctuating: a dip deeper than FLUCTUATION and a rise after it).
SCALE_STEP = 1.03
SCALE_MAX = 1.09
FULL = 0.98
FULL_SHARE = 0.85
FLUCTUATION = 0.03
#: Metres before the next braking point left out of the throttle test: the lift into a corner.
LIFT_M = 50.0


def factor_profile(offset: FloatArray, total: float, ramp_in: float, ramp_out: float, factor: float) -> FloatArray:
    """f over a window of `total` m: 1 at both ends, `factor` in between, raised-cosine ramps.

    dt* = dt / f (f < 1 slower, f > 1 faster): the peak before a corner and the corner's minimum
    move together, so the braking point moves earlier and the profile keeps its shape. The line
    (x, y) is observed where it is at the same points, because the demonstrations correlate line
    and speed and a speed change alone would drag the line along.
    """
    a = np.clip(offset / max(ramp_in, 1e-9), 0.0, 1.0)  # ≤ 0 before the window: f = 1
    b = np.clip((total - offset) / max(ramp_out, 1e-9), 0.0, 1.0)
    w = np.minimum(0.5 - 0.5 * np.cos(np.pi * a), 0.5 - 0.5 * np.cos(np.pi * b))
    return 1.0 + (factor - 1.0) * w


def _window_observation(
    target: TargetTrajectory,
    tau: MeanTrajectory,
    kind: str,
    start: float,
    total: float,
    ramp_in: float,
    ramp_out: float,
    factor: float,
    s_ref: float,
    info: dict,
) -> Observation:
    """Control points every basis spacing over [start, start + total] (lap-forward, at least 3)
    with dt* = dt / f and (x, y) kept; two more at each end with f = 1 anchor the profile's
    slope there, so that the change does not ripple on beyond the window."""
    spacing = target.promp.basis.spacing
    n = max(3, int(np.ceil(total / spacing)) + 1)
    off = np.concatenate([[-2 * spacing, -spacing], np.linspace(0.0, total, n), total + spacing * np.array([1.0, 2.0])])
    s = np.mod(start + off, tau.length)
    f = factor_profile(off, total, ramp_in, ramp_out, factor)
    dt = tau.at(tau.dt, s) / f
    y = np.column_stack([tau.at(tau.x, s), tau.at(tau.y, s), dt])
    keep = np.full(s.size, KEEP_XY_STD**2)
    ceiling = np.column_stack([keep, keep, (DT_REL_STD * dt) ** 2])
    var = observation_variance(target, s, ("x", "y", "dt"), ceiling)
    window = [float(start % tau.length), float(total)]
    return Observation(kind, s, ("x", "y", "dt"), y, var, s_ref, {**info, "factor": float(factor), "window_m": window})


def adapt_speed(
    target: TargetTrajectory, tau: MeanTrajectory, info: TrackInfo, corner: Corner, failure_s: float, factor: float
) -> Observation:
    """adaptSpeed: lower the target speed by `factor` (< 1) from the peak before `corner` to
    past the failure, keeping the profile's shape.

    The window runs from `RAMP_IN` before the corner's braking point (its speed peak) to
    `HOLD_PAST` beyond the later of the corner's exit and the failure, plus `RAMP_OUT`; outside
    it the target's speed is observed unchanged at the window's ends (f = 1 there).

    Returns
    -------
    Observation
        kind "speed", at least three control points, s_ref the braking point.
    """
    if not 0.0 < factor < 1.0:
        raise ConfigError(f"adapt_speed: factor must be in (0, 1), got {factor}")
    start = corner.brake_s - RAMP_IN
    to_fail = info.ahead(start, failure_s)
    end = max(info.ahead(start, corner.exit_s), to_fail if to_fail < 0.5 * info.length else 0.0)
    total = end + HOLD_PAST + RAMP_OUT
    return _window_observation(
        target,
        tau,
        "speed",
        start,
        total,
        RAMP_IN,
        RAMP_OUT,
        factor,
        corner.brake_s,
        {"corner": corner.index, "failure_s_m": float(failure_s)},
    )


def straight_needs_scaling(lap: LapResult, info: TrackInfo, corner: Corner) -> bool:
    """Whether the acceleration interval after `corner` was under-used: from the corner's exit
    to `LIFT_M` before the next braking point (a lift there is the next corner's), the throttle
    was at full in less than `FULL_SHARE` of the samples and fluctuated: it fell by more than
    `FLUCTUATION` below a value it had reached and rose again (a driver tracking a target speed
    below what the car could do, not one limited by traction on the way out of the corner)."""
    tr = lap.trace
    if not lap.completed or not len(tr):
        return False
    a, b = corner.exit_s, corner.next_brake_s
    span = info.ahead(a, b) - LIFT_M
    if span < 60.0:
        return False
    u = (tr.s - a) % info.length
    mask = u <= span
    if mask.sum() < 20:
        return False
    th = tr.throttle[mask][np.argsort(u[mask])]
    drop = np.maximum.accumulate(th) - th  # how far below the highest throttle so far
    k = int(np.argmax(drop))
    dip = drop[k] > FLUCTUATION and np.max(th[k:]) > th[k] + FLUCTUATION
    return bool(np.mean(th >= FULL) < FULL_SHARE and dip)


def speed_scaling(
    target: TargetTrajectory,
    tau: MeanTrajectory,
    lap: LapResult,
    info: TrackInfo,
    *,
    scaled: dict[int, float],
    blocked: set[int],
    step: float = SCALE_STEP,
    cap: float = SCALE_MAX,
) -> list[Observation]:
    """speedScaling: raise the target speed on every acceleration interval the completed lap
    under-used (`straight_needs_scaling`), by `step` per lap up to `cap` in all.

    An interval runs from a corner's apex to the next corner's braking point; the factor ramps
    in over the corner's exit, holds to the braking point and ramps out over the first half of
    the next braking zone, so only acceleration intervals (and the top of the braking zone
    after them) change. Straights whose scaling made a later lap fail (`blocked`) stay as they
    are: the caller takes such a scaling back.

    Parameters
    ----------
    scaled : dict of corner index to the factor applied so far (read, not written).
    blocked : corner indices whose straight is not to be scaled again.

    Returns
    -------
    list of Observation
        kind "scaling", one per straight, s_ref its start (the corner's apex).
    """
    out = []
    for a, b, c in info.accelerations():
        if c.index in blocked or not straight_needs_scaling(lap, info, c):
            continue
        done = scaled.get(c.index, 1.0)
        f = min(step, cap / done)
        if f <= 1.0 + 1e-6:
            continue
        nxt = info.corners[(c.index + 1) % len(info.corners)]
        span = info.ahead(a, b)
        ramp_out = 0.5 * info.ahead(b, nxt.apex_s)
        ramp_in = max(info.ahead(a, c.exit_s), 0.25 * span)
        total = span + ramp_out
        out.append(
            _window_observation(
                target,
                tau,
                "scaling",
                a,
                total,
                ramp_in,
                ramp_out,
                f,
                a,
                {"corner": c.index, "straight_m": [float(a), float(b)], "cumulative": float(done * f)},
            )
        )
    return out
