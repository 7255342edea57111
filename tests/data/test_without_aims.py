"""`promod demos strip-aims`: a reference driver's laps as if imported (no recorded aim)."""

import json
from dataclasses import replace

import numpy as np
from data_helpers import make_lap
from typer.testing import CliRunner

from promod.cli import app
from promod.data import Dataset, write_dataset
from promod.model.demonstrations import aim_line

runner = CliRunner()


def _aimed(lap: int):
    rec = make_lap(lap)
    t = rec.samples["t"]
    aims = {"aim_x": np.cos(t) + 0.5, "aim_y": np.sin(t), "aim_v": np.full(t.size, 26.0)}
    return replace(rec, samples={**rec.samples, **aims})


def test_strip_aims_keeps_everything_else(tmp_path):
    src = write_dataset(tmp_path / "ref", [_aimed(1), _aimed(2)], {"vehicle": {"preset": "av21"}, "seeds": [3]})
    out = tmp_path / "log"
    res = runner.invoke(app, ["demos", "strip-aims", str(src), "--out", str(out), "--json"])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert summary["laps"] == summary["completed"] == 2 and summary["aims_dropped"] == 400
    before, after = Dataset.open(src), Dataset.open(out)
    assert after.manifest["seeds"] == [3] and after.manifest["aims_dropped_from"] == str(src.resolve())
    for a, b in zip(before.laps(), after.laps(), strict=True):
        assert np.isfinite(a.aim_x).all() and not np.isfinite(b.aim_x).any() and not np.isfinite(b.aim_v).any()
        np.testing.assert_array_equal(a.x, b.x)
        np.testing.assert_array_equal(a.throttle, b.throttle)
        assert aim_line(b, None, np.linspace(0.0, 10.0, 5)) is None  # targets and features use the driven path


def test_strip_aims_refuses_an_existing_target(tmp_path):
    src = write_dataset(tmp_path / "ref", [_aimed(1)], {})
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "notes.txt").write_text("mine")
    res = runner.invoke(app, ["demos", "strip-aims", str(src), "--out", str(tmp_path / "taken")])
    assert res.exit_code == 2 and len(res.stderr.strip().splitlines()) == 1
    assert (tmp_path / "taken" / "notes.txt").read_text() == "mine"
