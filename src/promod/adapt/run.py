"""One adaptation run as `promod adapt` starts it, and ProMoD laps on a saved target.

The reference driver's laps with the car driven are never an input (`start_target`).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from promod.adapt.artifact import is_adaptation, load_adaptation, load_target, save_adaptation
from promod.adapt.process import AdaptConfig, AdaptState, IterationLog, adapt, start_state, summary
from promod.data import Dataset
from promod.drivers.promod_driver import ProModDriver
from promod.errors import ConfigError, ModelError
from promod.model.demonstrations import demonstrated_target
from promod.model.ensemble import load_model
from promod.model.target_trajectory import TargetTrajectory
from promod.sim import SimResult, simulate_laps
from promod.track import Circuit
from promod.vehicle import SingleTrack, VehicleParams, load_preset

__all__ = ["drive_target", "generalized_target", "run_adaptation", "start_target"]


def generalized_target(
    circuit: Circuit,
    model: str | os.PathLike[str],
    params: VehicleParams,
    *,
    rng: np.random.Generator,
    samples: int = 32,
) -> tuple[TargetTrajectory, dict[str, Any]]:
    """Track generalization's target on a circuit without demonstrations (Algorithm 1), after
    its preparation and warm-up (`generalize.warmup.prepare`): adaptation starts where the
    warm-up left the driver, at the share of the envelope it kept, not at the full envelope.
    Also {"envelope_fraction", "warmup": [{envelope_fraction, completed, lap_time_s}]}."""
    try:
        from promod.generalize import load_experience
        from promod.generalize.warmup import prepare
    except ImportError as exc:  # pragma: no cover - generalize is part of the package
        raise ModelError(f"track generalization is not available ({exc}); pass --target or --demos") from None
    lines_rng, warmup_rng = rng.spawn(2)
    experience, members = load_experience(model), load_model(model)
    _, warm, kept = prepare(circuit, experience, members, params, rng=lines_rng, warmup_rng=warmup_rng, samples=samples)
    return kept.target, {"envelope_fraction": kept.envelope_fraction, "warmup": [lap.as_dict() for lap in warm.laps]}


def start_target(
    circuit: Circuit,
    model: str | os.PathLike[str],
    params: VehicleParams,
    *,
    driver: str,
    target: str | os.PathLike[str] | None = None,
    demos: str | os.PathLike[str] | None = None,
    rng: np.random.Generator,
) -> tuple[TargetTrajectory, dict[str, Any]]:
    """The target an adaptation starts from, and how it was got (for the manifest).

    A saved target (`target`); the target fitted on the model's driver's demonstrations on a
    known circuit (`demos`, e.g. with the original car while a changed car drives); or, with
    neither, track generalization (Algorithm 1) with the model's corner experience and its
    warm-up (`generalized_target`).
    """
    if target is not None and demos is not None:
        raise ConfigError("pass either --target or --demos, not both")
    if target is not None:
        return load_target(target), {"kind": "target", "path": str(target)}
    if demos is not None:
        _, t = demonstrated_target(Dataset.open(demos), driver, circuit)
        return t, {"kind": "demos", "path": str(demos), "driver": driver}
    t, warm = generalized_target(circuit, model, params, rng=rng)
    return t, {"kind": "generalize", "model": str(model), **warm}


def run_adaptation(
    circuit: Circuit,
    *,
    model: str | os.PathLike[str],
    out: str | os.PathLike[str],
    iterations: int,
    preset: str = "av21",
    target: str | os.PathLike[str] | None = None,
    demos: str | os.PathLike[str] | None = None,
    seed: int = 0,
    track_spec: str | None = None,
    config: AdaptConfig | None = None,
    progress: Callable[[int, IterationLog], None] | None = None,
) -> dict[str, Any]:
    """Adapt a target on `circuit` for `iterations` laps and write the artifact at `out`.

    With `target` an adaptation artifact, the adaptation resumes from it (its state, its log;
    iterations go on counting); `out` may be the same directory.

    Returns
    -------
    dict
        The issue's JSON summary (`process.summary`) of every iteration so far.
    """
    t0 = time.perf_counter()
    config = config or AdaptConfig()
    members = load_model(model)
    driver = str(members[0].extra.get("driver", "smooth"))
    params = load_preset(preset)
    seq = np.random.SeedSequence(seed)
    start_rng, loop_rng = (np.random.default_rng(s) for s in seq.spawn(2))
    state: AdaptState
    if target is not None and Path(target).is_dir() and is_adaptation(target):
        if demos is not None:
            raise ConfigError("pass either --target or --demos, not both")
        state, man = load_adaptation(target)
        if abs(state.target.length - circuit.length) > 1e-6 * circuit.length:
            raise ModelError(
                f"{target}: an adaptation on {state.target.track!r} ({state.target.length:.1f} m), "
                f"not on {circuit.name!r} ({circuit.length:.1f} m)"
            )
        start = man.get("start", {"kind": "target", "path": str(target)})
        resumed = {"resumed_from": str(target), "runs": int(man.get("runs", 1)) + 1}
    else:
        t, start = start_target(circuit, model, params, driver=driver, target=target, demos=demos, rng=start_rng)
        if abs(t.length - circuit.length) > 1e-6 * circuit.length:
            raise ModelError(
                f"target of {t.track!r} ({t.length:.1f} m) does not fit circuit {circuit.name!r} "
                f"({circuit.length:.1f} m)"
            )
        state = start_state(t, bandwidth=config.bandwidth)
        resumed = {"runs": 1}
    adapt(state, members, circuit, params, iterations=iterations, rng=loop_rng, config=config, progress=progress)
    elapsed = time.perf_counter() - t0
    manifest = {
        "track": circuit.name,
        "track_spec": track_spec or circuit.name,
        "model": str(model),
        "driver": driver,
        "preset": preset,
        "start": start,
        "seed": seed,
        **resumed,
    }
    save_adaptation(out, state, manifest=manifest, config=config, time_s=elapsed)
    return summary(state, circuit.name, elapsed)


def drive_target(
    circuit: Circuit,
    target: str | os.PathLike[str],
    *,
    model: str | os.PathLike[str],
    params: VehicleParams,
    laps: int = 1,
    batch: int = 1,
    seed: int = 0,
    sample_lines: bool = True,
    progress: Callable[[float], None] | None = None,
) -> SimResult:
    """ProMoD laps on a saved or adapted target (`promod drive --target`): each car draws its
    line per lap from the target's distribution (`sample_lines`), or all follow its mean."""
    t = load_target(target)
    driver = ProModDriver(load_model(model), t, circuit, sample_lines=sample_lines)
    return simulate_laps(
        SingleTrack(params), driver, circuit, batch=batch, laps=laps, rng=np.random.default_rng(seed), progress=progress
    )
