"""Simulated laps as demonstration rows: `promod.sim.SimResult` → `LapRecord`s.

`data` sits below `sim` in the import layers, so the result is read by its attributes
(`result[b][k]` a LapResult with `.completed`, `.lap_time`, `.trace`), never imported.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from promod.data.records import LapRecord
from promod.data.schema import BOOL_FIELDS, SAMPLE_FIELDS
from promod.errors import DataError

__all__ = ["lap_records_from_sim"]

_FROM_TRACE = tuple(f for f in SAMPLE_FIELDS if f not in BOOL_FIELDS and not f.startswith("aim_"))


def lap_records_from_sim(
    result: Any,
    *,
    session: str,
    driver: str | Sequence[str],
    track: Any,
    vehicle: str,
    setup_id: str,
) -> list[LapRecord]:
    """One `LapRecord` per driven lap of a simulation result.

    Each car of a batch is an independent run, so with B > 1 cars car b's laps go to session
    ``f"{session}-{b:03d}"`` (with one car, to `session`); lap k of a car is lap number k.
    Laps never driven (empty trace, `Failure.NOT_STARTED`) are left out; a failed lap is kept
    with ``completed=False`` and lap_time NaN. The trace's `sideslip` is dropped (it is
    atan2(vy, vx)); `gap` is False throughout.

    Parameters
    ----------
    result : promod.sim.SimResult
        ``result[b][k]`` is car b's lap k (a LapResult with `.trace`, `.completed`, `.lap_time`).
    session, vehicle, setup_id : str
    driver : str or sequence of str
        One driver name for every car, or one per car.
    track : str or Circuit
        A circuit name, or the `Circuit` driven (then its `.name`, and its `.length` is recorded
        as `track_length`, the period of s).

    Returns
    -------
    list of LapRecord
    """
    cars = list(result)
    drivers = [driver] * len(cars) if isinstance(driver, str) else list(driver)
    if len(drivers) != len(cars):
        raise DataError(f"lap_records_from_sim: {len(drivers)} driver names for {len(cars)} cars")
    if isinstance(track, str):
        name, length = track, np.nan
    else:
        name, length = str(track.name), float(track.length)
    out = []
    for b, car in enumerate(cars):
        sess = session if len(cars) == 1 else f"{session}-{b:03d}"
        for k, lap in enumerate(car):
            trace = lap.trace
            if len(trace) == 0:
                continue
            done = bool(lap.completed)
            samples = {f: np.asarray(getattr(trace, f), dtype=float) for f in _FROM_TRACE}
            out.append(
                LapRecord(
                    session=sess,
                    driver=drivers[b],
                    track=name,
                    vehicle=vehicle,
                    setup_id=setup_id,
                    lap=k,
                    completed=done,
                    lap_time=float(lap.lap_time) if done else np.nan,
                    track_length=length,
                    samples=samples,
                )
            )
    return out
