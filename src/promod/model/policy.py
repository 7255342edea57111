"""Action Selection: the recurrent policy that maps ProMoD features to driver actions.

A GRU or LSTM reads the feature sequence x = [x_LP, x_P] and emits a = [δ, g, b] ("Action
Selection", Löckel et al.): `RecurrentPolicy` is the torch module `train_policy` fits,
`NumpyPolicy` runs the same weights step by step for a batch of cars in the closed loop. Both
take raw features: the normalization lives inside the module, so the weights define the policy.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field, model_validator

from promod._io import read_toml, validate_model
from promod._types import FloatArray
from promod.errors import ConfigError, ModelError
from promod.model._policy_kernels import gru_layer, head, lstm_layer

__all__ = [
    "ACTIONS",
    "STEER_SCALE",
    "LossWeights",
    "NumpyPolicy",
    "PolicyConfig",
    "RecurrentPolicy",
]

ACTIONS = ("steer", "throttle", "brake")
STEER_SCALE = 0.279 * 15.0  # rad at the steering wheel: AV-21 ±0.279 rad at the wheel × ratio 15


class LossWeights(BaseModel):
    """Weights of each action's mean squared error in the training loss (steer normalized)."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    steer: float = Field(1.0, ge=0, description="weight of (δ̂ − δ)²/steer_scale²")
    throttle: float = Field(1.0, ge=0, description="weight of (ĝ − g)²")
    brake: float = Field(1.0, ge=0, description="weight of (b̂ − b)²")

    @model_validator(mode="after")
    def _some_weight(self) -> LossWeights:
        if self.steer + self.throttle + self.brake <= 0:
            raise ValueError("at least one loss weight must be > 0")
        return self

    def as_tuple(self) -> tuple[float, float, float]:
        """(steer, throttle, brake)."""
        return (self.steer, self.throttle, self.brake)


class PolicyConfig(BaseModel):
    """Architecture and training of the recurrent policy (one driver, all demonstration laps).

    Training cuts laps into windows of `seq_len` samples (truncated back-propagation through
    time); each window starts from a zero hidden state, so the first `burn_in` samples of a
    window that does not start at the lap's first sample are not scored. By default an epoch is
    `windows_per_epoch` windows drawn at random (seeded) over the training laps, so an epoch
    costs the same however much data there is; None makes an epoch cover every sample.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    cell: Literal["gru", "lstm"] = Field("gru", description="recurrent cell")
    hidden: int = Field(64, ge=1, le=4096, description="hidden units per layer")
    layers: int = Field(1, ge=1, le=8, description="stacked recurrent layers")
    seq_len: int = Field(200, ge=2, description="training window [samples]; 200 = 2 s at 100 Hz")
    burn_in: int = Field(50, ge=0, description="unscored samples at a window's start [samples]")
    windows_per_epoch: int | None = Field(
        512, ge=1, description="windows drawn per epoch; None: every sample once per epoch"
    )
    batch_size: int = Field(32, ge=1, description="windows per optimizer step")
    lr: float = Field(2e-3, gt=0, description="Adam learning rate")
    weight_decay: float = Field(0.0, ge=0, description="Adam L2 penalty")
    grad_clip: float | None = Field(1.0, gt=0, description="max gradient 2-norm; None: off")
    max_epochs: int = Field(100, ge=1, description="epoch limit (may grow when resuming)")
    time_limit_s: float | None = Field(
        None, gt=0, description="stop after the epoch that passes this training time [s]"
    )
    patience: int = Field(10, ge=1, description="epochs without improvement before stopping")
    min_delta: float = Field(0.0, ge=0, description="smallest loss decrease that counts")
    val_fraction: float = Field(0.1, ge=0, lt=1, description="share of laps held out for validation (split by lap)")
    seed: int = Field(0, ge=0, description="seeds the split, initial weights and windows")
    threads: int = Field(
        1,
        ge=1,
        description=(
            "torch CPU threads while training (1: a second thread spins on a busy 2-core machine; "
            "90 epochs took 235 s with 1, 4 took 660 s with 2 under load)"
        ),
    )
    steer_scale: float = Field(STEER_SCALE, gt=0, description="max |δ| the policy outputs [rad]")
    std_floor: float = Field(1e-6, gt=0, description="features with training std below this are only centred")
    loss_weights: LossWeights = Field(default_factory=LossWeights)
    input_noise: float = Field(
        0.0,
        ge=0,
        description="std of white noise added to training inputs, in feature stds: a network "
        "that cannot lean on sample-to-sample detail answers the car's fast motions with less gain",
    )

    @model_validator(mode="after")
    def _burn_in_below_seq_len(self) -> PolicyConfig:
        if self.burn_in >= self.seq_len:
            raise ValueError(f"burn_in ({self.burn_in}) must be < seq_len ({self.seq_len})")
        return self

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, where: str = "policy config") -> PolicyConfig:
        """Validate a mapping of fields; `ConfigError` naming `where` and the field."""
        return validate_model(cls, dict(data), where)

    @classmethod
    def from_toml(cls, path: str | Path, *, table: str | None = None) -> PolicyConfig:
        """Read fields from a TOML file (from its `table`, e.g. ``"policy"``, if given)."""
        path = Path(path)
        data = read_toml(path, what="policy config")
        if table is not None:
            if not isinstance(data.get(table), dict):
                raise ConfigError(f"{path}: no [{table}] table")
            data = data[table]
        return cls.from_dict(data, where=str(path))


class RecurrentPolicy(torch.nn.Module):
    """Features → actions: normalize, GRU/LSTM, linear head, squashing.

    The actions: steering-wheel angle δ [rad] = steer_scale·tanh(·), throttle g and brake b in
    [0, 1] = σ(·).

    Parameters
    ----------
    n_features : int
        F, the feature vector's length.
    cell, hidden, layers, steer_scale
        As in `PolicyConfig`.

    Notes
    -----
    Buffers ``feature_mean`` and ``feature_std`` (shape (F,), set by `set_normalization`,
    default 0 and 1) normalize the raw input: the state dict is the whole policy.
    """

    def __init__(
        self,
        n_features: int,
        *,
        cell: Literal["gru", "lstm"] = "gru",
        hidden: int = 64,
        layers: int = 1,
        steer_scale: float = STEER_SCALE,
    ) -> None:
        super().__init__()
        if n_features < 1:
            raise ModelError(f"RecurrentPolicy: n_features must be ≥ 1, got {n_features}")
        if cell not in ("gru", "lstm"):
            raise ModelError(f"RecurrentPolicy: cell must be 'gru' or 'lstm', got {cell!r}")
        self.n_features, self.cell, self.hidden, self.layers = n_features, cell, hidden, layers
        self.steer_scale = float(steer_scale)
        rnn = torch.nn.GRU if cell == "gru" else torch.nn.LSTM
        self.rnn = rnn(n_features, hidden, num_layers=layers, batch_first=True)
        self.head = torch.nn.Linear(hidden, 3)
        self.register_buffer("feature_mean", torch.zeros(n_features))
        self.register_buffer("feature_std", torch.ones(n_features))

    @classmethod
    def from_config(cls, n_features: int, config: PolicyConfig) -> RecurrentPolicy:
        """The untrained module for `config` (weights from torch's current RNG)."""
        return cls(
            n_features,
            cell=config.cell,
            hidden=config.hidden,
            layers=config.layers,
            steer_scale=config.steer_scale,
        )

    def set_normalization(self, mean: np.ndarray, std: np.ndarray) -> None:
        """Set the feature mean and std, shape (F,) each, std > 0."""
        mean, std = np.asarray(mean, dtype=float), np.asarray(std, dtype=float)
        if mean.shape != (self.n_features,) or std.shape != (self.n_features,):
            raise ModelError(f"normalization must have shape ({self.n_features},), got {mean.shape}, {std.shape}")
        if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(std)) and np.all(std > 0)):
            raise ModelError("normalization: mean must be finite and std finite and > 0")
        dtype = self.feature_mean.dtype
        self.feature_mean.copy_(torch.as_tensor(mean, dtype=dtype))
        self.feature_std.copy_(torch.as_tensor(std, dtype=dtype))

    def forward(
        self, x: torch.Tensor, h0: torch.Tensor | tuple[torch.Tensor, torch.Tensor] | None = None
    ) -> tuple[torch.Tensor, torch.Tensor | tuple[torch.Tensor, torch.Tensor]]:
        """Actions for feature sequences.

        Parameters
        ----------
        x : Tensor, shape (N, T, F)
            Raw features.
        h0 : Tensor (layers, N, hidden), for LSTM a pair (h, c) of them, or None for zeros.

        Returns
        -------
        actions : Tensor, shape (N, T, 3)
            Steering-wheel angle [rad] in (−steer_scale, steer_scale), throttle and brake in (0, 1).
        h : the final hidden state, as `h0`.
        """
        z = (x - self.feature_mean) / self.feature_std
        out, h = self.rnn(z, h0)
        y = self.head(out)
        steer = self.steer_scale * torch.tanh(y[..., :1])
        return torch.cat([steer, torch.sigmoid(y[..., 1:])], dim=-1), h


class NumpyPolicy:
    """The trained policy stepped in numpy for B cars at once, each with its own hidden state.

    Equal to `RecurrentPolicy` fed one sample at a time (the equations of torch's GRU/LSTM);
    no torch on the closed-loop path. At load the weights are rearranged for speed
    (normalization folded into the first layer, gates negated, tanh(u) written as 2σ(2u) − 1,
    [W_ih, W_hh] side by side on [x, h]), which changes results only by round-off; `step` runs
    compiled single-threaded kernels (`_policy_kernels`), one call per layer, so it is
    deterministic and never waits on BLAS threads. In float32 the gates use a rational tanh
    (error < 3e-7, below float32 round-off of the sums); float64 uses exp.

    Parameters
    ----------
    weights : mapping of str to ndarray
        `RecurrentPolicy.state_dict()` entries as arrays (what `weights.npz` holds).
    cell, hidden, layers, steer_scale
        As in `PolicyConfig`.
    dtype : float32 (default) or float64
        Arithmetic precision of `step` (the network is trained in float32; float32 is faster).
    """

    def __init__(
        self,
        weights: Mapping[str, np.ndarray],
        *,
        cell: Literal["gru", "lstm"],
        hidden: int,
        layers: int,
        steer_scale: float,
        dtype: type[np.floating] | np.dtype = np.float32,
    ) -> None:
        self.dtype = np.dtype(dtype)
        if self.dtype not in (np.float32, np.float64):
            raise ModelError(f"NumpyPolicy: dtype must be float32 or float64, got {self.dtype}")
        if cell not in ("gru", "lstm"):
            raise ModelError(f"NumpyPolicy: cell must be 'gru' or 'lstm', got {cell!r}")
        self.cell, self.hidden, self.layers = cell, int(hidden), int(layers)
        self.steer_scale = float(steer_scale)
        self.gates = 3 if cell == "gru" else 4
        mean = _get(weights, "feature_mean", None)
        self.n_features = mean.shape[0] if mean.ndim == 1 else -1
        F, H, G = self.n_features, self.hidden, self.gates
        std = _get(weights, "feature_std", (F,))
        if np.any(std <= 0):
            raise ModelError("policy weights: 'feature_std' must be > 0")
        self._layers: list[tuple[np.ndarray, ...]] = []  # kernel weights of each layer
        for k in range(self.layers):
            n_in = F if k == 0 else H
            wi = _get(weights, f"rnn.weight_ih_l{k}", (G * H, n_in))
            wh = _get(weights, f"rnn.weight_hh_l{k}", (G * H, H))
            bi = _get(weights, f"rnn.bias_ih_l{k}", (G * H,))
            bh = _get(weights, f"rnn.bias_hh_l{k}", (G * H,))
            if k == 0:  # W (x − μ)/σ + b = (W/σ) x + (b − W μ/σ)
                bi = bi - wi @ (mean / std)
                wi = wi / std
            if cell == "gru":  # rows r, z: −1 (σ) on [x, h]; n: −2 (tanh), b_hn inside r ⊙ (…)
                w_rz = -np.concatenate([wi[: 2 * H], wh[: 2 * H]], axis=1)
                b_rz = -(bi[: 2 * H] + bh[: 2 * H])
                arrays = (w_rz, b_rz, -2.0 * wi[2 * H :], -2.0 * bi[2 * H :], -2.0 * wh[2 * H :], -2.0 * bh[2 * H :])
            else:  # torch's i, f, g, o → i, f, o (σ: −1), g (tanh: −2), on [x, h]
                order = np.r_[0 : 2 * H, 3 * H : 4 * H, 2 * H : 3 * H]
                sign = np.r_[np.full(3 * H, -1.0), np.full(H, -2.0)]
                w = np.concatenate([wi, wh], axis=1)[order]
                arrays = (sign[:, None] * w, sign * (bi + bh)[order])
            self._layers.append(tuple(np.ascontiguousarray(a, dtype=self.dtype) for a in arrays))
        sign = np.array([-2.0, -1.0, -1.0])  # steer = S tanh(y0) = S (2σ(2y0) − 1); σ(y1), σ(y2)
        wo, bo = _get(weights, "head.weight", (3, H)), _get(weights, "head.bias", (3,))
        self._wo = np.ascontiguousarray(sign[:, None] * wo, dtype=self.dtype)
        self._bo = (sign * bo).astype(self.dtype)
        self._fast = self.dtype == np.float32  # rational tanh gates; float64: exp (round-off only)
        self.reset(1)

    @classmethod
    def from_module(cls, module: RecurrentPolicy, *, dtype: type[np.floating] | np.dtype = np.float32) -> NumpyPolicy:
        """A NumpyPolicy with `module`'s current weights."""
        weights = {k: v.detach().cpu().double().numpy() for k, v in module.state_dict().items()}
        return cls(
            weights,
            cell=module.cell,
            hidden=module.hidden,
            layers=module.layers,
            steer_scale=module.steer_scale,
            dtype=dtype,
        )

    @property
    def batch(self) -> int:
        """B, the number of cars since the last `reset`."""
        return self._h.shape[1]

    @property
    def hidden_state(self) -> np.ndarray:
        """A copy of the hidden state, shape (layers, B, hidden) (LSTM: h only)."""
        return self._h.copy()

    def reset(self, batch: int) -> None:
        """Start B new cars, all with a zero hidden state (the state at a lap's first sample)."""
        if batch < 1:
            raise ModelError(f"NumpyPolicy.reset: batch must be ≥ 1, got {batch}")
        L, H, dt = self.layers, self.hidden, self.dtype
        self._h = np.zeros((L, batch, H), dt)
        self._c = np.zeros((L, batch, H), dt) if self.cell == "lstm" else None
        self._xh = [np.empty((batch, (self.n_features if k == 0 else H) + H), dt) for k in range(L)]
        self._g = np.empty((batch, 4 * H), dt)

    def reset_cars(self, mask: np.ndarray) -> None:
        """Zero the hidden state of the cars where `mask` (shape (B,), bool) is true."""
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != (self.batch,):
            raise ModelError(f"reset_cars: mask must have shape ({self.batch},), got {mask.shape}")
        self._h[:, mask] = 0.0
        if self._c is not None:
            self._c[:, mask] = 0.0

    def step(self, features: np.ndarray) -> np.ndarray:
        """Advance every car by one sample.

        Parameters
        ----------
        features : ndarray, shape (B, F)
            Raw features of each car (non-finite input gives non-finite actions, not an error).

        Returns
        -------
        ndarray, shape (B, 3), `dtype`
            Steering-wheel angle [rad], throttle and brake in [0, 1].
        """
        x = np.ascontiguousarray(features)
        if x.dtype not in (np.float32, np.float64):  # the kernels cast float32/64 as they read
            x = x.astype(self.dtype)
        if x.shape != (self.batch, self.n_features):
            raise ModelError(
                f"NumpyPolicy.step: features must have shape {(self.batch, self.n_features)}, got {x.shape}"
            )
        for k, w in enumerate(self._layers):
            if self.cell == "gru":
                gru_layer(x, *w, self._h[k], self._xh[k], self._g, self._fast)
            else:
                lstm_layer(x, *w, self._h[k], self._c[k], self._xh[k], self._g, self._fast)
            x = self._h[k]
        out = np.empty((x.shape[0], 3), self.dtype)
        head(x, self._wo, self._bo, self.steer_scale, out)
        return out

    def run(self, features: np.ndarray) -> FloatArray:
        """Actions for whole sequences from a zero state, shape (B, T, F) → (B, T, 3)."""
        features = np.asarray(features)
        if features.ndim != 3:
            raise ModelError(f"NumpyPolicy.run: features must be (B, T, F), got {features.shape}")
        self.reset(features.shape[0])
        out = np.empty((*features.shape[:2], 3), self.dtype)
        for t in range(features.shape[1]):
            out[:, t] = self.step(features[:, t])
        return out


def _get(weights: Mapping[str, np.ndarray], key: str, shape: tuple | None) -> np.ndarray:
    """weights[key] as float64, checked for presence, shape and finiteness."""
    if key not in weights:
        raise ModelError(f"policy weights: missing '{key}'")
    a = np.asarray(weights[key], dtype=np.float64)
    if shape is not None and a.shape != shape:
        raise ModelError(f"policy weights: '{key}' has shape {a.shape}, expected {shape}")
    if not np.all(np.isfinite(a)):
        raise ModelError(f"policy weights: '{key}' is not finite")
    return a


def n_parameters(module: torch.nn.Module) -> int:
    """Number of trainable parameters."""
    return int(sum(math.prod(p.shape) for p in module.parameters() if p.requires_grad))
