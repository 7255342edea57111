"""A ProMoD model: one policy bundle, or an ensemble of bundles trained alike with other seeds.

How well an imitation policy holds the closed loop varies from one training seed to the next,
and the mean action of a few members is steadier than any one of them (the shipped figures are
in README.md and `model/bundles/README.md`). An ensemble is a directory with `ensemble.json`
({"kind": "promod.ensemble", "members": [subdirectory, ...]}) and the member bundles inside.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from promod._types import FloatArray
from promod.errors import ModelError
from promod.model.bundle import Bundle, is_bundle, load_bundle
from promod.model.policy import NumpyPolicy

__all__ = ["ENSEMBLE_FILE", "PolicyEnsemble", "is_model", "load_model"]

ENSEMBLE_FILE = "ensemble.json"
ENSEMBLE_KIND = "promod.ensemble"


def is_model(path: str | os.PathLike[str]) -> bool:
    """True for a policy bundle or an ensemble directory."""
    return is_bundle(path) or (Path(path) / ENSEMBLE_FILE).is_file()


def load_model(path: str | os.PathLike[str]) -> list[Bundle]:
    """The member bundles of the model at `path` (one for a plain bundle), all alike."""
    path = Path(path)
    if is_bundle(path):
        return [load_bundle(path)]
    spec_path = path / ENSEMBLE_FILE
    try:
        spec = json.loads(spec_path.read_text(encoding="utf-8"))
    except OSError:
        raise ModelError(f"{path}: not a model (no manifest.json of a bundle, no {ENSEMBLE_FILE})") from None
    except ValueError as exc:
        raise ModelError(f"{spec_path}: invalid JSON: {exc}") from None
    members = spec.get("members") if isinstance(spec, dict) else None
    if spec.get("kind") != ENSEMBLE_KIND or not isinstance(members, list) or not members:
        raise ModelError(f"{spec_path}: needs kind {ENSEMBLE_KIND!r} and a non-empty 'members' list")
    bundles = [load_bundle(path / str(m)) for m in members]
    first = bundles[0]
    for b in bundles[1:]:
        if b.feature_names != first.feature_names or b.extra.get("preview_times") != first.extra.get("preview_times"):
            raise ModelError(f"{b.path}: its features differ from {first.path}'s; an ensemble's members must match")
    return bundles


class PolicyEnsemble:
    """The mean action of several policies, each with its own recurrent state (`NumpyPolicy` face)."""

    def __init__(self, policies: Sequence[NumpyPolicy]) -> None:
        if not policies:
            raise ModelError("PolicyEnsemble needs at least one policy")
        self.policies = list(policies)

    def reset(self, batch: int) -> None:
        for p in self.policies:
            p.reset(batch)

    def reset_cars(self, mask: np.ndarray) -> None:
        for p in self.policies:
            p.reset_cars(mask)

    def step(self, features: np.ndarray) -> FloatArray:
        out = np.array(self.policies[0].step(features), dtype=float)
        for p in self.policies[1:]:
            out += p.step(features)
        return out / len(self.policies)
