"""ProMoD on any circuit: what `promod generalize` and `promod drive --driver promod` run.

Without a stored target the circuit is generalized (Algorithm 1) and warmed up first; nothing of
the circuit's demonstrations is read, there may be none.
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
from promod.generalize.warmup import WarmUpSchedule, warm_up
from promod.model.ensemble import load_model
from promod.model.library import resolve_model
from promod.sim import simulate_laps
from promod.track import Circuit
from promod.vehicle import SingleTrack, VehicleParams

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
) -> dict[str, Any]:
    """ProMoD's laps on `circuit`: {"laps": [lap_summary...], "warmup": [{envelope_fraction,
    completed, lap_time_s}], "envelope_fraction", "generalize_s"}.

    With `target` (a `promod generalize` directory) it drives that target, no warm-up;
    otherwise it generalizes (`samples` lines, rng from `seed`) and warms up first (`schedule`,
    default `WarmUpSchedule` up to the experience's ceiling; `warmup_laps` caps its laps).
    """
    from promod.workflows.runs import lap_summary

    members = load_model(resolve_model(model))
    seeds = np.random.SeedSequence(seed).spawn(3)
    env = vehicle_envelope(params)
    warm: list[dict[str, Any]] = []
    gen_s = None
    if target is not None:
        gen = Generalization.load(Path(target))
    else:
        experience = load_experience(resolve_model(model))
        gen = generalize_track(
            circuit,
            experience,
            params,
            samples=samples,
            rng=np.random.default_rng(seeds[0]),
            envelope_fraction=experience.envelope_ceiling(),
            envelope=env,
        )
        gen_s = gen.time_s
        sched = schedule or WarmUpSchedule(ceiling=experience.envelope_ceiling())
        if warmup_laps is not None:
            sched = replace(sched, max_laps=int(warmup_laps))
        result, gen = warm_up(
            gen, circuit, members, params, schedule=sched, rng=np.random.default_rng(seeds[1]), envelope=env
        )
        warm = [lap.as_dict() for lap in result.laps]
    driver = ProModDriver(members, gen.target, circuit)
    res = simulate_laps(
        SingleTrack(params), driver, circuit, batch=batch, laps=laps, rng=np.random.default_rng(seeds[2])
    )
    return {
        "laps": [lap_summary(lap) for car in res for lap in car],
        "warmup": warm,
        "envelope_fraction": gen.envelope_fraction,
        "generalize_s": gen_s,
    }
