"""Speed benchmarks behind `promod bench`: medians of repeated runs after a JIT warm-up.

Budgets (DESIGN.md, this 2-core machine): vehicle ≤ 1 µs per car-step at batch 256 (a car-step
is one 1 ms physics sub-step of one car); closed loop ≥ 500× real time single car; ProMoD closed
loop ≥ 1000× real time at batch 64; QSS ≤ 5 ms for 5 km at 1 m; racing line ≤ 2 s per circuit.
"""

from __future__ import annotations

import statistics
import time
import tomllib
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch

from promod.data import LapData, lap_records_from_sim
from promod.drivers.baseline import BaselineDriver
from promod.drivers.promod_driver import ProModDriver
from promod.lapsim import speed_profile
from promod.lapsim.envelope import envelope_from_vehicle
from promod.lines import driving_line
from promod.model.bundle import Bundle
from promod.model.demonstrations import policy_inputs
from promod.model.ensemble import load_model
from promod.model.features import DEFAULT_PREVIEW_TIMES, DEFAULT_V_MIN
from promod.model.library import shipped_models
from promod.model.policy import PolicyConfig, RecurrentPolicy
from promod.model.target_trajectory import TargetTrajectory
from promod.sim import FailureCriteria, simulate_laps
from promod.sim.rollout import DEFAULT_CONTROL_HZ
from promod.track import builtin, builtin_names
from promod.vehicle import BRAKE, STEER, THROTTLE, SingleTrack, load_preset


def _median_time(fn: Callable[[], object], repeat: int) -> float:
    fn()  # warm-up (JIT compilation, caches)
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def vehicle_us_per_car_step(model: SingleTrack, batch: int, substeps: int, repeat: int) -> float:
    """Median µs per car per 1 ms sub-step of `model.advance_into` on a cornering batch."""
    state = model.initial_state(np.linspace(20.0, 80.0, batch))
    inputs = np.zeros((batch, 3))
    inputs[:, STEER], inputs[:, THROTTLE], inputs[:, BRAKE] = 0.3, 0.6, 0.0
    out = np.empty_like(state)
    t = _median_time(lambda: model.advance_into(state, inputs, substeps, out), repeat)
    return 1e6 * t / (batch * substeps)


def closed_loop_rtf(params, circuit, batch: int, laps: int = 1) -> float:
    """Aggregate real-time factor (simulated car-seconds per wall second) of baseline laps."""
    model = SingleTrack(params)
    driver = BaselineDriver(params, circuit)

    def run():
        return simulate_laps(model, driver, circuit, batch=batch, laps=laps, rng=np.random.default_rng(0))

    run()  # warm-up
    t0 = time.perf_counter()
    result = run()
    wall = time.perf_counter() - t0
    sim_time = sum(float(lap.trace.t[-1] - lap.trace.t[0]) for car in result for lap in car if len(lap.trace))
    return sim_time / wall


class _Timed:
    """Wraps `obj`; each call of the named methods adds its wall time to ``seconds[name]``."""

    def __init__(self, obj, *names: str) -> None:
        self._obj, self.seconds = obj, dict.fromkeys(names, 0.0)
        for name in names:
            setattr(self, name, self._timer(name, getattr(obj, name)))

    def _timer(self, name: str, method: Callable) -> Callable:
        def timed(*args, **kwargs):
            t0 = time.perf_counter()
            out = method(*args, **kwargs)
            self.seconds[name] += time.perf_counter() - t0
            return out

        return timed

    def __getattr__(self, attr: str):
        return getattr(self._obj, attr)


def synthetic_promod_driver(params, circuit, *, seed: int = 0, members: Sequence[Bundle] | None = None) -> ProModDriver:
    """A ProMoD driver without shipped data: for speed, not for driving well.

    The target trajectory is fitted on two laps of the baseline driver; the policy is an
    untrained `RecurrentPolicy` (default `PolicyConfig`, weights from a seeded torch RNG) with
    the default inputs and a unit normalization, packed into an in-memory `Bundle`. Every step
    costs what a trained bundle's does: same features, same network shape. `members`: a trained
    model's bundles (an ensemble costs one policy step per member) instead of the untrained one.
    """
    result = simulate_laps(
        SingleTrack(params), BaselineDriver(params, circuit), circuit, laps=2, rng=np.random.default_rng(seed)
    )
    records = lap_records_from_sim(
        result, session="bench", driver="baseline", track=circuit, vehicle="bench", setup_id="base"
    )
    laps = [LapData(**r.meta, samples=r.samples) for r in records]
    target = TargetTrajectory.fit(laps, circuit)
    if members is not None:
        return ProModDriver(list(members), target, circuit)
    inputs = policy_inputs(DEFAULT_PREVIEW_TIMES)
    config = PolicyConfig(seed=seed)
    torch.manual_seed(seed)
    module = RecurrentPolicy.from_config(len(inputs), config)
    weights = {k: v.detach().numpy().astype(np.float32) for k, v in module.state_dict().items()}
    bundle = Bundle(
        path=Path("<bench: untrained>"),
        config=config,
        feature_names=inputs,
        extra={"preview_times": list(DEFAULT_PREVIEW_TIMES), "v_min": DEFAULT_V_MIN},
        manifest={},
        curves={},
        weights=weights,
    )
    return ProModDriver(bundle, target, circuit)


def closed_loop_promod(
    params, circuit, batch: int, steps: int, repeat: int, members: Sequence[Bundle] | None = None
) -> dict:
    """Real-time factor and per-step split of the ProMoD closed loop (`simulate_laps`).

    The untrained policy soon leaves the track, so the criteria end a car only at the time limit
    (no off-track, spin or stall ends): all `batch` cars run `steps` control steps of the work a
    real ProMoD run does (features against each car's line, policy, vehicle, bookkeeping).
    Medians over `repeat` runs after a warm-up; the split comes from timing wrappers. The
    driver's `reset` (drawing each car's target line) is a one-off per run, reported apart as
    ``reset_s`` and left out of the per-step figures and the real-time factor.
    """
    model, driver = SingleTrack(params), synthetic_promod_driver(params, circuit, members=members)
    dt = 1.0 / DEFAULT_CONTROL_HZ  # s, the control period simulate_laps runs at
    criteria = FailureCriteria(
        spin_sideslip=1e9, spin_min_speed=1e9, stall_speed=1e-9, stall_time=1e9, max_lap_time=steps * dt
    )
    runs = []
    for k in range(repeat + 1):  # the first is the warm-up (JIT compilation, caches)
        vehicle, policy = _Timed(model, "advance_into"), _Timed(driver.policy, "step")
        timed = _Timed(driver, "act", "reset")
        driver.policy = policy
        try:
            t0 = time.perf_counter()
            result = simulate_laps(
                vehicle,
                timed,
                circuit,
                batch=batch,
                off_track_margin=1e9,
                criteria=criteria,
                rng=np.random.default_rng(k),
            )
            wall = time.perf_counter() - t0 - timed.seconds["reset"]
        finally:
            driver.policy = policy._obj
        lengths = [len(car[0].trace) for car in result]  # control steps driven by each car
        n = max(lengths)  # steps of the loop
        act, pol = timed.seconds["act"], policy.seconds["step"]
        runs.append(
            (
                wall / n,
                sum(lengths) * dt / wall,
                vehicle.seconds["advance_into"] / n,
                (act - pol) / n,
                pol / n,
                timed.seconds["reset"],
                n,
            )
        )
    per_step, rtf, veh, feat, pol, reset, n = (statistics.median(r[i] for r in runs[1:]) for i in range(7))
    return {
        "batch": batch,
        "steps": int(n),
        "real_time_factor": rtf,
        "us_per_step": 1e6 * per_step,
        "us_per_step_vehicle": 1e6 * veh,
        "us_per_step_features": 1e6 * feat,  # the driver's act less the policy
        "us_per_step_policy": 1e6 * pol,
        "us_per_step_other": 1e6 * (per_step - veh - feat - pol),  # simulator bookkeeping
        "reset_s": reset,
    }


def run_benchmarks(*, quick: bool = False) -> dict:
    """All benchmark figures as a JSON-ready dict (medians; seconds unless the key says)."""
    params = load_preset("av21")
    model = SingleTrack(params)
    repeat = 3 if quick else 7
    names = builtin_names()[: 3 if quick else 12]
    circuits = [builtin(n) for n in names]
    line_times = {"mincurv": [], "elastic": []}
    for c in circuits:
        for method in line_times:
            t0 = time.perf_counter()
            driving_line(c, method=method)
            line_times[method].append(time.perf_counter() - t0)
    envelope = envelope_from_vehicle(params)
    longest = max(circuits, key=lambda c: c.length)
    kappa = np.resize(longest.curvature, 5000)  # a 5 km lap at 1 m spacing
    qss = _median_time(lambda: speed_profile(kappa, 1.0, envelope), 5 * repeat)
    return {
        "vehicle_us_per_car_step_b1": vehicle_us_per_car_step(model, 1, 2000, repeat),
        "vehicle_us_per_car_step_b256": vehicle_us_per_car_step(model, 256, 100, repeat),
        **fmu_step_overhead(model, steps=100 if quick else 500, repeat=repeat),
        "closed_loop_rtf_b1": closed_loop_rtf(params, circuits[0], 1),
        "closed_loop_rtf_b64": closed_loop_rtf(params, circuits[0], 8 if quick else 64),
        "closed_loop_promod": closed_loop_promod(
            params, builtin("halvorsund"), 64, 200 if quick else 1000, 2 if quick else 3
        ),
        "closed_loop_promod_shipped": _shipped_promod(params, 200 if quick else 1000, 2 if quick else 3),
        "adapt_iteration_s": adapt_iteration_s(params, repeat=1 if quick else 2),
        "qss_ms_5km": 1e3 * qss,
        "line_s_per_circuit": statistics.median(line_times["mincurv"]),
        "elastic_s_per_circuit": statistics.median(line_times["elastic"]),
        "line_circuits": names,
        **sweep_figures(quick=quick),
        "generalize_s": _generalize_s(params, envelope, 1 if quick else 3),
    }


def adapt_iteration_s(params, *, track: str = "lunegarde", repeat: int = 2) -> float | None:
    """Median wall time [s] of one feature-adaptation iteration (lap, analysis, conditioning) of
    the shipped model on a 5 km circuit (lunegarde, 4978 m), after one warm-up iteration.

    The target is fitted on the aims of two laps of the `smooth` reference driver (as `promod
    adapt --demos` starts); None when no model is shipped.
    """
    from promod.adapt import AdaptConfig, adapt, start_state
    from promod.drivers.reference import ReferenceDriver
    from promod.model.demonstrations import fit_target
    from promod.workflows.record_demos import with_aims

    models = shipped_models()
    if not models:
        return None
    members = load_model(models[0]["path"])
    circuit = builtin(track)
    car = SingleTrack(params)
    ref = ReferenceDriver("smooth", car, circuit)
    ref.record_aims = True
    result = simulate_laps(car, ref, circuit, batch=2, laps=1, rng=np.random.default_rng(0))
    records = with_aims(
        lap_records_from_sim(result, session="bench", driver="smooth", track=circuit, vehicle="av21", setup_id="bench"),
        result,
        ref,
    )
    laps = [LapData(**r.meta, samples=r.samples) for r in records]
    state = start_state(fit_target(laps, circuit, driver="smooth", track=circuit.name))
    config = AdaptConfig(stop_when_settled=False)
    adapt(state, members, circuit, params, iterations=1 + repeat, rng=np.random.default_rng(0), config=config)
    return statistics.median(r.wall_s for r in state.iterations[1:])


def fmu_step_overhead(model: SingleTrack, *, steps: int, repeat: int) -> dict:
    """A co-simulation FMU car against the native one: µs per control step (10 ms, one doStep
    against 10 compiled sub-steps) of one car, and the ratio ``fmu_step_overhead_ratio``.

    The FMU is the example vehicle (`vehicle.fmu_example`, a Python slave), built now with
    pythonfmu; its step is the adapter (FMPy calls) plus the slave's own Python physics. All
    None when pythonfmu is not installed (the `test` extra).
    """
    import tempfile

    from promod.errors import ConfigError
    from promod.vehicle.fmu import FmuVehicle
    from promod.vehicle.fmu_example import EXAMPLE_MAPPING, build_example_fmu

    def per_step(m) -> float:
        state = m.initial_state(np.array([40.0]))
        inputs, out = np.array([[0.3, 0.6, 0.0]]), np.empty_like(state)

        def run():
            s, o = state.copy(), out
            for _ in range(steps):
                m.advance_into(s, inputs, 10, o)
                s, o = o, s

        return 1e6 * _median_time(run, repeat) / steps

    with tempfile.TemporaryDirectory(prefix="promod-bench-fmu-") as tmp:
        try:
            fmu = FmuVehicle(build_example_fmu(tmp), tomllib.loads(EXAMPLE_MAPPING))
        except ConfigError:
            return {"fmu_step_overhead_ratio": None, "fmu_us_per_step_b1": None, "native_us_per_step_b1": None}
        try:
            t_fmu = per_step(fmu)
        finally:
            fmu.close()
    t_native = per_step(model)
    return {"fmu_step_overhead_ratio": t_fmu / t_native, "fmu_us_per_step_b1": t_fmu, "native_us_per_step_b1": t_native}


def _generalize_s(params, envelope, repeat: int) -> float | None:
    """Median wall time of track generalization (Algorithm 1, all steps to the fitted target, 32
    samples) on the built-in circuit nearest 5 km, with the default model's experience (None
    when no shipped model carries one). The envelope P is an input, as the circuit is."""
    from promod.errors import ModelError
    from promod.generalize import generalize_track, load_experience

    try:
        experience = load_experience(None)
    except ModelError:
        return None
    circuit = min((builtin(n) for n in builtin_names()), key=lambda c: abs(c.length - 5000.0))
    return _median_time(
        lambda: generalize_track(
            circuit, experience, params, samples=32, envelope=envelope, rng=np.random.default_rng(0)
        ),
        repeat,
    )


def sweep_figures(*, quick: bool) -> dict:
    """`promod sweep` throughput: laps per second with two workers on the local pool and on a
    local Ray cluster (2 CPUs, started here; left out with --quick, as starting it takes ~20 s),
    and each engine's speed-up from one to two workers (`sweep.throughput`), with the cores other
    processes used during its two-worker sweep (a speed-up is only what the cores left allow)."""
    from promod.sweep.throughput import local_ray_cluster, sweep_throughput

    size = {"setups": 2, "laps": 1} if quick else {"setups": 4, "laps": 2}
    pool = sweep_throughput(workers=(1, 2), **size)
    out = {
        "sweep_laps_per_s_pool": pool["laps_per_s"]["2"],
        "sweep_speedup_1_to_2_pool": pool["speedup"],
        "sweep_other_load_cores_pool": pool["other_load_cores"]["2"],
        "sweep_laps_per_s_ray": None,
        "sweep_speedup_1_to_2_ray": None,
        "sweep_other_load_cores_ray": None,
    }
    if not quick:
        try:
            with local_ray_cluster(2) as address:
                ray = sweep_throughput(workers=(1, 2), address=address, **size)
            out |= {
                "sweep_laps_per_s_ray": ray["laps_per_s"]["2"],
                "sweep_speedup_1_to_2_ray": ray["speedup"],
                "sweep_other_load_cores_ray": ray["other_load_cores"]["2"],
            }
        except (ImportError, RuntimeError):  # no Ray here, or its cluster did not start: no figure
            pass
    return out


def _shipped_promod(params, steps: int, repeat: int) -> dict | None:
    """`closed_loop_promod` with the default shipped model (its members: an ensemble's cost), or
    None when none is shipped."""
    models = shipped_models()
    if not models:
        return None
    members = load_model(models[0]["path"])
    out = closed_loop_promod(params, builtin("halvorsund"), 64, steps, repeat, members=members)
    return {"model": models[0]["name"], "members": len(members)} | out
