"""`promod demos import` and `promod demos info` end to end on a synthetic log."""

import json

from data_helpers import circle_log, write_csv
from typer.testing import CliRunner

from promod.cli import app

runner = CliRunner()


def test_import_then_info(tmp_path, write_mapping):
    log = write_csv(circle_log(), tmp_path / "session.csv")
    out = tmp_path / "ds"
    res = runner.invoke(app, ["demos", "import", str(log), "--mapping", str(write_mapping()),
                              "--out", str(out), "--json"])
    assert res.exit_code == 0, res.output
    imported = json.loads(res.stdout)
    assert imported["laps"] == len(imported["lap_time_s"]) >= 2
    res = runner.invoke(app, ["demos", "info", str(out), "--json"])
    assert res.exit_code == 0, res.output
    info = json.loads(res.stdout)
    assert info["completed"] == imported["laps"]


def test_import_with_missing_channel_fails_cleanly(tmp_path, write_mapping):
    log = write_csv(circle_log(), tmp_path / "session.csv")
    res = runner.invoke(app, ["demos", "import", str(log), "--mapping",
                              str(write_mapping(speed="Speedo")), "--out", str(tmp_path / "ds")])
    assert res.exit_code == 2
    assert len(res.stderr.strip().splitlines()) == 1 and "Speedo" in res.stderr
    assert not (tmp_path / "ds").exists()
