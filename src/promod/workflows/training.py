"""Training one driver's ProMoD from a demonstration dataset: what `promod train` runs.

An interrupted training resumes when the same command is run again (the checkpoint sits in
``<out>.partial`` beside the bundle).
"""

from __future__ import annotations

import shutil
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from promod import __version__
from promod.data import Dataset
from promod.errors import DataError
from promod.generalize import attach_experience, experience_from_dataset
from promod.generalize.speed import vehicle_envelope
from promod.lapsim.envelope import Envelope
from promod.model.bundle import save_bundle
from promod.model.demonstrations import (
    dataset_circuits,
    input_columns,
    policy_inputs,
    track_demos,
)
from promod.model.features import DEFAULT_PREVIEW_TIMES
from promod.model.local_path import DEFAULT_V_MIN
from promod.model.policy import PolicyConfig
from promod.model.train import train_policy
from promod.vehicle import load_preset

__all__ = ["train_driver"]


def train_driver(
    demos: str | Path | Sequence[str | Path],
    driver: str,
    out: str | Path,
    *,
    tracks: Sequence[str] | None = None,
    holdout: Sequence[str] = (),
    config: PolicyConfig | None = None,
    track_files: Sequence[str] = (),
    overwrite: bool = False,
    progress: Callable[[int, float, float], None] | None = None,
    aimless_line: str = "own",
) -> dict[str, Any]:
    """Train `driver`'s policy on the dataset `demos` and write the bundle `out`.

    Parameters
    ----------
    demos : dataset directory, or several: the first holds the demonstrations (they give each
        track's target trajectory), the others more laps of the driver, e.g. DAgger rounds
        (`workflows.dagger`) on some of its tracks.
    tracks : track names to train on (default: all of the driver's tracks in the first dataset).
    holdout : tracks left out of training (a leave-one-track-out run), in every dataset.
    config : PolicyConfig, optional
    track_files : CSV files of tracks that are neither built in nor named in the manifest.
    progress : called after each epoch with (epoch, train_loss, val_loss).
    aimless_line : what laps without recorded aims (a log) are learnt against: "own" (each lap's
        reconstruction) or "mean" (the track's mean target line); see `track_demos`.

    Returns
    -------
    dict
        {"epochs", "train_loss", "val_loss", "time_s", "best_epoch", "stop_reason", "laps",
        "samples", "tracks", "path"}; time_s is the whole run (features and training).

    Features of every completed lap of the driver on the chosen tracks (against the lap's own
    target line), the recurrent policy trained on all of them, then a model bundle, with the
    driver's track-generalization experience of those tracks beside it (`promod.generalize`). The run
    directory beside the bundle (``<out>.partial``) holds the training checkpoint, so an
    interrupted training resumes when the same command is run again; it is removed once the bundle
    is written.
    """
    t0 = time.perf_counter()
    paths = [Path(demos)] if isinstance(demos, (str, Path)) else [Path(d) for d in demos]
    if not paths:
        raise DataError("no demonstration dataset given")
    datasets = [Dataset.open(p) for p in paths]
    dataset = datasets[0]
    names = list(tracks) if tracks is not None else dataset.tracks
    unknown = [t for t in list(names) + list(holdout) if t not in dataset.tracks]
    if unknown:
        raise DataError(f"{dataset.path}: no track {unknown[0]!r}; tracks: {', '.join(dataset.tracks)}")
    names = [t for t in names if t not in set(holdout)]
    if not names:
        raise DataError(f"{dataset.path}: no track left to train on after the holdout")
    circuits = dataset_circuits(dataset, names, track_files)
    inputs = policy_inputs()
    cols = input_columns(inputs, DEFAULT_PREVIEW_TIMES)
    demos_ = track_demos(dataset, driver, circuits, tracks=names, aimless_line=aimless_line)
    targets = {d.track: d.target for d in demos_}
    seqs = [(lap_id, f[:, cols], a) for d in demos_ for lap_id, f, a in d.sequences]
    for k, more in enumerate(datasets[1:], start=1):
        own = [t for t in names if t in more.tracks and driver in more.drivers]
        for d in track_demos(more, driver, circuits, tracks=own, targets=targets, aimless_line=aimless_line):
            seqs += [(f"{k}:{lap_id}", f[:, cols], a) for lap_id, f, a in d.sequences]
    manifest = {
        "dataset": str(paths[0].resolve()),
        "dataset_manifest": {k: dataset.manifest.get(k) for k in ("generator", "seed", "vehicle")},
        "more_datasets": [
            {"path": str(p.resolve()), "dagger": d.manifest.get("dagger")}
            for p, d in zip(paths[1:], datasets[1:], strict=True)
        ],
        "driver": driver,
        "tracks": names,
        "holdout": list(holdout),
        "aimless_line": aimless_line,
        "laps": len(seqs),
        "samples": int(sum(f.shape[0] for _, f, _ in seqs)),
    }
    out = Path(out)
    run_dir = out.with_name(out.name + ".partial")
    result = train_policy(seqs, run_dir, config, manifest=manifest, progress=progress)
    extra = {
        "driver": driver,
        "preview_times": list(DEFAULT_PREVIEW_TIMES),
        "v_min": DEFAULT_V_MIN,
        "tracks": names,
        "holdout": list(holdout),
        "promod_version": __version__,
    }
    save_bundle(out, result, feature_names=inputs, extra=extra, overwrite=overwrite)
    shutil.rmtree(run_dir, ignore_errors=True)
    experience = _store_experience(out, dataset, driver, circuits)
    return {
        "epochs": result.epochs,
        "train_loss": result.train_loss,
        "val_loss": result.val_loss,
        "time_s": time.perf_counter() - t0,
        "train_time_s": result.time_s,
        "best_epoch": result.best_epoch,
        "stop_reason": result.stop_reason,
        "laps": manifest["laps"],
        "samples": manifest["samples"],
        "tracks": names,
        "path": str(out),
        "experience": None if experience is None else str(experience),
    }


def _envelope(dataset: Dataset) -> Envelope:
    """The envelope of the car the demonstrations were recorded with (the manifest's preset;
    av21 when it names none): the experience measures the driver's pace as a share of it."""
    vehicle = dataset.manifest.get("vehicle") or {}
    return vehicle_envelope(load_preset(vehicle.get("preset") or "av21"))


def _store_experience(out: Path, dataset: Dataset, driver: str, circuits: dict) -> Path | None:
    """The driver's experience of its training tracks, stored beside the bundle (tracks with
    fewer than 2 completed laps give none; None when no track does)."""
    known = {t: c for t, c in circuits.items() if len(dataset.laps(driver=driver, track=t, completed=True)) >= 2}
    if not known:
        return None
    return attach_experience(out, experience_from_dataset(dataset, driver, known, envelope=_envelope(dataset)))
