"""Laps without recorded aims (a log): learnt against their own path or the track's mean line."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from promod.cli import app
from promod.data import Dataset
from promod.data.without_aims import strip_aims
from promod.errors import ConfigError
from promod.model.demonstrations import dataset_circuits, lap_sequence, track_demos
from promod.model.features import FEATURE_NAMES
from promod.workflows.record_demos import generate_demonstrations

runner = CliRunner()
TRACK = "halvorsund"


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    root = tmp_path_factory.mktemp("aimless")
    generate_demonstrations(root / "ref", drivers=["smooth"], tracks=[TRACK], laps=3, seed=4)
    strip_aims(root / "ref", root / "log")
    return root / "log"


def test_mean_line_keeps_the_laps_deviations(logs):
    ds = Dataset.open(logs)
    circuits = dataset_circuits(ds, ds.tracks)
    (own,) = track_demos(ds, "smooth", circuits)
    (mean,) = track_demos(ds, "smooth", circuits, aimless_line="mean")
    lap = ds.laps(driver="smooth", track=TRACK, completed=True)[0]
    expected, _ = lap_sequence(lap, mean.target.mean_lines(), circuits[TRACK])
    np.testing.assert_array_equal(mean.sequences[0][1], expected)
    k = FEATURE_NAMES.index("target_offset")
    off_own = np.median(np.abs(own.sequences[0][1][:, k]))
    off_mean = np.median(np.abs(mean.sequences[0][1][:, k]))
    assert off_mean > 2.0 * off_own  # against its own path a lap is always on its line
    np.testing.assert_array_equal(own.sequences[0][2], mean.sequences[0][2])  # the same labels
    with pytest.raises(ConfigError, match="aimless line 'aim'"):
        track_demos(ds, "smooth", circuits, aimless_line="aim")


def test_train_records_the_aimless_line(logs, tmp_path):
    cfg = tmp_path / "tiny.toml"
    cfg.write_text("hidden = 8\nseq_len = 60\nburn_in = 10\nwindows_per_epoch = 16\nbatch_size = 8\nthreads = 1\n")
    out = tmp_path / "m"
    args = ["train", "--demos", str(logs), "--driver", "smooth", "--out", str(out), "--config", str(cfg)]
    res = runner.invoke(app, [*args, "--max-epochs", "1", "--aimless-line", "mean", "--json"])
    assert res.exit_code == 0, res.output
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["training_data"]["aimless_line"] == "mean"
    res = runner.invoke(app, [*args, "--overwrite", "--aimless-line", "nope"])
    assert res.exit_code == 2 and "aimless line 'nope'" in res.stderr
