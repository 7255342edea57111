"""Irregular, multi-rate channels onto one uniform time grid (the control rate), gaps flagged.

Each channel is cleaned and read at its own rate, so a slow channel is interpolated between its
samples and a hole in it is flagged, not filled.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import maximum_filter1d, minimum_filter1d

from promod._types import FloatArray
from promod.errors import DataError

__all__ = ["GAP_INTERVALS", "RawChannel", "check_time", "resample", "resample_channels"]

#: A hole is a gap only when longer than this many of the channel's own median sample intervals.
GAP_INTERVALS = 2.5


@dataclass(frozen=True, eq=False)
class RawChannel:
    """One logged channel as read: its own time stamps and values (already in SI).

    Attributes
    ----------
    field : str
        The schema (or position / lap) field it feeds.
    source : str
        Its name in the log (for messages).
    t : ndarray, shape (M,), s
        Time stamps, non-decreasing.
    values : ndarray, shape (M,)
        Values, NaN where not logged.
    hold : bool
        Piecewise constant (gear, lap number): never interpolated between samples.
    max_gap_s : float or None, s
        This channel's own gap limit (e.g. a gear logged only when it changes); None: the
        importer's.
    """

    field: str
    source: str
    t: FloatArray
    values: FloatArray
    hold: bool = False
    max_gap_s: float | None = None


def check_time(t: FloatArray, file: str, channel: str) -> None:
    """Raise `DataError` unless the time stamps are finite and non-decreasing."""
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise DataError(f"{file}: time channel '{channel}': non-finite time stamp at row {bad[0]}")
    back = np.flatnonzero(np.diff(t) < 0)
    if back.size:
        i = int(back[0])
        raise DataError(
            f"{file}: time channel '{channel}' is not monotonic: row {i + 1} at {t[i + 1]:.6g} s follows {t[i]:.6g} s"
        )


def _clean(ch: RawChannel, file: str, bursts: str = "spread") -> tuple[FloatArray, FloatArray]:
    """Finite samples with unique, increasing time stamps (bursts spread, see the module doc)."""
    ok = np.isfinite(ch.values)
    t, v = ch.t[ok], ch.values[ok]
    if t.size < 2:
        raise DataError(f"{file}: channel '{ch.source}' ({ch.field}) has {t.size} finite values; need ≥ 2")
    same = np.concatenate([[False], (t[1:] == t[:-1]) & (v[1:] == v[:-1])])
    t, v = t[~same], v[~same]  # a repeated row
    t_u, first, counts = np.unique(t, return_index=True, return_counts=True)
    if t_u.size < 2:
        raise DataError(f"{file}: channel '{ch.source}' ({ch.field}) has one time stamp; need ≥ 2")
    if bursts == "first" or counts.max() == 1:
        return t_u, v[first]
    return _spread(t_u, counts), v  # t is sorted, so v is in burst order


def _spread(stamps: FloatArray, counts: np.ndarray) -> FloatArray:
    """Sample times of bursts: counts[i] samples received at stamps[i].

    A logger that flushes its buffer on receipt sends a sample at the first receipt after it was
    measured, so sample j lies in (the previous stamp, its stamp]; and a channel samples at a
    steady interval h. Within `_WINDOW` samples either side, the regular grid through sample j
    is bounded above by every later stamp, U_j = min over i ≥ j of (stamp_i − (i − j)·h), and
    below by every earlier previous stamp, L_j = max over i ≤ j of (prev_i + (j − i)·h); the
    time is their midpoint (U_j where they cross, at a pause or a rate change). h is the mean
    interval over the stretches without a pause (time per sample at most 4× its median).
    """
    gaps = np.diff(stamps)
    steady = gaps / counts[1:] <= 4.0 * np.median(gaps / counts[1:])
    h = float(np.sum(gaps[steady]) / np.sum(counts[1:][steady]))
    t = np.repeat(stamps, counts)
    prev = np.repeat(np.concatenate([[stamps[0] - counts[0] * h], stamps[:-1]]), counts)
    i = np.arange(t.size) * h
    w = 2 * _WINDOW + 1
    upper = minimum_filter1d(t - i, w, origin=-_WINDOW, mode="nearest") + i
    lower = maximum_filter1d(prev - i, w, origin=_WINDOW, mode="nearest") + i
    upper = np.minimum(upper, t)
    out = np.where(lower < upper, 0.5 * (lower + upper), upper)
    ramp = 1e-9 * np.arange(t.size)  # s: strictly increasing after the running maximum
    return np.maximum.accumulate(out - ramp) + ramp


_WINDOW = 25  # samples either side that bound a burst's times


def resample(
    channels: list[RawChannel],
    rate_hz: float,
    max_gap_s: float,
    file: str,
    *,
    on_gap: str = "flag",
    gap_intervals: float = GAP_INTERVALS,
    bursts: str = "spread",
) -> tuple[FloatArray, dict[str, FloatArray], np.ndarray]:
    """All channels on a common grid, one gap flag for all (see `resample_channels`).

    Returns
    -------
    t : ndarray, shape (K,), s
        The grid, in the log's time.
    values : dict of str to ndarray, shape (K,)
        Per field, NaN at gaps.
    gap : ndarray, shape (K,), bool
        True where any channel is in a gap.
    """
    grid, values, holes = resample_channels(
        channels,
        rate_hz,
        max_gap_s,
        file,
        on_gap=on_gap,
        gap_intervals=gap_intervals,
        bursts=bursts,
    )
    gap = np.zeros(grid.shape, bool)
    for hole in holes.values():
        gap |= hole
    return grid, values, gap


def resample_channels(
    channels: list[RawChannel],
    rate_hz: float,
    max_gap_s: float,
    file: str,
    *,
    on_gap: str = "flag",
    gap_intervals: float = GAP_INTERVALS,
    bursts: str = "spread",
    span: tuple[str, ...] | None = None,
) -> tuple[FloatArray, dict[str, FloatArray], dict[str, np.ndarray]]:
    """All channels on a common grid, each channel's holes apart.

    Parameters
    ----------
    channels : list of RawChannel
    rate_hz : float, Hz
        Grid rate.
    max_gap_s : float, s
        Longest hole between two samples of a channel that is always interpolated.
    file : str
        For messages.
    on_gap : {"flag", "error"}
        "error": a hole longer than its limit inside the grid span raises `DataError`.
    gap_intervals : float
        A hole is interpolated while at most this many of the channel's own median sample
        intervals long (a 1 Hz channel is not in a gap between two of its samples); 0: only
        `max_gap_s` counts.
    bursts : {"spread", "first"}
        Several values at one time stamp: spread back from the stamp, or keep the first.
    span : tuple of str, optional
        Fields whose common time span is the grid's (default: every channel); another channel
        is in a gap where it has no data yet or any more.

    Returns
    -------
    t : ndarray, shape (K,), s
        The grid, in the log's time.
    values : dict of str to ndarray, shape (K,)
        Per field, NaN in its holes.
    holes : dict of str to ndarray, shape (K,), bool
        Per field, True in its holes.

    Each channel is cleaned on its own: non-finite values are dropped (a channel logged at a lower
    rate leaves empty cells in a wide CSV), time stamps must be finite and non-decreasing, repeated
    samples (same stamp, same value) are dropped, and several different values at one stamp are a
    receive-time burst: a logger that stamps messages when it receives them writes a buffer of
    samples at once, so the burst's samples are placed on the channel's own sample interval inside
    the times their stamps allow (`_spread`; `bursts = "first"` keeps the first value instead). The
    grid spans the time in which every channel (or every channel named in `span`) has data,
    t = t0 + k/rate. Each channel is read at its own rate: a grid point between two of its samples
    at most ``max(max_gap_s, gap_intervals · its median sample interval)`` apart is interpolated
    (linearly; hold channels keep the earlier value); one inside a longer hole, or outside the
    channel's own span, is a gap: the channel's value there is NaN and flagged.
    """
    cleaned = [(ch, *_clean(ch, file, bursts)) for ch in channels]
    spanning = [c for c in cleaned if span is None or c[0].field in span] or cleaned
    t0 = max(t[0] for _, t, _ in spanning)
    t1 = min(t[-1] for _, t, _ in spanning)
    if not t1 > t0:
        raise DataError(f"{file}: the channels' time spans do not overlap; nothing to resample")
    grid = t0 + np.arange(int(np.floor((t1 - t0) * rate_hz + 1e-9)) + 1) / rate_hz
    values: dict[str, FloatArray] = {}
    holes: dict[str, np.ndarray] = {}
    for ch, t, v in cleaned:
        own = max_gap_s if ch.max_gap_s is None else ch.max_gap_s
        limit = max(own, gap_intervals * float(np.median(np.diff(t))))
        j = np.clip(np.searchsorted(t, grid, side="right"), 1, t.size - 1)
        lo, hi = j - 1, j
        on_sample = (grid == t[lo]) | (grid == t[hi])
        hole = ~on_sample & (t[hi] - t[lo] > limit)
        outside = (grid < t[0]) | (grid > t[-1])
        if ch.hold:
            out = np.where(grid >= t[hi], v[hi], v[lo])
        else:
            out = np.interp(grid, t, v)
        if np.any(hole):
            k = int(np.flatnonzero(hole)[0])
            if on_gap == "error":
                raise DataError(
                    f"{file}: channel '{ch.source}' ({ch.field}) has no data for "
                    f"{t[hi[k]] - t[lo[k]]:.3g} s from t = {t[lo[k]]:.3f} s (limit {limit:.3g} s: "
                    f"sampling.max_gap_s = {own:g} s or {gap_intervals:g} sample intervals)"
                )
        hole |= outside
        values[ch.field] = np.where(hole, np.nan, out)
        holes[ch.field] = hole
    return grid, values, holes
