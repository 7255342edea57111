"""The feature-adaptation report (`promod adapt --report`), from adaptation artifacts alone.

The paper's pictures: prior and posterior line at an adapted corner with the driven paths
(Fig. 11), speed, actions and balance there (Fig. 12), throttle before and after speed scaling,
and the progress per iteration (Fig. 13).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from promod.adapt.artifact import load_history
from promod.evaluate.report import Report, write_atomic
from promod.track import Circuit, load_track

__all__ = ["adaptation_figures", "write_adaptation_report"]

#: Window around an adapted corner shown in the pictures [m before its braking point, after its exit].
BEFORE_M, AFTER_M = 150.0, 150.0


def _load(path: Path) -> tuple[dict[str, Any], dict[str, Any], list[dict[str, np.ndarray]]]:
    man = json.loads((path / "manifest.json").read_text(encoding="utf-8"))
    log = json.loads((path / "log.json").read_text(encoding="utf-8"))
    return man, log, load_history(path)


def _unwrap(s: np.ndarray, a: float, length: float) -> np.ndarray:
    """s as distance ahead of a, in (-length/2, length/2]."""
    return (np.asarray(s, dtype=float) - a + 0.5 * length) % length - 0.5 * length


def _broken(u: np.ndarray, m: np.ndarray, *ys: np.ndarray) -> list[np.ndarray]:
    """u[m] and each y[m] with NaN where the samples jump along u (a lap's end and its start
    both lie in a window across the start line): no line drawn across the gap."""
    idx = np.flatnonzero(m)
    cut = np.flatnonzero(np.abs(np.diff(u[idx])) > 20.0) + 1
    return [np.insert(np.asarray(a[idx], dtype=float), cut, np.nan) for a in (u, *ys)]


def _adapted_corner(log: dict[str, Any]) -> tuple[int, int, int | None] | None:
    """(corner, iteration adapted there, first later iteration whose lap got past the corner),
    preferring a failure of the mean lap with a line observation, then any failure of the mean,
    then a failure of a sampled lap (the mean lap completed; the pictures show its laps)."""
    its = log["iterations"]
    ranked = []
    for r in its:
        fix = [o for o in r["observations"] if o["kind"] in ("line", "speed")]
        if not fix:
            continue
        c = r.get("corner") if r.get("corner") is not None else fix[0].get("info", {}).get("corner")
        if c is None:
            continue
        later = next((q["i"] for q in its if q["i"] > r["i"] and q.get("corner") != c), None)
        rank = (0 if not r["completed"] else 1, 0 if any(o["kind"] == "line" for o in fix) else 1, r["i"])
        ranked.append((rank, (c, r["i"], later)))
    return min(ranked)[1] if ranked else None


def _corner_window(log: dict[str, Any], i: int, circuit: Circuit) -> tuple[float, float]:
    obs = log["iterations"][i]["observations"]
    pts = np.concatenate(
        [np.asarray(o["points_s_m"], dtype=float) for o in obs]
        + [[log["iterations"][i]["failure_s_m"] or obs[0]["s_m"]]]
    )
    ref = float(pts[0])
    u = _unwrap(pts, ref, circuit.length)
    return ref + float(u.min()) - 60.0, ref + float(u.max()) + 60.0


def _line_window(log, i: int, circuit: Circuit) -> tuple[float, float]:
    """Around the line control points of iteration i (else the whole adapted window)."""
    pts = [p for o in log["iterations"][i]["observations"] if o["kind"] == "line" for p in o["points_s_m"]]
    if not pts:
        return _corner_window(log, i, circuit)
    f = log["iterations"][i]["failure_s_m"]
    ref = float(pts[0])
    u = _unwrap(np.array(pts + ([f] if f is not None else [])), ref, circuit.length)
    return ref + float(min(u.min(), 0.0)) - 80.0, ref + float(u.max()) + 60.0


def _line_figure(circuit: Circuit, log, hist, corner: int, i: int, j: int | None) -> Figure:
    """Fig. 11: (a) prior (black) and posterior (red) target line; (b) driven paths; (c) the
    same as lateral offsets over s, with the track edges."""
    a, b = _line_window(log, i, circuit)
    fig = Figure(figsize=(13, 9))
    gs = fig.add_gridspec(2, 2, height_ratios=[1.3, 1.0])
    axes = [fig.add_subplot(gs[0, 0]), fig.add_subplot(gs[0, 1]), fig.add_subplot(gs[1, :])]
    s = np.linspace(a, b, 300)
    left, right = circuit.boundaries_at(np.mod(s, circuit.length))
    after = j if j is not None else len(hist) - 1
    for ax in axes[:2]:
        ax.plot(left[:, 0], left[:, 1], color="0.3", lw=1.0)
        ax.plot(right[:, 0], right[:, 1], color="0.3", lw=1.0)
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
    m_grid = hist[i]["target_x"].size
    grid_s = np.arange(m_grid) * (circuit.length / m_grid)
    ug = _unwrap(grid_s, a, circuit.length)
    keep = (ug >= 0) & (ug <= b - a)
    order = np.argsort(ug[keep])
    w_left, w_right = circuit.widths(np.mod(s, circuit.length))
    axes[2].plot(s - a, w_left, color="0.3", lw=1.0, label="track edges")
    axes[2].plot(s - a, -w_right, color="0.3", lw=1.0)
    runs = ((i, "k", f"iteration {i} (before)"), (after, "tab:red", f"iteration {after} (after)"))
    for k, color, label in runs:
        h = hist[k]
        axes[0].plot(
            h["target_x"][keep][order],
            h["target_y"][keep][order],
            color=color,
            lw=1.6,
            label=("prior" if k == i else "posterior") + f" target, {label}",
        )
        axes[2].plot(
            ug[keep][order], h["target_n"][keep][order], color=color, lw=1.6, ls="--", label=f"target, {label}"
        )
        ut = _unwrap(h["trace_s"], a, circuit.length)
        m = (ut >= 0) & (ut <= b - a)
        _, bx, by, bn = _broken(ut, m, h["trace_x"], h["trace_y"], h["trace_n"])
        axes[1].plot(bx, by, color=color, lw=1.4, label=f"driven, {label}")
        axes[2].plot(_broken(ut, m)[0], bn, color=color, lw=1.2, label=f"driven, {label}")
    fail = log["iterations"][i]["failure"]
    if fail:
        axes[1].plot(hist[i]["trace_x"][-1], hist[i]["trace_y"][-1], "kx", ms=10, label=f"failure: {fail}")
    for o in log["iterations"][i]["observations"]:
        if o["kind"] == "line":
            p = np.asarray(o["y"], dtype=float)
            axes[0].plot(p[:, 0], p[:, 1], ".", color="tab:red", ms=4, label="line control points")
            axes[2].plot(
                _unwrap(np.array([o["s_m"]]), a, circuit.length),
                [o["info"]["n_to_m"]],
                "o",
                color="tab:red",
                mfc="none",
                ms=9,
                label="line observation (centre)",
            )
    axes[0].set_title(f"(a) target line at T{corner + 1}")
    axes[1].set_title("(b) driven paths before and after")
    axes[2].set_title("(c) lateral offset n (> 0 left) of targets and driven paths")
    axes[2].set_xlabel(f"distance from s = {a % circuit.length:.0f} m [m]")
    axes[2].set_ylabel("n [m]")
    for ax in axes:
        ax.legend(fontsize=7, loc="best")
    axes[2].grid(alpha=0.3)
    fig.suptitle(f"{circuit.name}: adaptation of T{corner + 1}")
    return fig


def _profile_figure(circuit: Circuit, log, hist, corner: int, i: int, j: int | None, wheelbase_note: str) -> Figure:
    """Fig. 12: target speed and speed, throttle and brake, steering, balance over the corner."""
    a, b = _corner_window(log, i, circuit)
    a -= 100.0
    after = j if j is not None else len(hist) - 1
    fig = Figure(figsize=(10, 9))
    axes = fig.subplots(4, 1, sharex=True)
    for k, color, tag in ((i, "k", f"before (it. {i})"), (after, "tab:red", f"after (it. {after})")):
        h = hist[k]
        grid_s = np.arange(h["target_v"].size) * (circuit.length / h["target_v"].size)
        ug = _unwrap(grid_s, a, circuit.length)
        g = (ug >= 0) & (ug <= b - a)
        og = np.argsort(ug[g])
        axes[0].plot(ug[g][og], 3.6 * h["target_v"][g][og], color=color, ls="--", lw=1.0, label=f"target {tag}")
        ut = _unwrap(h["trace_s"], a, circuit.length)
        m = (ut >= 0) & (ut <= b - a)
        bu, sp, th, br, st, ba = _broken(
            ut, m, h["trace_speed"], h["trace_throttle"], h["trace_brake"], h["trace_steer"], h["trace_balance"]
        )
        axes[0].plot(bu, 3.6 * sp, color=color, lw=1.4, label=f"speed {tag}")
        axes[1].plot(bu, th, color=color, lw=1.2, label=f"throttle {tag}")
        axes[1].plot(bu, -br, color=color, lw=1.2, ls=":", label=f"−brake {tag}")
        axes[2].plot(bu, st, color=color, lw=1.2, label=tag)
        axes[3].plot(bu, 1e3 * ba, color=color, lw=1.2, label=tag)
    for o in log["iterations"][i]["observations"]:
        if o["kind"] == "speed":
            u = _unwrap(np.asarray(o["points_s_m"]), a, circuit.length)
            axes[0].plot(u, np.full(u.shape, axes[0].get_ylim()[0]), "|", color="tab:red", ms=10)
    axes[0].set_ylabel("speed [km/h]")
    axes[1].set_ylabel("throttle / −brake")
    axes[2].set_ylabel("steering wheel [rad]")
    axes[3].set_ylabel("balance [mrad]")
    axes[3].axhline(0.0, color="0.5", lw=0.8)
    axes[3].set_xlabel(f"distance from s = {a % circuit.length:.0f} m [m]")
    axes[0].set_title(
        f"{circuit.name}: T{corner + 1} before and after adaptation ({wheelbase_note})\n"
        "ticks: speed control points; balance > 0 understeer, < 0 oversteer",
        fontsize=10,
    )
    for ax in axes:
        ax.legend(fontsize=7, loc="best", ncol=2)
        ax.grid(alpha=0.3)
    return fig


def _scaling_figure(circuit: Circuit, log, hist) -> Figure | None:
    """Throttle over the lap before the first kept scaling and on the last completed lap, with
    the scaled straights shaded."""
    its = log["iterations"]
    scaled = [r for r in its if any(o["kind"] == "scaling" for o in r["observations"])]
    best = log["state"].get("best_iteration")
    if not scaled or best is None or best <= scaled[0]["i"]:
        return None
    i0 = scaled[0]["i"]
    fig = Figure(figsize=(12, 6))
    axes = fig.subplots(2, 1, sharex=True)
    for k, color, tag in ((i0, "k", f"before scaling (it. {i0})"), (best, "tab:red", f"after scaling (it. {best})")):
        h = hist[k]
        axes[0].plot(
            h["trace_s"], 3.6 * h["trace_speed"], color=color, lw=1.0, label=f"{tag}, {its[k]['lap_time_s']:.3f} s"
        )
        axes[1].plot(h["trace_s"], h["trace_throttle"], color=color, lw=0.9, label=tag)
    shown = set()
    for r in scaled:
        for o in r["observations"]:
            if o["kind"] != "scaling" or o["info"]["corner"] in shown:
                continue
            shown.add(o["info"]["corner"])
            lo, hi = o["info"]["straight_m"]
            spans = [(lo, hi)] if hi > lo else [(lo, circuit.length), (0.0, hi)]
            for x0, x1 in spans:
                for ax in axes:
                    ax.axvspan(x0, x1, color="tab:orange", alpha=0.12, lw=0)
    axes[0].set_ylabel("speed [km/h]")
    axes[1].set_ylabel("throttle")
    axes[1].set_xlabel("s [m]")
    axes[0].set_title(f"{circuit.name}: speed scaling (shaded: scaled straights)")
    for ax in axes:
        ax.legend(fontsize=8, loc="lower left")
        ax.grid(alpha=0.3)
    return fig


def _progress_figure(runs: Sequence[tuple[str, dict[str, Any], float]]) -> Figure:
    """Fig. 13: per iteration the share of the lap covered and the lap time of each run (less
    its first completed lap's, so that runs on circuits of other lengths share an axis)."""
    fig = Figure(figsize=(13, 7.5))
    axes = fig.subplots(2, 1, sharex=True)
    for label, log, length in runs:
        its = log["iterations"]
        i = [r["i"] for r in its]
        axes[0].plot(i, [100.0 * r["distance_m"] / length for r in its], "o-", ms=4, label=label)
        lt = np.array([r["lap_time_s"] if r["lap_time_s"] is not None else np.nan for r in its])
        done = np.flatnonzero(np.isfinite(lt))
        if done.size:
            axes[1].plot(i, lt - lt[done[0]], "o-", ms=4, label=f"{label}: first {lt[done[0]]:.2f} s")
    axes[0].set_ylabel("distance covered [% of lap]")
    axes[0].set_ylim(0, 105)
    axes[1].set_ylabel("lap time − first completed [s]")
    axes[1].set_xlabel("iteration")
    axes[0].set_title("adaptation progress (a lap that failed covered less than 100 %)")
    axes[0].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    axes[1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    for ax in axes:
        ax.grid(alpha=0.3)
    return fig


def adaptation_figures(artifact: str | Path) -> list[tuple[str, Figure]]:
    """The pictures of one adaptation artifact: (name, figure) pairs (Fig. 11, 12, scaling)."""
    path = Path(artifact)
    man, log, hist = _load(path)
    circuit = load_track(man.get("track_spec", man["track"]))
    out: list[tuple[str, Figure]] = []
    found = _adapted_corner(log)
    if found is not None and hist:
        corner, i, j = found
        out.append((f"line_T{corner + 1}", _line_figure(circuit, log, hist, corner, i, j)))
        out.append(
            (
                f"speed_T{corner + 1}",
                _profile_figure(circuit, log, hist, corner, i, j, f"car: {man.get('preset', '?')}"),
            )
        )
    fig = _scaling_figure(circuit, log, hist) if hist else None
    if fig is not None:
        out.append(("scaling", fig))
    return out


def write_adaptation_report(report: str | Path, artifacts: Sequence[str | Path], *, title: str | None = None) -> Path:
    """Write report.html (and each picture as a PNG beside it) for adaptation artifacts.

    Returns
    -------
    Path
        The report.html written.
    """
    report = Path(report)
    report.mkdir(parents=True, exist_ok=True)
    rep = Report(title or "ProMoD feature adaptation")
    rows, runs = [], []
    for art in artifacts:
        man, log, _ = _load(Path(art))
        circuit = load_track(man.get("track_spec", man["track"]))
        label = f"{man['track']} ({man.get('preset', '?')}, start: {man.get('start', {}).get('kind', '?')})"
        runs.append((label, log, circuit.length))
        s = log["summary"]
        first, gain = s["first_complete_iteration"], s["scaling_gain_s"]
        rows.append(
            [
                man["track"],
                man.get("preset", "?"),
                man.get("start", {}).get("kind", "?"),
                len(log["iterations"]),
                "–" if first is None else first,
                s["final_lap_time_s"] or "–",
                "–" if gain is None else gain,
            ]
        )
    rep.paragraph(
        "Each iteration ProMoD drives one lap on the mean of the current target; the policy is never "
        "changed. After a failure the target line moves back into the corridor before the apex and the "
        "target speed drops into the corner; after a completed lap smaller corridor excursions are "
        "corrected and the target speed rises on under-used straights."
    )
    rep.table(["track", "car", "start", "iterations", "first complete", "final lap [s]", "scaling gain [s]"], rows)
    figs = [("progress", _progress_figure(runs))]
    rep.figure(figs[0][1], alt="adaptation progress")
    for art in artifacts:
        man = json.loads((Path(art) / "manifest.json").read_text(encoding="utf-8"))
        rep.heading(f"{man['track']} ({man.get('preset', '?')})")
        pics = adaptation_figures(art)
        if not pics:
            rep.paragraph("No corner was adapted and nothing was scaled: the first lap completed and stayed as it was.")
        for name, fig in pics:
            rep.figure(fig, alt=name)
            figs.append((f"{man['track']}_{man.get('preset', 'car')}_{name}", fig))
    for name, fig in figs:
        fig.savefig(report / f"{name}.png", dpi=90, bbox_inches="tight")
    out = rep.write(report / "report.html")
    write_atomic(report / "runs.json", json.dumps([str(a) for a in artifacts], indent=2) + "\n")
    return out
