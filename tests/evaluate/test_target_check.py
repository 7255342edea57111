"""promod target fit / check: a target fitted on some laps, scored on the laps it never saw.

The laps are synthetic: a line n(s) on a built-in circuit plus a smooth per-lap wobble drawn
from one Gaussian, so held-out laps come from the distribution the fit sees.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from promod.cli import app
from promod.data import LapRecord, write_dataset
from promod.errors import DataError, ModelError
from promod.evaluate.target_check import check_target_coverage, fit_target_file, sidecar_path
from promod.track import load_track

TRACK = "halvorsund"
runner = CliRunner()


def laps_on(circuit, rng, k: int, wobble: float = 0.4):
    out = []
    for i in range(k):
        s = np.arange(0.0, circuit.length, 1.0)
        a = wobble * rng.standard_normal(4) / 2.0
        n = 1.5 * np.sin(2 * np.pi * 4 * s / circuit.length) + sum(
            a[j] * np.sin(2 * np.pi * (j + 1) * s / circuit.length + j) for j in range(4)
        )
        x, y, _ = circuit.to_cartesian(s, n)
        v = 40.0 + rng.normal(0.0, 0.3)
        t = s / v
        out.append(
            LapRecord(
                session="s",
                driver="log",
                track=circuit.name,
                vehicle="v",
                setup_id="x",
                lap=i + 1,
                completed=True,
                lap_time=circuit.length / v,
                track_length=circuit.length,
                samples={"t": t, "s": s, "n": n, "x": x, "y": y, "vx": np.full_like(s, v)},
            )
        )
    return out


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    circuit = load_track(TRACK)
    path = tmp_path_factory.mktemp("target") / "ds"
    write_dataset(path, laps_on(circuit, np.random.default_rng(3), 16), {})
    return path


def test_fit_then_check_covers_held_out_laps(demos, tmp_path):
    fit = fit_target_file(demos, TRACK, tmp_path / "t.npz", holdout_laps=4)
    assert fit["laps_fit"] == 12 and fit["fitted_on"] == "paths"
    side = json.loads(sidecar_path(tmp_path / "t.npz").read_text())
    assert len(side["laps"]) == 12 and side["track"] == TRACK
    res = check_target_coverage(tmp_path / "t.npz", demos, holdout_laps=4)
    assert res["laps_fit"] == 12 and res["laps_held_out"] == 4 and res["points"] == "paths"
    assert res["coverage_2sigma_pct"] >= 85.0  # same distribution: ≈ 95 % expected
    # the wobble's σ: 0.4/2 per harmonic, √(Σ sin²) ≈ √2 · 0.2 ≈ 0.28 m rms over s
    assert 0.08 < res["line_std_m"]["median"] < 0.5
    assert res["line_std_m"]["p90"] >= res["line_std_m"]["median"]
    narrow = check_target_coverage(tmp_path / "t.npz", demos, holdout_laps=4, k=0.5)
    assert narrow["coverage_0.5sigma_pct"] < res["coverage_2sigma_pct"]


def test_a_lap_fitted_on_is_not_held_out(demos, tmp_path):
    fit_target_file(demos, TRACK, tmp_path / "t.npz", holdout_laps=2)
    with pytest.raises(DataError, match=r"held-out laps \[13, 14\] were fitted on; fit with --holdout-laps 4"):
        check_target_coverage(tmp_path / "t.npz", demos, holdout_laps=4)
    sidecar_path(tmp_path / "t.npz").unlink()
    with pytest.raises(ModelError, match="laps.json: missing; fit the target with `promod target fit`"):
        check_target_coverage(tmp_path / "t.npz", demos, holdout_laps=2)
    with pytest.raises(DataError, match=r"--holdout-laps must leave at least 2 to fit \(0\.\.14\)"):
        fit_target_file(demos, TRACK, tmp_path / "u.npz", holdout_laps=15)


def test_cli_json(demos, tmp_path):
    out = tmp_path / "t.npz"
    res = runner.invoke(
        app,
        ["target", "fit", "--demos", str(demos), "--track", TRACK, "--out", str(out), "--holdout-laps", "4", "--json"],
    )
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["laps_held_out"] == 4
    res = runner.invoke(app, ["target", "check", str(out), "--demos", str(demos), "--holdout-laps", "4", "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert {"coverage_2sigma_pct", "line_std_m", "laps_fit", "laps_held_out"} <= set(doc)
    res = runner.invoke(app, ["target", "check", str(out), "--demos", str(demos), "--holdout-laps", "5"])
    assert res.exit_code == 2 and "held-out laps [12] were fitted on" in res.stderr


@pytest.mark.slow
@pytest.mark.parametrize("driven", [True, False])
def test_reference_laps_held_out(tmp_path_factory, driven):
    """20 laps of the smooth reference driver, the last 5 held out: ≥ 85 % inside 2σ, fitted on
    the paths driven (as real laps) or on the aims (scored on the held-out aims)."""
    path = tmp_path_factory.getbasetemp() / "ref20"
    if not path.exists():
        res = runner.invoke(
            app, ["demos", "generate", "--drivers", "smooth", "--tracks", TRACK, "--laps", "20", "--out", str(path)]
        )
        assert res.exit_code == 0, res.output
    out = tmp_path_factory.mktemp("fit") / "t.npz"
    fit_target_file(path, TRACK, out, holdout_laps=5, driven=driven)
    res = check_target_coverage(out, path, holdout_laps=5)
    assert res["points"] == ("paths" if driven else "aims")
    assert res["coverage_2sigma_pct"] >= 85.0, res
