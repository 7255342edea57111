"""ProMoD against its reference driver, per track: what `promod evaluate` measures and shows.

On each track the reference driver's demonstrations give the track's target trajectory (the
ProMP ProMoD samples its lines from) and the yardsticks: their median lap time, their mean line
and lateral spread, and their actions over distance. ProMoD drives `laps` laps (each car one
flying lap from the start line, so a failure costs one lap); the figures compare the two.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from promod._io import write_json
from promod.adapt.artifact import load_target
from promod.data import Dataset
from promod.drivers.promod_driver import ProModDriver
from promod.errors import DataError
from promod.evaluate.plots import action_traces, driving_line_map
from promod.evaluate.report import Report
from promod.model.demonstrations import dataset_circuits, demonstrated_target
from promod.model.ensemble import load_model
from promod.sim import simulate_laps
from promod.sim.results import Failure, LapResult
from promod.track import Circuit
from promod.vehicle import SingleTrack, load_preset

__all__ = ["action_trace", "compare_laps", "evaluate_model", "lap_failures", "line_offsets"]

ACTIONS = ("steer", "throttle", "brake")


def line_offsets(circuit: Circuit, s: np.ndarray, n: np.ndarray) -> np.ndarray:
    """A lap's lateral offset n [m] at the circuit's knots (periodic interpolation over s)."""
    order = np.argsort(s)
    return np.interp(circuit.s, s[order], n[order], period=circuit.length)


def lap_failures(laps: Sequence[LapResult]) -> list[dict[str, Any]]:
    """Where and why the laps that did not complete ended, in the order of `laps`.

    Each is {"kind": the `Failure` name in lower case ("off_track", "spin", ...), "s_m": the
    car's s on the reference line there [m], or None if unknown}; laps never started (the car
    had failed before) are left out.
    """
    out = []
    for lap in laps:
        if lap.completed or lap.failure is None or lap.failure == Failure.NOT_STARTED:
            continue
        s = float(lap.failure_s)
        out.append({"kind": lap.failure.name.lower(), "s_m": s if np.isfinite(s) else None})
    return out


def action_trace(lap: Any) -> dict[str, np.ndarray]:
    """{s, v, throttle, brake, steer} of a recorded lap (`LapData`) or a simulated one
    (`LapResult`), the rows `plots.action_traces` draws."""
    if isinstance(lap, LapResult):
        tr = lap.trace
        return {"s": tr.s, "v": tr.speed, "throttle": tr.throttle, "brake": tr.brake, "steer": tr.steer}
    return {"s": lap.s, "v": np.hypot(lap.vx, lap.vy), "throttle": lap.throttle, "brake": lap.brake, "steer": lap.steer}


def _failure_marks(laps: Sequence[LapResult]) -> list[tuple[str, float, float, float]]:
    """(kind, s, x, y) of each failed lap's last sample, for the driving-line map."""
    marks = []
    for lap, f in zip(
        (lap for lap in laps if not lap.completed and lap.failure is not None and lap.failure != Failure.NOT_STARTED),
        lap_failures(laps),
        strict=True,
    ):
        if len(lap.trace):
            s = f["s_m"] if f["s_m"] is not None else float(lap.trace.s[-1])
            marks.append((f["kind"], s, float(lap.trace.x[-1]), float(lap.trace.y[-1])))
    return marks


def _failure_summary(failures: list[dict[str, Any]]) -> str:
    """'off_track ×15 at s ≈ 2579–4935 m' per kind, for the report's table."""
    parts = []
    for kind in sorted({f["kind"] for f in failures}):
        s = [f["s_m"] for f in failures if f["kind"] == kind and f["s_m"] is not None]
        where = f" at s ≈ {min(s):.0f}–{max(s):.0f} m" if len(s) > 1 else (f" at s ≈ {s[0]:.0f} m" if s else "")
        parts.append(f"{kind} ×{sum(f['kind'] == kind for f in failures)}{where}")
    return "; ".join(parts) or "–"


def _profile(circuit: Circuit, s: np.ndarray, values: np.ndarray) -> np.ndarray:
    order = np.argsort(s)
    return np.interp(circuit.s, s[order], values[order], period=circuit.length)


def _stats(circuit: Circuit, laps: Sequence[Any]) -> dict[str, np.ndarray]:
    """Per-knot lines and actions of completed laps (rows: laps)."""
    out: dict[str, list[np.ndarray]] = {"n": [], **{a: [] for a in ACTIONS}}
    for lap in laps:
        tr = lap.trace if isinstance(lap, LapResult) else lap
        s, n = np.asarray(tr.s), np.asarray(tr.n)
        out["n"].append(line_offsets(circuit, s, n))
        for a in ACTIONS:
            out[a].append(_profile(circuit, s, np.asarray(getattr(tr, a))))
    return {k: np.array(v) for k, v in out.items()}


def _similarity(a: np.ndarray, b: np.ndarray) -> float | None:
    """Pearson correlation of two mean action profiles over distance (1: the same shape)."""
    if a.std() < 1e-9 or b.std() < 1e-9:
        return None
    return float(np.corrcoef(a, b)[0, 1])


def compare_laps(
    circuit: Circuit, laps: Sequence[LapResult], reference: Sequence[Any], *, trained: bool, wall_s: float
) -> dict[str, Any]:
    """ProMoD's `laps` (one flying lap per car) against the reference driver's laps on `circuit`.

    The figures every evaluation reports per track, whatever gave ProMoD its target.

    Returns
    -------
    dict
        {"completed_pct", "lap_time_median_s", "reference_median_s", "lap_time_ratio",
        "line_rms_m", "line_std_ratio", "action_similarity": {"steer", "throttle", "brake"},
        "laps", "trained_on", "real_time_factor", "failures"}; figures that need completed laps
        are None without them.
    """
    done = [lap for lap in laps if lap.completed]
    driven_s = sum(float(lap.trace.t[-1]) for lap in laps if len(lap.trace))
    ref_med = float(np.median([lap.lap_time for lap in reference]))
    ref = _stats(circuit, reference)
    ref_spread = float(np.median(ref["n"].std(0)))
    row: dict[str, Any] = {
        "completed_pct": 100.0 * len(done) / len(laps),
        "lap_time_median_s": float(np.median([lap.lap_time for lap in done])) if done else None,
        "reference_median_s": ref_med,
        "lap_time_ratio": None,
        "line_rms_m": None,
        "line_std_ratio": None,
        "action_similarity": dict.fromkeys(ACTIONS),
        "laps": len(laps),
        "trained_on": trained,
        "real_time_factor": driven_s / wall_s if wall_s > 0 else None,
        "failures": lap_failures(laps),
    }
    if done:
        mine = _stats(circuit, done)
        row["lap_time_ratio"] = row["lap_time_median_s"] / ref_med
        row["line_rms_m"] = float(np.sqrt(np.mean((mine["n"].mean(0) - ref["n"].mean(0)) ** 2)))
        if len(done) >= 2 and ref_spread > 0:
            row["line_std_ratio"] = float(np.median(mine["n"].std(0)) / ref_spread)
        row["action_similarity"] = {a: _similarity(mine[a].mean(0), ref[a].mean(0)) for a in ACTIONS}
    return row


def evaluate_model(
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
    targets: Sequence[str | Path] = (),
) -> dict[str, Any]:
    """ProMoD `model` on each of `tracks`, against the reference driver's demonstrations.

    `targets`: saved or adapted targets (a target .npz or a `promod adapt` directory) that ProMoD
    samples its lines from on their tracks instead of the one fitted on the demonstrations
    (which then only give the yardsticks: e.g. the reference driver's laps with a changed car).

    Returns
    -------
    dict
        Keyed by track: {"completed_pct", "lap_time_median_s", "reference_median_s",
        "lap_time_ratio", "line_rms_m", "line_std_ratio", "action_similarity": {"steer",
        "throttle", "brake"}, "laps", "trained_on", "real_time_factor", "failures": [{"kind",
        "s_m"}] of the laps that did not complete (`lap_failures`)}.
    """
    members = load_model(model)
    bundle = members[0]
    driver = driver or bundle.extra.get("driver")
    dataset = Dataset.open(demos)
    if driver not in dataset.drivers:
        raise DataError(f"{dataset.path}: no laps of driver {driver!r}; drivers: {', '.join(dataset.drivers)}")
    circuits = dataset_circuits(dataset, tracks, track_files)
    car = SingleTrack(load_preset(preset))
    seeds = np.random.SeedSequence(seed).spawn(len(tracks))
    trained = set(bundle.extra.get("tracks", []))
    given = {t.track: t for t in (load_target(p) for p in targets)}
    results: dict[str, Any] = {}
    shown: dict[str, tuple] = {}
    for i, track in enumerate(tracks):
        circuit = circuits[track]
        demo_laps, target = demonstrated_target(dataset, driver, circuit)
        target = given.get(track, target)
        pm = ProModDriver(members, target, circuit)
        t0 = time.perf_counter()
        res = simulate_laps(car, pm, circuit, batch=laps, laps=1, rng=np.random.default_rng(seeds[i]))
        wall = time.perf_counter() - t0
        ref_times = np.array([lap.lap_time for lap in demo_laps])
        row = compare_laps(circuit, [carl[0] for carl in res.laps], demo_laps, trained=track in trained, wall_s=wall)
        results[track] = row
        shown[track] = (circuit, demo_laps, res, ref_times)
    if report is not None:
        _write_report(Path(report), results, shown, driver, bundle.path)
    return results


def _box_plot(results: dict[str, Any], shown: dict[str, tuple]) -> Figure:
    """Lap times of ProMoD and the reference, each normalized to the reference's median."""
    fig = Figure(figsize=(max(6.0, 1.6 * len(results)), 4.5))
    ax = fig.add_subplot()
    data, pos, colors = [], [], []
    for k, (track, (_, _, res, ref_times)) in enumerate(shown.items()):
        med = results[track]["reference_median_s"]
        mine = np.array([carl[0].lap_time for carl in res.laps if carl[0].completed])
        data += [ref_times / med, mine / med if mine.size else np.array([np.nan])]
        pos += [3 * k, 3 * k + 1]
        colors += ["tab:gray", "tab:blue"]
    parts = ax.boxplot(data, positions=pos, widths=0.8, patch_artist=True, showfliers=True)
    for patch, c in zip(parts["boxes"], colors, strict=True):
        patch.set_facecolor(c)
        patch.set_alpha(0.5)
    ax.set_xticks([3 * k + 0.5 for k in range(len(shown))], list(shown))
    ax.axhline(1.0, color="0.5", lw=0.8, ls="--")
    ax.set_ylabel("lap time / reference median")
    ax.set_title("lap times: reference driver (grey) and ProMoD (blue)")
    return fig


def _write_report(path: Path, results: dict, shown: dict, driver: str, model: Path) -> None:
    rep = Report(f"ProMoD ({model.name}) against reference driver '{driver}'")
    rep.paragraph(
        "Each track: the reference driver's demonstrations give the target trajectory "
        "ProMoD samples its lines from, and the yardsticks below."
    )
    header = [
        "track",
        "trained on",
        "completed %",
        "median [s]",
        "reference [s]",
        "ratio",
        "line RMS [m]",
        "spread ratio",
        "steer sim.",
        "throttle sim.",
        "brake sim.",
        "failures",
    ]
    rows = []
    for track, r in results.items():
        sim = r["action_similarity"]
        rows.append(
            [
                track,
                "yes" if r["trained_on"] else "no",
                r["completed_pct"],
                r["lap_time_median_s"] or "–",
                r["reference_median_s"],
                r["lap_time_ratio"] or "–",
                r["line_rms_m"] or "–",
                r["line_std_ratio"] or "–",
                *(sim[a] if sim[a] is not None else "–" for a in ACTIONS),
                _failure_summary(r["failures"]),
            ]
        )
    rep.table(header, rows)
    rep.figure(_box_plot(results, shown), alt="lap-time box plots")
    for track, (circuit, demo_laps, res, _) in shown.items():
        rep.heading(track)
        pm = [carl[0] for carl in res.laps if len(carl[0].trace)][:6]
        refs = demo_laps[:3]
        paths = [np.column_stack([lap.x, lap.y]) for lap in refs] + [
            np.column_stack([lap.trace.x, lap.trace.y]) for lap in pm
        ]
        labels = [f"reference lap {lap.lap}" for lap in refs] + [f"ProMoD {k + 1}" for k in range(len(pm))]
        marks = _failure_marks([carl[0] for carl in res.laps])
        rep.figure(
            driving_line_map(circuit, paths, labels=labels, failures=marks),
            alt=f"driving lines on {track}, failure places marked",
        )
        traces = [action_trace(lap) for lap in [*refs, *pm]]
        rep.figure(action_traces(traces, labels=labels), alt=f"action traces on {track}")
    path.mkdir(parents=True, exist_ok=True)
    rep.write(path / "report.html")
    write_json(path / "evaluation.json", results)  # strict: NaN is null
