"""The held-out protocol of track generalization: `promod evaluate --generalize` and its figures.

Targets come from Algorithm 1 only (a track the experience knows is left out of it first), then a
warm-up and the laps; the reference driver's laps on the track are the yardstick and nothing else.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure

from promod._io import write_json
from promod.data import Dataset
from promod.drivers.promod_driver import ProModDriver
from promod.errors import DataError
from promod.evaluate.plots import action_traces, corner_centres
from promod.evaluate.promod_eval import action_trace, compare_laps, line_offsets
from promod.evaluate.report import Report
from promod.generalize import Experience, Generalization, load_experience
from promod.generalize.speed import vehicle_envelope
from promod.generalize.warmup import WarmUpResult, WarmUpSchedule, prepare
from promod.model.demonstrations import dataset_circuits
from promod.model.ensemble import load_model
from promod.sim import simulate_laps
from promod.sim.results import LapResult
from promod.track import Circuit
from promod.vehicle import SingleTrack, load_preset

__all__ = [
    "corridor_coverage",
    "corridor_profile",
    "distribution_map",
    "evaluate_generalized",
    "source_map",
    "warmup_figure",
    "write_generalization_figures",
]

#: Reference and predicted lines drawn per map (the paper's Fig. 7 shows 25 of each).
SHOWN_LINES = 25


# ----------------------------------------------------------------------------------- figures


def _edges(ax, circuit: Circuit) -> None:
    """The track as a light grey area (quads between the edges), as in the paper's figures."""
    left, right = circuit.left_boundary, circuit.right_boundary
    a = np.stack([left, right], axis=1)
    quads = np.concatenate([a, np.roll(a, -1, axis=0)[:, ::-1]], axis=1)
    ax.add_collection(PolyCollection(quads, facecolor="0.88", edgecolor="0.88", lw=0.3))
    for edge in (left, right):
        closed = np.vstack([edge, edge[:1]])
        ax.plot(closed[:, 0], closed[:, 1], color="0.6", lw=0.5)


def _band(ax, circuit: Circuit, s: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
    """The corridor n ∈ [lo, hi] at s as filled quads between neighbouring grid points."""
    xl, yl, _ = circuit.to_cartesian(s, lo)
    xh, yh, _ = circuit.to_cartesian(s, hi)
    a = np.stack([np.column_stack([xl, yl]), np.column_stack([xh, yh])], axis=1)  # (K, 2, 2)
    b = np.roll(a, -1, axis=0)
    quads = np.concatenate([a, b[:, ::-1]], axis=1)  # lo_k, hi_k, hi_k+1, lo_k+1
    ax.add_collection(
        PolyCollection(quads, facecolor="tab:red", edgecolor="none", alpha=0.25, label="predicted 2σ corridor")
    )


def distribution_map(
    circuit: Circuit,
    gen: Generalization,
    reference: Sequence[np.ndarray] = (),
    *,
    rng: np.random.Generator | None = None,
    corners: np.ndarray | None = None,
    zoom: float = 70.0,
    title: str | None = None,
) -> Figure:
    """The predicted line distribution (mean, 2σ corridor, sampled lines) against the reference
    driver's laps: the whole circuit, then a zoom on each of the sharpest corners (Fig. 7).

    reference : each an (K, 2) array of a reference lap's x, y [m].
    """
    corners = corner_centres(circuit) if corners is None else np.asarray(corners, dtype=float)
    cols = 4
    rows = int(np.ceil(len(corners) / cols))
    fig = Figure(figsize=(13, 6.5 + 3.2 * rows))
    grid = fig.add_gridspec(rows + 1, cols, height_ratios=[2.0] + [1.0] * rows)
    overview = fig.add_subplot(grid[0, :])
    zooms = [fig.add_subplot(grid[1 + i // cols, i % cols]) for i in range(len(corners))]
    s = gen.target.s
    n_mean, lo, hi = gen.target.corridor(circuit, 2.0)
    mx, my, _ = circuit.to_cartesian(s, n_mean)
    lines = gen.target.sample(SHOWN_LINES, rng=rng or np.random.default_rng(0))
    for ax in [overview, *zooms]:
        _edges(ax, circuit)
        _band(ax, circuit, s, lo, hi)
        for i, xy in enumerate(reference[:SHOWN_LINES]):
            ax.plot(
                xy[:, 0],
                xy[:, 1],
                color="k",
                lw=0.5,
                alpha=0.7,
                label="reference laps" if i == 0 and ax is overview else None,
            )
        for i in range(lines.batch):
            ax.plot(
                lines.x[i],
                lines.y[i],
                color="tab:red",
                lw=0.4,
                alpha=0.6,
                label="predicted lines" if i == 0 and ax is overview else None,
            )
        ax.plot(
            np.append(mx, mx[0]),
            np.append(my, my[0]),
            color="darkred",
            lw=0.8,
            ls="--",
            label="predicted mean" if ax is overview else None,
        )
        ax.set_aspect("equal")
    cx, cy, _ = circuit.to_cartesian(corners, np.zeros_like(corners))
    for i, (ax, x, y) in enumerate(zip(zooms, cx, cy, strict=True)):
        ax.set_xlim(x - zoom, x + zoom)
        ax.set_ylim(y - zoom, y + zoom)
        ax.set_title(f"corner {i + 1} (s ≈ {corners[i]:.0f} m)", fontsize=9)
        ax.tick_params(labelsize=7)
        overview.annotate(str(i + 1), (x, y), fontsize=9, color="tab:blue", weight="bold")
    x0, y0, _ = circuit.to_cartesian(np.array([0.0]), np.array([0.0]))
    overview.plot(x0, y0, ">", color="tab:blue", ms=9, label="start / finish")
    overview.legend(loc="best", fontsize=7)
    overview.set_title(
        title or f"predicted line distribution on {circuit.name} (σ median {np.median(gen.line_std_m):.2f} m)"
    )
    return fig


def corridor_profile(
    circuit: Circuit, gen: Generalization, reference: Sequence[Any] = (), *, title: str | None = None
) -> Figure:
    """The reference laps' lateral offset from the predicted mean line over s, with the predicted
    ±2σ corridor: where the corridor holds the reference's points and where the mean misses."""
    fig = Figure(figsize=(12, 4.5))
    ax = fig.add_subplot()
    n_mean, lo, hi = gen.target.corridor(circuit, 2.0)
    s = gen.target.s
    ax.fill_between(s, lo - n_mean, hi - n_mean, color="tab:red", alpha=0.3, lw=0, label="predicted ±2σ")
    for i, lap in enumerate(reference[:SHOWN_LINES]):
        tr = lap.trace if isinstance(lap, LapResult) else lap
        n_ref = line_offsets(circuit, np.asarray(tr.s, float), np.asarray(tr.n, float))
        ax.plot(
            circuit.s,
            n_ref - np.interp(circuit.s, s, n_mean, period=circuit.length),
            color="k",
            lw=0.5,
            alpha=0.6,
            label="reference laps" if i == 0 else None,
        )
    ax.axhline(0.0, color="darkred", lw=0.8, ls="--", label="predicted mean")
    ax.set_xlabel("distance s [m]")
    ax.set_ylabel("offset from the predicted mean [m] (> 0 left)")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(title or f"{circuit.name}: reference laps against the predicted corridor")
    return fig


def source_map(circuit: Circuit, gen: Generalization, *, title: str | None = None) -> Figure:
    """The circuit coloured by the known track each stretch was matched to (dotted: mirrored)."""
    fig = Figure(figsize=(10, 7.5))
    ax = fig.add_subplot()
    _edges(ax, circuit)
    sources = sorted({m["source_track"] for m in gen.matches})
    cmap = matplotlib.colormaps["tab20"]
    colour = {name: cmap(i % 20) for i, name in enumerate(sources)}
    for m in gen.matches:
        a, b = m["s_start_m"], m["s_end_m"]
        if b < a:
            b += circuit.length
        s = np.linspace(a, b, max(3, int((b - a) / 2.0)))
        x, y, _ = circuit.to_cartesian(np.mod(s, circuit.length), np.zeros_like(s))
        ax.plot(x, y, color=colour[m["source_track"]], lw=4.0, solid_capstyle="butt")
        if m["mirrored"]:
            ax.plot(x, y, color="w", lw=1.2, ls=(0, (1, 2)))
    for name in sources:
        ax.plot([], [], color=colour[name], lw=4, label=name)
    ax.plot([], [], color="0.5", lw=4, label="white dots: mirrored corner")
    x0, y0, _ = circuit.to_cartesian(np.array([0.0]), np.array([0.0]))
    ax.plot(x0, y0, "k>", ms=9)
    ax.set_aspect("equal")
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=8)
    ax.set_title(title or f"{circuit.name}: the known track each window matched")
    return fig


def warmup_figure(warm: WarmUpResult, *, title: str | None = None) -> Figure:
    """Warm-up laps: lap time and envelope share per lap; failed laps marked."""
    fig = Figure(figsize=(8, 4.5))
    ax = fig.add_subplot()
    k = np.arange(1, len(warm.laps) + 1)
    f = np.array([lap.envelope_fraction for lap in warm.laps])
    t = np.array([lap.lap_time_s for lap in warm.laps])
    ok = np.isfinite(t)
    ax.plot(k[ok], t[ok], "o-", color="tab:blue", label="completed lap")
    ax.set_xlabel("warm-up lap")
    ax.set_ylabel("lap time [s]", color="tab:blue")
    ax2 = ax.twinx()
    ax2.step(k, f, where="mid", color="tab:orange", label="envelope share")
    ax2.plot(k[~ok], f[~ok], "x", color="tab:red", ms=10, mew=2, label="failed lap")
    ax2.set_ylabel("envelope share [-]", color="tab:orange")
    ax2.axhline(warm.fraction, color="tab:orange", lw=0.7, ls="--")
    lines = ax.get_legend_handles_labels()
    lines2 = ax2.get_legend_handles_labels()
    ax.legend(lines[0] + lines2[0], lines[1] + lines2[1], loc="upper right", fontsize=8)
    ax.set_xticks(k)
    ax.grid(alpha=0.3)
    ax.set_title(title or f"warm-up: kept share {warm.fraction:.3f}")
    return fig


def write_generalization_figures(out: str | Path, circuit: Circuit, gen: Generalization) -> list[Path]:
    """The small report of `promod generalize`: lines.png (the predicted distribution) and
    sources.png (where each stretch's variance came from) in `out`."""
    out = Path(out)
    paths = []
    for name, fig in (("lines.png", distribution_map(circuit, gen)), ("sources.png", source_map(circuit, gen))):
        fig.savefig(out / name, dpi=100, bbox_inches="tight")
        paths.append(out / name)
    return paths


# ----------------------------------------------------------------------------------- figures of merit


def corridor_coverage(circuit: Circuit, gen: Generalization, laps: Sequence[Any], k: float = 2.0) -> float:
    """Share [%] of the laps' points (s, n) inside the predicted ±kσ corridor."""
    _, lo, hi = gen.target.corridor(circuit, k)
    inside, total = 0, 0
    for lap in laps:
        tr = lap.trace if isinstance(lap, LapResult) else lap
        s, n = np.asarray(tr.s, float), np.asarray(tr.n, float)
        ok = np.isfinite(s) & np.isfinite(n)
        s, n = s[ok], n[ok]
        lo_s = np.interp(s, gen.target.s, lo, period=circuit.length)
        hi_s = np.interp(s, gen.target.s, hi, period=circuit.length)
        inside += int(np.sum((n >= lo_s) & (n <= hi_s)))
        total += s.size
    return 100.0 * inside / total if total else float("nan")


def _spread(circuit: Circuit, laps: Sequence[Any]) -> float:
    """Median over the circuit's knots of the laps' lateral spread (std of n) [m]."""
    traces = [lap.trace if isinstance(lap, LapResult) else lap for lap in laps]
    n = np.array([line_offsets(circuit, np.asarray(tr.s, float), np.asarray(tr.n, float)) for tr in traces])
    return float(np.median(n.std(0)))


def _none(x: float | None) -> float | None:
    return None if x is None or not np.isfinite(x) else float(x)


def evaluate_generalized(
    model: str | Path,
    demos: str | Path,
    *,
    tracks: Sequence[str],
    laps: int,
    seed: int = 0,
    preset: str = "av21",
    driver: str | None = None,
    track_files: Sequence[str] = (),
    report: str | Path | None = None,
    samples: int = 32,
    schedule: WarmUpSchedule | None = None,
    experience: Experience | None = None,
) -> dict[str, Any]:
    """ProMoD `model` on each of `tracks` with targets from Algorithm 1 (the held-out protocol).

    Per track: Algorithm 1 with the model's experience less that track, the warm-up, then `laps`
    flying laps (one per car) at the share the warm-up kept. The reference driver's completed
    laps there give the yardsticks only: their median lap time, mean line and spread, actions,
    and the corridor coverage (the share of their points inside the predicted ±2σ corridor of
    the target driven, `corridor_coverage`).

    Returns
    -------
    dict
        Keyed by track: the keys of `evaluate_model` ("completed_pct", "lap_time_median_s",
        "reference_median_s", "lap_time_ratio", "line_rms_m", "line_std_ratio",
        "action_similarity", "laps", "trained_on", "real_time_factor") plus
        "corridor_coverage_pct", "predicted_spread_ratio" (median predicted σ over the
        reference laps' median spread), "warmup_laps", "warmup", "envelope_fraction",
        "qss_lap_time_s", "generalize_s", "failures" (`lap_failures`: [{kind, s_m}]).
    """
    members = load_model(model)
    bundle = members[0]
    driver = driver or bundle.extra.get("driver")
    dataset = Dataset.open(demos)
    if driver not in dataset.drivers:
        raise DataError(f"{dataset.path}: no laps of driver {driver!r}; drivers: {', '.join(dataset.drivers)}")
    circuits = dataset_circuits(dataset, tracks, track_files)
    params = load_preset(preset)
    env = vehicle_envelope(params)
    car = SingleTrack(params)
    experience = load_experience(model) if experience is None else experience
    trained = set(bundle.extra.get("tracks", []))
    seeds = np.random.SeedSequence(seed).spawn(len(tracks))
    results: dict[str, Any] = {}
    shown: dict[str, tuple] = {}
    for i, track in enumerate(tracks):
        circuit = circuits[track]
        ref_laps = dataset.laps(driver=driver, track=track, completed=True)  # the yardstick only
        if len(ref_laps) < 2:
            raise DataError(f"{dataset.path}: {driver!r} needs at least 2 completed laps on {track!r} as the yardstick")
        known = experience.without([track])  # held out: the track's own laps never feed its target
        r_gen, r_warm, r_laps = (np.random.default_rng(s) for s in seeds[i].spawn(3))
        gen, warm, gen_final = prepare(
            circuit,
            known,
            members,
            params,
            rng=r_gen,
            warmup_rng=r_warm,
            samples=samples,
            schedule=schedule,
            envelope=env,
        )
        pm = ProModDriver(members, gen_final.target, circuit)
        t0 = time.perf_counter()
        res = simulate_laps(car, pm, circuit, batch=laps, laps=1, rng=r_laps)
        wall = time.perf_counter() - t0
        ref_times = np.array([lap.lap_time for lap in ref_laps])
        row = compare_laps(circuit, [carl[0] for carl in res.laps], ref_laps, trained=track in trained, wall_s=wall)
        ref_spread = _spread(circuit, ref_laps)
        row |= {
            "corridor_coverage_pct": _none(corridor_coverage(circuit, gen_final, ref_laps)),
            "predicted_spread_ratio": (
                _none(float(np.median(gen_final.line_std_m)) / ref_spread) if ref_spread > 0 else None
            ),
            "warmup_laps": len(warm.laps),
            "warmup": [lap.as_dict() for lap in warm.laps],
            "envelope_fraction": gen_final.envelope_fraction,
            "qss_lap_time_s": gen_final.qss_lap_time_s,
            "generalize_s": gen.time_s,
        }
        results[track] = row
        shown[track] = (circuit, ref_laps, res, ref_times, gen_final, warm)
    if report is not None:
        _write_report(Path(report), results, shown, driver, Path(model))
    return results


def _box_plot(results: dict[str, Any], shown: dict[str, tuple]) -> Figure:
    """Lap times of the reference and of generalized ProMoD, each over the reference median (Fig. 10)."""
    fig = Figure(figsize=(max(6.0, 0.9 * len(results) + 2), 4.8))
    ax = fig.add_subplot()
    data, pos, colors = [], [], []
    for k, (track, entry) in enumerate(shown.items()):
        res, ref_times = entry[2], entry[3]
        med = results[track]["reference_median_s"]
        mine = np.array([carl[0].lap_time for carl in res.laps if carl[0].completed])
        data += [ref_times / med, mine / med if mine.size else np.array([np.nan])]
        pos += [3 * k, 3 * k + 1]
        colors += ["tab:gray", "tab:red"]
    parts = ax.boxplot(
        data,
        positions=pos,
        widths=0.8,
        patch_artist=True,
        showfliers=True,
        whis=(0, 100),
        medianprops={"color": "k", "lw": 2.0},
    )
    for patch, c in zip(parts["boxes"], colors, strict=True):
        patch.set_facecolor(c)
        patch.set_alpha(0.5)
    ax.set_xticks([3 * k + 0.5 for k in range(len(shown))], list(shown), rotation=45, ha="right", fontsize=8)
    ax.axhline(1.0, color="0.5", lw=0.8, ls="--")
    ax.set_ylabel("lap time / reference median")
    ax.set_title("lap times: reference driver (grey), generalized ProMoD (red); whiskers min/max")
    return fig


def _two_colours(fig: Figure, n_ref: int) -> None:
    """Recolour `action_traces`' lines as in the paper's Fig. 9: the reference's laps dark grey,
    ProMoD's red (its lines come lap by lap in the order given, on every axis)."""
    for ax in fig.axes:
        for i, line in enumerate(ax.get_lines()):
            line.set_color("0.25" if i < n_ref else "tab:red")
            line.set_alpha(0.7)
    first = fig.axes[0]
    handles = [first.get_lines()[0], first.get_lines()[n_ref]] if len(first.get_lines()) > n_ref else []
    if handles:
        first.legend(handles, ["reference driver", "generalized ProMoD"], loc="lower right", fontsize=8)


def _write_report(path: Path, results: dict, shown: dict, driver: str, model: Path) -> None:
    path.mkdir(parents=True, exist_ok=True)
    rep = Report(f"Track generalization: ProMoD ({model.name}) on unseen tracks, against '{driver}'")
    rep.paragraph(
        "Each track: the target comes from Algorithm 1 (the experience of the other tracks, the "
        "circuit's boundaries, the envelope) and a warm-up; the reference driver's laps are only "
        "the yardstick."
    )
    header = [
        "track",
        "trained on",
        "completed %",
        "ratio",
        "corridor %",
        "pred. spread ratio",
        "driven spread ratio",
        "line RMS [m]",
        "warm-up laps",
        "share",
        "generalize [s]",
    ]
    rows = [
        [
            t,
            "yes" if r["trained_on"] else "no",
            r["completed_pct"],
            r["lap_time_ratio"] or "–",
            r["corridor_coverage_pct"] or "–",
            r["predicted_spread_ratio"] or "–",
            r["line_std_ratio"] or "–",
            r["line_rms_m"] or "–",
            r["warmup_laps"],
            r["envelope_fraction"],
            r["generalize_s"],
        ]
        for t, r in results.items()
    ]
    rep.table(header, rows)

    def figure(fig: Figure, name: str, alt: str) -> None:
        fig.savefig(path / name, dpi=100, bbox_inches="tight")
        rep.figure(fig, alt=alt, dpi=90)

    figure(_box_plot(results, shown), "laptimes.png", "lap-time box plots")
    for track, (circuit, ref_laps, res, _, gen, warm) in shown.items():
        rep.heading(track)
        refs = [np.column_stack([lap.x, lap.y]) for lap in ref_laps]
        figure(distribution_map(circuit, gen, refs), f"{track}_lines.png", f"predicted lines on {track}")
        figure(source_map(circuit, gen), f"{track}_sources.png", f"matched sources on {track}")
        figure(corridor_profile(circuit, gen, ref_laps), f"{track}_corridor.png", f"corridor on {track}")
        pm = [carl[0] for carl in res.laps if len(carl[0].trace)][:5]
        traces = [action_trace(lap) for lap in [*ref_laps[:5], *pm]]
        labels = [f"reference lap {lap.lap}" for lap in ref_laps[:5]] + [f"ProMoD {k + 1}" for k in range(len(pm))]
        fig = action_traces(traces, labels=labels, title=f"{track}: reference (grey) and generalized ProMoD (red)")
        _two_colours(fig, len(ref_laps[:5]))
        figure(fig, f"{track}_actions.png", f"actions on {track}")
        figure(
            warmup_figure(warm, title=f"{track}: warm-up (kept share {warm.fraction:.3f})"),
            f"{track}_warmup.png",
            f"warm-up on {track}",
        )
    rep.write(path / "report.html")
    write_json(path / "evaluation.json", results)  # strict: NaN is null
