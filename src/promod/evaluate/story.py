"""Figures of the main job's story: ProMoD meets a circuit, warms up, adapts, races.

Each function returns a matplotlib Figure (no pyplot state) of one step: warm-up and adaptation
progress lap by lap, the prior and the adapted target at the corners the adaptation changed most,
lap-time box plots normalised to the reference driver's median, the delta time over distance of
ProMoD's median lap against the reference's best (corners labelled), and the time per corner.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.figure import Figure

from promod.adapt import MeanTrajectory, TrackInfo
from promod.evaluate.corner_feedback import CornerFeedback
from promod.track import Circuit

__all__ = [
    "adapted_corners",
    "corner_change_figure",
    "corner_delta_figure",
    "delta_time_figure",
    "lap_time_boxes",
    "progress_figure",
]


def progress_figure(warmup: Sequence[dict], iterations: Sequence[dict], length: float) -> Figure:
    """Warm-up laps then adaptation iterations, one x position per lap: distance covered [% of
    the lap], lap time, and the envelope share of the warm-up laps.

    warmup : {envelope_fraction, completed, lap_time_s} per lap; iterations : `promod.adapt.summary`'s
    {i, completed, distance_m, lap_time_s, observations: [{kind, s_m}]} per iteration.
    """
    fig = Figure(figsize=(11, 6.5))
    ax_d, ax_t = fig.subplots(2, 1, sharex=True)
    nw = len(warmup)
    k_w = np.arange(1, nw + 1)
    k_a = nw + 1 + np.arange(len(iterations))
    dist_w = [100.0 if w["completed"] else np.nan for w in warmup]
    dist_a = [100.0 * r["distance_m"] / length for r in iterations]
    t_w = [w["lap_time_s"] if w["lap_time_s"] is not None else np.nan for w in warmup]
    t_a = [r["lap_time_s"] if r["lap_time_s"] is not None else np.nan for r in iterations]
    for ax in (ax_d, ax_t):
        if nw:
            ax.axvspan(0.5, nw + 0.5, color="tab:orange", alpha=0.10, lw=0)
        ax.axvspan(nw + 0.5, nw + len(iterations) + 0.5, color="tab:green", alpha=0.08, lw=0)
        ax.grid(alpha=0.3)
    ax_d.plot(k_w, dist_w, "o", color="tab:orange", label="warm-up lap")
    ax_d.plot(k_a, dist_a, "o-", color="tab:green", label="adaptation iteration")
    fail_w = [k for k, w in zip(k_w, warmup, strict=True) if not w["completed"]]
    fail_a = [k for k, r in zip(k_a, iterations, strict=True) if not r["completed"]]
    d_fail_a = [100.0 * r["distance_m"] / length for r in iterations if not r["completed"]]
    ax_d.plot(fail_w, [0.0] * len(fail_w), "x", color="tab:red", ms=10, mew=2, label="failed lap")
    ax_d.plot(fail_a, d_fail_a, "x", color="tab:red", ms=10, mew=2)
    ax_d.set_ylim(-5, 108)
    ax_d.set_ylabel("distance covered [% of lap]")
    ax_d.legend(loc="lower right", fontsize=8)
    ax_t.plot(k_w, t_w, "o-", color="tab:orange", label="warm-up lap time")
    ax_t.plot(k_a, t_a, "o-", color="tab:green", label="adaptation lap time")
    for k, r in zip(k_a, iterations, strict=True):
        kinds = sorted({o["kind"] for o in r["observations"]})
        if kinds and np.isfinite(t_a[k - nw - 1]):
            ax_t.annotate(
                ",".join(kinds),
                (k, t_a[k - nw - 1]),
                textcoords="offset points",
                xytext=(0, 6),
                ha="center",
                fontsize=6,
                color="0.3",
            )
    ax_t.set_ylabel("lap time [s]")
    ax_t.set_xlabel("lap (orange: warm-up, green: adaptation)")
    if nw:
        ax_f = ax_t.twinx()
        ax_f.step(
            k_w,
            [w["envelope_fraction"] for w in warmup],
            where="mid",
            color="tab:brown",
            lw=1.0,
            label="warm-up envelope share",
        )
        ax_f.set_ylabel("envelope share [-]", color="tab:brown")
        h1, l1 = ax_t.get_legend_handles_labels()
        h2, l2 = ax_f.get_legend_handles_labels()
        ax_t.legend(h1 + h2, l1 + l2, loc="upper right", fontsize=8)
    else:
        ax_t.legend(loc="upper right", fontsize=8)
    ax_d.set_title("warm-up and adaptation, lap by lap")
    ax_t.set_xticks(np.arange(1, nw + len(iterations) + 1))
    return fig


def _fwd(s: np.ndarray, a: float, length: float) -> np.ndarray:
    """Distance ahead of a in (-length/2, length/2]."""
    return (np.asarray(s, dtype=float) - a + 0.5 * length) % length - 0.5 * length


def adapted_corners(prior: MeanTrajectory, post: MeanTrajectory, info: TrackInfo, count: int = 3) -> list[int]:
    """Indices of the corners whose target (line or speed) the adaptation changed most, in
    driving order: the change is max |Δn| [m] + max |Δv| / 5 [m/s] over braking point to exit."""
    scores = []
    for c in info.corners:
        m = (prior.s - c.brake_s) % info.length <= info.ahead(c.brake_s, c.exit_s)
        if not m.any():
            continue
        score = float(np.max(np.abs(post.n[m] - prior.n[m])) + np.max(np.abs(post.v[m] - prior.v[m])) / 5.0)
        scores.append((score, c.index))
    top = sorted(scores, reverse=True)[:count]
    return sorted(i for score, i in top if score > 0.05)


def corner_change_figure(
    circuit: Circuit,
    prior: MeanTrajectory,
    post: MeanTrajectory,
    info: TrackInfo,
    corner: int,
    *,
    before: dict | None = None,
    after: dict | None = None,
) -> Figure:
    """At one corner: (a) the prior (before adaptation) and posterior (adapted) target line on
    the track; (b) their lateral offsets; (c) their target speeds with the speeds driven on the
    first and the last adaptation lap (`before`, `after`: {s, n, x, y, speed} arrays)."""
    c = info.corners[corner]
    a = c.brake_s - 120.0
    span = info.ahead(c.brake_s, c.exit_s) + 220.0
    fig = Figure(figsize=(12, 7))
    gs = fig.add_gridspec(2, 2, width_ratios=[1.0, 1.4])
    ax_map = fig.add_subplot(gs[:, 0])
    ax_n = fig.add_subplot(gs[0, 1])
    ax_v = fig.add_subplot(gs[1, 1], sharex=ax_n)
    s = np.mod(a + np.linspace(0.0, span, 300), circuit.length)
    left, right = circuit.boundaries_at(s)
    ax_map.plot(left[:, 0], left[:, 1], color="0.3", lw=1.0, label="track edges")
    ax_map.plot(right[:, 0], right[:, 1], color="0.3", lw=1.0)
    u = _fwd(prior.s, a, circuit.length)
    m = (u >= 0) & (u <= span)
    o = np.argsort(u[m])
    w_left, w_right = circuit.widths(s)
    ax_n.plot(np.linspace(0.0, span, 300), w_left, color="0.3", lw=1.0, label="track edges")
    ax_n.plot(np.linspace(0.0, span, 300), -w_right, color="0.3", lw=1.0)
    for tau, colour, label in ((prior, "k", "prior target (before adaptation)"), (post, "tab:red", "adapted target")):
        ax_map.plot(tau.x[m][o], tau.y[m][o], color=colour, lw=1.6, label=label)
        ax_n.plot(u[m][o], tau.n[m][o], color=colour, lw=1.6, label=label)
        ax_v.plot(u[m][o], 3.6 * tau.v[m][o], color=colour, lw=1.4, ls="--", label=f"{label}: speed")
    for tr, colour, label in ((before, "0.45", "driven, first adaptation lap"), (after, "tab:blue", "driven, last")):
        if tr is None or not len(tr["s"]):
            continue
        ut = _fwd(tr["s"], a, circuit.length)
        mt = np.flatnonzero((ut >= 0) & (ut <= span))
        mt = mt[np.argsort(ut[mt], kind="stable")]  # a window across the start line: the lap's end, then its start
        ax_map.plot(tr["x"][mt], tr["y"][mt], color=colour, lw=0.9, ls=":", label=label)
        ax_v.plot(ut[mt], 3.6 * tr["speed"][mt], color=colour, lw=1.0, label=label)
    for name, s_mark in (("brake", c.brake_s), ("apex", c.apex_s), ("exit", c.exit_s)):
        x = float(_fwd(np.array([s_mark]), a, circuit.length)[0])
        for ax in (ax_n, ax_v):
            ax.axvline(x, color="0.6", lw=0.7, ls=":")
        ax_v.annotate(name, (x, 0.02), xycoords=("data", "axes fraction"), fontsize=7, color="0.4")
    ax_map.set_aspect("equal")
    ax_map.set_xlabel("x [m]")
    ax_map.set_ylabel("y [m]")
    ax_map.legend(fontsize=7, loc="best")
    ax_map.set_title(f"(a) T{corner + 1}: target line before and after")
    ax_n.set_ylabel("lateral offset n [m] (> 0 left)")
    ax_n.set_title("(b) lateral offset of the targets")
    ax_n.legend(fontsize=7, loc="best")
    ax_v.set_ylabel("speed [km/h]")
    ax_v.set_xlabel(f"distance from s = {a % circuit.length:.0f} m [m]")
    ax_v.set_title("(c) target speed and speed driven")
    ax_v.legend(fontsize=7, loc="best")
    for ax in (ax_n, ax_v):
        ax.grid(alpha=0.3)
    return fig


def lap_time_boxes(groups: Sequence[tuple[str, Sequence[float]]], reference_median: float) -> Figure:
    """Box plots of lap times per group in % of the reference driver's median (the paper's Fig. 10)."""
    fig = Figure(figsize=(9, 4.8))
    ax = fig.add_subplot()
    data = [100.0 * (np.asarray(t, dtype=float) / reference_median - 1.0) for _, t in groups]
    boxes = [d if d.size else [np.nan] for d in data]
    try:  # matplotlib ≥ 3.10 (vert= is deprecated there)
        ax.boxplot(boxes, orientation="horizontal", widths=0.5)
    except TypeError:  # pragma: no cover - older matplotlib
        ax.boxplot(boxes, vert=False, widths=0.5)
    for i, d in enumerate(data):
        ax.plot(d, np.full(d.shape, i + 1.0), ".", color="tab:blue", alpha=0.6, ms=5)
    ax.set_yticks(np.arange(1, len(groups) + 1), [f"{name} ({len(t)} laps)" for name, t in groups])
    ax.axvline(0.0, color="k", lw=0.8)
    ax.axvspan(-0.5, 0.5, color="tab:green", alpha=0.08, lw=0, label="±0.5 % of the reference median")
    ax.set_xlabel(f"lap time against the reference driver's median ({reference_median:.3f} s) [%]")
    ax.grid(alpha=0.3, axis="x")
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title("lap times (completed laps)")
    return fig


def delta_time_figure(
    s: np.ndarray,
    delta: np.ndarray,
    info: TrackInfo,
    *,
    speed: np.ndarray | None = None,
    speed_ref: np.ndarray | None = None,
    label: str = "",
    ref_label: str = "",
) -> Figure:
    """Δt(s) of one lap against another (> 0: behind) with the corners shaded and labelled, and
    both laps' speeds below."""
    fig = Figure(figsize=(13, 6.5))
    ax, ax_v = fig.subplots(2, 1, sharex=True, height_ratios=[1.2, 1.0])
    ax.plot(s, delta, color="tab:red", lw=1.4)
    ax.fill_between(s, 0.0, delta, where=delta >= 0, color="tab:red", alpha=0.12, lw=0, label="ProMoD behind")
    ax.fill_between(s, 0.0, delta, where=delta < 0, color="tab:green", alpha=0.15, lw=0, label="ProMoD ahead")
    ax.axhline(0.0, color="k", lw=0.7)
    top = np.nanmax(np.abs(delta)) if np.isfinite(delta).any() else 1.0
    for c in info.corners:
        spans = [(c.brake_s, c.exit_s)] if c.brake_s <= c.exit_s else [(c.brake_s, info.length), (0.0, c.exit_s)]
        for a, b in spans:
            for axx in (ax, ax_v):
                axx.axvspan(a, b, color="0.5", alpha=0.10, lw=0)
        ax.annotate(
            f"T{c.index + 1}",
            (c.apex_s, 1.02),
            xycoords=("data", "axes fraction"),
            ha="center",
            fontsize=8,
            weight="bold",
            color="0.25",
        )
    ax.set_ylim(-1.15 * top - 1e-3, 1.15 * top + 1e-3)
    ax.set_ylabel("delta time [s]")
    ax.legend(loc="upper left", fontsize=8)
    ax.grid(alpha=0.3)
    if speed is not None:
        ax_v.plot(s, 3.6 * speed, color="tab:red", lw=1.0, label=label or "ProMoD")
    if speed_ref is not None:
        ax_v.plot(s, 3.6 * speed_ref, color="k", lw=1.0, label=ref_label or "reference")
    ax_v.set_ylabel("speed [km/h]")
    ax_v.set_xlabel("distance s [m] (shaded: corners, braking point to exit)")
    ax_v.legend(loc="lower right", fontsize=8)
    ax_v.grid(alpha=0.3)
    ax.set_title(f"delta time: {label or 'ProMoD'} against {ref_label or 'the reference'} (> 0: ProMoD behind)", pad=16)
    return fig


def corner_delta_figure(feedback: Sequence[CornerFeedback]) -> Figure:
    """Per corner: time lost (> 0) or gained, and the apex and minimum speed against the reference."""
    fig = Figure(figsize=(11, 5.5))
    ax_t, ax_v = fig.subplots(2, 1, sharex=True)
    k = np.arange(len(feedback))
    dt = np.array([np.nan if f.delta_time_s is None else f.delta_time_s for f in feedback])
    ax_t.bar(k, dt, color=np.where(dt >= 0, "tab:red", "tab:green"))
    ax_t.axhline(0.0, color="k", lw=0.7)
    ax_t.set_ylabel("time lost in corner [s]")
    ax_t.grid(alpha=0.3, axis="y")

    def kph(v):
        return np.array([np.nan if x is None else 3.6 * x for x in v])

    w = 0.38
    ax_v.bar(
        k - w / 2,
        kph([f.min_speed for f in feedback]) - kph([f.min_speed_ref for f in feedback]),
        w,
        color="tab:blue",
        label="minimum speed",
    )
    ax_v.bar(
        k + w / 2,
        kph([f.exit_speed for f in feedback]) - kph([f.exit_speed_ref for f in feedback]),
        w,
        color="tab:purple",
        label="exit speed",
    )
    ax_v.axhline(0.0, color="k", lw=0.7)
    ax_v.set_ylabel("ProMoD − reference [km/h]")
    ax_v.legend(fontsize=8, loc="best")
    ax_v.grid(alpha=0.3, axis="y")
    ax_v.set_xticks(k, [f"T{f.corner}" for f in feedback])
    ax_t.set_title("per corner: time lost (red) or gained (green), speeds against the reference")
    return fig
