"""The main job: a built-in circuit, its racing line and lap-time estimate, laps driven, a report.

`promod demo --out DIR` writes DIR/report.html (track map, speed and inputs over distance,
lap table) and DIR/summary.json (figures, inputs, seeds, version).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from promod import __version__
from promod._io import write_json
from promod.drivers.reference import ReferenceDriver
from promod.data import lap_records_from_sim, write_dataset
from promod.workflows.record_demos import with_aims
from promod.evaluate.plots import action_traces, driving_line_map, gg_diagram, track_map
from promod.evaluate.report import Report
from promod.evaluate.promod_eval import evaluate_model
from promod.workflows.runs import drive_laps, lap_summary, line_estimate
from promod.lapsim.envelope import vehicle_summary
from promod.model.library import shipped_models
from promod.sim import simulate_laps
from promod.track import builtin, builtin_names, load_track, track_info
from promod.vehicle import SingleTrack, load_preset

DEFAULT_TRACK_INDEX = 0  # the first built-in circuit
REFERENCE_PERSONA = "smooth"
REFERENCE_LAPS = 6
PROMOD_LAPS = 8


def run_demo(
    out: Path,
    *,
    track: str | None = None,
    preset: str = "av21",
    laps: int = 3,
    seed: int = 0,
    console: Console | None = None,
) -> dict:
    """Run the demo into directory `out`; returns the summary written to summary.json."""
    out = Path(out)
    t_start = time.perf_counter()
    circuit = load_track(track) if track else builtin(builtin_names()[DEFAULT_TRACK_INDEX])
    params = load_preset(preset)
    console = console or Console(stderr=True)
    with Progress(
        TextColumn("{task.description}"), BarColumn(), TimeElapsedColumn(),
        console=console, transient=True, disable=not console.is_terminal,
    ) as bar:
        step = bar.add_task(f"racing line on {circuit.name}", total=None)
        est = line_estimate(circuit, params, method="mincurv")
        bar.update(step, description=f"driving {laps} laps", total=1.0, completed=0.0)
        driver, result = drive_laps(
            circuit, params, driver="baseline", laps=laps, seed=seed,
            progress=lambda f: bar.update(step, completed=f),
        )
        bar.update(step, description=f"reference driver: {REFERENCE_LAPS} laps", completed=1.0)
        ref = ReferenceDriver(REFERENCE_PERSONA, SingleTrack(params), circuit)
        ref.record_aims = True  # ProMoD's target trajectory is fitted on where it aimed
        ref_laps = simulate_laps(ref.model, ref, circuit, laps=REFERENCE_LAPS,
                                 rng=np.random.default_rng(seed))[0]
        bar.update(step, description=f"ProMoD: {PROMOD_LAPS} laps")
        promod = _promod_run(out, circuit, track, ref, ref_laps, seed=seed)
        bar.update(step, description="writing report")
        car = result[0]
        summary = {
            "version": __version__,
            "inputs": {"track": circuit.name, "preset": preset, "driver": "baseline",
                       "laps": laps, "seed": seed},
            "track": track_info(circuit),
            "vehicle": vehicle_summary(params),
            "line": {"method": "mincurv", "length_m": est.line_circuit.length},
            "qss_lap_time_s": est.profile.lap_time,
            "laps": [lap_summary(lap) for lap in car],
            "lap_times_s": [float(lap.lap_time) for lap in car],
            "reference_driver": {
                "persona": REFERENCE_PERSONA,
                "qss_lap_time_s": ref.reference_profile.lap_time,
                "laps": [lap_summary(lap) for lap in ref_laps],
            },
            "promod": promod,
        }
        _write_report(out / "report.html", circuit, est, driver, car, summary, ref, ref_laps)
        summary["elapsed_s"] = time.perf_counter() - t_start
        write_json(out / "summary.json", summary)  # strict: a NaN lap time is null
    return summary


def _promod_run(out: Path, circuit, track: str | None, ref: ReferenceDriver, ref_laps, *,
                seed: int) -> dict | None:
    """ProMoD (the default shipped bundle) against the reference driver's laps just driven:
    they become the demonstration dataset out/demos (the track's target trajectory and the
    yardsticks), `promod evaluate` writes out/promod/report.html. None without a shipped model."""
    models = shipped_models()
    if not models:
        return None
    records = lap_records_from_sim([ref_laps], session=f"demo@{circuit.name}", driver=ref.persona.name,
                                   track=circuit, vehicle="av21", setup_id="default")  # fmt: skip
    demos = write_dataset(out / "demos", with_aims(records, [ref_laps], ref), {"generator": f"promod {__version__} demo", "seed": seed},
                          overwrite=True)  # fmt: skip
    files = [track] if track and track not in builtin_names() else []  # a CSV track by its file
    results = evaluate_model(models[0]["path"], demos, tracks=[circuit.name], laps=PROMOD_LAPS, seed=seed,
                             driver=ref.persona.name, track_files=files, report=out / "promod")  # fmt: skip
    return {"model": models[0]["name"], "report": "promod/report.html", **results[circuit.name]}


def _write_report(path, circuit, est, driver, car, summary, ref, ref_laps) -> None:
    rep = Report(f"promod demo: baseline driver on {circuit.name}")
    info = summary["track"]
    rep.paragraph(
        f"Circuit {circuit.name}: {info['length_m']:.0f} m, width {info['min_width_m']:.1f}–"
        f"{info['max_width_m']:.1f} m. Vehicle preset {summary['inputs']['preset']}. "
        f"The baseline driver tracks the minimum-curvature line and a quasi-steady-state speed "
        f"profile at {100 * driver.envelope_scale:.0f} % of the vehicle's envelope."
    )
    rep.heading("Laps")
    qss = est.profile.lap_time
    rows = []
    for i, lap in enumerate(car):
        ratio = lap.lap_time / qss if lap.completed else float("nan")
        rows.append([i + 1, "yes" if lap.completed else "no",
                     lap.lap_time if lap.completed else "–", f"{ratio:.4f}",
                     "" if lap.failure is None else lap.failure.name.lower()])
    rep.table(["lap", "completed", "lap time [s]", "/ QSS estimate", "failure"], rows)
    rep.paragraph(f"QSS lap-time estimate on the line with the full envelope: {qss:.3f} s "
                  f"(v {est.profile.v.min() * 3.6:.0f}–{est.profile.v.max() * 3.6:.0f} km/h).")
    driven = [lap for lap in car if len(lap.trace)]
    xy = np.concatenate([np.column_stack([lap.trace.x, lap.trace.y]) for lap in driven])
    speed = np.concatenate([lap.trace.speed for lap in driven])
    rep.heading("Track map")
    rep.figure(track_map(circuit, line_xy=np.column_stack([est.line_circuit.x, est.line_circuit.y]),
                         path_xy=xy, speed=speed), alt="track map")
    rep.heading("Speed and inputs over distance")
    s_line, _ = circuit.to_frenet(est.line_circuit.x, est.line_circuit.y)
    order = np.argsort(s_line)
    reference = {"s": s_line[order], "v": driver.speed_profile.v[order]}
    laps = [{"s": lap.trace.s, "v": lap.trace.speed, "throttle": lap.trace.throttle,
             "brake": lap.trace.brake, "steer": lap.trace.steer} for lap in driven]
    rep.figure(action_traces(laps, reference=reference), alt="action traces")
    rep.heading("Accelerations used")
    rep.figure(gg_diagram([(lap.trace.ax, lap.trace.ay) for lap in driven], est.envelope,
                          speed=float(np.median(speed))), alt="g-g diagram")
    _reference_section(rep, circuit, ref, ref_laps)
    _promod_section(rep, summary.get("promod"))
    veh = summary["vehicle"]
    rep.heading("Vehicle envelope")
    rep.table(["figure", "value"], [
        ["top speed [km/h]", veh["top_speed_mps"] * 3.6],
        ["braking at 80 m/s [g]", veh["decel_g_at_80mps"]],
        *[[f"lateral at {v} m/s [g]", g] for v, g in veh["lat_g"].items()],
    ])
    rep.write(path)


def _reference_section(rep: Report, circuit, ref: ReferenceDriver, laps) -> None:
    """Laps of a virtual professional: lap times, lines at the corners, inputs."""
    rep.heading(f"Reference driver '{ref.persona.name}': {ref.persona.description}")
    done = [lap for lap in laps if lap.completed]
    times = np.array([lap.lap_time for lap in done])
    qss = ref.reference_profile.lap_time
    rows = [[i + 1, "yes" if lap.completed else "no",
             lap.lap_time if lap.completed else "–",
             f"{lap.lap_time / qss:.4f}" if lap.completed else "–"] for i, lap in enumerate(laps)]
    rep.table(["lap", "completed", "lap time [s]", "/ QSS on its line"], rows)
    if times.size >= 2:
        q1, med, q3 = np.percentile(times, [25, 50, 75])
        rep.paragraph(f"Median {med:.3f} s, inter-quartile range {100 * (q3 - q1) / med:.2f} % of "
                      f"the median, best lap {100 * (med - times.min()) / med:.2f} % under it; "
                      f"QSS estimate on the persona's line with the full envelope {qss:.3f} s.")
    driven = [lap for lap in laps if len(lap.trace)]
    labels = [f"lap {i + 1}" for i in range(len(driven))]
    rep.figure(driving_line_map(circuit, [np.column_stack([lap.trace.x, lap.trace.y])
                                          for lap in driven], labels=labels),
               alt="driving lines per corner")
    rep.figure(action_traces([{"s": lap.trace.s, "v": lap.trace.speed, "throttle": lap.trace.throttle,
                               "brake": lap.trace.brake, "steer": lap.trace.steer}
                              for lap in driven], labels=labels),
               alt="reference driver action traces")


def _promod_section(rep: Report, promod: dict | None) -> None:
    """ProMoD's laps against the reference driver's (the full comparison: promod/report.html)."""
    rep.heading("ProMoD against the reference driver")
    if promod is None:
        rep.paragraph("No model bundle is installed; train one with `promod train`.")
        return
    sim = promod["action_similarity"]
    rep.table(["figure", "value"], [
        ["model", promod["model"]],
        ["laps completed [%]", promod["completed_pct"]],
        ["median lap time [s]", promod["lap_time_median_s"] or "–"],
        ["reference median [s]", promod["reference_median_s"]],
        ["lap-time ratio", promod["lap_time_ratio"] or "–"],
        ["line RMS to the reference mean line [m]", promod["line_rms_m"] or "–"],
        ["line spread / reference spread", promod["line_std_ratio"] or "–"],
        *[[f"{a} similarity (correlation over distance)", v if v is not None else "–"] for a, v in sim.items()],
    ])  # fmt: skip
    rep.paragraph("Lap-time box plots, driving lines per corner and action traces of ProMoD "
                  "against the reference driver: promod/report.html.")
