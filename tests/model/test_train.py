"""Training the policy (a task that needs memory, split, early stopping, resume) and the bundle."""

import json

import numpy as np
import pytest
import torch
from numpy.testing import assert_allclose

from promod.errors import DataError, ModelError
from promod.model.bundle import is_bundle, load_bundle, save_bundle
from promod.model.policy import PolicyConfig
from promod.model.train import CHECKPOINT_NAME, train_policy

SMALL = {  # small and quick: 2 cores are shared
    "hidden": 16,
    "seq_len": 60,
    "burn_in": 20,
    "windows_per_epoch": None,
    "batch_size": 16,
    "lr": 1e-2,
    "threads": 1,
    "val_fraction": 0.25,
}


def memory_lap(rng, T=300):
    """Actions that are low-pass filtered (EMA, time constant 10 samples) features.

    The current features explain ≈ 19 % of the EMA's variance, so a feed-forward map cannot fit
    the actions; the recurrent state can hold the filter exactly.
    """
    x = rng.normal(size=(T, 3))
    ema, e = np.empty(T), 0.0
    for t in range(T):
        e = 0.9 * e + 0.1 * x[t, 0]
        ema[t] = e
    steer = 2.0 * np.tanh(3.0 * ema)
    throttle = np.clip(0.5 + 1.5 * ema, 0.0, 1.0)
    brake = np.clip(0.5 - 1.5 * ema, 0.0, 1.0)
    return x, np.stack([steer, throttle, brake], axis=1)


def memory_laps(seed, n=8, T=300):
    rng = np.random.default_rng(seed)
    return [(f"lap{i:02d}", *memory_lap(rng, T)) for i in range(n)]


def val_loss_of(predict, laps, cfg):
    """Loss over whole laps by an independent route (numpy), as train_policy defines it."""
    scale, w = np.array([cfg.steer_scale, 1.0, 1.0]), np.array(cfg.loss_weights.as_tuple())
    err = np.concatenate([((predict(f) - a) / scale) ** 2 @ w for _, f, a in laps])
    return err.mean() / w.sum()


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    laps = memory_laps(1)
    cfg = PolicyConfig(**SMALL, max_epochs=35, patience=35)
    result = train_policy(laps, tmp_path_factory.mktemp("run"), cfg, manifest={"dataset": "x"})
    return laps, cfg, result


def test_gru_learns_a_task_that_needs_memory(trained):
    laps, cfg, result = trained
    val = [lap for lap in laps if lap[0] in result.val_laps]
    train = [lap for lap in laps if lap[0] in result.train_laps]
    mean = np.concatenate([a for _, _, a in train]).mean(axis=0)
    X = np.concatenate([np.c_[f, np.ones(len(f))] for _, f, _ in train])
    coef = np.linalg.lstsq(X, np.concatenate([a for _, _, a in train]), rcond=None)[0]
    mean_loss = val_loss_of(lambda f: np.broadcast_to(mean, (len(f), 3)), val, cfg)
    linear_loss = val_loss_of(lambda f: np.c_[f, np.ones(len(f))] @ coef, val, cfg)
    policy = load_or_numpy(result)
    gru_loss = val_loss_of(lambda f: policy.run(f[None])[0], val, cfg)
    assert_allclose(gru_loss, result.val_loss, rtol=1e-4)  # float32 torch vs float64 numpy
    assert linear_loss > 0.6 * mean_loss  # the task defeats a feed-forward fit ...
    assert result.val_loss < 0.1 * linear_loss  # ... and the recurrent state solves it


def load_or_numpy(result):
    from promod.model.policy import NumpyPolicy

    return NumpyPolicy.from_module(result.module)


def test_split_is_by_lap_and_normalization_from_training_laps(trained):
    laps, _, result = trained
    assert set(result.train_laps).isdisjoint(result.val_laps)
    assert sorted(result.train_laps + result.val_laps) == [lap[0] for lap in laps]
    assert len(result.val_laps) == 2  # 25 % of 8
    train_x = np.concatenate([f for i, f, _ in laps if i in result.train_laps])
    assert_allclose(result.module.feature_mean.numpy(), train_x.mean(0), rtol=1e-5, atol=1e-6)
    assert_allclose(result.module.feature_std.numpy(), train_x.std(0), rtol=1e-5)
    again = train_policy(laps[::-1][:5] + laps[::-1][5:], result.checkpoint.parent, result.config)
    assert again.val_laps == result.val_laps  # resumed (finished) run, input order irrelevant


def test_early_stopping_keeps_the_best_epoch(tmp_path):
    rng = np.random.default_rng(3)
    laps = [(f"n{i}", rng.normal(size=(200, 3)), rng.uniform(0, 1, (200, 3))) for i in range(6)]
    cfg = PolicyConfig(**{**SMALL, "lr": 3e-2}, max_epochs=60, patience=3)
    seen = []
    result = train_policy(laps, tmp_path, cfg, progress=lambda *a: seen.append(a))
    val = np.array(result.curves["val_loss"])
    assert result.stopped_early and result.stop_reason == "patience" and result.epochs < 60
    assert result.epochs == result.best_epoch + cfg.patience == len(seen) == val.size
    assert val.argmin() + 1 == result.best_epoch and result.val_loss == val.min()
    assert np.all(val[result.best_epoch :] >= result.val_loss)
    val_laps = [lap for lap in laps if lap[0] in result.val_laps]
    policy = load_or_numpy(result)  # the module holds the best epoch's weights, not the last
    loss = val_loss_of(lambda f: policy.run(f[None])[0], val_laps, cfg)
    assert_allclose(loss, result.val_loss, rtol=1e-4)


class Interrupt(Exception):
    pass


@pytest.mark.parametrize("noise", [0.0, 0.5], ids=["clean", "input-noise"])
def test_resume_equals_uninterrupted_run(tmp_path, noise):
    laps = memory_laps(2, n=4, T=150)
    cfg = PolicyConfig(**{**SMALL, "windows_per_epoch": 12, "seq_len": 40}, max_epochs=3, input_noise=noise)
    whole = train_policy(laps, tmp_path / "a", cfg)

    def stop_after_two(epoch, *_):
        if epoch == 2:
            raise Interrupt

    with pytest.raises(Interrupt):
        train_policy(laps, tmp_path / "b", cfg, progress=stop_after_two)
    assert torch.load(tmp_path / "b" / CHECKPOINT_NAME, weights_only=True)["epoch"] == 2
    resumed = train_policy(laps, tmp_path / "b", cfg)
    assert resumed.curves == whole.curves  # bitwise: same windows, same optimizer state
    assert (resumed.epochs, resumed.best_epoch) == (whole.epochs, whole.best_epoch) == (3, 3)
    for (k, a), b in zip(whole.module.state_dict().items(), resumed.module.state_dict().values(), strict=True):
        assert torch.equal(a, b), k
    longer = train_policy(laps, tmp_path / "b", cfg.model_copy(update={"max_epochs": 4}))
    assert longer.epochs == 4 and longer.curves["train_loss"][:3] == whole.curves["train_loss"]
    with pytest.raises(ModelError, match=r"another config \(lr"):
        train_policy(laps, tmp_path / "b", cfg.model_copy(update={"lr": 0.1}))
    with pytest.raises(ModelError, match="other training data"):
        train_policy(laps[:3], tmp_path / "b", cfg)
    assert not [p for p in (tmp_path / "b").iterdir() if p.name != CHECKPOINT_NAME]


def test_input_noise_perturbs_training_inputs_only(tmp_path):
    """Noise on the training windows raises the training loss of the same weights' path, and
    leaves validation (whole clean laps) as the judge."""
    laps = memory_laps(3, n=8, T=150)
    cfg = PolicyConfig(**{**SMALL, "windows_per_epoch": 24, "seq_len": 40}, max_epochs=4)
    clean = train_policy(laps, tmp_path / "a", cfg)
    noisy = train_policy(laps, tmp_path / "b", cfg.model_copy(update={"input_noise": 1.0}))
    assert clean.val_laps == noisy.val_laps  # the same split
    assert noisy.curves["train_loss"][0] > clean.curves["train_loss"][0]
    assert all(np.isfinite(noisy.curves["val_loss"]))


def test_time_limit_stops_and_a_larger_one_continues(tmp_path):
    laps = memory_laps(5, n=3, T=80)
    cfg = PolicyConfig(**SMALL, max_epochs=3, time_limit_s=1e-9)
    first = train_policy(laps, tmp_path, cfg)
    assert (first.epochs, first.stop_reason, first.stopped_early) == (1, "time_limit", False)
    more = train_policy(laps, tmp_path, cfg.model_copy(update={"time_limit_s": None}))
    assert (more.epochs, more.stop_reason) == (3, "max_epochs")
    assert more.curves["train_loss"][0] == first.curves["train_loss"][0]


def test_bad_sequences_are_rejected(tmp_path):
    good = memory_laps(4, n=2, T=50)
    bad_nan = [good[0], ("x", good[1][1].copy(), good[1][2])]
    bad_nan[1][1][7, 2] = np.nan
    cases = {
        "features not finite at sample 7": bad_nan,
        "2 features, other laps have 3": [good[0], ("y", good[1][1][:, :2], good[1][2])],
        r"actions must have shape \(50, 3\)": [good[0], ("z", good[1][1], good[1][2][:, :2])],
        "not a unique str": [good[0], good[0]],
        "no demonstration laps": [],
    }
    for message, laps in cases.items():
        with pytest.raises(DataError, match=message):
            train_policy(laps, tmp_path, PolicyConfig(**SMALL))


def test_bundle_round_trip(trained, tmp_path):
    _, cfg, result = trained
    names = ("kappa_0", "n_err", "v_err")
    path = save_bundle(tmp_path / "drv", result, feature_names=names, extra={"ds": 5.0})
    bundle = load_bundle(path)
    assert bundle.config == cfg and bundle.feature_names == names and bundle.extra == {"ds": 5.0}
    assert bundle.manifest["training_data"] == {"dataset": "x"}
    assert bundle.manifest["seeds"] == {"policy": cfg.seed}
    assert bundle.manifest["training"]["val_laps"] == list(result.val_laps)
    assert bundle.curves["val_loss"] == pytest.approx(result.curves["val_loss"])
    assert (path / "curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for k, v in result.module.state_dict().items():
        assert torch.equal(bundle.torch_module().state_dict()[k], v), k
    x = np.random.default_rng(0).normal(size=(2, 20, 3))
    assert_allclose(bundle.policy().run(x), load_or_numpy(result).run(x), atol=0)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["drv"]  # no temporary left


def test_bundle_overwrite_rules(trained, tmp_path):
    _, _, result = trained
    names = ("a", "b", "c")
    path = save_bundle(tmp_path / "m", result, feature_names=names)
    with pytest.raises(ModelError, match="already exists; pass overwrite=True"):
        save_bundle(path, result, feature_names=names)
    save_bundle(path, result, feature_names=names, extra={"v": 2}, overwrite=True)
    assert load_bundle(path).extra == {"v": 2}
    other = tmp_path / "notes"
    other.mkdir()
    (other / "keep.txt").write_text("mine")
    with pytest.raises(ModelError, match="not a promod policy bundle; refusing"):
        save_bundle(other, result, feature_names=names, overwrite=True)
    assert (other / "keep.txt").read_text() == "mine" and not is_bundle(other)
    with pytest.raises(ModelError, match="3 unique feature names, got 2"):
        save_bundle(tmp_path / "n", result, feature_names=("a", "b"))
    with pytest.raises(ModelError, match=r"config\.json is not JSON-serialisable"):
        save_bundle(tmp_path / "n", result, feature_names=names, extra={"f": object()})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m", "notes"]


def _break(path, name, how):
    if how == "delete":
        (path / name).unlink()
    elif how == "garble":
        (path / name).write_bytes(b"\x00not what it should be{")
    else:
        doc = json.loads((path / name).read_text())
        doc.update(how)
        (path / name).write_text(json.dumps(doc))


@pytest.mark.parametrize(
    "name, how, message",
    [
        ("manifest.json", "delete", r"manifest\.json: missing"),
        ("manifest.json", "garble", r"manifest\.json: corrupt JSON"),
        ("manifest.json", {"format_version": 99}, "format_version 99 is not supported"),
        ("manifest.json", {"kind": "dataset"}, "not a promod policy bundle"),
        ("config.json", "garble", r"config\.json: corrupt JSON"),
        ("config.json", {"policy": {"hidden": -1}}, r"config\.json: hidden"),
        ("weights.npz", "delete", r"weights\.npz: missing"),
        ("weights.npz", "garble", r"weights\.npz: corrupt weights file"),
        ("curves.json", "delete", r"curves\.json: missing"),
    ],
)
def test_bad_bundle_raises_model_error(trained, tmp_path, name, how, message):
    path = save_bundle(tmp_path / "b", trained[2], feature_names=("a", "b", "c"))
    _break(path, name, how)
    with pytest.raises(ModelError, match=message):
        load_bundle(path)


def test_bundle_with_wrong_weights_shape(trained, tmp_path):
    path = save_bundle(tmp_path / "b", trained[2], feature_names=("a", "b", "c"))
    doc = json.loads((path / "config.json").read_text())
    doc["policy"]["hidden"] = 17
    (path / "config.json").write_text(json.dumps(doc))
    with pytest.raises(ModelError, match=r"weights\.npz: .*has shape"):
        load_bundle(path)
