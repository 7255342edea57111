"""ProMoD end to end (slow: laps of the shipped model): a too fast target fails at first and
completes after adaptation; the CLI's JSON contract; drive and evaluate read the artifact."""

import json
from dataclasses import replace

import numpy as np
import pytest
from typer.testing import CliRunner

from promod.cli import app
from promod.data import Dataset
from promod.model.demonstrations import demonstrated_target
from promod.model.library import shipped_models
from promod.track import builtin
from promod.workflows.record_demos import generate_demonstrations

pytestmark = pytest.mark.slow

DT_SCALE = 0.91  # the target asks for 10 % more speed everywhere than the reference driver aimed at


@pytest.fixture(scope="module")
def fast_target(tmp_path_factory):
    if not shipped_models():
        pytest.skip("no shipped model")
    root = tmp_path_factory.mktemp("adapt_e2e")
    generate_demonstrations(root / "demos", drivers=["smooth"], tracks=["halvorsund"], laps=3, stint_laps=3)
    _, target = demonstrated_target(Dataset.open(root / "demos"), "smooth", builtin("halvorsund"))
    p = target.promp
    nb, it = p.basis.n_basis, p.var_index("dt")[0]
    mean = np.array(p.mean)
    mean[it * nb : (it + 1) * nb] *= DT_SCALE
    path = replace(target, promp=replace(p, mean=mean)).save(root / "fast.npz")
    return root, path


def test_a_too_fast_target_fails_first_and_completes_within_the_limit(fast_target):
    root, path = fast_target
    out = root / "adapted"
    res = CliRunner().invoke(
        app, ["adapt", "halvorsund", "--target", str(path), "--iterations", "10", "--out", str(out), "--json"]
    )
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout)
    assert set(data) == {
        "track",
        "iterations",
        "first_complete_iteration",
        "final_lap_time_s",
        "scaling_gain_s",
        "time_s",
    }
    its = data["iterations"]
    assert not its[0]["completed"] and its[0]["failure"] is not None
    assert data["first_complete_iteration"] is not None and 1 <= data["first_complete_iteration"] <= 9
    kinds = {o["kind"] for r in its for o in r["observations"]}
    assert "speed" in kinds and kinds <= {"line", "speed", "envelope", "scaling"}
    # promod drive and promod evaluate read the adapted target
    res = CliRunner().invoke(app, ["drive", "halvorsund", "--target", str(out), "--laps", "1", "--json"])
    assert res.exit_code == 0, res.output
    assert len(json.loads(res.stdout)["laps"]) == 1
    res = CliRunner().invoke(
        app,
        [
            "evaluate",
            "--demos",
            str(root / "demos"),
            "--tracks",
            "halvorsund",
            "--laps",
            "2",
            "--target",
            str(out),
            "--json",
        ],
    )
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["halvorsund"]["laps"] == 2


def test_adapting_a_new_circuit_starts_where_its_warm_up_left(tmp_path):
    """Without a target, adapt generalizes and warms up first (Algorithm 1's preparation), so the
    first iteration drives the share the warm-up kept, never the whole envelope."""
    if not shipped_models():
        pytest.skip("no shipped model")
    from promod.generalize import load_experience
    from promod.model.library import resolve_model

    out = tmp_path / "adapted"
    res = CliRunner().invoke(app, ["adapt", "ostravel", "--iterations", "1", "--out", str(out), "--json"])
    assert res.exit_code == 0, res.output
    start = json.loads((out / "manifest.json").read_text())["start"]
    ceiling = load_experience(resolve_model(None)).envelope_ceiling()
    assert start["kind"] == "generalize" and len(start["warmup"]) >= 2
    assert start["warmup"][0]["envelope_fraction"] < start["envelope_fraction"] <= ceiling + 1e-9
    kept = [lap for lap in start["warmup"] if lap["completed"]]
    assert any(abs(lap["envelope_fraction"] - start["envelope_fraction"]) < 1e-9 for lap in kept)
