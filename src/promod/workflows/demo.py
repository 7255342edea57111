"""The main job: ProMoD meets a circuit it has never seen, warms up, adapts and races.

`promod demo --out DIR` runs the story on a built-in circuit that is not among the model's
training circuits and writes DIR/report.html and DIR/summary.json (steps in `run_demo`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from promod import __version__
from promod._io import write_json
from promod.adapt import AdaptConfig, adapt, analyse_track, calc_mean_trajectory, start_state, summary
from promod.drivers.promod_driver import ProModDriver
from promod.drivers.reference import ReferenceDriver
from promod.evaluate.corner_feedback import corner_feedback, delta_time, median_lap
from promod.evaluate.generalized import corridor_coverage, distribution_map
from promod.evaluate.plots import action_traces, gg_diagram, track_map
from promod.evaluate.report import Report
from promod.evaluate.story import (
    adapted_corners,
    corner_change_figure,
    corner_delta_figure,
    delta_time_figure,
    lap_time_boxes,
    progress_figure,
)
from promod.generalize import generalize_track, load_experience
from promod.generalize.speed import vehicle_envelope
from promod.generalize.warmup import WarmUpLap, WarmUpSchedule, warm_up
from promod.lapsim.envelope import vehicle_summary
from promod.model.ensemble import load_model
from promod.model.library import resolve_model
from promod.sim import LapResult, simulate_laps
from promod.track import Circuit, builtin, load_track, track_info
from promod.vehicle import SingleTrack, load_preset
from promod.workflows.runs import drive_laps, lap_summary, line_estimate

__all__ = ["DEFAULT_TRACK", "run_demo"]

#: Built in and not among the shipped model's training circuits (bundles/README.md).
DEFAULT_TRACK = "norrinthal"
REFERENCE_PERSONA = "smooth"
#: Laps of each kind, sized so the whole demo stays within 10 minutes on two cores.
REFERENCE_LAPS = 10
FINAL_LAPS = 12
ADAPT_ITERATIONS = 10
WARMUP_LAPS = 10
SAMPLES = 32
BASELINE_LAPS = 2
#: Grid step [m] of the delta-time curve in summary.json.
DELTA_STEP_M = 10.0


def _lap_stats(laps: list[LapResult]) -> dict[str, Any]:
    t = np.array([lap.lap_time for lap in laps if lap.completed])
    out: dict[str, Any] = {
        "laps": len(laps),
        "completed": int(t.size),
        "completed_pct": 100.0 * t.size / len(laps) if laps else None,
    }
    if t.size:
        q1, med, q3 = np.percentile(t, [25, 50, 75])
        out |= {"median_s": float(med), "best_s": float(t.min()), "iqr_pct": float(100 * (q3 - q1) / med)}
    else:
        out |= {"median_s": None, "best_s": None, "iqr_pct": None}
    return out


def _trace_dict(lap: LapResult) -> dict[str, np.ndarray]:
    tr = lap.trace
    return {"s": tr.s, "v": tr.speed, "throttle": tr.throttle, "brake": tr.brake, "steer": tr.steer}


def run_demo(
    out: Path,
    *,
    track: str | None = None,
    preset: str = "av21",
    laps: int = FINAL_LAPS,
    iterations: int = ADAPT_ITERATIONS,
    reference_laps: int = REFERENCE_LAPS,
    seed: int = 0,
    console: Console | None = None,
    quiet: bool = False,
) -> dict:
    """Run the story into directory `out`; returns the summary written to summary.json.

    `track`: a built-in name or a CSV (default `DEFAULT_TRACK`); `laps`: ProMoD's final laps
    (and as many on the target before adaptation); `iterations`: most adaptation laps. A
    progress bar per phase on a terminal (none with `quiet`).

    The story, with the shipped default model and built-in defaults:

    1. track generalization (Algorithm 1): the predicted driving-line distribution from the
       circuit's boundaries and the driver's corner experience on its known circuits;
    2. the warm-up laps on a growing share of the car's envelope;
    3. feature adaptation (Algorithm 2): lap by lap until laps complete, then speed scaling;
    4. the final laps, sampled from the adapted target, against the reference driver's laps on the
       same circuit and car.

    The reference driver (`smooth`, the driver the model imitates) records its laps on the circuit
    only as the yardstick: they never feed the generalization, the warm-up or the adaptation. The
    physics (envelope, quasi-steady-state lap time) and the baseline line-tracking driver are the
    report's appendix. DIR/report.html is one self-contained page; DIR/summary.json carries every
    figure of the page (strict JSON), among them the contract `story`.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    spec = track or DEFAULT_TRACK
    circuit = load_track(spec) if track else builtin(DEFAULT_TRACK)
    params = load_preset(preset)
    model = resolve_model(None)
    members = load_model(model)
    driver_name = str(members[0].extra.get("driver", REFERENCE_PERSONA))
    training = list(members[0].extra.get("tracks", []))
    experience = load_experience(model)
    if circuit.name in experience.names:  # a known circuit presented as new: leave it out
        experience = experience.without([circuit.name])
    env = vehicle_envelope(params)
    car = SingleTrack(params)
    seeds = iter(np.random.SeedSequence(seed).spawn(8))
    phases: dict[str, float] = {}
    console = console or Console(stderr=True)
    with Progress(
        TextColumn("{task.description:<44}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=console,
        transient=False,
        disable=quiet or not console.is_terminal,
    ) as bar:

        def phase(name: str, total: int | None) -> tuple[int, Callable[..., None], float]:
            task = bar.add_task(name, total=total)
            return task, lambda **kw: bar.update(task, **kw), time.perf_counter()

        def done(task: int, name: str, t0: float) -> None:
            t = bar.tasks[task].total or 1
            bar.update(task, total=t, completed=t)
            phases[name] = time.perf_counter() - t0

        # 1. Algorithm 1: the driver's line distribution from the boundaries
        task, upd, t0 = phase(f"1 track generalization on {circuit.name}", 1)
        gen = generalize_track(
            circuit,
            experience,
            params,
            samples=SAMPLES,
            rng=np.random.default_rng(next(seeds)),
            envelope_fraction=experience.envelope_ceiling(),
            envelope=env,
        )
        done(task, "generalize", t0)

        # 2. warm-up on a growing share of the envelope
        sched = WarmUpSchedule(ceiling=experience.envelope_ceiling(), max_laps=WARMUP_LAPS)
        task, upd, t0 = phase("2 warm-up laps", sched.max_laps)

        def warm_lap(lap: WarmUpLap) -> None:
            what = f"{lap.lap_time_s:.2f} s" if lap.completed else "failed"
            upd(advance=1, description=f"2 warm-up: share {lap.envelope_fraction:.3f}, {what}")

        warm, warmed = warm_up(
            gen,
            circuit,
            members,
            params,
            schedule=sched,
            rng=np.random.default_rng(next(seeds)),
            envelope=env,
            vehicle=car,
            progress=warm_lap,
        )
        done(task, "warmup", t0)

        # 3. Algorithm 2: adapt until laps complete, then speed scaling
        task, upd, t0 = phase("3 adaptation", iterations)
        state = start_state(warmed.target)

        def it_done(i: int, rec) -> None:
            what = f"{rec.lap_time_s:.2f} s" if rec.completed else f"{rec.failure} at {rec.failure_s_m or 0:.0f} m"
            upd(advance=1, description=f"3 adaptation {i}: {what}")

        adapt(
            state,
            members,
            circuit,
            params,
            iterations=iterations,
            rng=np.random.default_rng(next(seeds)),
            config=AdaptConfig(),
            progress=it_done,
        )
        adapted = summary(state, circuit.name, time.perf_counter() - t0)
        final_target = state.best if state.best is not None else state.target
        done(task, "adapt", t0)

        # 4. final laps, and as many on the target before adaptation
        task, upd, t0 = phase(f"4 ProMoD: {laps} + {laps} laps", 2)
        before = simulate_laps(
            car,
            ProModDriver(members, warmed.target, circuit),
            circuit,
            batch=laps,
            laps=1,
            rng=np.random.default_rng(next(seeds)),
        )
        upd(advance=1)
        final = simulate_laps(
            car,
            ProModDriver(members, final_target, circuit),
            circuit,
            batch=laps,
            laps=1,
            rng=np.random.default_rng(next(seeds)),
        )
        before_laps = [lap for c in before for lap in c]
        final_laps = [lap for c in final for lap in c]
        done(task, "final_laps", t0)

        # 5. the yardstick: the reference driver's laps (never an input of the above)
        task, upd, t0 = phase(f"5 reference driver '{REFERENCE_PERSONA}': {reference_laps} laps", 1)
        ref = ReferenceDriver(REFERENCE_PERSONA, car, circuit)
        ref_res = simulate_laps(car, ref, circuit, batch=reference_laps, laps=1, rng=np.random.default_rng(next(seeds)))
        ref_laps = [lap for c in ref_res for lap in c]
        done(task, "reference", t0)

        # appendix: the physics and the baseline driver
        task, upd, t0 = phase("6 appendix: racing line, baseline driver", 1)
        est = line_estimate(circuit, params, method="mincurv")
        baseline, base_res = drive_laps(circuit, params, driver="baseline", laps=BASELINE_LAPS, seed=seed)
        base_laps = list(base_res[0])
        done(task, "appendix", t0)

        task, upd, t0 = phase("7 report", 1)
        summary_json = _summary(
            circuit=circuit,
            spec=spec,
            preset=preset,
            seed=seed,
            model=model,
            driver_name=driver_name,
            training=training,
            gen=gen,
            warm=warm,
            adapted=adapted,
            final_target=final_target,
            before_laps=before_laps,
            final_laps=final_laps,
            ref_laps=ref_laps,
            est=est,
            baseline=baseline,
            base_laps=base_laps,
            params=params,
            laps=laps,
            iterations=iterations,
        )
        _write_report(
            out / "report.html",
            circuit,
            params,
            summary_json,
            gen=gen,
            state=state,
            final_target=final_target,
            before_laps=before_laps,
            final_laps=final_laps,
            ref_laps=ref_laps,
            est=est,
            baseline=baseline,
            base_laps=base_laps,
        )
        done(task, "report", t0)
    summary_json["phases_s"] = phases
    summary_json["elapsed_s"] = time.perf_counter() - t_start
    write_json(out / "summary.json", summary_json)  # strict: a NaN is null
    return summary_json


def _feedback(circuit: Circuit, final_target, final_laps, ref_laps, params):
    """Corners of the adapted target, ProMoD's median lap, the reference's best and their feedback."""
    info = analyse_track(calc_mean_trajectory(final_target, circuit))
    lap = median_lap(final_laps)
    best = min((x for x in ref_laps if x.completed), key=lambda x: x.lap_time)
    return info, lap, best, corner_feedback(lap, best, info, params)


def _summary(
    *,
    circuit,
    spec,
    preset,
    seed,
    model,
    driver_name,
    training,
    gen,
    warm,
    adapted,
    final_target,
    before_laps,
    final_laps,
    ref_laps,
    est,
    baseline,
    base_laps,
    params,
    laps,
    iterations,
) -> dict[str, Any]:
    final = _lap_stats(final_laps)
    refs = _lap_stats(ref_laps)
    prior = _lap_stats(before_laps)
    ratio = final["median_s"] / refs["median_s"] if final["median_s"] and refs["median_s"] else None
    ratio_before = prior["median_s"] / refs["median_s"] if prior["median_s"] and refs["median_s"] else None
    story = {
        "track": circuit.name,
        "in_training": circuit.name in training,
        "warmup_laps": len(warm.laps),
        "first_complete_iteration": adapted["first_complete_iteration"],
        "final_completed_pct": final["completed_pct"],
        "final_lap_time_ratio": ratio,
    }
    fb_json, delta = [], None
    if final["completed"] and refs["completed"]:
        info, lap, best, fb = _feedback(circuit, final_target, final_laps, ref_laps, params)
        fb_json = [f.to_json() for f in fb]
        s = np.arange(0.0, circuit.length, DELTA_STEP_M)
        delta = {
            "s_m": s,
            "delta_s": delta_time(lap, best, circuit.length, s),
            "promod_lap_s": float(lap.lap_time),
            "reference_best_s": float(best.lap_time),
            "total_s": float(lap.lap_time - best.lap_time),
        }
    ref_xy = [np.column_stack([x.trace.x, x.trace.y]) for x in ref_laps if x.completed]
    coverage = corridor_coverage(circuit, gen, [x for x in ref_laps if x.completed]) if ref_xy else None
    return {
        "version": __version__,
        "inputs": {
            "track": spec,
            "preset": preset,
            "seed": seed,
            "model": str(model),
            "driver": driver_name,
            "final_laps": laps,
            "adapt_iterations": iterations,
            "reference_laps": len(ref_laps),
            "warmup_max_laps": WARMUP_LAPS,
            "samples": SAMPLES,
        },
        "story": story,
        "track": track_info(circuit),
        "training_tracks": training,
        "generalization": gen.summary() | {"time_s": gen.time_s, "corridor_coverage_pct": coverage},
        "warmup": {
            "laps": [lap.as_dict() for lap in warm.laps],
            "envelope_fraction": warm.fraction,
            # the share split as the driver splits it on its known tracks (Experience.pace_shape)
            "lateral_share": warm.fraction ** gen.pace_shape[0],
            "longitudinal_share": warm.fraction ** gen.pace_shape[1],
        },
        "adaptation": adapted,
        "promod_before_adaptation": prior
        | {"lap_time_ratio": ratio_before, "laps_detail": [lap_summary(x) for x in before_laps]},
        "promod_final": final | {"lap_time_ratio": ratio, "laps_detail": [lap_summary(x) for x in final_laps]},
        "reference_driver": {
            "persona": REFERENCE_PERSONA,
            "role": "yardstick only",
            **refs,
            "laps_detail": [lap_summary(x) for x in ref_laps],
        },
        "corner_feedback": fb_json,
        "delta_time": delta,
        "appendix": {
            "vehicle": vehicle_summary(params),
            "line": {"method": "mincurv", "length_m": est.line_circuit.length},
            "qss_lap_time_s": est.profile.lap_time,
            "baseline_driver": {"envelope_scale": baseline.envelope_scale, "laps": [lap_summary(x) for x in base_laps]},
        },
    }


def _fmt(v: float | None, spec: str = ".1f", scale: float = 1.0) -> str:
    return "–" if v is None else format(scale * v, spec)


def _write_report(
    path, circuit, params, sj, *, gen, state, final_target, before_laps, final_laps, ref_laps, est, baseline, base_laps
) -> None:
    st = sj["story"]
    rep = Report(f"ProMoD learns {circuit.name}: a circuit it has never driven")
    known = (
        "one of its training circuits (shown as new: its own experience left out)"
        if st["in_training"]
        else "not one of its training circuits"
    )
    ratio = st["final_lap_time_ratio"]
    rep.paragraph(
        f"The shipped ProMoD model imitates the reference driver '{sj['inputs']['driver']}'. Circuit {circuit.name} "
        f"({sj['track']['length_m']:.0f} m, {sj['track']['min_width_m']:.1f}–{sj['track']['max_width_m']:.1f} m wide) "
        f"is {known}. ProMoD gets its boundaries only: it predicts where the driver would drive, warms up in "
        f"{st['warmup_laps']} laps, adapts its target lap by lap and then races {sj['promod_final']['laps']} laps. "
        f"The reference driver's laps on this circuit with the same car ({sj['inputs']['preset']}) are the yardstick "
        f"and nothing else: they never feed the prediction, the warm-up or the adaptation."
    )
    rep.table(
        ["the story in figures", "value"],
        [
            ["circuit in the model's training data", "yes" if st["in_training"] else "no"],
            ["warm-up laps", st["warmup_laps"]],
            ["envelope share after the warm-up", _fmt(sj["warmup"]["envelope_fraction"], ".3f")],
            [
                "of it: lateral limit, longitudinal limits (the driver's split on its known circuits)",
                f"{sj['warmup']['lateral_share']:.3f}, {sj['warmup']['longitudinal_share']:.3f}",
            ],
            [
                "first complete adaptation iteration (0: the first lap)",
                "none" if st["first_complete_iteration"] is None else st["first_complete_iteration"],
            ],
            ["adaptation iterations", len(sj["adaptation"]["iterations"])],
            ["speed-scaling gain [s]", _fmt(sj["adaptation"]["scaling_gain_s"], ".3f")],
            ["final laps completed [%]", _fmt(st["final_completed_pct"])],
            ["final median lap time [s]", _fmt(sj["promod_final"]["median_s"], ".3f")],
            ["reference driver's median lap time [s]", _fmt(sj["reference_driver"]["median_s"], ".3f")],
            ["final median / reference median", _fmt(ratio, ".4f")],
        ],
    )

    rep.heading("1. The predicted driving-line distribution")
    ref_xy = [np.column_stack([x.trace.x, x.trace.y]) for x in ref_laps if x.completed]
    g = sj["generalization"]
    rep.figure(
        distribution_map(circuit, gen, ref_xy),
        alt="predicted line distribution",
        caption=f"Top: the whole circuit; below: zooms on its sharpest corners. Red band: the predicted 2σ "
        f"corridor of the driver's line, from the circuit's boundaries and corner experience on other "
        f"circuits; thin red: lines sampled from it; black: the reference driver's laps, drawn only to "
        f"score the prediction. Look for the black lines inside the red band, above all at the apexes: "
        f"{_fmt(g['corridor_coverage_pct'])} % of the reference laps' points are inside it; predicted "
        f"spread σ median {g['line_std_m']['median']:.2f} m.",
    )

    rep.heading("2. Warm-up and adaptation, lap by lap")
    rep.figure(
        progress_figure(sj["warmup"]["laps"], sj["adaptation"]["iterations"], circuit.length),
        alt="warm-up and adaptation progress",
        caption="Orange: warm-up laps on a growing share of the car's envelope (brown steps, right axis): "
        "each completed lap that got faster raises the share, a failed lap lowers it. Green: "
        "adaptation iterations on the target of the warm-up. Top: how far each lap got (a cross is "
        "a failed lap); bottom: lap times, labelled with what the lap led to (line: the line moved "
        "back into the corridor; speed: less speed into a corner; envelope: a smaller excursion "
        "corrected; scaling: more speed on a straight). Look for laps that complete and get faster.",
    )

    rep.heading("3. What adaptation changed: prior and adapted target at the corners")
    prior_tau = calc_mean_trajectory(state.prior, circuit)
    post_tau = calc_mean_trajectory(final_target, circuit)
    info = analyse_track(prior_tau)
    hist = state.history

    def tr(h):
        return (
            None if h is None else {"s": h["trace_s"], "x": h["trace_x"], "y": h["trace_y"], "speed": h["trace_speed"]}
        )

    last = hist[state.best_iteration] if state.best_iteration is not None else (hist[-1] if hist else None)
    shown = adapted_corners(prior_tau, post_tau, info)
    if not shown:
        rep.paragraph("The adaptation left every corner's line and speed as the warm-up had them.")
    for c in shown:
        rep.figure(
            corner_change_figure(
                circuit, prior_tau, post_tau, info, c, before=tr(hist[0] if hist else None), after=tr(last)
            ),
            alt=f"prior and adapted target at T{c + 1}",
            caption=f"T{c + 1}, one of the corners the adaptation changed most. Black: the target before "
            f"adaptation (the prior); red: the adapted target ProMoD races with. (a) the lines on the "
            f"track, (b) their lateral offsets with the track edges, (c) the target speeds (dashed) "
            f"and the speeds driven on the first and on the best adaptation lap. Look where red "
            f"leaves black: a line moved back into the corridor, a lower speed into the corner, or "
            f"more speed on the straight out of it.",
        )

    rep.heading("4. Lap times against the reference driver")
    r_med = sj["reference_driver"]["median_s"]
    if r_med:
        groups = [
            ("ProMoD before adaptation", [x.lap_time for x in before_laps if x.completed]),
            ("ProMoD adapted", [x.lap_time for x in final_laps if x.completed]),
            (f"reference driver '{REFERENCE_PERSONA}'", [x.lap_time for x in ref_laps if x.completed]),
        ]
        rep.figure(
            lap_time_boxes(groups, r_med),
            alt="lap-time box plots",
            caption=f"Completed laps in % of the reference driver's median ({r_med:.3f} s); each dot one lap, "
            f"the green band ±0.5 %. Look at how far the adapted ProMoD's box sits from 0 and how wide "
            f"it is against the reference's (a human's laps spread by about 0.3–0.6 %). Laps "
            "completed: before adaptation "
            f"{_fmt(sj['promod_before_adaptation']['completed_pct'], '.0f')} "
            f"%, adapted {_fmt(st['final_completed_pct'], '.0f')} %.",
        )
    rep.table(
        ["laps", "completed [%]", "median [s]", "best [s]", "IQR [% of median]", "median / reference"],
        [
            [
                name,
                _fmt(d["completed_pct"]),
                _fmt(d["median_s"], ".3f"),
                _fmt(d["best_s"], ".3f"),
                _fmt(d["iqr_pct"], ".2f"),
                _fmt(d.get("lap_time_ratio", 1.0 if d is sj["reference_driver"] else None), ".4f"),
            ]
            for name, d in (
                ("ProMoD before adaptation", sj["promod_before_adaptation"]),
                ("ProMoD adapted", sj["promod_final"]),
                ("reference driver", sj["reference_driver"]),
            )
        ],
    )

    if not sj["corner_feedback"]:
        rep.heading("5. Driver feedback per corner")
        rep.paragraph("No completed ProMoD or reference lap to compare.")
    else:
        info_f, lap, best, fb = _feedback(circuit, final_target, final_laps, ref_laps, params)
        rep.heading("5. Where ProMoD loses time: delta time over the lap")
        d = sj["delta_time"]
        s = np.arange(0.0, circuit.length, 2.0)

        def speed_at(x: LapResult) -> np.ndarray:
            order = np.argsort(x.trace.s)
            return np.interp(s, x.trace.s[order], x.trace.speed[order])

        rep.figure(
            delta_time_figure(
                s,
                delta_time(lap, best, circuit.length, s),
                info_f,
                speed=speed_at(lap),
                speed_ref=speed_at(best),
                label=f"ProMoD median lap ({lap.lap_time:.3f} s)",
                ref_label=f"reference best lap ({best.lap_time:.3f} s)",
            ),
            alt="delta time over distance",
            caption=f"Top: time ProMoD's median lap is behind (> 0) the reference driver's best lap at each "
            f"point of the lap; it ends at {d['total_s']:+.3f} s. Where the curve rises ProMoD loses "
            f"time, where it falls it gains. Corners T1… are shaded from their braking point to their "
            f"exit. Bottom: both laps' speeds. Look for the steepest rises: those corners are where to "
            f"look in the table below.",
        )
        rep.heading("6. Driver feedback per corner")
        rep.figure(
            corner_delta_figure(fb),
            alt="time per corner",
            caption="Top: time lost (red) or gained (green) from each corner's braking point to its exit, "
            "ProMoD's median lap against the reference's best. Bottom: the difference of the minimum "
            "and the exit speed in the corner. A corner with lost time and a lower minimum speed is "
            "taken too slowly; lost time with a lower exit speed costs on the straight after it too.",
        )
        rows = []
        for f in fb:
            rows.append(
                [
                    f"T{f.corner} ({f.direction})",
                    f"{_fmt(f.entry_speed, '.0f', 3.6)} / {_fmt(f.entry_speed_ref, '.0f', 3.6)}",
                    f"{_fmt(f.apex_speed, '.0f', 3.6)} / {_fmt(f.apex_speed_ref, '.0f', 3.6)}",
                    f"{_fmt(f.exit_speed, '.0f', 3.6)} / {_fmt(f.exit_speed_ref, '.0f', 3.6)}",
                    f"{_fmt(f.min_speed, '.0f', 3.6)} / {_fmt(f.min_speed_ref, '.0f', 3.6)}",
                    f"{_fmt(f.brake_point_m, '.0f')} / {_fmt(f.brake_point_ref_m, '.0f')} "
                    f"({_fmt(f.brake_point_delta_m, '+.0f')})",
                    f"{_fmt(f.peak_brake, '.2f')} / {_fmt(f.peak_brake_ref, '.2f')}",
                    _fmt(f.delta_time_s, "+.3f"),
                    " · ".join(f.balance[p].verdict for p in ("entry", "apex", "exit")),
                    " · ".join(f.balance_ref[p].verdict for p in ("entry", "apex", "exit")),
                ]
            )
        rep.paragraph(
            "ProMoD / reference driver in each cell. Speeds in km/h at the corner's entry (turn-in), apex "
            "and "
            "exit and the lowest in the corner; brake point: the reference-line distance where the brake "
            "first goes on (in brackets: metres later than the reference, > 0 later); peak brake pedal; "
            "delta: seconds lost (> 0) from braking point to exit; balance by phase (entry · apex · exit) "
            "from the yaw-rate response: steering beyond what the car's turn needs is understeer, less "
            "is oversteer (slip angles in summary.json)."
        )
        rep.table(
            [
                "corner",
                "entry km/h",
                "apex km/h",
                "exit km/h",
                "min km/h",
                "brake point m (Δ)",
                "peak brake",
                "delta s",
                "balance ProMoD",
                "balance reference",
            ],
            rows,
        )
        rep.heading("7. Actions over distance")
        rep.figure(
            action_traces(
                [_trace_dict(lap), _trace_dict(best)],
                labels=[f"ProMoD median lap ({lap.lap_time:.3f} s)", f"reference best lap ({best.lap_time:.3f} s)"],
            ),
            alt="actions over distance",
            caption="Speed, throttle, brake and steering wheel over the lap, ProMoD's median lap (blue) and the "
            "reference driver's best (orange): the paper's Fig. 9. Look for where the pedals differ: "
            "an earlier brake or a later throttle point is where the delta time above rises.",
        )

    _appendix(rep, circuit, sj, est, baseline, base_laps)
    rep.write(path)


def _appendix(rep: Report, circuit, sj, est, baseline, base_laps) -> None:
    """The physics and the baseline driver (the former demo)."""
    rep.heading("Appendix A. The car's envelope and the lap-time estimate")
    veh = sj["appendix"]["vehicle"]
    rep.table(
        ["figure", "value"],
        [
            ["top speed [km/h]", veh["top_speed_mps"] * 3.6],
            ["braking at 80 m/s [g]", veh["decel_g_at_80mps"]],
            *[[f"lateral at {v} m/s [g]", g] for v, g in veh["lat_g"].items()],
            ["quasi-steady-state lap time on the minimum-curvature line [s]", est.profile.lap_time],
        ],
    )
    rep.heading("Appendix B. The baseline line-tracking driver")
    rows = [
        [
            i + 1,
            "yes" if x.completed else "no",
            x.lap_time if x.completed else "–",
            f"{x.lap_time / est.profile.lap_time:.4f}" if x.completed else "–",
            "" if x.failure is None else x.failure.name.lower(),
        ]
        for i, x in enumerate(base_laps)
    ]
    rep.table(["lap", "completed", "lap time [s]", "/ QSS estimate", "failure"], rows)
    driven = [x for x in base_laps if len(x.trace)]
    if not driven:
        return
    xy = np.concatenate([np.column_stack([x.trace.x, x.trace.y]) for x in driven])
    speed = np.concatenate([x.trace.speed for x in driven])
    rep.figure(
        track_map(
            circuit,
            line_xy=np.column_stack([est.line_circuit.x, est.line_circuit.y]),
            path_xy=xy,
            speed=speed,
            title=f"{circuit.name}: baseline driver on the minimum-curvature line",
        ),
        alt="track map",
        caption=f"The minimum-curvature line (dashed) and the baseline driver's path coloured by speed, at "
        f"{100 * baseline.envelope_scale:.0f} % of the envelope: a robot, not a human, and the "
        f"physics check of the car. Look for the slow (dark) corners and the fast (yellow) straights.",
    )
    s_line, _ = circuit.to_frenet(est.line_circuit.x, est.line_circuit.y)
    order = np.argsort(s_line)
    rep.figure(
        action_traces(
            [_trace_dict(x) for x in driven], reference={"s": s_line[order], "v": baseline.speed_profile.v[order]}
        ),
        alt="baseline action traces",
        caption="The baseline driver's speed against its quasi-steady-state target profile (dashed) and its "
        "inputs: look for the speed following the profile, the braking zones at full pedal.",
    )
    rep.figure(
        gg_diagram([(x.trace.ax, x.trace.ay) for x in driven], est.envelope, speed=float(np.median(speed))),
        alt="g-g diagram",
        caption="Longitudinal against lateral acceleration of the baseline laps over the envelope at the median "
        "speed: look for points near the black limit in corners and under braking.",
    )
