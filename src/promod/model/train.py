"""Training the Action Selection network by imitation: supervised on all laps of one driver.

`train_policy` fits a `RecurrentPolicy` on windows of the demonstration laps (split by lap,
seeded; truncated back-propagation through time, early stopping on the validation laps), and
checkpoints every epoch into its run directory, so an interrupted training resumes. Saving the
result as a bundle is the caller's step (`promod.model.bundle.save_bundle`).
"""

from __future__ import annotations

import hashlib
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from promod._io import atomic_file
from promod.errors import DataError, ModelError
from promod.model.policy import PolicyConfig, RecurrentPolicy

__all__ = ["CHECKPOINT_NAME", "TrainResult", "policy_loss", "train_policy"]

CHECKPOINT_NAME = "checkpoint.pt"
_CHECKPOINT_FORMAT = 1
# fields that may change between an interrupted run and its resumption (they do not alter the
# optimisation path up to the epoch reached)
_RESUMABLE = frozenset({"max_epochs", "time_limit_s", "patience", "min_delta", "threads"})
_SPLIT, _INIT, _WINDOWS, _NOISE = 0, 1, 2, 3  # independent random streams under the seed
_VAL_CHUNK = 64  # laps per validation forward pass: per-step overhead dominates small batches

Sequences = Sequence[tuple[str, np.ndarray, np.ndarray]]
Progress = Callable[[int, float, float], Any]


@dataclass(frozen=True, slots=True)
class TrainResult:
    """What `train_policy` returns.

    Attributes
    ----------
    epochs : int
        Epochs run in total (over all resumptions).
    train_loss : float
        Training loss at `best_epoch`.
    val_loss : float
        Best validation loss (at `best_epoch`); nan when there are no validation laps, in which
        case the training loss selects the epoch and drives early stopping.
    time_s : float, s
        Wall time spent training, over all resumptions.
    best_epoch : int
        1-based epoch whose weights `module` holds.
    stopped_early : bool
        True when `patience` epochs passed without improvement before `max_epochs`.
    stop_reason : str
        ``"patience"``, ``"max_epochs"`` or ``"time_limit"`` (`PolicyConfig.time_limit_s`
        reached; a later call with a larger limit continues).
    module : RecurrentPolicy
        The best weights, normalization included, in eval mode.
    config : PolicyConfig
    curves : dict
        ``{"epoch": [1, ...], "train_loss": [...], "val_loss": [...]}`` (val nan without
        validation laps).
    train_laps, val_laps : tuple of str
        Lap ids in each part of the split.
    manifest : dict or None
        The training-data manifest given to `train_policy`.
    checkpoint : Path
        `out_dir/checkpoint.pt`.
    """

    epochs: int
    train_loss: float
    val_loss: float
    time_s: float
    best_epoch: int
    stopped_early: bool
    stop_reason: str
    module: RecurrentPolicy = field(repr=False)
    config: PolicyConfig = field(repr=False)
    curves: dict[str, list[float]] = field(repr=False)
    train_laps: tuple[str, ...] = field(repr=False)
    val_laps: tuple[str, ...] = field(repr=False)
    manifest: dict[str, Any] | None = field(repr=False)
    checkpoint: Path = field(repr=False)


def train_policy(
    sequences: Sequences,
    out_dir: str | os.PathLike[str],
    config: PolicyConfig | None = None,
    *,
    manifest: Mapping[str, Any] | None = None,
    progress: Progress | None = None,
) -> TrainResult:
    """Fit the recurrent policy to demonstration laps; resume from `out_dir` if interrupted.

    The laps are split into training and validation laps (by lap, seeded); features are
    normalized by the training laps' mean and std; the policy is fitted by truncated
    back-propagation through time on windows of `seq_len` samples (MSE, steer divided by
    `steer_scale`, burn-in unscored, Adam, gradient clipping), stopping early on the validation
    loss and keeping the best weights.

    Parameters
    ----------
    sequences : sequence of (lap_id, features, actions)
        One entry per demonstration lap: a unique str id, features shape (T, F) (the same F for
        all laps) and actions shape (T, 3): steering-wheel angle [rad], throttle and brake [0, 1].
    out_dir : path-like
        Run directory (created); holds ``checkpoint.pt``, rewritten atomically after each epoch.
        If one is there, training resumes from it: it must come from the same data and config
        (except max_epochs, time_limit_s, patience, min_delta and threads), else `ModelError`.
        A run stopped by patience returns at once; one stopped by max_epochs or time_limit_s
        continues when called with a larger limit.
    config : PolicyConfig, optional
        Defaults to ``PolicyConfig()``.
    manifest : mapping, optional
        JSON-ready description of the training data; returned in `TrainResult.manifest` for
        the bundle.
    progress : callable(epoch, train_loss, val_loss), optional
        Called after each epoch, once its checkpoint is written (an exception it raises
        interrupts training; the run resumes from that epoch).

    Returns
    -------
    TrainResult

    Notes
    -----
    Deterministic for a given seed, data and thread count (unless `time_limit_s` cuts it): the
    split, the initial weights and each epoch's windows come from generators seeded by (seed,
    stream, epoch), so a resumed run equals an uninterrupted one without saved RNG state.
    Validation runs whole laps from a zero state, as the closed loop does.
    """
    config = PolicyConfig() if config is None else config
    laps = _check_sequences(sequences)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    ckpt_path = out_dir / CHECKPOINT_NAME
    fingerprint = _fingerprint(laps)
    n_features = laps[0][1].shape[1]
    threads = torch.get_num_threads()
    torch.set_num_threads(config.threads)
    try:
        return _train(laps, n_features, config, ckpt_path, fingerprint, manifest, progress)
    finally:
        torch.set_num_threads(threads)


def policy_loss(
    pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor, config: PolicyConfig
) -> tuple[torch.Tensor, torch.Tensor]:
    """The weighted masked MSE and the number of scored samples.

    Σ_k w_k Σ_t m_t (â_k,t − a_k,t)² / (Σ_t m_t · Σ_k w_k), steer divided by `steer_scale`;
    pred, target: (N, T, 3); mask: (N, T), 1 where scored.
    """
    w = torch.tensor(config.loss_weights.as_tuple(), dtype=pred.dtype)
    scale = torch.tensor([config.steer_scale, 1.0, 1.0], dtype=pred.dtype)
    err = ((pred - target) / scale) ** 2 * w
    n = mask.sum()
    loss = (err.sum(-1) * mask).sum() / (n.clamp(min=1.0) * w.sum())
    return loss, n


def _check_sequences(sequences: Sequences) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """Validated laps as float32 arrays, sorted by lap id (so the order given does not matter)."""
    if len(sequences) == 0:
        raise DataError("train_policy: no demonstration laps")
    out, seen, n_features = [], set(), None
    for i, item in enumerate(sequences):
        try:
            lap_id, feats, acts = item
        except (TypeError, ValueError):
            raise DataError(f"train_policy: sequence {i} is not (lap_id, features, actions)") from None
        if not isinstance(lap_id, str) or lap_id in seen:
            raise DataError(f"train_policy: lap id {lap_id!r} is not a unique str")
        seen.add(lap_id)
        feats, acts = np.asarray(feats, dtype=np.float32), np.asarray(acts, dtype=np.float32)
        if feats.ndim != 2 or feats.shape[0] < 1 or feats.shape[1] < 1:
            raise DataError(f"lap {lap_id}: features must have shape (T, F), got {feats.shape}")
        n_features = feats.shape[1] if n_features is None else n_features
        if feats.shape[1] != n_features:
            raise DataError(f"lap {lap_id}: {feats.shape[1]} features, other laps have {n_features}")
        if acts.shape != (feats.shape[0], 3):
            raise DataError(f"lap {lap_id}: actions must have shape ({feats.shape[0]}, 3), got {acts.shape}")
        for name, a in (("features", feats), ("actions", acts)):
            if not np.all(np.isfinite(a)):
                row = int(np.flatnonzero(~np.all(np.isfinite(a), axis=1))[0])
                raise DataError(f"lap {lap_id}: {name} not finite at sample {row}")
        out.append((lap_id, feats, acts))
    return sorted(out, key=lambda lap: lap[0])


def _fingerprint(laps: list[tuple[str, np.ndarray, np.ndarray]]) -> str:
    h = hashlib.blake2b(digest_size=16)
    for lap_id, feats, acts in laps:
        h.update(lap_id.encode() + b"\0" + repr(feats.shape).encode())
        h.update(np.ascontiguousarray(feats).data)
        h.update(np.ascontiguousarray(acts).data)
    return h.hexdigest()


def _split(ids: list[str], config: PolicyConfig) -> tuple[list[int], list[int]]:
    """Indices of training and validation laps: at least one of each when there are ≥ 2 laps."""
    n = len(ids)
    n_val = 0 if n < 2 or config.val_fraction == 0 else min(n - 1, max(1, round(config.val_fraction * n)))
    perm = np.random.default_rng([config.seed, _SPLIT]).permutation(n)
    return sorted(perm[n_val:].tolist()), sorted(perm[:n_val].tolist())


def _normalization(feats: list[np.ndarray], floor: float) -> tuple[np.ndarray, np.ndarray]:
    """Mean and std over all training samples (float64); std below `floor` → 1 (centre only)."""
    total = sum(f.shape[0] for f in feats)
    mean = sum(f.sum(axis=0, dtype=np.float64) for f in feats) / total
    var = sum(((f - mean) ** 2).sum(axis=0) for f in feats) / total
    std = np.sqrt(var)
    return mean, np.where(std < floor, 1.0, std)


class _Windows:
    """Training laps concatenated, and windows of seq_len cut from them."""

    def __init__(self, laps: list[tuple[str, np.ndarray, np.ndarray]], config: PolicyConfig):
        self.x = torch.from_numpy(np.concatenate([f for _, f, _ in laps]))
        self.y = torch.from_numpy(np.concatenate([a for _, _, a in laps]))
        self.lengths = np.array([f.shape[0] for _, f, _ in laps])
        self.offsets = np.concatenate([[0], np.cumsum(self.lengths)[:-1]])
        self.L, self.burn_in = config.seq_len, config.burn_in
        self.stride = config.seq_len - config.burn_in
        self.config = config

    def draw(self, epoch: int) -> tuple[np.ndarray, np.ndarray]:
        """(lap index, start sample) of this epoch's windows, shuffled; seeded by epoch."""
        rng = np.random.default_rng([self.config.seed, _WINDOWS, epoch])
        L, stride, T = self.L, self.stride, self.lengths
        room = np.maximum(T - L, 0)
        if self.config.windows_per_epoch is None:  # cover every sample, random phase per lap
            laps, starts = [], []
            for i, phase in enumerate(rng.integers(0, stride, size=T.size)):
                s = np.unique(np.clip(np.arange(phase - stride, room[i] + stride, stride), 0, room[i]))
                laps.append(np.full(s.size, i))
                starts.append(s)
            laps, starts = np.concatenate(laps), np.concatenate(starts)
            order = rng.permutation(laps.size)
            return laps[order], starts[order]
        # start uniform on {−stride, …, T − L}, clipped at 0: a lap's first sample as often as
        # in coverage mode; laps drawn in proportion to their number of start positions
        weight = room + stride + 1
        n = self.config.windows_per_epoch
        laps = rng.choice(T.size, size=n, p=weight / weight.sum())
        starts = np.maximum(rng.integers(-stride, room[laps] + 1), 0)
        return laps, starts

    def batch(self, laps: np.ndarray, starts: np.ndarray) -> tuple[torch.Tensor, ...]:
        """Features (N, L, F), actions (N, L, 3) and mask (N, L) of the given windows."""
        t = np.arange(self.L)
        within = t[None, :] < (self.lengths[laps] - starts)[:, None]  # short laps: pad, unscored
        idx = self.offsets[laps, None] + np.minimum(starts[:, None] + t, self.lengths[laps, None] - 1)
        mask = within & ((starts[:, None] == 0) | (t[None, :] >= self.burn_in))
        idx_t = torch.from_numpy(idx)
        return self.x[idx_t], self.y[idx_t], torch.from_numpy(mask.astype(np.float32))


def _evaluate(module: RecurrentPolicy, laps: list[tuple[str, np.ndarray, np.ndarray]], config: PolicyConfig) -> float:
    """Loss over whole laps from a zero state (every sample scored)."""
    total, count = 0.0, 0.0
    with torch.no_grad():
        for a in range(0, len(laps), _VAL_CHUNK):
            chunk = laps[a : a + _VAL_CHUNK]
            T = max(f.shape[0] for _, f, _ in chunk)
            x = torch.zeros(len(chunk), T, chunk[0][1].shape[1])
            y = torch.zeros(len(chunk), T, 3)
            mask = torch.zeros(len(chunk), T)
            for i, (_, f, act) in enumerate(chunk):
                x[i, : f.shape[0]], y[i, : f.shape[0]] = torch.from_numpy(f), torch.from_numpy(act)
                mask[i, : f.shape[0]] = 1.0
            pred, _ = module(x)
            loss, n = policy_loss(pred, y, mask, config)
            total += float(loss) * float(n)
            count += float(n)
    return total / count


def _train(
    laps: list[tuple[str, np.ndarray, np.ndarray]],
    n_features: int,
    config: PolicyConfig,
    ckpt_path: Path,
    fingerprint: str,
    manifest: Mapping[str, Any] | None,
    progress: Progress | None,
) -> TrainResult:
    ids = [lap[0] for lap in laps]
    train_idx, val_idx = _split(ids, config)
    train_laps, val_laps = [laps[i] for i in train_idx], [laps[i] for i in val_idx]
    with torch.random.fork_rng(devices=[]):  # seeded init, torch's global RNG left untouched
        torch.manual_seed(int(np.random.default_rng([config.seed, _INIT]).integers(2**62)))
        module = RecurrentPolicy.from_config(n_features, config)
    module.set_normalization(*_normalization([f for _, f, _ in train_laps], config.std_floor))
    opt = torch.optim.Adam(module.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    state = {
        "epoch": 0,
        "best_epoch": 0,
        "best_loss": math.inf,
        "bad_epochs": 0,
        "stopped_early": False,
        "time_s": 0.0,
        "curves": {"epoch": [], "train_loss": [], "val_loss": []},
        "best_model": None,
    }
    if ckpt_path.is_file():
        state = _resume(ckpt_path, module, opt, config, fingerprint, n_features)
    windows = _Windows(train_laps, config)
    curves = state["curves"]
    while (
        state["epoch"] < config.max_epochs and not state["stopped_early"] and not _out_of_time(state["time_s"], config)
    ):
        t0 = time.perf_counter()
        epoch = state["epoch"] + 1
        train_loss = _train_epoch(module, opt, windows, epoch, config)
        val_loss = _evaluate(module, val_laps, config) if val_laps else math.nan
        module.train()
        if not (math.isfinite(train_loss) and (math.isfinite(val_loss) or not val_laps)):
            raise ModelError(
                f"training diverged at epoch {epoch} (train loss {train_loss}, val loss "
                f"{val_loss}); lower lr or set grad_clip"
            )
        score = val_loss if val_laps else train_loss
        curves["epoch"].append(epoch)
        curves["train_loss"].append(train_loss)
        curves["val_loss"].append(val_loss)
        if score < state["best_loss"] - config.min_delta:
            state.update(best_loss=score, best_epoch=epoch, bad_epochs=0)
            state["best_model"] = {k: v.clone() for k, v in module.state_dict().items()}
        else:
            state["bad_epochs"] += 1
        state["epoch"] = epoch
        if state["bad_epochs"] >= config.patience and epoch < config.max_epochs:
            state["stopped_early"] = True
        state["time_s"] += time.perf_counter() - t0
        _save_checkpoint(ckpt_path, module, opt, state, config, fingerprint, n_features, ids)
        if progress is not None:
            progress(epoch, train_loss, val_loss)
    module.load_state_dict(state["best_model"])
    module.eval()
    best = state["best_epoch"] - 1
    if state["stopped_early"]:
        reason = "patience"
    elif state["epoch"] >= config.max_epochs:
        reason = "max_epochs"
    else:
        reason = "time_limit"
    return TrainResult(
        epochs=state["epoch"],
        train_loss=curves["train_loss"][best],
        val_loss=curves["val_loss"][best],
        time_s=state["time_s"],
        best_epoch=state["best_epoch"],
        stopped_early=state["stopped_early"],
        stop_reason=reason,
        module=module,
        config=config,
        curves={k: list(v) for k, v in curves.items()},
        train_laps=tuple(lap[0] for lap in train_laps),
        val_laps=tuple(lap[0] for lap in val_laps),
        manifest=None if manifest is None else dict(manifest),
        checkpoint=ckpt_path,
    )


def _train_epoch(
    module: RecurrentPolicy,
    opt: torch.optim.Optimizer,
    windows: _Windows,
    epoch: int,
    config: PolicyConfig,
) -> float:
    module.train()
    laps, starts = windows.draw(epoch)
    noise = torch.Generator().manual_seed(int(np.random.default_rng([config.seed, _NOISE, epoch]).integers(2**62)))
    total, count = 0.0, 0.0
    for a in range(0, laps.size, config.batch_size):
        x, y, mask = windows.batch(laps[a : a + config.batch_size], starts[a : a + config.batch_size])
        if config.input_noise > 0.0:
            x = x + config.input_noise * module.feature_std.to(x.dtype) * torch.randn(x.shape, generator=noise)
        pred, _ = module(x)
        loss, n = policy_loss(pred, y, mask, config)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        if config.grad_clip is not None:
            torch.nn.utils.clip_grad_norm_(module.parameters(), config.grad_clip)
        opt.step()
        total += float(loss.detach()) * float(n)
        count += float(n)
    return total / max(count, 1.0)


def _out_of_time(time_s: float, config: PolicyConfig) -> bool:
    return config.time_limit_s is not None and time_s >= config.time_limit_s


def _comparable(config: PolicyConfig) -> dict[str, Any]:
    return {k: v for k, v in config.model_dump(mode="json").items() if k not in _RESUMABLE}


def _save_checkpoint(
    path: Path,
    module: RecurrentPolicy,
    opt: torch.optim.Optimizer,
    state: dict[str, Any],
    config: PolicyConfig,
    fingerprint: str,
    n_features: int,
    ids: list[str],
) -> None:
    payload = {
        "format": _CHECKPOINT_FORMAT,
        "config": config.model_dump(mode="json"),
        "fingerprint": fingerprint,
        "n_features": n_features,
        "lap_ids": list(ids),
        "model": module.state_dict(),
        "optimizer": opt.state_dict(),
        "rng": {"seed": config.seed, "note": "windows of epoch e drawn from (seed, 2, e)"},
        **state,
    }
    with atomic_file(path, "wb") as fh:
        torch.save(payload, fh)


def _resume(
    path: Path,
    module: RecurrentPolicy,
    opt: torch.optim.Optimizer,
    config: PolicyConfig,
    fingerprint: str,
    n_features: int,
) -> dict[str, Any]:
    try:
        ck = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a corrupt file
        raise ModelError(f"{path}: unreadable checkpoint ({exc}); delete it to start over") from None
    if not isinstance(ck, dict) or ck.get("format") != _CHECKPOINT_FORMAT:
        raise ModelError(f"{path}: not a promod training checkpoint (format {_CHECKPOINT_FORMAT})")
    old = {k: v for k, v in ck["config"].items() if k not in _RESUMABLE}
    new = _comparable(config)
    diff = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
    if diff:
        k = diff[0]
        raise ModelError(
            f"{path}: written with another config ({k}: {old.get(k)!r} there, {new.get(k)!r} "
            f"now); use another out_dir or delete the checkpoint"
        )
    if ck["fingerprint"] != fingerprint or ck["n_features"] != n_features:
        raise ModelError(f"{path}: written for other training data; use another out_dir or delete the checkpoint")
    module.load_state_dict(ck["model"])
    opt.load_state_dict(ck["optimizer"])
    keys = ("epoch", "best_epoch", "best_loss", "bad_epochs", "stopped_early", "time_s", "curves", "best_model")
    state = {k: ck[k] for k in keys}
    if state["stopped_early"] is False and state["bad_epochs"] >= config.patience:
        state["stopped_early"] = state["epoch"] < config.max_epochs  # patience lowered on resume
    return state
