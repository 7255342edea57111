"""ProMoD on any circuit and any car: what `promod generalize` and `promod drive --driver promod` run.

Without a stored target the circuit is generalized (Algorithm 1) and warmed up first; nothing of
the circuit's demonstrations is read, there may be none. The car is the preset's `SingleTrack` or
any `VehicleModel` (an `FmuVehicle`), the preset then giving the envelope the speeds plan on.
"""

from __future__ import annotations

import os
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from promod.drivers.promod_driver import ProModDriver
from promod.generalize import Generalization, generalize_track, load_experience
from promod.generalize.speed import vehicle_envelope
from promod.generalize.warmup import WarmUpSchedule, prepare
from promod.model.ensemble import load_model
from promod.model.library import resolve_model
from promod.sim import simulate_laps
from promod.track import Circuit
from promod.vehicle import SingleTrack, VehicleModel, VehicleParams

__all__ = ["drive_promod", "generalize_to_dir"]


def generalize_to_dir(
    circuit: Circuit,
    params: VehicleParams,
    out: str | os.PathLike[str],
    *,
    model: str | None = None,
    samples: int = 32,
    seed: int = 0,
    envelope_fraction: float | None = None,
) -> tuple[Generalization, dict[str, Any]]:
    """Generalize `circuit` with the model's experience and store it in `out` (the summary as
    summary.json beside it). Speeds on the driver's own share of the envelope unless given.

    Returns
    -------
    Generalization, dict
        The result and the JSON figures of `promod generalize`.
    """
    t0 = time.perf_counter()
    experience = load_experience(resolve_model(model))
    frac = experience.envelope_ceiling() if envelope_fraction is None else float(envelope_fraction)
    gen = generalize_track(
        circuit, experience, params, samples=samples, rng=np.random.default_rng(seed), envelope_fraction=frac
    )
    gen.save(out)
    summary = gen.summary() | {"time_s": time.perf_counter() - t0, "out": str(out)}
    return gen, summary


def drive_promod(
    circuit: Circuit,
    params: VehicleParams,
    *,
    model: str | None = None,
    target: str | os.PathLike[str] | None = None,
    laps: int = 3,
    batch: int = 1,
    seed: int = 0,
    samples: int = 32,
    schedule: WarmUpSchedule | None = None,
    warmup_laps: int | None = None,
    vehicle: VehicleModel | None = None,
) -> dict[str, Any]:
    """ProMoD's laps on `circuit`: {"laps": [lap_summary...], "warmup": [{envelope_fraction,
    completed, lap_time_s}], "envelope_fraction", "generalize_s"}.

    With `target` a `promod generalize` directory it drives that target, no warm-up; with a
    target .npz or a `promod adapt` directory, that target (its laps drawn as
    `adapt.run.drive_target` draws them; envelope_fraction None); without, it generalizes
    (`samples` lines, rng from `seed`) and warms up first (`schedule`, default `WarmUpSchedule`
    up to the experience's ceiling; `warmup_laps` caps its laps). `vehicle` is the car of the
    warm-up and the laps (default `SingleTrack(params)`); its `state_fields` feed the features.
    """
    from promod.workflows.runs import lap_summary

    members = load_model(resolve_model(model))
    car = vehicle if vehicle is not None else SingleTrack(params)
    fields = tuple(car.state_fields)
    seeds = np.random.SeedSequence(seed).spawn(3)
    warm: list[dict[str, Any]] = []
    gen_s = None
    if target is not None and not (Path(target) / "generalization.json").is_file():
        from promod.adapt.artifact import load_target

        driver = ProModDriver(members, load_target(target), circuit, state_fields=fields)
        res = simulate_laps(car, driver, circuit, batch=batch, laps=laps, rng=np.random.default_rng(seed))
        laps_out = [lap_summary(lap) for c in res for lap in c]
        return {"laps": laps_out, "warmup": [], "envelope_fraction": None, "generalize_s": None}
    env = vehicle_envelope(params)
    if target is not None:
        gen = Generalization.load(Path(target))
    else:
        experience = load_experience(resolve_model(model))
        sched = schedule or WarmUpSchedule(ceiling=experience.envelope_ceiling())
        if warmup_laps is not None:
            sched = replace(sched, max_laps=int(warmup_laps))
        first, result, gen = prepare(
            circuit,
            experience,
            members,
            params,
            rng=np.random.default_rng(seeds[0]),
            warmup_rng=np.random.default_rng(seeds[1]),
            samples=samples,
            schedule=sched,
            envelope=env,
            vehicle=vehicle,
        )
        gen_s = first.time_s
        warm = [lap.as_dict() for lap in result.laps]
    driver = ProModDriver(members, gen.target, circuit, state_fields=fields)
    res = simulate_laps(car, driver, circuit, batch=batch, laps=laps, rng=np.random.default_rng(seeds[2]))
    return {
        "laps": [lap_summary(lap) for car in res for lap in car],
        "warmup": warm,
        "envelope_fraction": gen.envelope_fraction,
        "generalize_s": gen_s,
    }
