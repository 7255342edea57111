"""The recurrent policy: config validation, the torch module, and its numpy twin."""

import numpy as np
import pytest
import torch
from numpy.testing import assert_allclose
from pydantic import ValidationError

from promod.errors import ConfigError, ModelError
from promod.model._policy_kernels import _project, _tanh_f32
from promod.model.policy import STEER_SCALE, NumpyPolicy, PolicyConfig, RecurrentPolicy

torch.set_num_threads(1)


def _module(cell, layers, *, n_features=5, hidden=8, seed=0, dtype=torch.float32):
    torch.manual_seed(seed)
    m = RecurrentPolicy(n_features, cell=cell, hidden=hidden, layers=layers, steer_scale=3.0)
    rng = np.random.default_rng(seed)
    m.set_normalization(rng.normal(size=n_features), rng.uniform(0.5, 2.0, n_features))
    with torch.no_grad():  # larger weights than torch's init: saturating gates get exercised too
        for p in m.parameters():
            p.mul_(3.0)
    return m.to(dtype).eval()


def test_config_defaults_and_validation():
    cfg = PolicyConfig()
    assert (cfg.cell, cfg.hidden, cfg.layers, cfg.seq_len) == ("gru", 64, 1, 200)
    assert cfg.steer_scale == pytest.approx(0.279 * 15)
    with pytest.raises(ValidationError, match="burn_in"):
        PolicyConfig(seq_len=50, burn_in=50)
    with pytest.raises(ValidationError):
        PolicyConfig(cell="rnn")
    with pytest.raises(ValidationError):
        PolicyConfig(hiden=32)  # typo: extra fields are forbidden
    with pytest.raises(ConfigError, match=r"run\.toml: hidden"):
        PolicyConfig.from_dict({"hidden": 0}, where="run.toml")
    with pytest.raises(ConfigError, match="loss_weights"):
        PolicyConfig.from_dict({"loss_weights": {"steer": 0, "throttle": 0, "brake": 0}})
    with pytest.raises(ValidationError):
        cfg.model_copy().__setattr__("hidden", 3)  # frozen


def test_config_from_toml(tmp_path):
    path = tmp_path / "train.toml"
    path.write_text('[policy]\ncell = "lstm"\nhidden = 32\n[policy.loss_weights]\nsteer = 2.0\n')
    cfg = PolicyConfig.from_toml(path, table="policy")
    assert (cfg.cell, cfg.hidden, cfg.loss_weights.steer, cfg.loss_weights.brake) == (
        "lstm",
        32,
        2.0,
        1.0,
    )
    assert PolicyConfig.model_validate(cfg.model_dump(mode="json")) == cfg
    path.write_text("[policy]\nhidden = 'many'\n")
    with pytest.raises(ConfigError, match=r"train\.toml: hidden"):
        PolicyConfig.from_toml(path, table="policy")
    path.write_text("hidden = \n")
    with pytest.raises(ConfigError, match="invalid TOML"):
        PolicyConfig.from_toml(path)


@pytest.mark.parametrize("cell", ["gru", "lstm"])
def test_module_outputs_in_range_and_state_carries(cell, rng):
    m = _module(cell, layers=2)
    x = torch.from_numpy(rng.normal(size=(3, 40, 5)) * 5).float()
    with torch.no_grad():
        a, _ = m(x)
        first, h = m(x[:, :25])
        second, _ = m(x[:, 25:], h)  # twin: one pass = two passes with the state handed on
    assert a.shape == (3, 40, 3)
    assert torch.all(a[..., 0].abs() < 3.0) and torch.all((a[..., 1:] >= 0) & (a[..., 1:] <= 1))
    assert_allclose(torch.cat([first, second], 1).numpy(), a.numpy(), atol=1e-6)


@pytest.mark.parametrize("cell", ["gru", "lstm"])
@pytest.mark.parametrize("layers", [1, 2])
@pytest.mark.parametrize(
    "dtype, tol",
    [(np.float64, 1e-10), (np.float32, 1e-5)],  # round-off of each precision
)
def test_numpy_policy_equals_torch_step_by_step(cell, layers, dtype, tol, rng):
    m = _module(cell, layers, dtype=torch.float64 if dtype == np.float64 else torch.float32)
    B, T = 6, 30  # a block of 4 cars and 2 left over
    x = (rng.normal(size=(B, T, 5)) * 3).astype(dtype)
    reset_at = {1: 12, 3: 20}  # car → step at which reset_cars zeroes its state
    ref = np.empty((B, T, 3))
    with torch.no_grad():  # reference: torch over whole segments, a fresh zero state after reset
        for b in range(B):
            cut = reset_at.get(b, T)
            for lo, hi in ((0, cut), (cut, T)):
                if hi > lo:
                    ref[b, lo:hi] = m(torch.from_numpy(x[b : b + 1, lo:hi]))[0][0].numpy()
    pol = NumpyPolicy.from_module(m, dtype=dtype)
    pol.reset(B)
    out = np.empty((B, T, 3))
    for t in range(T):
        pol.reset_cars(np.array([reset_at.get(b) == t for b in range(B)]))
        a = pol.step(x[:, t])
        assert a.dtype == dtype and a.shape == (B, 3)
        out[:, t] = a
    assert_allclose(out, ref, atol=tol)
    assert np.ptp(out[:, :, 0]) > 0.5  # not a trivially saturated or constant policy


def test_numpy_policy_reset_and_errors(rng):
    m = _module("gru", 1)
    pol = NumpyPolicy.from_module(m)
    x = rng.normal(size=(2, 10, 5))
    first = pol.run(x)
    assert_allclose(pol.run(x), first, atol=0)  # run resets: same input, same output
    assert pol.batch == 2 and pol.hidden_state.shape == (1, 2, 8)
    with pytest.raises(ModelError, match=r"shape \(2, 5\)"):
        pol.step(np.zeros((3, 5)))
    with pytest.raises(ModelError, match="mask"):
        pol.reset_cars(np.ones(3, bool))
    weights = {k: v.numpy() for k, v in m.state_dict().items()}
    del weights["head.bias"]
    with pytest.raises(ModelError, match=r"head\.bias"):
        NumpyPolicy(weights, cell="gru", hidden=8, layers=1, steer_scale=STEER_SCALE)
    with pytest.raises(ModelError, match=r"rnn.weight_ih_l0. has shape \(24, 5\)"):
        NumpyPolicy(dict(m.state_dict()), cell="gru", hidden=9, layers=1, steer_scale=1.0)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("B, J, n", [(1, 1, 1), (4, 3, 8), (7, 5, 13), (9, 8, 40)])
def test_blocked_projection_equals_matmul(B, J, n, dtype, rng):
    x, w, bias = rng.normal(size=(B, n)), rng.normal(size=(J, n)), rng.normal(size=J)
    out = np.full((B, J + 3), 7.0, dtype)
    _project(x.astype(dtype), w.astype(dtype), bias.astype(dtype), out, 2)  # rows 2 … J + 1
    tol = 1e-4 if dtype == np.float32 else 1e-12  # round-off of n-term sums
    assert_allclose(out[:, 2 : J + 2], x @ w.T + bias, atol=tol)
    assert np.all(out[:, :2] == 7.0) and np.all(out[:, J + 2 :] == 7.0)  # nothing else written


def test_rational_tanh_is_float32_accurate():
    u = np.r_[np.linspace(-12.0, 12.0, 4801), -np.inf, np.inf].astype(np.float32)
    t = np.array([_tanh_f32(v) for v in u])
    assert_allclose(t, np.tanh(u.astype(np.float64)), atol=3e-7)  # ~2 float32 ulp of 1
    assert np.isnan(_tanh_f32(np.float32(np.nan)))


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("cell", ["gru", "lstm"])
def test_non_finite_features_stay_in_their_car(cell, dtype, rng):
    pol = NumpyPolicy.from_module(_module(cell, 2), dtype=dtype)
    pol.reset(3)
    x = rng.normal(size=(3, 5))
    x[1, 2] = np.nan
    a = pol.step(x)
    assert np.all(np.isnan(a[1])) and np.all(np.isfinite(a[[0, 2]]))
    pol.reset_cars(np.array([False, True, False]))  # the simulator ends that lap; state cleared
    assert np.all(np.isfinite(pol.step(rng.normal(size=(3, 5)))))


def test_numpy_policy_kernels_run_without_jit(interpreted):
    code = (
        "import numpy as np, torch; from promod.model.policy import RecurrentPolicy, NumpyPolicy\n"
        "for cell in ('gru', 'lstm'):\n"
        "    torch.manual_seed(1); m = RecurrentPolicy(3, cell=cell, hidden=4, layers=2).double()\n"
        "    x = np.random.default_rng(0).normal(size=(2, 6, 3))\n"
        "    ref = m(torch.from_numpy(x))[0].detach().numpy()\n"
        "    out = NumpyPolicy.from_module(m, dtype=np.float64).run(x)\n"
        "    assert np.abs(out - ref).max() < 1e-10, np.abs(out - ref).max()\n"
        "    out = NumpyPolicy.from_module(m, dtype=np.float32).run(x)\n"  # the rational tanh
        "    assert np.abs(out - ref).max() < 1e-5, np.abs(out - ref).max()\n"
    )
    interpreted(code)
