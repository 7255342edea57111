"""A circuit built from driven laps: the mean path, or the middle of the road it implies, as the line.

A team without a boundary file for a circuit has GPS laps of it. Without a width the reference
line is where the cars drive (a racing line), so ``promod laptime --method centreline`` gives the
lap time on the line driven; with the road's width it is the middle of the road (`road_centre`).
"""

from __future__ import annotations

import dataclasses
import os
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
from scipy.ndimage import gaussian_filter1d, maximum_filter1d, uniform_filter1d

from promod._types import FloatArray
from promod.data.records import LapData
from promod.errors import DataError
from promod.lines import min_curvature_line
from promod.lines.min_curvature import DEFAULT_MARGIN as LINE_MARGIN_M
from promod.track import Circuit, TrackWarning, from_centerline, save_csv, to_frenet

__all__ = ["CENTRES", "LINE_MARGIN_M", "MARGIN_M", "circuit_from_laps", "road_centre", "write_circuit_from_laps"]

Centre = Literal["auto", "mean-path", "road"]
CENTRES: tuple[str, ...] = ("auto", "mean-path", "road")

MARGIN_M = 2.0  # m added to each side of the laps' spread (half a car and some room)
SPREAD_WINDOW_M = 25.0  # m either side over which the largest offset is taken
CLOSE_TOL_M = 30.0  # m: a completed lap ends this near its start
STEP_M = 1.0  # m between the resampled points of a lap
KNOT_DS = 2.0  # m between the knots of the built line
ITERATIONS = 4
TUBE_M = 1.0  # m: half-width of the thin tube about the driven line in `road_centre`
CENTRE_SMOOTHING_M = 25.0  # m: Gaussian σ over s of the road centre's offset from the line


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


def road_centre(line: Circuit, width_m: float, *, line_margin_m: float = LINE_MARGIN_M) -> FloatArray:
    """The middle of the road that a racing line implies: its offsets c(s) from `line` [m].

    c > 0: the middle lies left of the line; shape (M,) at `line`'s knots, |c| ≤ W/2 - m.

    `line` is taken as (close to) the minimum-curvature line within the corridor
    [-W/2 + m, W/2 - m] about the road's centre (W = `width_m`, m = `line_margin_m`): it touches
    the inside edge at an apex and the outside one at turn-in and exit, and crosses over between
    corners of opposite direction. Where it touches an edge, the constraint holds it (its
    Lagrange multiplier is not 0): freed a little, it would move further that way. So the
    minimum-curvature line within a thin tube of ±`TUBE_M` about `line` itself
    (`lines.min_curvature_line`) is pressed against the tube's wall on the side of the edge it
    touches, and stays near `line` where it runs free. Its offset f(s), scaled from the tube's
    half-width to the corridor's, b = W/2 - m, is where the road's middle lies:

        c(s) = clip(-b · f(s) / TUBE_M, -b, b),

    then smoothed over s by a Gaussian of σ = `CENTRE_SMOOTHING_M`. On a free stretch the laps
    carry no trace of the edges, and c stays near 0 there (the road's middle is taken near the
    line).

    Chosen on the reference driver's laps of Spa, Monza, Budapest, Hockenheim, Suzuka and
    Zandvoort (figures in `circuit_from_laps`): σ 10 m gives the same rms and lengths up to
    0.85 % long, 40 m 0.1 m further off and up to 0.63 % short; a tube of ±2 m the same rms on
    average, ±0.5 m 0.13 m worse. Two other inversions did worse there: the fixed point c ← c - F(c), F the
    line's offset from the minimum-curvature line of the corridor about c, drifts among the many
    corridors that fit the laps (2.2-2.8 m rms after 8 steps, worse the more), and contacts read
    off the tube, at ±b, joined by a smoothing spline, square off the crossings (1.3-3.3 m).
    """
    half = 0.5 * width_m - line_margin_m
    if not half > 0.0:
        raise DataError(
            f"circuit from laps: width_m {width_m:g} m leaves no room for a line {line_margin_m:g} m from "
            f"each edge; pass a width over {2.0 * line_margin_m:g} m or a smaller line margin"
        )
    wall = np.full(line.n_points, TUBE_M + line_margin_m)
    tube = dataclasses.replace(line, w_left=wall, w_right=wall)
    f = np.asarray(min_curvature_line(tube, margin=line_margin_m).n, dtype=float)
    c = np.clip(-half * f / TUBE_M, -half, half)
    c = gaussian_filter1d(c, CENTRE_SMOOTHING_M / line.ds, mode="wrap")
    return np.clip(c, -half, half)


def circuit_from_laps(
    laps: Sequence[LapData],
    *,
    name: str = "from_laps",
    width_m: float | None = None,
    margin_m: float = MARGIN_M,
    centre: Centre = "auto",
    line_margin_m: float = LINE_MARGIN_M,
    smoothing: float = 0.25,
) -> tuple[Circuit, dict[str, Any]]:
    """The circuit the laps drove: their mean path or the road's middle as reference line.

    Parameters
    ----------
    laps : sequence of LapData
        Completed laps of one circuit (positions x, y [m]; each from start line to start line).
    name : str
        The circuit's name.
    width_m : float, optional, m
        The road's total width, split evenly about the line; None: estimated from the laps'
        spread.
    margin_m : float, m
        Added to each side of the estimated width.
    centre : {"auto", "mean-path", "road"}
        The reference line. "mean-path": the laps' mean path (the line driven). "road": the
        middle of a road `width_m` wide of which the mean path is the racing line
        (`road_centre`); needs `width_m`. "auto" (default): "road" when `width_m` is given, else
        "mean-path". A given width is the road's, and a road's width is about its middle: edges
        at ±W/2 about the racing line would put the apexes W/2 - m inside the real road and make
        every line and lap time on the circuit too fast (Spa from 10 reference laps, 9.2 m: the
        minimum-curvature QSS lap 122.5 s on the mean path's circuit, 127.7 s on the road's,
        128.5 s on Spa itself). Without a width the edges come from the laps' own spread, about
        the line they drove.
    line_margin_m : float, m
        Distance from the racing line to the edge it touches ("road" only); the default is
        promod's line margin, which the reference driver keeps.
    smoothing : float, m
        Tube radius of the reference line's smoother (`track.from_centerline`).

    Returns
    -------
    circuit : Circuit
        s = 0 at the mean start of the laps; the driving direction is theirs.
    figures : dict
        ``{"length_m", "n_points", "laps_used", "line_spread_m": median over s of the laps'
        lateral standard deviation, "line_spread_p90_m", "half_width_m": {"min", "median"},
        "centre_method": "mean-path" or "road", "line_offset_m": {"rms", "max"} of the mean path
        from the reference line (0 for "mean-path")}``.

    The laps are aligned on distance along a common line (each lap's points projected onto it, its
    lateral offset n read at every station s), their mean path becomes the reference line, and the
    line is refitted until the laps' mean offset from it vanishes. The laps carry no edge: the width
    is given, or estimated from the laps' spread: each side the largest offset of any lap from the
    mean (smoothed over ±`SPREAD_WINDOW_M`) plus a margin. With "road" the reference line then
    moves to the road's middle, offset c(s) from the mean path, and the edges lie at ±W/2 about
    it. On the reference driver's 10 laps of each of 14 TUMFTM circuits, given each circuit's
    median width, "road" lies 1.2-3.5 m rms from the circuit's centreline (median 2.4 m; mean
    path: 3.1-4.9 m) and its length within 0.4 % (mean path: 0.5-1.8 % short). What remains is
    where the road is wider than its median (a line that keeps to one side of a wide stretch),
    and where the line runs free of both edges, for there the laps say nothing of them.
    """
    if not laps:
        raise DataError("circuit from laps: no laps given; pass completed laps of one circuit")
    if width_m is not None and not width_m > 0:
        raise DataError(f"circuit from laps: width_m must be > 0 m, got {width_m}")
    if centre not in CENTRES:
        raise DataError(f"circuit from laps: centre must be one of {', '.join(CENTRES)}, got {centre!r}")
    method = ("road" if width_m is not None else "mean-path") if centre == "auto" else centre
    if method == "road" and width_m is None:
        raise DataError("circuit from laps: centre 'road' needs the road's width; pass width_m (--width-m)")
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
    offset = np.zeros(line.n_points)
    if method == "road":
        offset = road_centre(line, width_m, line_margin_m=line_margin_m)
        x, y, _ = line.to_cartesian(line.s, offset)
        line = _build(name, x, y, np.full(x.size, 5.0), np.full(x.size, 5.0), smoothing)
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
        "centre_method": method,
        "line_offset_m": {"rms": float(np.sqrt(np.mean(offset**2))), "max": float(np.max(np.abs(offset)))},
    }
    return circuit, figures


def write_circuit_from_laps(
    dataset: str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    track: str | None = None,
    width_m: float | None = None,
    margin_m: float = MARGIN_M,
    centre: Centre = "auto",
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
    circuit, figures = circuit_from_laps(laps, name=out.stem, width_m=width_m, margin_m=margin_m, centre=centre)
    save_csv(circuit, out)
    return {**figures, "track": track, "out": str(out)}
