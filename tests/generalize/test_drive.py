"""End to end: ProMoD on a built-in circuit nobody recorded laps on, from the command line."""

import json

import pytest
from typer.testing import CliRunner

from promod.cli import app
from promod.model.ensemble import load_model
from promod.model.library import resolve_model

runner = CliRunner()


def test_promod_drives_a_circuit_without_demonstrations():
    circuit = "ostravel"  # built in, not among the shipped model's training circuits
    assert circuit not in load_model(resolve_model(None))[0].extra["tracks"]
    res = runner.invoke(app, ["drive", circuit, "--driver", "promod", "--laps", "1", "--warmup-laps", "1", "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert len(out["laps"]) == 1 and set(out["laps"][0]) == {"completed", "lap_time_s", "failure", "failure_s"}
    assert len(out["warmup"]) == 1
    assert set(out["warmup"][0]) == {"envelope_fraction", "completed", "lap_time_s"}
    assert 0.5 < out["warmup"][0]["envelope_fraction"] <= 1.0


@pytest.mark.slow  # generalize, then drive its artifact: ~8 s (the default run drives ostravel directly)
def test_generalize_writes_a_target_that_drive_reads(tmp_path):
    res = runner.invoke(app, ["generalize", "ostravel", "--out", str(tmp_path / "gen"), "--samples", "4", "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert {"track", "length_m", "samples", "windows", "line_std_m", "qss_lap_time_s", "matches", "time_s"} <= set(out)
    assert set(out["line_std_m"]) == {"median", "p90"} and out["samples"] == 4
    assert set(out["matches"][0]) >= {"s_start_m", "s_end_m", "source_track", "source_s_m"}
    assert (tmp_path / "gen" / "lines.png").is_file()
    res = runner.invoke(
        app, ["drive", "ostravel", "--driver", "promod", "--target", str(tmp_path / "gen"), "--laps", "1", "--json"]
    )
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["warmup"] == []


def test_a_missing_target_is_one_line(tmp_path):
    (tmp_path / "gen").mkdir()
    (tmp_path / "gen" / "generalization.json").write_text("{}")
    res = runner.invoke(app, ["drive", "ostravel", "--driver", "promod", "--target", str(tmp_path / "gen"), "--json"])
    assert res.exit_code == 2 and "generalization" in res.stderr
