"""Irregular, multi-rate channels onto one uniform time grid (the control rate), gaps flagged.

Each channel is cleaned on its own: non-finite values are dropped (a channel logged at a lower
rate leaves empty cells in a wide CSV), time stamps must be finite and non-decreasing, and of
duplicate stamps the first finite value is kept (a documented repair). The grid spans the time
in which every channel has data, t = t0 + k/rate. A grid point between two samples of a channel
at most `max_gap_s` apart is interpolated (linearly; hold channels keep the earlier value); one
inside a longer hole is a gap: the channel's value there is NaN and the point's `gap` flag set.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from promod._types import FloatArray
from promod.errors import DataError

__all__ = ["RawChannel", "check_time", "resample"]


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
    """

    field: str
    source: str
    t: FloatArray
    values: FloatArray
    hold: bool = False


def check_time(t: FloatArray, file: str, channel: str) -> None:
    """Raise `DataError` unless the time stamps are finite and non-decreasing."""
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise DataError(f"{file}: time channel '{channel}': non-finite time stamp at row {bad[0]}")
    back = np.flatnonzero(np.diff(t) < 0)
    if back.size:
        i = int(back[0])
        raise DataError(
            f"{file}: time channel '{channel}' is not monotonic: row {i + 1} at {t[i + 1]:.6g} s "
            f"follows {t[i]:.6g} s"
        )


def _clean(ch: RawChannel, file: str) -> tuple[FloatArray, FloatArray]:
    """Finite samples with unique, increasing time stamps (first finite value of duplicates)."""
    ok = np.isfinite(ch.values)
    t, v = ch.t[ok], ch.values[ok]
    if t.size < 2:
        raise DataError(
            f"{file}: channel '{ch.source}' ({ch.field}) has {t.size} finite values; need ≥ 2"
        )
    t_u, first = np.unique(t, return_index=True)
    return t_u, v[first]


def resample(
    channels: list[RawChannel], rate_hz: float, max_gap_s: float, file: str, *, on_gap: str = "flag"
) -> tuple[FloatArray, dict[str, FloatArray], np.ndarray]:
    """All channels on a common grid.

    Parameters
    ----------
    channels : list of RawChannel
    rate_hz : float, Hz
        Grid rate.
    max_gap_s : float, s
        Longest hole between two samples of a channel that is interpolated.
    file : str
        For messages.
    on_gap : {"flag", "error"}
        "error": a hole longer than `max_gap_s` inside the grid span raises `DataError`.

    Returns
    -------
    t : ndarray, shape (K,), s
        The grid, in the log's time.
    values : dict of str to ndarray, shape (K,)
        Per field, NaN at gaps.
    gap : ndarray, shape (K,), bool
        True where any channel is in a gap.
    """
    cleaned = [(ch, *_clean(ch, file)) for ch in channels]
    t0 = max(t[0] for _, t, _ in cleaned)
    t1 = min(t[-1] for _, t, _ in cleaned)
    if not t1 > t0:
        raise DataError(f"{file}: the channels' time spans do not overlap; nothing to resample")
    grid = t0 + np.arange(int(np.floor((t1 - t0) * rate_hz + 1e-9)) + 1) / rate_hz
    gap = np.zeros(grid.shape, bool)
    values: dict[str, FloatArray] = {}
    for ch, t, v in cleaned:
        j = np.clip(np.searchsorted(t, grid, side="right"), 1, t.size - 1)
        lo, hi = j - 1, j
        on_sample = (grid == t[lo]) | (grid == t[hi])
        hole = ~on_sample & (t[hi] - t[lo] > max_gap_s)
        if ch.hold:
            out = np.where(grid >= t[hi], v[hi], v[lo])
        else:
            out = np.interp(grid, t, v)
        if np.any(hole):
            k = int(np.flatnonzero(hole)[0])
            if on_gap == "error":
                raise DataError(
                    f"{file}: channel '{ch.source}' ({ch.field}) has no data for "
                    f"{t[hi[k]] - t[lo[k]]:.3g} s from t = {t[lo[k]]:.3f} s (limit "
                    f"sampling.max_gap_s = {max_gap_s:g} s)"
                )
            out = np.where(hole, np.nan, out)
            gap |= hole
        values[ch.field] = out
    return grid, values, gap
