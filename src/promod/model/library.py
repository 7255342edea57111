"""The model bundles the project ships (package data under `promod/model/bundles/`).

Each is a `promod train` bundle, reproducible with the command in `bundles/README.md`; the
first of `MODEL_ORDER` is the default. `resolve_model` turns a name or a path into a bundle path.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from promod.errors import ModelError
from promod.model.ensemble import is_model, load_model

__all__ = ["BUNDLE_DIR", "MODEL_ORDER", "resolve_model", "shipped_models"]

BUNDLE_DIR = Path(__file__).with_name("bundles")
#: Shipped bundles in the order `promod models list` gives them; the first is the default.
MODEL_ORDER = ("smooth",)


def shipped_models() -> list[dict[str, Any]]:
    """[{"name", "driver", "path"}, ...] of the shipped bundles, the default first."""
    found = sorted(p.name for p in BUNDLE_DIR.iterdir() if is_model(p)) if BUNDLE_DIR.is_dir() else []
    ordered = [n for n in MODEL_ORDER if n in found] + [n for n in found if n not in MODEL_ORDER]
    out = []
    for name in ordered:
        bundle = load_model(BUNDLE_DIR / name)[0]
        out.append({"name": name, "driver": bundle.extra.get("driver"), "path": str(BUNDLE_DIR / name)})
    return out


def resolve_model(spec: str | os.PathLike[str] | None) -> Path:
    """A bundle path from a shipped model's name, a bundle directory, or None (the default)."""
    models = shipped_models()
    if spec is None:
        if not models:
            raise ModelError("no model bundle is shipped with this installation; train one with `promod train`")
        return Path(models[0]["path"])
    for m in models:
        if m["name"] == os.fspath(spec):
            return Path(m["path"])
    path = Path(spec)
    if not is_model(path):
        names = ", ".join(m["name"] for m in models) or "none"
        raise ModelError(
            f"{path}: not a model bundle (no manifest.json of kind promod.policy, no ensemble.json); shipped: {names}"
        )
    return path
