"""`promod demos import` and `promod demos info` end to end on a synthetic log."""

import json

from data_helpers import circle_log, write_csv
from typer.testing import CliRunner

from promod.cli import app

runner = CliRunner()


def test_import_then_info(tmp_path, write_mapping):
    log = write_csv(circle_log(), tmp_path / "session.csv")
    out = tmp_path / "ds"
    res = runner.invoke(
        app, ["demos", "import", str(log), "--mapping", str(write_mapping()), "--out", str(out), "--json"]
    )
    assert res.exit_code == 0, res.output
    imported = json.loads(res.stdout)
    assert imported["laps"] == len(imported["lap_time_s"]) >= 2
    res = runner.invoke(app, ["demos", "info", str(out), "--json"])
    assert res.exit_code == 0, res.output
    info = json.loads(res.stdout)
    assert info["completed"] == imported["laps"]


def test_import_with_missing_channel_fails_cleanly(tmp_path, write_mapping):
    log = write_csv(circle_log(), tmp_path / "session.csv")
    res = runner.invoke(
        app,
        ["demos", "import", str(log), "--mapping", str(write_mapping(speed="Speedo")), "--out", str(tmp_path / "ds")],
    )
    assert res.exit_code == 2
    assert len(res.stderr.strip().splitlines()) == 1 and "Speedo" in res.stderr
    assert not (tmp_path / "ds").exists()


def test_generate_then_info(tmp_path):
    out = tmp_path / "demos"
    res = runner.invoke(
        app,
        [
            "demos",
            "generate",
            "--out",
            str(out),
            "--drivers",
            "smooth",
            "--tracks",
            "halvorsund",
            "--laps",
            "2",
            "--json",
        ],
    )
    assert res.exit_code == 0, res.output
    made = json.loads(res.stdout)
    assert made["laps"] == 2 and made["drivers"] == ["smooth"] and made["tracks"] == ["halvorsund"]
    info = json.loads(runner.invoke(app, ["demos", "info", str(out), "--json"]).stdout)
    assert info["laps"] == 2 and info["completed"] == made["completed"]
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["seed"] == 0 and manifest["vehicle"]["preset"] == "av21"
    res = runner.invoke(
        app, ["demos", "generate", "--out", str(out), "--drivers", "smooth", "--tracks", "halvorsund", "--laps", "2"]
    )
    assert res.exit_code == 2  # an existing dataset is never overwritten without --overwrite


def test_generate_rejects_unknown_persona(tmp_path):
    res = runner.invoke(
        app,
        [
            "demos",
            "generate",
            "--out",
            str(tmp_path / "d"),
            "--drivers",
            "nobody",
            "--tracks",
            "halvorsund",
            "--laps",
            "1",
        ],
    )
    assert res.exit_code == 2 and "nobody" in res.stderr


def test_generate_with_a_persona_file(tmp_path):
    persona = tmp_path / "varied.toml"
    persona.write_text('base = "smooth"\nentry_std = 0.4\nexit_std = 0.5\n', encoding="utf-8")
    out = tmp_path / "demos"
    res = runner.invoke(
        app,
        ["demos", "generate", "--out", str(out), "--drivers", str(persona), "--tracks", "halvorsund", "--laps", "1"],
    )
    assert res.exit_code == 0, res.output
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["drivers"] == ["varied"]  # the laps carry the file's persona name
    assert manifest["persona_files"]["varied"]["entry_std"] == 0.4
    assert manifest["persona_files"]["varied"]["grip_use"] == 0.975  # the rest is smooth's
