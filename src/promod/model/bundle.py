"""The policy bundle: a trained Action Selection network as a self-describing directory.

``weights.npz`` (float32 state dict, feature normalization included; no pickle), ``config.json``
(architecture, feature names and what the driver needs to rebuild its features), training curves
and ``manifest.json`` last (versions, seeds, split, training data). Saved atomically, so an
interrupted save never leaves a half bundle (`save_bundle` tells the layout).
"""

from __future__ import annotations

import json
import math
import os
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import torch

from promod import __version__
from promod._io import atomic_dir, dumps_json, refuse_existing
from promod.errors import ConfigError, ModelError
from promod.model.policy import NumpyPolicy, PolicyConfig, RecurrentPolicy
from promod.model.train import TrainResult

__all__ = ["BUNDLE_FORMAT", "BUNDLE_KIND", "Bundle", "check_bundle_target", "is_bundle", "load_bundle", "save_bundle"]

BUNDLE_FORMAT = 1
BUNDLE_KIND = "promod.policy"
_FILES = ("weights.npz", "config.json", "curves.json", "curves.png", "manifest.json")


@dataclass(frozen=True, eq=False)
class Bundle:
    """A loaded policy bundle.

    Attributes
    ----------
    path : Path
    config : PolicyConfig
    feature_names : tuple of str
        Names of the F features, in the order the policy reads them.
    extra : dict
        What the caller stored for the driver (feature settings and the like).
    manifest : dict
        The parsed manifest.json.
    curves : dict
        ``{"epoch": [...], "train_loss": [...], "val_loss": [...]}`` (nan where no validation).
    weights : dict of str to ndarray
        The state dict as float32 arrays.
    """

    path: Path
    config: PolicyConfig
    feature_names: tuple[str, ...]
    extra: dict[str, Any]
    manifest: dict[str, Any]
    curves: dict[str, list[float]]
    weights: dict[str, np.ndarray] = field(repr=False)

    @property
    def n_features(self) -> int:
        return len(self.feature_names)

    def policy(self, *, dtype: type[np.floating] | np.dtype = np.float32) -> NumpyPolicy:
        """The policy for closed-loop stepping (numpy, batched; float32 as trained, or float64)."""
        c = self.config
        return NumpyPolicy(
            self.weights,
            cell=c.cell,
            hidden=c.hidden,
            layers=c.layers,
            steer_scale=c.steer_scale,
            dtype=dtype,
        )

    def torch_module(self) -> RecurrentPolicy:
        """The policy as a torch module (float32, eval mode)."""
        module = RecurrentPolicy.from_config(self.n_features, self.config)
        try:
            module.load_state_dict({k: torch.from_numpy(v) for k, v in self.weights.items()})
        except RuntimeError as exc:
            first = str(exc).strip().splitlines()[-1].strip()
            raise ModelError(f"{self.path / 'weights.npz'}: does not fit the config: {first}") from None
        return module.eval()


def is_bundle(path: str | os.PathLike[str]) -> bool:
    """True if `path` is a directory whose manifest.json names it a promod policy bundle."""
    mpath = Path(path) / "manifest.json"
    try:
        return json.loads(mpath.read_text(encoding="utf-8")).get("kind") == BUNDLE_KIND
    except (OSError, ValueError, AttributeError):
        return False


def save_bundle(
    path: str | os.PathLike[str],
    result: TrainResult,
    *,
    feature_names: Sequence[str],
    extra: Mapping[str, Any] | None = None,
    overwrite: bool = False,
) -> Path:
    """Write a trained policy as a bundle directory at `path`, atomically.

    Layout of ``PATH/``: ``weights.npz`` (the `RecurrentPolicy` state dict as float32 arrays,
    feature normalization included; no pickle), ``config.json`` (`PolicyConfig`, feature names,
    n_features and the caller's ``extra``: what the driver needs to rebuild its features),
    ``curves.json`` and ``curves.png`` (per-epoch losses), and ``manifest.json`` last (format
    version, generator, creation time, seeds, split, training summary, training-data manifest).
    Built in a hidden sibling ``.NAME.tmp-XXXX`` and renamed into place.

    Parameters
    ----------
    path : path-like
        The bundle directory to create (its parent is created if needed).
    result : TrainResult
        From `train_policy`: best weights, config, curves, split, training-data manifest.
    feature_names : sequence of str
        One unique name per feature column (F of them).
    extra : mapping, optional
        JSON-ready settings the driver needs (stored in config.json).
    overwrite : bool
        Replace an existing bundle at `path`. Anything else there is never replaced.

    Returns
    -------
    Path
        `path`.

    Raises
    ------
    ModelError
        The target exists (without overwrite) or is not a bundle; feature names do not match
        the policy; `extra` or the manifest is not JSON-serialisable. Nothing is written.
    """
    path = check_bundle_target(path, overwrite)
    module = result.module
    names = tuple(feature_names)
    if len(names) != module.n_features or len(set(names)) != len(names):
        raise ModelError(
            f"{path}: need {module.n_features} unique feature names, got {len(names)}"
            f"{' (duplicates)' if len(set(names)) != len(names) else ''}"
        )
    if not all(isinstance(n, str) for n in names):
        raise ModelError(f"{path}: feature names must be str")
    config_doc = {
        "policy": result.config.model_dump(mode="json"),
        "n_features": module.n_features,
        "feature_names": list(names),
        "extra": dict(extra or {}),
    }
    curves = {k: [_json_float(v) for v in vals] for k, vals in result.curves.items()}
    manifest = {
        "kind": BUNDLE_KIND,
        "format_version": BUNDLE_FORMAT,
        "generator": {"name": "promod", "version": __version__, "torch": torch.__version__},
        "created_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "seeds": {"policy": result.config.seed},
        "training": {
            "epochs": result.epochs,
            "best_epoch": result.best_epoch,
            "train_loss": _json_float(result.train_loss),
            "val_loss": _json_float(result.val_loss),
            "time_s": round(result.time_s, 3),
            "stopped_early": result.stopped_early,
            "stop_reason": result.stop_reason,
            "train_laps": list(result.train_laps),
            "val_laps": list(result.val_laps),
        },
        "training_data": result.manifest,
        "files": list(_FILES),
    }
    texts = {}
    for name, doc in (("config.json", config_doc), ("curves.json", curves), ("manifest.json", manifest)):
        try:
            texts[name] = dumps_json(doc, indent=2, sort_keys=True) + "\n"
        except (TypeError, ValueError) as exc:
            raise ModelError(f"{path}: {name} is not JSON-serialisable: {exc}") from None
    weights = {k: v.detach().cpu().float().numpy() for k, v in module.state_dict().items()}
    with atomic_dir(path) as tmp:
        np.savez(tmp / "weights.npz", **weights)
        for name in ("config.json", "curves.json"):
            (tmp / name).write_text(texts[name], encoding="utf-8")
        _plot_curves(result.curves, result.best_epoch, tmp / "curves.png")
        (tmp / "manifest.json").write_text(texts["manifest.json"], encoding="utf-8")
    return path


def load_bundle(path: str | os.PathLike[str]) -> Bundle:
    """Open the bundle at `path`; `ModelError` naming the file for anything missing or broken."""
    path = Path(path)
    if not path.is_dir():
        raise ModelError(f"{path}: no such bundle directory")
    manifest = _read_json(path / "manifest.json")
    if manifest.get("kind") != BUNDLE_KIND:
        raise ModelError(f"{path / 'manifest.json'}: not a promod policy bundle (kind {manifest.get('kind')!r})")
    version = manifest.get("format_version")
    if not isinstance(version, int) or isinstance(version, bool) or not 1 <= version <= BUNDLE_FORMAT:
        raise ModelError(
            f"{path / 'manifest.json'}: format_version {version!r} is not supported (this promod "
            f"reads 1 to {BUNDLE_FORMAT}); use a matching promod version"
        )
    cpath = path / "config.json"
    doc = _read_json(cpath)
    try:
        config = PolicyConfig.from_dict(doc["policy"], where=str(cpath))
        names = tuple(str(n) for n in doc["feature_names"])
        extra = dict(doc.get("extra") or {})
        n_features = int(doc["n_features"])
    except ConfigError as exc:
        raise ModelError(str(exc)) from None
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelError(f"{cpath}: missing or invalid entry {exc}") from None
    if len(names) != n_features:
        raise ModelError(f"{cpath}: {len(names)} feature names for n_features {n_features}")
    curves = _read_json(path / "curves.json")
    curves = {k: [math.nan if v is None else float(v) for v in vals] for k, vals in curves.items()}
    weights = _read_weights(path / "weights.npz")
    bundle = Bundle(path, config, names, extra, manifest, curves, weights)
    try:
        policy = bundle.policy()
    except ModelError as exc:
        raise ModelError(f"{path / 'weights.npz'}: {exc}") from None
    if policy.n_features != n_features:
        raise ModelError(f"{path / 'weights.npz'}: {policy.n_features} inputs, config.json says {n_features}")
    return bundle


def _read_json(path: Path) -> dict[str, Any]:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ModelError(f"{path}: missing; not a complete promod policy bundle") from None
    except OSError as exc:
        raise ModelError(f"{path}: cannot read: {exc.strerror}") from None
    except ValueError as exc:
        raise ModelError(f"{path}: corrupt JSON: {exc}") from None
    if not isinstance(doc, dict):
        raise ModelError(f"{path}: expected a JSON object, got {type(doc).__name__}")
    return doc


def _read_weights(path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as npz:
            return {k: np.asarray(npz[k], dtype=np.float32) for k in npz.files}
    except FileNotFoundError:
        raise ModelError(f"{path}: missing; not a complete promod policy bundle") from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise ModelError(f"{path}: corrupt weights file: {exc}") from None


def check_bundle_target(path: str | os.PathLike[str], overwrite: bool) -> Path:
    """Check that a bundle may be written at `path` (before training); `ModelError` if it exists
    without `overwrite`, or exists and is neither a bundle nor an empty directory."""
    return refuse_existing(path, overwrite, kind="promod policy bundle", is_kind=is_bundle, error=ModelError)


def _json_float(v: float) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


def _plot_curves(curves: Mapping[str, Sequence[float]], best_epoch: int, out: Path) -> None:
    """Training and validation loss per epoch (log scale), best epoch marked; Agg, no pyplot."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.0, 3.6), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    epochs = list(curves["epoch"])
    ax.plot(epochs, curves["train_loss"], label="training")
    val = np.asarray(curves["val_loss"], dtype=float)
    if np.any(np.isfinite(val)):
        ax.plot(epochs, val, label="validation")
    ax.axvline(best_epoch, color="0.5", linestyle=":", label=f"best (epoch {best_epoch})")
    positive = [v for v in list(curves["train_loss"]) + val.tolist() if v > 0]
    if positive:
        ax.set_yscale("log")
    ax.set_xlabel("epoch")
    ax.set_ylabel("loss (normalized MSE)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out, format="png")
