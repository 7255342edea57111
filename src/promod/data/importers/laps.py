"""Splitting a log into laps: start/finish crossing times from a lap column, the track or a line.

Every splitter returns the crossing times (s, increasing); sample k belongs to segment
``searchsorted(crossings, t[k], "right")``: segment 0 runs up to the first crossing (the out lap
the log starts inside), segment C after the last (the in lap). Only segments bounded by two
crossings can be complete laps; their lap time is the difference of the two crossing times.
"""

from __future__ import annotations

import numpy as np

from promod._types import FloatArray
from promod.data.importers.grid import RawChannel
from promod.errors import DataError

__all__ = ["crossings_from_column", "crossings_from_line", "crossings_from_track", "min_spacing"]


def crossings_from_column(lap: RawChannel, file: str) -> tuple[FloatArray, list[int]]:
    """Lap changes of a lap-number channel: crossing times and the lap number of each segment.

    A crossing is the time stamp of the first sample with a new lap number (so its accuracy is
    the channel's sample interval). Lap numbers must be integers and must not repeat.

    Returns
    -------
    crossings : ndarray, shape (C,), s
    lap_ids : list of int, length C + 1
        Lap number of each segment.
    """
    ok = np.isfinite(lap.values)
    t, v = lap.t[ok], lap.values[ok]
    if t.size == 0:
        raise DataError(f"{file}: lap channel '{lap.source}' has no finite values")
    if np.any(v != np.round(v)):
        bad = v[v != np.round(v)][0]
        raise DataError(f"{file}: lap channel '{lap.source}' holds a non-integer lap number {bad}")
    change = np.flatnonzero(v[1:] != v[:-1]) + 1
    ids = [int(v[0])] + [int(x) for x in v[change]]
    seen: set[int] = set()
    for i, k in enumerate(ids):
        if k in seen:
            at = t[change[i - 1]]
            raise DataError(f"{file}: lap channel '{lap.source}' repeats lap {k} at t = {at:.3f} s")
        seen.add(k)
    return t[change], ids


def crossings_from_track(t: FloatArray, s: FloatArray, length: float) -> FloatArray:
    """Times where the car passes s = 0 (mod `length`) going forward.

    s is unwrapped across the line and held at its running maximum, so a car jittering on the
    line or rolling back counts each lap once; a crossing time is interpolated between the two
    grid samples around it. NaN samples (gaps) are skipped.
    """
    fin = np.flatnonzero(np.isfinite(s))
    if fin.size < 2:
        return np.empty(0)
    tt, ss = t[fin], s[fin]
    d = np.diff(ss)
    d = (d + 0.5 * length) % length - 0.5 * length
    s_u = ss[0] + np.concatenate([[0.0], np.cumsum(d)])
    m = np.maximum.accumulate(s_u)
    levels = np.arange(np.floor(m[0] / length) + 1, np.floor(m[-1] / length) + 1) * length
    i = np.searchsorted(m, levels, side="left")  # first sample at or past each level; i ≥ 1
    frac = (levels - s_u[i - 1]) / (s_u[i] - s_u[i - 1])
    return tt[i - 1] + frac * (tt[i] - tt[i - 1])


def crossings_from_line(
    t: FloatArray, x: FloatArray, y: FloatArray, line: tuple[tuple[float, float], ...]
) -> FloatArray:
    """Times where the path crosses the segment `line` = (p, q) [m], in its usual direction.

    The path between consecutive finite samples is a straight chord; a chord meeting the
    segment gives a crossing at the interpolated time. Crossings against the direction most
    crossings take (a car reversing over the line) are ignored.
    """
    fin = np.flatnonzero(np.isfinite(x) & np.isfinite(y))
    tt, px, py = t[fin], x[fin], y[fin]
    (p1x, p1y), (p2x, p2y) = line
    ex, ey = p2x - p1x, p2y - p1y
    dx, dy = np.diff(px), np.diff(py)
    ax, ay = p1x - px[:-1], p1y - py[:-1]
    den = dx * ey - dy * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        u = (ax * ey - ay * ex) / den  # along the chord
        w = (ax * dy - ay * dx) / den  # along the line
    hit = (den != 0) & (u >= 0) & (u < 1) & (w >= 0) & (w <= 1)
    if not np.any(hit):
        return np.empty(0)
    sign = np.sign(den[hit])
    forward = 1.0 if np.sum(sign > 0) >= np.sum(sign < 0) else -1.0
    k = np.flatnonzero(hit)[sign == forward]
    return tt[k] + u[k] * (tt[k + 1] - tt[k])


def min_spacing(crossings: FloatArray, min_lap_time: float) -> FloatArray:
    """Crossings with any closer than `min_lap_time` [s] to the previous kept one dropped."""
    kept: list[float] = []
    for c in crossings:
        if not kept or c - kept[-1] >= min_lap_time:
            kept.append(float(c))
    return np.asarray(kept)
