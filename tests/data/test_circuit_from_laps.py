"""A circuit from driven laps: laps at known offsets from a known circuit, built back."""

from __future__ import annotations

import numpy as np
import pytest
from data_helpers import one_line_error

from promod.data import Dataset, LapData, LapRecord, write_dataset
from promod.data.circuit_from_laps import circuit_from_laps, write_circuit_from_laps
from promod.track import load_csv, load_track, to_frenet


@pytest.fixture(scope="module")
def track():
    return load_track("halvorsund")


def line_offset(track, s):
    """The drivers' line: n(s) [m], a racing-line-like weave across the road."""
    return 2.5 * np.sin(2 * np.pi * 5 * s / track.length)


def make_laps(track, rng, k: int = 5, jitter: float = 0.3, name: str = "halvorsund"):
    """k laps from s = 0 round to s = 0 at line_offset + a per-lap smooth offset of ±jitter."""
    laps = []
    for i in range(k):
        s = np.arange(0.0, track.length, 0.7) + rng.uniform(0.0, 0.5)
        wob = (
            jitter
            * rng.standard_normal(3)
            @ np.array([np.sin(2 * np.pi * (j + 1) * s / track.length + j) for j in range(3)])
            / np.sqrt(3)
        )
        x, y, _ = track.to_cartesian(s, line_offset(track, s) + wob)
        t = s / 40.0
        rec = LapRecord(
            session="s",
            driver="d",
            track=name,
            vehicle="v",
            setup_id="x",
            lap=i + 1,
            completed=True,
            lap_time=track.length / 40.0,
            track_length=np.nan,
            samples={"t": t, "s": s, "x": x, "y": y},
        )
        laps.append(LapData(**rec.meta, samples=rec.samples))
    return laps


def test_mean_path_becomes_the_line(track, rng):
    laps = make_laps(track, rng)
    built, fig = circuit_from_laps(laps, name="built")
    s, n = to_frenet(track, built.x, built.y)
    # the mean of the laps: the weave plus the laps' mean wobble (≤ 0.3 m/√5 ≈ 0.13 m rms)
    err = n - line_offset(track, s)
    assert np.sqrt(np.mean(err**2)) < 0.2 and np.max(np.abs(err)) < 0.5
    # length: the weave's own length, within the smoother's reach
    ss = np.linspace(0.0, track.length, 20001)
    xs, ys, _ = track.to_cartesian(ss, line_offset(track, ss))
    weave = np.sum(np.hypot(np.diff(xs), np.diff(ys)))
    assert fig["length_m"] == pytest.approx(weave, rel=2e-3)
    assert fig["laps_used"] == 5 and fig["n_points"] == built.n_points
    assert 0.1 < fig["line_spread_m"] < 0.4  # per-lap wobbles of 0.3 m rms
    # s = 0 where the laps start, and the laps' direction
    assert np.hypot(built.x[0] - laps[0].x[0], built.y[0] - laps[0].y[0]) < 1.5
    assert np.hypot(built.x[1] - laps[0].x[2], built.y[1] - laps[0].y[2]) < 1.5
    # the estimated width holds every lap with the margin to spare
    for lap in laps:
        sl, nl = to_frenet(built, lap.x, lap.y)
        wl, wr = built.widths(sl)
        assert np.all((nl < wl - 1.0) & (-nl < wr - 1.0))


def test_given_width_and_csv_round_trip(track, rng, tmp_path):
    laps = make_laps(track, rng, k=3)
    write_dataset(tmp_path / "ds", laps, {})
    out = write_circuit_from_laps(tmp_path / "ds", tmp_path / "built.csv", width_m=12.0)
    assert out["track"] == "halvorsund" and out["laps_used"] == 3
    loaded = load_csv(tmp_path / "built.csv")  # every command reads it
    assert loaded.name == "built"
    assert loaded.length == pytest.approx(out["length_m"], rel=1e-3)
    np.testing.assert_allclose(loaded.w_left + loaded.w_right, 12.0, atol=0.05)
    assert not any(p.name.endswith(".tmp") for p in tmp_path.iterdir())


def test_bad_input(track, rng, tmp_path):
    with one_line_error("no laps given"):
        circuit_from_laps([])
    lap = make_laps(track, rng, k=1)[0]
    half = LapData(**lap.meta, samples={k: v[: v.size // 2] for k, v in lap.samples.items()})
    with one_line_error(r"lap 1 of 'd'/'halvorsund' ends \d+ m from where it starts"):
        circuit_from_laps([half])
    two = make_laps(track, rng, k=1) + make_laps(track, rng, k=1, name="other")
    write_dataset(tmp_path / "ds", two, {})
    with one_line_error(r"holds laps of 2 circuits \(halvorsund, other\); choose one with --track"):
        write_circuit_from_laps(tmp_path / "ds", tmp_path / "c.csv")
    with one_line_error(r"no laps on 'nowhere'"):
        write_circuit_from_laps(tmp_path / "ds", tmp_path / "c.csv", track="nowhere")
    assert Dataset.open(tmp_path / "ds").tracks == ["halvorsund", "other"]


def test_cli_from_laps_then_laptime_on_it(track, rng, tmp_path):
    import json

    from typer.testing import CliRunner

    from promod.cli import app

    runner = CliRunner()
    write_dataset(tmp_path / "ds", make_laps(track, rng, k=3), {})
    out = tmp_path / "built.csv"
    res = runner.invoke(app, ["track", "from-laps", str(tmp_path / "ds"), "--out", str(out), "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert {"length_m", "n_points", "laps_used", "line_spread_m"} <= set(doc) and doc["laps_used"] == 3
    res = runner.invoke(app, ["laptime", str(out), "--method", "centreline", "--json"])
    assert res.exit_code == 0, res.output
    lap = json.loads(res.stdout)
    assert lap["line"] == "centreline" and lap["line_length_m"] == pytest.approx(doc["length_m"], rel=2e-3)


@pytest.mark.slow
def test_reference_laps_on_a_shared_circuit(shared_tracks, tmp_path):
    """The reference driver's laps on Spa, built back: the line is the laps' mean path (the
    racing line, not the circuit's centreline) within 1 m rms, its length within 0.5 %."""
    from typer.testing import CliRunner

    from promod.cli import app

    spa = next(p for p in shared_tracks if p.stem == "Spa")
    res = CliRunner().invoke(
        app,
        [
            "demos",
            "generate",
            "--drivers",
            "smooth",
            "--tracks",
            str(spa),
            "--laps",
            "3",
            "--out",
            str(tmp_path / "spa"),
        ],
    )
    assert res.exit_code == 0, res.output
    laps = Dataset.open(tmp_path / "spa").laps(completed=True)
    built, fig = circuit_from_laps(laps, name="built")
    true = load_csv(spa)
    n_mean = np.mean(
        [np.interp(true.s, np.sort(lap.s), lap.n[np.argsort(lap.s)], period=true.length) for lap in laps], axis=0
    )
    s, n = to_frenet(true, built.x, built.y)
    err = n - np.interp(s, true.s, n_mean, period=true.length)
    assert np.sqrt(np.mean(err**2)) < 1.0
    px, py, _ = true.to_cartesian(true.s, n_mean)
    mean_len = np.sum(np.hypot(np.diff(np.r_[px, px[0]]), np.diff(np.r_[py, py[0]])))
    assert fig["length_m"] == pytest.approx(mean_len, rel=5e-3)
    assert fig["length_m"] < true.length  # the racing line cuts the corners of the centreline
