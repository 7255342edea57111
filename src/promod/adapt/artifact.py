"""The adapted target as an artifact directory, read by `--target` of drive, evaluate and adapt.

It is written to a hidden temporary directory beside it and renamed into place, so an
interrupted run leaves the previous artifact or the new one, never half of one; its files are
listed at `save_adaptation`.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from promod._io import atomic_dir, dumps_json
from promod.adapt.process import AdaptConfig, AdaptState, IterationLog, summary
from promod.errors import ModelError
from promod.model.target_trajectory import TargetTrajectory

__all__ = ["KIND", "VERSION", "is_adaptation", "load_adaptation", "load_history", "load_target", "save_adaptation"]

KIND = "promod.adaptation"
VERSION = 1
MANIFEST = "manifest.json"
LOG = "log.json"


def is_adaptation(path: str | os.PathLike[str]) -> bool:
    """True for a directory written by `save_adaptation`."""
    try:
        return json.loads((Path(path) / MANIFEST).read_text(encoding="utf-8")).get("kind") == KIND
    except (OSError, ValueError, AttributeError):
        return False


def _json(data: Any) -> str:
    return dumps_json(data, indent=2) + "\n"


def save_adaptation(
    path: str | os.PathLike[str],
    state: AdaptState,
    *,
    manifest: dict[str, Any],
    config: AdaptConfig,
    time_s: float = 0.0,
) -> Path:
    """Write the adaptation `state` as an artifact directory at `path` (atomically).

    Files::

        manifest.json       kind "promod.adaptation", version, track, model, preset, start, seed
        target.npz          the result to drive (`AdaptState.best`; the latest target while no lap
                            completed), `TargetTrajectory.save`
        next.npz            the target the next iteration drives (adaptation resumes from it)
        prior.npz           the start target after processVariance (corridor, "before" pictures)
        before_scaling.npz  while the last lap's changes await the next lap's verdict
        log.json            every iteration: lap result, failure kind and place, lap time, what
                            was conditioned where with which observation and variance; the state
        history.npz         per iteration the driven trace and the mean target driven (report)

    Parameters
    ----------
    manifest : dict
        Inputs to record (track, circuit spec, model, preset, start, seed); kind and version added.
    config : AdaptConfig
        The settings the iterations ran with.
    time_s : float, s
        Wall time of this run, for the summary in log.json.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.exists() and not (path.is_dir() and (is_adaptation(path) or not any(path.iterdir()))):
        raise ModelError(f"{path}: exists and is not an adaptation artifact; refusing to replace it")
    with atomic_dir(path) as tmp:
        drive = state.best if state.best is not None else state.target
        drive.save(tmp / "target.npz")
        state.target.save(tmp / "next.npz")
        state.prior.save(tmp / "prior.npz")
        pending = None
        if state.pending is not None:
            state.pending["before"].save(tmp / "before_scaling.npz")
            pending = {k: v for k, v in state.pending.items() if k != "before"}
        log = {
            "format": KIND,
            "version": VERSION,
            "track": state.target.track,
            "summary": {k: v for k, v in summary(state, state.target.track, time_s).items() if k != "iterations"},
            "iterations": [r.to_json() for r in state.iterations],
            "state": {
                "best_iteration": state.best_iteration,
                "attempts": state.attempts,
                "scaled": state.scaled,
                "blocked": state.blocked,
                "envelope_tries": state.envelope_tries,
                "pending": pending,
            },
            "config": config.to_json(),
        }
        (tmp / LOG).write_text(_json(log), encoding="utf-8")
        arrays = {f"{i}/{k}": v for i, h in enumerate(state.history) for k, v in h.items()}
        with open(tmp / "history.npz", "wb") as fh:
            np.savez_compressed(fh, **arrays)
        man = {
            "kind": KIND,
            "version": VERSION,
            **manifest,
            "iterations": len(state.iterations),
            "files": sorted(p.name for p in tmp.iterdir()) + [MANIFEST],
        }
        (tmp / MANIFEST).write_text(_json(man), encoding="utf-8")
    return path


def _manifest(path: Path) -> dict[str, Any]:
    try:
        man = json.loads((path / MANIFEST).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ModelError(
            f"{path}: not an adaptation artifact (no {MANIFEST}); pass a directory "
            "`promod adapt --out` wrote, or a target .npz"
        ) from None
    except (OSError, ValueError) as exc:
        raise ModelError(f"{path / MANIFEST}: unreadable ({exc}); run promod adapt again") from None
    if not isinstance(man, dict) or man.get("kind") != KIND:
        raise ModelError(f"{path}: {MANIFEST} is not of kind {KIND!r}")
    if man.get("version") != VERSION:
        raise ModelError(f"{path}: adaptation artifact version {man.get('version')}, this promod reads {VERSION}")
    return man


def load_target(path: str | os.PathLike[str]) -> TargetTrajectory:
    """The target to drive from `path`: an adaptation artifact (its target.npz) or a target
    file written by `TargetTrajectory.save`."""
    path = Path(path)
    if path.is_dir():
        _manifest(path)
        return TargetTrajectory.load(path / "target.npz")
    return TargetTrajectory.load(path)


def load_adaptation(path: str | os.PathLike[str]) -> tuple[AdaptState, dict[str, Any]]:
    """The state an adaptation artifact resumes from, and its manifest."""
    path = Path(path)
    man = _manifest(path)
    try:
        log = json.loads((path / LOG).read_text(encoding="utf-8"))
        st = log["state"]
        iterations = [IterationLog.from_json(d) for d in log["iterations"]]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ModelError(f"{path / LOG}: unreadable adaptation log ({exc!r}); run promod adapt again") from None
    best_i = st.get("best_iteration")
    state = AdaptState(
        prior=TargetTrajectory.load(path / "prior.npz"),
        target=TargetTrajectory.load(path / "next.npz"),
        best=TargetTrajectory.load(path / "target.npz") if best_i is not None else None,
        best_iteration=best_i,
        iterations=iterations,
        attempts={int(k): int(v) for k, v in st.get("attempts", {}).items()},
        scaled={int(k): float(v) for k, v in st.get("scaled", {}).items()},
        blocked={int(c) for c in st.get("blocked", [])},
        envelope_tries={int(k): int(v) for k, v in st.get("envelope_tries", {}).items()},
        history=load_history(path),
    )
    pending = st.get("pending")
    if pending is not None:
        state.pending = {**pending, "before": TargetTrajectory.load(path / "before_scaling.npz")}
    return state, man


def load_history(path: str | os.PathLike[str]) -> list[dict[str, np.ndarray]]:
    """Per iteration the driven trace and mean target arrays of an artifact (history.npz)."""
    f = Path(path) / "history.npz"
    if not f.is_file():
        return []
    out: dict[int, dict[str, np.ndarray]] = {}
    with np.load(f, allow_pickle=False) as z:
        for key in z.files:
            i, name = key.split("/", 1)
            out.setdefault(int(i), {})[name] = z[key]
    return [out[i] for i in sorted(out)]
