"""Speed benchmarks behind `promod bench`: medians of repeated runs after a JIT warm-up.

Budgets (DESIGN.md, this 2-core machine): vehicle ≤ 1 µs per car-step at batch 256 (a car-step
is one 1 ms physics sub-step of one car); closed loop ≥ 500× real time single car; QSS ≤ 5 ms
for 5 km at 1 m; racing line ≤ 2 s per circuit.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

import numpy as np

from promod.drivers.baseline import BaselineDriver
from promod.lapsim import speed_profile
from promod.lapsim.envelope import envelope_from_vehicle
from promod.lines import driving_line
from promod.sim import simulate_laps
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
        return simulate_laps(model, driver, circuit, batch=batch, laps=laps,
                             rng=np.random.default_rng(0))

    run()  # warm-up
    t0 = time.perf_counter()
    result = run()
    wall = time.perf_counter() - t0
    sim_time = sum(float(lap.trace.t[-1] - lap.trace.t[0]) for car in result for lap in car
                   if len(lap.trace))
    return sim_time / wall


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
        "closed_loop_rtf_b1": closed_loop_rtf(params, circuits[0], 1),
        "closed_loop_rtf_b64": closed_loop_rtf(params, circuits[0], 8 if quick else 64),
        "qss_ms_5km": 1e3 * qss,
        "line_s_per_circuit": statistics.median(line_times["mincurv"]),
        "elastic_s_per_circuit": statistics.median(line_times["elastic"]),
        "line_circuits": names,
    }
