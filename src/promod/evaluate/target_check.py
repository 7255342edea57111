"""A target trajectory fitted on some of a driver's laps, checked on the laps it never saw.

A ProMP that has learnt the driver's line and its lap-to-lap variation covers about 95 % of the
held-out points at 2σ; far less or far more says its corridor is too narrow or too wide.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from promod._io import write_json
from promod.data import Dataset, LapData
from promod.errors import DataError, ModelError
from promod.model.demonstrations import fit_target
from promod.model.target_trajectory import TargetTrajectory
from promod.track import Circuit, load_track

__all__ = ["check_target_coverage", "fit_target_file", "heldout_coverage", "sidecar_path"]


def sidecar_path(path: str | os.PathLike[str]) -> Path:
    """The JSON beside a fitted target that names the laps it was fitted on."""
    path = Path(path)
    return path.with_name(path.name + ".laps.json")


def _lap_id(lap: LapData) -> list:
    return [lap.session, lap.vehicle, lap.setup_id, int(lap.lap)]


def _driver_laps(data: Dataset, circuit: Circuit, driver: str | None) -> tuple[str, list[LapData]]:
    laps = data.laps(track=circuit.name, completed=True)
    drivers = sorted({lap.driver for lap in laps})
    if driver is None:
        if len(drivers) != 1:
            raise DataError(
                f"{data.path}: {len(drivers)} drivers on {circuit.name!r} "
                f"({', '.join(drivers) or 'none'}); choose one with --driver"
            )
        driver = drivers[0]
    laps = [lap for lap in laps if lap.driver == driver]
    if not laps:
        raise DataError(f"{data.path}: no completed lap of {driver!r} on {circuit.name!r}")
    return driver, laps


def _without_aims(lap: LapData) -> LapData:
    nan = np.full(len(lap), np.nan)
    return LapData(**lap.meta, samples={**lap.samples, "aim_x": nan, "aim_y": nan, "aim_v": nan})


def fit_target_file(
    demos: str | os.PathLike[str],
    track: str,
    out: str | os.PathLike[str],
    *,
    driver: str | None = None,
    holdout_laps: int = 0,
    driven: bool = False,
) -> dict[str, Any]:
    """Fit a driver's target trajectory on `track` from `demos` and save it to `out`.

    Parameters
    ----------
    demos : path-like
        Dataset of the driver's laps.
    track : str
        Built-in circuit name or TUMFTM CSV path (the dataset's track is the circuit's name).
    out : path-like
        Target file (`TargetTrajectory.save`, atomic); `sidecar_path(out)` names the laps used.
    driver : str, optional
        Default: the only driver with completed laps on the track.
    holdout_laps : int
        The last K completed laps (in lap order) are left out, for `check_target_coverage`.
    driven : bool
        Fit on the paths driven even where the laps recorded an aim (as for a real log).

    Returns
    -------
    dict
        ``{"track", "driver", "laps_fit", "laps_held_out", "fitted_on": "aims" | "paths",
        "line_std_m": {"median", "p90"}, "out"}``.

    `promod target fit` fits the Global Target Trajectory on a driver's completed laps of one circuit
    but the last K (`holdout_laps`), and records beside the file which laps it used.
    """
    circuit = load_track(track)
    data = Dataset.open(demos)
    driver, laps = _driver_laps(data, circuit, driver)
    if not 0 <= holdout_laps <= len(laps) - 2:
        raise DataError(
            f"{data.path}: {len(laps)} completed laps of {driver!r} on {circuit.name!r}: "
            f"--holdout-laps must leave at least 2 to fit (0..{len(laps) - 2}), "
            f"got {holdout_laps}"
        )
    fit_laps = laps[: len(laps) - holdout_laps]
    if driven:
        fit_laps = [_without_aims(lap) for lap in fit_laps]
    target = fit_target(fit_laps, circuit, driver=driver, track=circuit.name)
    has_aims = all(np.isfinite(lap.aim_x).mean() > 0.9 for lap in fit_laps)
    out = Path(out)
    target.save(out)
    write_json(
        sidecar_path(out),
        {
            "demos": str(Path(demos).resolve()),
            "track": circuit.name,
            "driver": driver,
            "fitted_on": "aims" if has_aims else "paths",
            "laps": [_lap_id(lap) for lap in fit_laps],
        },
    )
    _, lo, hi = target.corridor(circuit, 1.0)
    sigma = 0.5 * (hi - lo)
    return {
        "track": circuit.name,
        "driver": driver,
        "laps_fit": len(fit_laps),
        "laps_held_out": holdout_laps,
        "fitted_on": "aims" if has_aims else "paths",
        "line_std_m": {"median": float(np.median(sigma)), "p90": float(np.quantile(sigma, 0.9))},
        "out": str(out),
    }


def heldout_coverage(
    target: TargetTrajectory, circuit: Circuit, laps: list[LapData], *, k: float = 2.0
) -> tuple[float, np.ndarray]:
    """Share [%] of the laps' points inside the ±kσ corridor, and σ [m] at the target's grid.

    Each lap's lateral offset n is read at every grid point s_k of the target (linear in s
    between its samples), so every metre of the lap counts the same whatever the speed.
    """
    n_mean, lo, hi = target.corridor(circuit, k)
    sigma = (hi - lo) / (2.0 * k) if k > 0 else np.zeros_like(n_mean)
    inside = total = 0
    for lap in laps:
        ok = np.isfinite(lap.x) & np.isfinite(lap.y)
        s, n = circuit.to_frenet(lap.x[ok], lap.y[ok])
        order = np.argsort(s)
        n_g = np.interp(target.s, s[order], n[order], period=circuit.length)
        inside += int(np.sum((n_g >= lo) & (n_g <= hi)))
        total += n_g.size
    return 100.0 * inside / total, sigma


def check_target_coverage(
    file: str | os.PathLike[str],
    demos: str | os.PathLike[str],
    *,
    holdout_laps: int,
    track: str | None = None,
    k: float = 2.0,
) -> dict[str, Any]:
    """Coverage of a driver's last `holdout_laps` completed laps by a fitted target's corridor.

    Parameters
    ----------
    file : path-like
        A target written by `fit_target_file` (its sidecar names the laps it was fitted on; a
        held-out lap among them is an error, a fit scored on its own laps says nothing).
    demos : path-like
        Dataset holding the held-out laps (the same driver and track).
    holdout_laps : int
        How many of the last completed laps to score, ≥ 1.
    track : str, optional
        Built-in name or CSV of the circuit; default the target's track (a built-in name).
    k : float
        Corridor half-width in σ.

    Returns
    -------
    dict
        ``{"coverage_2sigma_pct", "line_std_m": {"median", "p90"}, "laps_fit", "laps_held_out",
        "track", "driver", "k", "points": "paths" | "aims"}`` (the coverage key names 2σ for
        k = 2).

    `promod target check` asks how well the fitted distribution predicts the held-out laps: the share
    of their points (every grid step of s) whose lateral offset lies inside the ±kσ corridor
    (`TargetTrajectory.corridor`), and the corridor's own σ. A ProMP that has learnt the driver's
    line and its lap-to-lap variation covers about 95 % at 2σ; far less means the corridor is too
    narrow (the laps vary more than the fit says), far more that it is too wide to guide anything.

    A reference driver records where it aimed; real laps carry no aim. `driven=True` fits on the
    paths driven, as for an imported log. The held-out laps are scored on the points of the kind the
    target was fitted on: their driven paths, or the aims they recorded (an aim corridor says where
    the driver aims, not where the car goes: the car runs off its aim by more than the aims vary).
    """
    target = TargetTrajectory.load(file)
    circuit = load_track(track if track is not None else target.track)
    if circuit.name != target.track:
        raise ModelError(f"{file}: a target on {target.track!r}, checked on {circuit.name!r}")
    side = sidecar_path(file)
    try:
        meta = json.loads(side.read_text(encoding="utf-8"))
        fitted = {tuple(x) for x in meta["laps"]}
    except FileNotFoundError:
        raise ModelError(
            f"{side}: missing; fit the target with `promod target fit` so that the laps it used are known"
        ) from None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ModelError(f"{side}: unreadable ({exc}); fit the target again") from None
    data = Dataset.open(demos)
    _, laps = _driver_laps(data, circuit, target.driver)
    if not 1 <= holdout_laps <= len(laps):
        raise DataError(
            f"{data.path}: --holdout-laps must be in 1..{len(laps)} (completed laps of "
            f"{target.driver!r} on {circuit.name!r}), got {holdout_laps}"
        )
    held = laps[len(laps) - holdout_laps :]
    seen = [lap.lap for lap in held if tuple(_lap_id(lap)) in fitted]
    if seen:
        raise DataError(
            f"{file}: held-out laps {seen} were fitted on; fit with --holdout-laps "
            f"{holdout_laps} (or more) and check again"
        )
    points = meta.get("fitted_on", "paths")
    if points == "aims":
        if not all(np.isfinite(lap.aim_x).mean() > 0.9 for lap in held):
            raise DataError(f"{file}: fitted on aims, but the held-out laps recorded none; fit with --driven")
        held = [LapData(**lap.meta, samples={**lap.samples, "x": lap.aim_x, "y": lap.aim_y}) for lap in held]
    pct, sigma = heldout_coverage(target, circuit, held, k=k)
    key = "coverage_2sigma_pct" if k == 2.0 else f"coverage_{k:g}sigma_pct"
    return {
        key: pct,
        "line_std_m": {"median": float(np.median(sigma)), "p90": float(np.quantile(sigma, 0.9))},
        "laps_fit": len(fitted),
        "laps_held_out": len(held),
        "track": circuit.name,
        "driver": target.driver,
        "k": k,
        "points": points,
    }
