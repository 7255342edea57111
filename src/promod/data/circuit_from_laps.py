"""A circuit built from driven laps: their mean path is the reference line, their spread the width.

A team without a boundary file for a circuit has GPS laps of it. The result is where the cars
drive (a racing line, not the middle of the road), so ``promod laptime --method centreline`` on
it gives the lap time on the line actually driven.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy.ndimage import maximum_filter1d, uniform_filter1d

from promod._types import FloatArray
from promod.data.records import LapData
from promod.errors import DataError
from promod.track import Circuit, TrackWarning, from_centerline, save_csv, to_frenet

__all__ = ["MARGIN_M", "circuit_from_laps", "write_circuit_from_laps"]

MARGIN_M = 2.0  # m added to each side of the laps' spread (half a car and some room)
SPREAD_WINDOW_M = 25.0  # m either side over which the largest offset is taken
CLOSE_TOL_M = 30.0  # m: a completed lap ends this near its start
STEP_M = 1.0  # m between the resampled points of a lap
KNOT_DS = 2.0  # m between the knots of the built line
ITERATIONS = 4


def _lap_path(lap: LapData) -> FloatArray:
    """A lap's finite positions resampled every STEP_M of its own path, shape (P, 2)."""
    ok = np.isfinite(lap.x) & np.isfinite(lap.y)
    xy = np.column_stack([lap.x[ok], lap.y[ok]])
    step = np.hypot(*np.diff(xy, axis=0).T)
    keep = np.concatenate([[True], step > 1e-6])
    xy = xy[keep]
    d = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    if xy.shape[0] < 4 or d[-1] < 100.0:
        raise DataError(
            f"lap {lap.lap} of {lap.driver!r}/{lap.track!r}: too short a path ({d[-1]:.0f} m) to build a circuit from"
        )
    gap = float(np.hypot(*(xy[-1] - xy[0])))
    if gap > CLOSE_TOL_M:
        raise DataError(
            f"lap {lap.lap} of {lap.driver!r}/{lap.track!r} ends {gap:.0f} m from "
            f"where it starts (> {CLOSE_TOL_M:g} m): not a closed lap; use completed "
            "laps"
        )
    g = np.arange(0.0, d[-1], STEP_M)
    return np.column_stack([np.interp(g, d, xy[:, 0]), np.interp(g, d, xy[:, 1])])


def _build(
    name: str, x: FloatArray, y: FloatArray, w_right: FloatArray, w_left: FloatArray, smoothing: float
) -> Circuit:
    with warnings.catch_warnings():  # an inside edge narrowed on a guessed width is no news
        warnings.simplefilter("ignore", TrackWarning)
        return from_centerline(name, x, y, w_right, w_left, ds=KNOT_DS, smoothing=smoothing)


def _offsets(line: Circuit, paths: list[FloatArray]) -> FloatArray:
    """Each lap's lateral offset from `line` at its knots, shape (L, M)."""
    out = np.empty((len(paths), line.n_points))
    for i, xy in enumerate(paths):
        s, n = to_frenet(line, xy[:, 0], xy[:, 1])
        s_u = np.unwrap(s, period=line.length)  # the lap runs once round, s increasing
        s_u = s_u - line.length * np.floor(s_u[0] / line.length + 0.5)
        order = np.argsort(s_u)
        out[i] = np.interp(line.s, s_u[order], n[order], period=line.length)
    return out


def circuit_from_laps(
    laps: Sequence[LapData],
    *,
    name: str = "from_laps",
    width_m: float | None = None,
    margin_m: float = MARGIN_M,
    smoothing: float = 0.25,
) -> tuple[Circuit, dict[str, Any]]:
    """The circuit the laps drove: mean path as reference line, width given or estimated.

    Parameters
    ----------
    laps : sequence of LapData
        Completed laps of one circuit (positions x, y [m]; each from start line to start line).
    name : str
        The circuit's name.
    width_m : float, optional, m
        Track width, split evenly about the line; None: estimated from the laps' spread.
    margin_m : float, m
        Added to each side of the estimated width.
    smoothing : float, m
        Tube radius of the reference line's smoother (`track.from_centerline`).

    Returns
    -------
    circuit : Circuit
        s = 0 at the mean start of the laps; the driving direction is theirs.
    figures : dict
        ``{"length_m", "n_points", "laps_used", "line_spread_m": median over s of the laps'
        lateral standard deviation, "line_spread_p90_m", "half_width_m": {"min", "median"}}``.

    The laps are aligned on distance along a common line (each lap's points projected onto it, its
    lateral offset n read at every station s), their mean path becomes the reference line, and the
    line is refitted until the laps' mean offset from it vanishes. The laps carry no edge: the width
    is given, or estimated from the laps' spread: each side the largest offset of any lap from the
    mean (smoothed over ±`SPREAD_WINDOW_M`) plus a margin.
    """
    if not laps:
        raise DataError("circuit from laps: no laps given; pass completed laps of one circuit")
    if width_m is not None and not width_m > 0:
        raise DataError(f"circuit from laps: width_m must be > 0 m, got {width_m}")
    paths = [_lap_path(lap) for lap in laps]
    lengths = np.array([p.shape[0] * STEP_M for p in paths])
    ref = paths[int(np.argsort(lengths)[len(lengths) // 2])]  # the median-length lap
    wide = np.full(ref.shape[0], 5.0)
    line = _build(name, ref[:, 0], ref[:, 1], wide, wide, smoothing)
    for _ in range(ITERATIONS):
        n = _offsets(line, paths)
        shift = n.mean(axis=0)
        nx, ny = line.normal[:, 0], line.normal[:, 1]
        x, y = line.x + shift * nx, line.y + shift * ny
        wide = np.full(x.size, 5.0)
        line = _build(name, x, y, wide, wide, smoothing)
        if np.max(np.abs(shift)) < 0.01:
            break
    n = _offsets(line, paths)
    dev = n - n.mean(axis=0)
    spread = dev.std(axis=0, ddof=1) if len(paths) > 1 else np.zeros(line.n_points)
    if width_m is not None:
        left = right = np.full(line.n_points, 0.5 * width_m)
    else:
        win = max(int(round(SPREAD_WINDOW_M / line.ds)), 1)
        left = maximum_filter1d(np.max(np.maximum(dev, 0.0), axis=0), 2 * win + 1, mode="wrap")
        right = maximum_filter1d(np.max(np.maximum(-dev, 0.0), axis=0), 2 * win + 1, mode="wrap")
        left = uniform_filter1d(left, 2 * win + 1, mode="wrap") + margin_m
        right = uniform_filter1d(right, 2 * win + 1, mode="wrap") + margin_m
    circuit = _build(name, line.x, line.y, right, left, 0.0)
    figures = {
        "length_m": float(circuit.length),
        "n_points": int(circuit.n_points),
        "laps_used": len(paths),
        "line_spread_m": float(np.median(spread)),
        "line_spread_p90_m": float(np.quantile(spread, 0.9)),
        "half_width_m": {"min": float(min(left.min(), right.min())), "median": float(np.median(0.5 * (left + right)))},
    }
    return circuit, figures


def write_circuit_from_laps(
    dataset: str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    track: str | None = None,
    width_m: float | None = None,
    margin_m: float = MARGIN_M,
) -> dict[str, Any]:
    """``promod track from-laps``: the completed laps of one circuit of `dataset` as a TUMFTM CSV.

    Written atomically (`track.save_csv`); the circuit is named after the file's stem, as
    `track.load_csv` names it. Returns the figures of `circuit_from_laps` plus ``"track"`` (the
    dataset's circuit used) and ``"out"``.
    """
    from promod.data.store import Dataset

    data = Dataset.open(dataset)
    tracks = data.tracks
    if track is None:
        if len(tracks) != 1:
            raise DataError(
                f"{dataset}: holds laps of {len(tracks)} circuits ({', '.join(tracks)}); choose one with --track"
            )
        track = tracks[0]
    elif track not in tracks:
        raise DataError(f"{dataset}: no laps on {track!r}; it has {', '.join(tracks)}")
    laps = data.laps(track=track, completed=True)
    if not laps:
        raise DataError(f"{dataset}: no completed lap on {track!r} to build a circuit from")
    out = Path(out)
    circuit, figures = circuit_from_laps(laps, name=out.stem, width_m=width_m, margin_m=margin_m)
    save_csv(circuit, out)
    return {**figures, "track": track, "out": str(out)}
