"""End-to-end tests of the command line on small inputs."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from promod.cli import app
from promod.track import builtin_names

runner = CliRunner()


def _json(args):
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    return json.loads(res.stdout)


def _fails_cleanly(args, *needles):
    res = runner.invoke(app, args)
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, res.stderr
    assert "Traceback" not in res.output
    for needle in needles:
        assert needle in lines[0]
    return lines[0]


def test_track_list_names_every_builtin():
    rows = _json(["track", "list", "--json"])
    assert [r["name"] for r in rows] == builtin_names()
    assert len(rows) >= 12


def test_track_info_contract():
    info = _json(["track", "info", builtin_names()[0], "--json"])
    assert set(info) == {"name", "length_m", "n_points", "min_width_m", "max_width_m", "max_abs_curvature"}
    assert 3000 <= info["length_m"] <= 7000


def test_track_info_of_a_csv_uses_its_stem(tmp_path, shared_tracks):
    src = shared_tracks[0]
    dst = tmp_path / "my_circuit.csv"
    dst.write_text(src.read_text())
    assert _json(["track", "info", str(dst), "--json"])["name"] == "my_circuit"


def test_bad_csv_is_one_line_exit_2(tmp_path):
    bad = tmp_path / "broken.csv"
    bad.write_text("# x_m,y_m,w_tr_right_m,w_tr_left_m\n0,0,5,5\n1,abc,5,5\n")
    _fails_cleanly(["track", "info", str(bad)], "broken.csv")


def test_unknown_track_and_preset_fail_cleanly():
    _fails_cleanly(["track", "info", "no_such_track"], "no_such_track")
    _fails_cleanly(["vehicle", "envelope", "--preset", "no_such_car"], "no_such_car")


def test_vehicle_envelope_contract():
    env = _json(["vehicle", "envelope", "--preset", "av21", "--json"])
    assert set(env) >= {"top_speed_mps", "decel_g_at_80mps", "lat_g"}
    assert set(env["lat_g"]) == {"30", "50", "70"}
    assert 290 / 3.6 <= env["top_speed_mps"] <= 340 / 3.6


def test_laptime_contract():
    res = _json(["laptime", builtin_names()[0], "--preset", "av21", "--json"])
    assert res["line"] == "mincurv"
    assert 0 < res["v_min_mps"] < res["v_max_mps"]
    assert res["lap_time_s"] > 0


@pytest.mark.parametrize("method", ["mincurv", "elastic"])
def test_line_writes_csv(tmp_path, method):
    out = tmp_path / "line.csv"
    res = _json(["line", builtin_names()[1], "--method", method, "--out", str(out), "--json"])
    xy = np.loadtxt(out, delimiter=",")
    assert xy.shape[1] == 2 and xy.shape[0] > 1000
    length = np.sum(np.hypot(*np.diff(np.vstack([xy, xy[:1]]), axis=0).T))
    assert res["length_m"] == pytest.approx(length, rel=1e-3)
    assert res["time_s"] > 0


def test_line_rejects_unknown_method(tmp_path):
    _fails_cleanly(["line", builtin_names()[0], "--method", "spline", "--out", str(tmp_path / "x.csv")], "--method")
    assert not (tmp_path / "x.csv").exists()


def test_drive_contract():
    res = _json(["drive", builtin_names()[0], "--driver", "baseline", "--laps", "2", "--json"])
    assert len(res["laps"]) == 2
    for lap in res["laps"]:
        assert set(lap) == {"completed", "lap_time_s", "failure", "failure_s"}
    assert all(lap["completed"] for lap in res["laps"])


@pytest.mark.slow
def test_demo_writes_report_and_summary(tmp_path):
    out = tmp_path / "demo"
    res = runner.invoke(
        app, ["demo", "--out", str(out), "--track", "ostravel", "--laps", "2", "--iterations", "2", "--json"]
    )
    assert res.exit_code == 0, res.output
    summary = json.loads((out / "summary.json").read_text())
    assert json.loads(res.stdout)["story"] == summary["story"]
    assert summary["story"]["track"] == "ostravel" and summary["story"]["in_training"] is False
    assert summary["inputs"]["final_laps"] == 2 and len(summary["promod_final"]["laps_detail"]) == 2
    assert summary["reference_driver"]["laps_detail"]  # the yardstick's laps
    html = (out / "report.html").read_text()
    assert html.count("<img") >= 8 and "delta time over distance" in html and "Appendix" in html


# ---- sealed boundaries: option errors, limits, refusals before work, strict JSON ------------


@pytest.mark.parametrize(
    "args, needle",
    [
        (["drive", "halvorsund", "--laps", "x"], "--laps"),
        (["drive", "halvorsund", "--seed", "-5"], "--seed"),
        (["drive", "halvorsund", "--bogus"], "--bogus"),
        (["demos", "generate"], "--out"),
        (["track", "info"], "track"),
        (["nosuch"], "nosuch"),
    ],
)
def test_option_errors_are_one_line_exit_2(args, needle):
    line = _fails_cleanly(args, needle)
    assert line.startswith("promod: error: ") and "╭" not in line and "Usage" not in line


def test_help_still_works():
    res = runner.invoke(app, ["--help"])
    assert res.exit_code == 0 and "Usage" in res.stdout and "drive" in res.stdout
    res = runner.invoke(app, ["drive", "--help"])
    assert res.exit_code == 0 and "deterministic" in " ".join(res.stdout.split())  # --seed and baseline


def test_drive_refuses_more_laps_than_memory_allows():
    _fails_cleanly(["drive", "halvorsund", "--laps", "100000", "--json"], "--laps", "at most")


@pytest.mark.parametrize(
    "command, target",
    [
        (
            ["demos", "generate", "--drivers", "smooth", "--tracks", "halvorsund", "--laps", "50"],
            "promod.workflows.record_demos.generate_demonstrations",
        ),
        (["demos", "dagger", "--demos", "DEMOS", "--laps", "50"], "promod.workflows.dagger.generate_dagger"),
        (["demos", "import", "LOG", "--mapping", "MAP"], "promod.data.import_log"),
        (["train", "--demos", "DEMOS", "--driver", "smooth"], "promod.workflows.training.train_driver"),
    ],
)
def test_writers_refuse_an_existing_out_before_any_work(tmp_path, monkeypatch, command, target):
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")

    def no_work(*a, **k):
        raise AssertionError("work started before the --out check")

    monkeypatch.setattr(target, no_work)
    names = {"DEMOS": str(tmp_path / "demos"), "LOG": str(tmp_path / "log.csv"), "MAP": str(tmp_path / "m.toml")}
    line = _fails_cleanly([names.get(a, a) for a in command] + ["--out", str(out)], str(out), "--overwrite")
    assert "overwrite=True" not in line  # the CLI names its flag, not the library's argument
    assert (out / "keep.txt").read_text() == "mine"


def test_json_output_is_strict_with_nan(monkeypatch, capsys):
    from promod import cli

    cli._emit({"lap_time_s": float("nan"), "laps": [np.float64("inf"), 1.5], "n": np.int64(3)}, True)
    text = capsys.readouterr().out

    def reject(token):
        raise ValueError(f"non-standard JSON token {token}")

    assert json.loads(text, parse_constant=reject) == {"lap_time_s": None, "laps": [None, 1.5], "n": 3}
