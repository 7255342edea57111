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
    rows = (("v", "speed [km/h]", 3.6), ("throttle", "throttle [-]", 1.0),
            ("brake", "brake [-]", 1.0), ("steer", "steering wheel [deg]", 180 / np.pi))
    if reference is not None:
        axes[0].plot(reference["s"], 3.6 * reference["v"], color="0.5", lw=1.0, ls="--",
                     label="target profile")
    for i, lap in enumerate(laps):
        label = labels[i] if labels is not None else f"lap {i + 1}"
        for ax, (key, _, scale) in zip(axes, rows):
            ax.plot(lap["s"], scale * np.asarray(lap[key]), lw=0.9, label=label if key == "v" else None)
    for ax, (_, name, _) in zip(axes, rows):
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="lower right", fontsize=8, ncol=4)
    axes[-1].set_xlabel("distance s [m]")
    if title:
        axes[0].set_title(title)
    return fig


def gg_diagram(
    laps: Sequence[tuple[FloatArray, FloatArray]], envelope, *, speed: float
) -> Figure:
    """Driven (ay, ax) samples of each lap over the envelope's combined limit at one speed.

    laps : (ax, ay) pairs of arrays [m/s²]; envelope : `promod.lapsim.Envelope`; speed [m/s].
    """
    g = 9.81
    fig = Figure(figsize=(6, 6))
    ax = fig.add_subplot()
    for i, (a_x, a_y) in enumerate(laps):
        ax.plot(np.asarray(a_y) / g, np.asarray(a_x) / g, ".", ms=1.5, alpha=0.5,
                label=f"lap {i + 1}")
    ay_lim = float(envelope.lateral(speed))
    ay = np.linspace(-ay_lim, ay_lim, 201)
    ax.plot(ay / g, envelope.accel(speed, ay) / g, color="k", lw=1.0,
            label=f"envelope at {3.6 * speed:.0f} km/h")
    ax.plot(ay / g, -envelope.decel(speed, ay) / g, color="k", lw=1.0)
    ax.set_xlabel("lateral acceleration [g]")
    ax.set_ylabel("longitudinal acceleration [g]")
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    return fig
