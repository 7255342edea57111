"""Figures for reports: the track map with driven paths, and action traces over distance.

Plain matplotlib `Figure` objects (no pyplot state), so they can be built anywhere and embedded
in a report or saved.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure

from promod._types import FloatArray
from promod.track import Circuit


def track_map(
    circuit: Circuit,
    *,
    line_xy: FloatArray | None = None,
    path_xy: FloatArray | None = None,
    speed: FloatArray | None = None,
    title: str | None = None,
) -> Figure:
    """Track edges, a driving line and one driven path coloured by speed.

    line_xy, path_xy : ndarray, shape (K, 2), m; speed : ndarray, shape (K,), m/s (of path_xy).
    """
    fig = Figure(figsize=(9, 7))
    ax = fig.add_subplot()
    for edge in (circuit.left_boundary, circuit.right_boundary):
        closed = np.vstack([edge, edge[:1]])
        ax.plot(closed[:, 0], closed[:, 1], color="0.25", lw=0.8)
    if line_xy is not None:
        ax.plot(line_xy[:, 0], line_xy[:, 1], color="tab:blue", lw=0.7, ls="--", label="racing line")
    if path_xy is not None:
        pts = path_xy[:, None, :]
        segs = np.concatenate([pts[:-1], pts[1:]], axis=1)
        lc = LineCollection(segs, cmap="viridis", linewidths=2.0)
        lc.set_array(3.6 * np.asarray(speed)[:-1] if speed is not None else None)
        ax.add_collection(lc)
        if speed is not None:
            fig.colorbar(lc, ax=ax, label="speed [km/h]", shrink=0.8)
    start = circuit.to_cartesian(np.array([0.0]), np.array([0.0]))
    ax.plot(start[0], start[1], "k>", ms=9, label="start / finish")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="best", fontsize=8)
    ax.set_title(title or circuit.name)
    return fig


def action_traces(
    laps: Sequence[dict[str, FloatArray]],
    *,
    labels: Sequence[str] | None = None,
    reference: dict[str, FloatArray] | None = None,
    title: str | None = None,
) -> Figure:
    """Speed, throttle, brake and steering over distance, one line per lap.

    Each lap is a mapping with arrays 's' [m], 'v' [m/s], 'throttle', 'brake' [0, 1] and 'steer'
    [rad, steering-wheel angle]; `reference` (e.g. the target speed profile) may hold 's', 'v'.
    """
    fig = Figure(figsize=(11, 8))
    axes = fig.subplots(4, 1, sharex=True)
    rows = (
        ("v", "speed [km/h]", 3.6),
        ("throttle", "throttle [-]", 1.0),
        ("brake", "brake [-]", 1.0),
        ("steer", "steering wheel [deg]", 180 / np.pi),
    )
    if reference is not None:
        axes[0].plot(reference["s"], 3.6 * reference["v"], color="0.5", lw=1.0, ls="--", label="target profile")
    for i, lap in enumerate(laps):
        label = labels[i] if labels is not None else f"lap {i + 1}"
        for ax, (key, _, scale) in zip(axes, rows, strict=True):
            ax.plot(lap["s"], scale * np.asarray(lap[key]), lw=0.9, label=label if key == "v" else None)
    for ax, (_, name, _) in zip(axes, rows, strict=True):
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="lower right", fontsize=8, ncol=4)
    axes[-1].set_xlabel("distance s [m]")
    if title:
        axes[0].set_title(title)
    return fig


def gg_diagram(laps: Sequence[tuple[FloatArray, FloatArray]], envelope, *, speed: float) -> Figure:
    """Driven (ay, ax) samples of each lap over the envelope's combined limit at one speed.

    laps : (ax, ay) pairs of arrays [m/s²]; envelope : `promod.lapsim.Envelope`; speed [m/s].
    """
    g = 9.81
    fig = Figure(figsize=(6, 6))
    ax = fig.add_subplot()
    for i, (a_x, a_y) in enumerate(laps):
        ax.plot(np.asarray(a_y) / g, np.asarray(a_x) / g, ".", ms=1.5, alpha=0.5, label=f"lap {i + 1}")
    ay_lim = float(envelope.lateral(speed))
    ay = np.linspace(-ay_lim, ay_lim, 201)
    ax.plot(ay / g, envelope.accel(speed, ay) / g, color="k", lw=1.0, label=f"envelope at {3.6 * speed:.0f} km/h")
    ax.plot(ay / g, -envelope.decel(speed, ay) / g, color="k", lw=1.0)
    ax.set_xlabel("lateral acceleration [g]")
    ax.set_ylabel("longitudinal acceleration [g]")
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    return fig


def corner_centres(circuit: Circuit, *, count: int = 6, min_gap: float = 150.0) -> FloatArray:
    """Distances s [m] of the `count` sharpest corners, at least `min_gap` apart, in lap order."""
    k = np.abs(
        np.convolve(
            np.r_[circuit.curvature[-25:], circuit.curvature, circuit.curvature[:25]], np.ones(51) / 51, mode="valid"
        )
    )  # a 50 m running mean, periodic
    chosen: list[float] = []
    for i in np.argsort(k)[::-1]:
        s = float(circuit.s[i])
        gaps = np.abs((np.array(chosen) - s + 0.5 * circuit.length) % circuit.length - 0.5 * circuit.length)
        if not chosen or gaps.min() >= min_gap:
            chosen.append(s)
        if len(chosen) == count:
            break
    return np.sort(np.array(chosen))


#: Marker of each failure kind on the driving-line map (`promod.sim.Failure` names, lower-case).
FAILURE_MARKERS = {"off_track": "X", "spin": "P", "stall": "s", "numerical": "D", "timeout": "v"}


def failure_windows(
    circuit: Circuit,
    failures: Sequence[tuple[str, float, float, float]],
    corners: FloatArray,
    *,
    zoom: float,
    count: int = 4,
) -> FloatArray:
    """s [m] of up to `count` places where laps failed that no corner window (`zoom` m around
    a corner centre) shows: the failures' clusters along s, most failures first."""
    s = np.sort(np.array([f[1] for f in failures if np.isfinite(f[1])], dtype=float))
    if s.size == 0:
        return np.zeros(0)
    breaks = np.flatnonzero(np.diff(s) > zoom) + 1
    clusters = np.split(s, breaks)
    if len(clusters) > 1 and s[0] + circuit.length - s[-1] <= zoom:  # one cluster across s = 0
        clusters = [np.concatenate([clusters[-1] - circuit.length, clusters[0]]), *clusters[1:-1]]
    clusters.sort(key=len, reverse=True)
    cx, cy, _ = circuit.to_cartesian(corners, np.zeros_like(corners))
    out: list[float] = []
    for cl in clusters:
        centre = float(np.median(cl)) % circuit.length
        x, y, _ = circuit.to_cartesian(centre, 0.0)
        if np.all(np.hypot(cx - x, cy - y) > 0.8 * zoom) and len(out) < count:
            out.append(centre)
            cx, cy = np.append(cx, x), np.append(cy, y)
    return np.array(out)


def driving_line_map(
    circuit: Circuit,
    paths: Sequence[FloatArray],
    *,
    labels: Sequence[str] | None = None,
    corners: FloatArray | None = None,
    zoom: float = 90.0,
    title: str | None = None,
    failures: Sequence[tuple[str, float, float, float]] = (),
) -> Figure:
    """Track edges with a set of driven lines: the whole lap, then a zoom on each corner.

    paths : each an (K, 2) array of x, y [m]; corners : s [m] of the corners to zoom on
    (default: the sharpest six); zoom : half-width of each corner window [m]; failures : where
    laps ended, (kind, s [m], x [m], y [m]) each, kind as `promod.sim.Failure` names it in
    lower case: marked on every panel, with a zoom on each place no corner window shows.
    """
    corners = corner_centres(circuit) if corners is None else np.asarray(corners, dtype=float)
    extra = failure_windows(circuit, failures, corners, zoom=zoom)
    windows = np.concatenate([corners, extra])
    cols = 4
    rows = int(np.ceil(len(windows) / cols))  # rows of zooms under the overview
    fig = Figure(figsize=(13, 6.5 + 3.2 * rows))
    grid = fig.add_gridspec(rows + 1, cols, height_ratios=[2.0] + [1.0] * rows)
    overview = fig.add_subplot(grid[0, :])
    zooms = [fig.add_subplot(grid[1 + i // cols, i % cols]) for i in range(len(windows))]
    cx, cy, _ = circuit.to_cartesian(windows, np.zeros_like(windows))
    kinds = sorted({f[0] for f in failures})
    for ax in [overview, *zooms]:
        for edge in (circuit.left_boundary, circuit.right_boundary):
            closed = np.vstack([edge, edge[:1]])
            ax.plot(closed[:, 0], closed[:, 1], color="0.25", lw=0.8)
        for i, xy in enumerate(paths):
            ax.plot(
                xy[:, 0],
                xy[:, 1],
                lw=0.7,
                alpha=0.8,
                label=(labels[i] if labels is not None else None) if ax is overview else None,
            )
        for kind in kinds:
            xy = np.array([(f[2], f[3]) for f in failures if f[0] == kind], dtype=float)
            ax.plot(
                xy[:, 0],
                xy[:, 1],
                ls="none",
                marker=FAILURE_MARKERS.get(kind, "o"),
                ms=9 if ax is overview else 7,
                mfc="tab:red",
                mec="k",
                mew=0.6,
                alpha=0.85,
                zorder=5,
                label=f"failed: {kind} ({len(xy)})" if ax is overview else None,
            )
        ax.set_aspect("equal")
    for i, (ax, x, y) in enumerate(zip(zooms, cx, cy, strict=True)):
        ax.set_xlim(x - zoom, x + zoom)
        ax.set_ylim(y - zoom, y + zoom)
        if i < len(corners):
            ax.set_title(f"corner {i + 1} (s ≈ {windows[i]:.0f} m)", fontsize=9)
            overview.annotate(str(i + 1), (x, y), fontsize=9, color="tab:red", weight="bold")
        else:
            ax.set_title(f"failures near s ≈ {windows[i]:.0f} m", fontsize=9, color="tab:red")
        ax.tick_params(labelsize=7)
    overview.set_title(title or f"driving lines on {circuit.name}")
    if labels is not None or kinds:
        overview.legend(loc="best", fontsize=7, ncol=2)
    return fig
