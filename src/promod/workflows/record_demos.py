"""Built-in demonstration data: reference drivers' laps recorded as a Parquet dataset.

Each (driver, track) pair is driven as a few stints of consecutive flying laps, all stints at
once as one batch, so lap-to-lap variation within a stint is the persona's own. Every pair gets
its own child seed of the run's seed, recorded in the manifest with everything else needed to
reproduce the dataset.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from promod import __version__
from promod.data import lap_records_from_sim, write_dataset
from promod.drivers.personas import get_persona
from promod.drivers.reference import ReferenceDriver
from promod.errors import ConfigError
from promod.sim import Driver, simulate_laps
from promod.track import Circuit, builtin_names, load_track
from promod.vehicle import SingleTrack, load_preset

STINT_LAPS = 5  # consecutive laps per simulated car

#: Who drives while a reference driver's commands are recorded: (reference driver, circuit) → driver.
Executor = Callable[[ReferenceDriver, Circuit], Driver]


def generate_demonstrations(
    out: Path,
    *,
    drivers: Sequence[str],
    tracks: Sequence[str],
    laps: int,
    preset: str = "av21",
    seed: int = 0,
    overwrite: bool = False,
    disturbance: float = 0.0,
    pedal_disturbance: float = 0.0,
    executor: Executor | None = None,
    stint_laps: int = STINT_LAPS,
    manifest_extra: Mapping[str, Any] | None = None,
    progress: Callable[[str, float], None] | None = None,
) -> dict:
    """Drive `laps` laps per driver and track and write them as a dataset at `out`.

    Parameters
    ----------
    drivers : persona names (`promod.drivers.personas.persona_names()`) or `.toml` files of
        persona fields (`load_persona`; the laps carry the file's persona name).
    tracks : built-in circuit names or TUMFTM CSV paths.
    laps : laps per (driver, track), ≥ 1.
    disturbance : std [rad] of a steering-wheel disturbance the drivers correct while recording
        (`ReferenceDriver.disturbance`; training data for a policy), 0 for none.
    pedal_disturbance : std of a relative pedal gain the drivers correct while recording
        (`ReferenceDriver.pedal_disturbance`), 0 for none.
    executor : called with the reference driver and the circuit, returns the driver that
        drives the cars while the reference driver's commands are recorded as the labels
        (`drivers.blend.BlendedDriver`: DAgger); None: the reference driver drives. A blend's
        `expert` labels (the reference driver, or a stand-in teacher that records like one).
    stint_laps : consecutive laps per simulated car.
    manifest_extra : more entries for the dataset's manifest (how its laps were driven).
    progress : called with a label and the fraction of pairs done (0..1).

    Returns
    -------
    dict
        {"path", "drivers", "tracks", "laps", "completed", "time_s"}.
    """
    try:
        personas = [get_persona(d) for d in drivers]
    except ConfigError as exc:
        raise ConfigError(f"--drivers: {exc}") from None
    if len({p.name for p in personas}) < len(personas):
        raise ConfigError(f"--drivers: two personas share a name: {', '.join(p.name for p in personas)}")
    if laps < 1:
        raise ConfigError(f"--laps must be ≥ 1, got {laps}")
    t0 = time.perf_counter()
    circuits = [load_track(t) for t in tracks]
    params = load_preset(preset)
    model = SingleTrack(params)
    seeds = np.random.SeedSequence(seed).spawn(len(drivers) * len(circuits))
    cars = math.ceil(laps / stint_laps)
    records, pairs = [], len(drivers) * len(circuits)
    for i, (persona, circuit) in enumerate((p, c) for p in personas for c in circuits):
        driver = persona.name
        if progress is not None:
            progress(f"{driver} on {circuit.name}", i / pairs)
        ref = ReferenceDriver(persona, model, circuit)
        ref.record_aims = True
        ref.disturbance = disturbance
        ref.pedal_disturbance = pedal_disturbance
        at_wheel = ref if executor is None else executor(ref, circuit)
        result = simulate_laps(
            model, at_wheel, circuit, batch=cars, laps=min(laps, stint_laps), rng=np.random.default_rng(seeds[i])
        )
        session = f"{driver}@{circuit.name}" + ("" if executor is None else "-learner")
        pair = lap_records_from_sim(
            result, session=session, driver=driver, track=circuit, vehicle=preset, setup_id="default"
        )
        labeller = getattr(at_wheel, "expert", ref)
        records += _first_laps(with_aims(pair, result, labeller), laps)
    if progress is not None:
        progress("writing dataset", 1.0)
    manifest = {
        "generator": f"promod {__version__} reference drivers",
        "seed": seed,
        "pair_seeds": "numpy SeedSequence(seed).spawn(pairs), pairs in drivers x tracks order",
        "vehicle": {"preset": preset, "setup": {}},
        "drivers": [p.name for p in personas],
        # the fields of personas read from files (a shipped one is known by its name)
        "persona_files": {p.name: p.model_dump() for p, d in zip(personas, drivers, strict=True) if d != p.name},
        "tracks": [c.name for c in circuits],
        # where each track's circuit comes from: a built-in name or the CSV's absolute path
        "track_specs": {
            c.name: (t if t in builtin_names() else str(Path(t).resolve()))
            for c, t in zip(circuits, tracks, strict=True)
        },
        "laps_per_pair": laps,
        "disturbance_rad": disturbance,
        "pedal_disturbance": pedal_disturbance,
        "stint_laps": stint_laps,
    } | dict(manifest_extra or {})
    path = write_dataset(out, records, manifest, overwrite=overwrite)
    return {
        "path": str(path),
        "drivers": [p.name for p in personas],
        "tracks": [c.name for c in circuits],
        "laps": len(records),
        "completed": sum(bool(r.completed) for r in records),
        "time_s": time.perf_counter() - t0,
    }


def with_aims(records: list, result, ref: ReferenceDriver) -> list:
    """The records with where the driver aimed at every sample (aim_x, aim_y, aim_v).

    Records come in car order, each car's laps in order (`lap_records_from_sim`); a lap's t
    counts from its start, which is the sum of the car's earlier lap times. The inputs are
    the driver's own commands (without a disturbance, the same as the trace's).
    """
    out, k = [], 0
    for b, car in enumerate(result):
        start = 0.0
        for lap in car:
            if len(lap.trace) == 0:
                continue
            rec = records[k]
            k += 1
            t_run = np.asarray(rec.samples["t"]) + start
            aim, cmd = ref.aims(b, t_run), ref.commands(b, t_run)
            samples = dict(rec.samples) | {
                "aim_x": aim[:, 0],
                "aim_y": aim[:, 1],
                "aim_v": aim[:, 2],
                "steer": cmd[:, 0],
                "throttle": cmd[:, 1],
                "brake": cmd[:, 2],
            }
            out.append(replace(rec, samples=samples))
            start += lap.lap_time if lap.completed else 0.0
    return out


def _first_laps(records: list, laps: int) -> list:
    """The first `laps` recorded laps in stint order (the stints from car 0 on)."""
    return sorted(records, key=lambda r: (r.session, r.lap))[:laps]
