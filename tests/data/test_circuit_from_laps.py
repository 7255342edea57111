"""A circuit from driven laps: laps at known offsets from a known circuit, built back."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from data_helpers import one_line_error

from promod.data import Dataset, LapData, LapRecord, write_dataset
from promod.data.circuit_from_laps import LINE_MARGIN_M, circuit_from_laps, write_circuit_from_laps
from promod.lines import min_curvature_line
from promod.track import circle_circuit, load_csv, load_track, to_frenet


@pytest.fixture(scope="module")
def track():
    return load_track("halvorsund")


def line_offset(track, s):
    """The drivers' line: n(s) [m], a racing-line-like weave across the road."""
    return 2.5 * np.sin(2 * np.pi * 5 * s / track.length)


def make_laps(track, rng, k: int = 5, jitter: float = 0.3, name: str = "halvorsund", offset=None):
    """k laps from s = 0 round to s = 0 at `offset` (default line_offset) + a per-lap smooth
    offset of ±jitter."""
    offset = offset or line_offset
    laps = []
    for i in range(k):
        s = np.arange(0.0, track.length, 0.7) + rng.uniform(0.0, 0.5)
        wob = (
            jitter
            * rng.standard_normal(3)
            @ np.array([np.sin(2 * np.pi * (j + 1) * s / track.length + j) for j in range(3)])
            / np.sqrt(3)
        )
        x, y, _ = track.to_cartesian(s, offset(track, s) + wob)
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


def racing_line_laps(road, rng, k: int = 3):
    """k laps on `road`'s minimum-curvature line (promod's line margin) and the line's offsets."""
    n_line = np.asarray(min_curvature_line(road, margin=LINE_MARGIN_M).n)
    laps = make_laps(road, rng, k=k, jitter=0.1, offset=lambda c, s: np.interp(s, c.s, n_line, period=c.length))
    return laps, n_line


def test_road_centre_of_a_ring(rng):
    """On a ring the minimum-curvature line hugs the inside edge all round: the road's middle is
    then exactly known from the line and the width (R + W/2 - m), and is found again."""
    ring = circle_circuit(radius=100.0, width=12.0)
    laps, n_line = racing_line_laps(ring, rng)
    assert np.allclose(n_line, 6.0 - LINE_MARGIN_M, atol=0.05)  # the line: r = 94.75 m
    built, fig = circuit_from_laps(laps, name="ring", width_m=12.0)
    assert fig["centre_method"] == "road"
    r = np.hypot(built.x, built.y)
    assert np.sqrt(np.mean((r - 100.0) ** 2)) < 0.1
    assert fig["length_m"] == pytest.approx(2 * np.pi * 100.0, rel=1e-3)
    np.testing.assert_allclose(built.w_left + built.w_right, 12.0, atol=0.05)
    assert fig["line_offset_m"]["max"] <= 6.0 - LINE_MARGIN_M + 1e-9


def test_road_centre_from_a_racing_line(track, rng):
    """Laps on the minimum-curvature line of a road of constant width, built back with that
    width: the road's middle is found far nearer than the mean path lies to it, the length
    within 0.5 %, and the laps' line stays inside the road with the line margin."""
    width = 12.0
    half = np.full(track.n_points, width / 2)
    road = dataclasses.replace(track, w_left=half, w_right=half)
    laps, _ = racing_line_laps(road, rng)
    rms = {}
    for centre in ("mean-path", "road"):
        built, fig = circuit_from_laps(laps, name="built", width_m=width, centre=centre)
        assert fig["centre_method"] == centre
        _, n = to_frenet(road, built.x, built.y)
        rms[centre] = float(np.sqrt(np.mean(n**2)))
        length_err = fig["length_m"] / road.length - 1.0
    # measured: mean path 4.2 m rms, -1.4 % short; road 2.7 m rms, +0.07 % (where the line runs
    # free of both edges, the laps say nothing of where the middle is)
    assert rms["road"] < 0.7 * rms["mean-path"] and rms["road"] < 3.2
    assert abs(length_err) < 5e-3
    assert fig["line_offset_m"]["max"] <= width / 2 - LINE_MARGIN_M + 1e-9
    for lap in laps:
        sl, nl = to_frenet(built, lap.x, lap.y)
        wl, wr = built.widths(sl)
        assert np.all((nl < wl - 0.5) & (-nl < wr - 0.5))


def test_road_centre_does_not_depend_on_the_direction(track, rng):
    """The same laps driven backwards (points reversed) give the same road."""
    width = 12.0
    half = np.full(track.n_points, width / 2)
    laps, _ = racing_line_laps(dataclasses.replace(track, w_left=half, w_right=half), rng, k=2)
    back = [LapData(**lap.meta, samples={**lap.samples, "x": lap.x[::-1], "y": lap.y[::-1]}) for lap in laps]
    fwd, _ = circuit_from_laps(laps, width_m=width)
    rev, _ = circuit_from_laps(back, width_m=width)
    _, n = to_frenet(fwd, rev.x, rev.y)
    assert np.sqrt(np.mean(n**2)) < 0.3
    assert rev.length == pytest.approx(fwd.length, rel=1e-3)


def test_centre_defaults_and_bad_centres(track, rng):
    laps = make_laps(track, rng, k=2)
    _, fig = circuit_from_laps(laps)
    assert fig["centre_method"] == "mean-path" and fig["line_offset_m"] == {"rms": 0.0, "max": 0.0}
    _, fig = circuit_from_laps(laps, width_m=12.0, centre="mean-path")
    assert fig["centre_method"] == "mean-path"
    with one_line_error(r"centre 'road' needs the road's width; pass width_m \(--width-m\)"):
        circuit_from_laps(laps, centre="road")
    with one_line_error(r"width_m 1.2 m leaves no room for a line 0.75 m from each edge"):
        circuit_from_laps(laps, width_m=1.2)
    with one_line_error(r"centre must be one of auto, mean-path, road, got 'middle'"):
        circuit_from_laps(laps, centre="middle")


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


def test_cli_centre_option(track, rng, tmp_path):
    import json

    from typer.testing import CliRunner

    from promod.cli import app

    runner = CliRunner()
    write_dataset(tmp_path / "ds", make_laps(track, rng, k=2), {})
    base = ["track", "from-laps", str(tmp_path / "ds"), "--out", str(tmp_path / "c.csv"), "--json"]
    for extra, method in ((["--width-m", "12"], "road"), (["--width-m", "12", "--centre", "mean-path"], "mean-path")):
        res = runner.invoke(app, base + extra)
        assert res.exit_code == 0, res.output
        assert json.loads(res.stdout)["centre_method"] == method
    res = runner.invoke(app, base + ["--centre", "road"])
    assert res.exit_code == 2 and "needs the road's width" in res.output
    assert len(res.output.strip().splitlines()) == 1


@pytest.fixture(scope="module")
def spa_laps(shared_tracks, tmp_path_factory):
    """The reference driver's 3 laps of Spa (driver smooth) and Spa itself."""
    from typer.testing import CliRunner

    from promod.cli import app

    spa = next(p for p in shared_tracks if p.stem == "Spa")
    out = tmp_path_factory.mktemp("spa") / "spa"
    res = CliRunner().invoke(
        app, ["demos", "generate", "--drivers", "smooth", "--tracks", str(spa), "--laps", "3", "--out", str(out)]
    )
    assert res.exit_code == 0, res.output
    return Dataset.open(out).laps(completed=True), load_csv(spa)


@pytest.mark.slow
def test_reference_laps_on_a_shared_circuit(spa_laps):
    """The reference driver's laps on Spa, built back: the line is the laps' mean path (the
    racing line, not the circuit's centreline) within 1 m rms, its length within 0.5 %."""
    laps, true = spa_laps
    built, fig = circuit_from_laps(laps, name="built")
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


@pytest.mark.slow
def test_road_centre_on_a_shared_circuit(spa_laps):
    """The same laps with Spa's median width: the road's middle lies far nearer Spa's own
    centreline than the mean path (measured on 10 laps: 1.65 m rms against 3.22 m; length
    -0.15 % against -0.86 %), its length within 0.5 %."""
    laps, true = spa_laps
    width = float(np.median(true.w_left + true.w_right))  # 9.2 m; Spa is 8.6-13.7 m wide
    rms, length = {}, {}
    for centre in ("mean-path", "road"):
        built, fig = circuit_from_laps(laps, name="built", width_m=width, centre=centre)
        _, n = to_frenet(true, built.x, built.y)
        rms[centre], length[centre] = float(np.sqrt(np.mean(n**2))), fig["length_m"] / true.length - 1.0
    assert rms["road"] < 2.0 and rms["road"] < 0.6 * rms["mean-path"], rms
    assert abs(length["road"]) < 5e-3 and abs(length["road"]) < abs(length["mean-path"]), length
