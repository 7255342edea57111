"""EstimateSpeed's pace: the envelope share split between the limits, fitted on known tracks."""

import json

import numpy as np
import pytest

from promod.generalize import Experience, TrackExperience, build_promp, generalize_track, load_experience
from promod.generalize.experience import fit_pace_shape, lap_surface
from promod.generalize.speed import estimate_speed, reduced_envelope, vehicle_envelope
from promod.lapsim.qss import speed_profile
from promod.model.library import resolve_model
from promod.promp import Basis
from promod.track import builtin
from promod.vehicle import load_preset


@pytest.fixture(scope="module")
def env():
    return vehicle_envelope(load_preset("av21"))


def test_the_shape_splits_the_share_and_leaves_p_whole_at_one(env):
    whole = reduced_envelope(env, 1.0, (0.5, 1.7))
    np.testing.assert_allclose(whole.ay_max, env.ay_max)
    np.testing.assert_allclose(whole.ax_min, env.ax_min)
    one = reduced_envelope(env, 0.9)
    assert np.array_equal(reduced_envelope(env, 0.9, (1.0, 1.0)).ay_max, one.ay_max)
    split = reduced_envelope(env, 0.9, (0.5, 2.0))
    np.testing.assert_allclose(split.ax_min, env.ax_min * 0.81)
    np.testing.assert_allclose(split.ay_max, reduced_envelope(env, 0.9**0.5).ay_max)


def test_flat_out_keeps_the_cars_forward_acceleration_and_scales_the_rest(env):
    scaled = reduced_envelope(env, 0.9, (0.5, 2.0))
    flat = reduced_envelope(env, 0.9, (0.5, 2.0), flat_out=True)
    np.testing.assert_array_equal(flat.ax_max, env.ax_max)
    np.testing.assert_array_equal(flat.ax_min, scaled.ax_min)
    np.testing.assert_array_equal(flat.ay_max, scaled.ay_max)
    fast = env.ax_max > 0
    assert np.all(scaled.ax_max[fast] < env.ax_max[fast])


def test_the_generalized_target_runs_flat_out_where_the_car_accelerates(env):
    """The target's speeds come from the flat-out envelope at the share: its QSS lap is the one
    on those lines with P's forward acceleration, faster than with a share of it."""
    experience = load_experience(resolve_model(None))
    gen = generalize_track(
        builtin("fenwyck"),
        experience,
        load_preset("av21"),
        samples=4,
        rng=np.random.default_rng(0),
        envelope_fraction=0.9,
        envelope=env,
    )
    shape = experience.pace_shape
    _, flat = estimate_speed(gen.line_kappa, gen.line_step, reduced_envelope(env, 0.9, shape, flat_out=True))
    _, scaled = estimate_speed(gen.line_kappa, gen.line_step, reduced_envelope(env, 0.9, shape))
    assert gen.qss_lap_time_s == pytest.approx(float(np.median(flat)), rel=1e-9)
    assert np.all(flat < scaled)


def _known(circuit, lap_time, env):
    """A known track with nothing but its lap surface and the driver's lap time."""
    nb = 4
    basis = Basis(circuit.length, nb, circuit.length / nb, True)
    z = np.zeros(nb)
    return TrackExperience(circuit.name, basis, np.zeros((2, nb)), z, z, 0.95, lap_time, lap_surface(circuit, env))


def test_fit_pace_shape_recovers_a_drivers_split_from_lap_times_also_leaving_a_track_out(env):
    lines = [builtin(name) for name in ("halvorsund", "ironmere", "fenwyck", "corvaine")]
    ceiling, truth = 0.95, (0.6, 1.8)  # f_lat 0.970, f_long 0.912
    drv = reduced_envelope(env, ceiling, truth)
    tracks = [_known(c, speed_profile(np.asarray(c.curvature), c.ds, drv, closed=True).lap_time, env) for c in lines]
    shape, fit = fit_pace_shape(tracks, ceiling)
    assert fit["rms_pct"] < 0.02 < fit["one_share_rms_pct"] and fit["tracks"] == 4
    assert fit["lateral_share"] == pytest.approx(ceiling**0.6, abs=2e-3)
    assert fit["longitudinal_share"] == pytest.approx(ceiling**1.8, abs=5e-3)
    assert shape[0] < 1.0 < shape[1]
    # a track left out: the shape is fitted again on the others alone
    exp = Experience("synthetic", tuple(tracks), pace_shape=shape, pace_fit=fit)
    three = exp.without([lines[0].name])
    assert three.pace_fit["tracks"] == 3 and three.pace_shape == pytest.approx(shape, rel=0.05)
    assert exp.without([]) is exp
    # lap times of one share: the one share fits as well, nothing to split
    one = reduced_envelope(env, ceiling)
    tracks = [_known(c, speed_profile(np.asarray(c.curvature), c.ds, one, closed=True).lap_time, env) for c in lines]
    shape, fit = fit_pace_shape(tracks, ceiling)
    assert fit["rms_pct"] < 0.02 and shape == pytest.approx((1.0, 1.0), abs=0.05)


def _track(mean_line, seed=0):
    rng = np.random.default_rng(seed)
    dy = 0.2 * rng.standard_normal((4, mean_line.basis.n_basis)) @ mean_line.design.T
    x = mean_line.x - np.sin(mean_line.phi) * dy
    y = mean_line.y + np.cos(mean_line.phi) * dy
    return build_promp(mean_line, [(x[i], y[i]) for i in range(4)], lap_time_s=60.0, envelope=None)


def test_the_pace_shape_travels_with_experience_and_generalization(mean_line, circuit, tmp_path, env):
    exp = Experience("synthetic", (_track(mean_line),), pace_shape=(0.5, 1.7), pace_fit={"rms_pct": 0.3})
    back = Experience.load(exp.save(tmp_path / "exp.npz"))
    assert back.pace_shape == (0.5, 1.7) and back.pace_fit == {"rms_pct": 0.3}
    assert back.without(["nothing"]).pace_shape == (0.5, 1.7)
    # a file from before the pace shape: one share for all
    with np.load(tmp_path / "exp.npz") as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays.pop("meta")))
    del meta["pace_shape"], meta["pace_fit"]
    np.savez_compressed(tmp_path / "old.npz", meta=np.array(json.dumps(meta)), **arrays)
    assert Experience.load(tmp_path / "old.npz").pace_shape == (1.0, 1.0)

    params = load_preset("av21")
    kw = {"samples": 4, "envelope_fraction": 0.9, "envelope": env}
    split = generalize_track(circuit, exp, params, rng=np.random.default_rng(0), **kw)
    plain = generalize_track(circuit, Experience("synthetic", exp.tracks), params, rng=np.random.default_rng(0), **kw)
    assert split.pace_shape == (0.5, 1.7)
    assert split.qss_lap_time_s != pytest.approx(plain.qss_lap_time_s, rel=1e-4)
    again = split.with_envelope(circuit, 0.9, envelope=env)
    assert again.qss_lap_time_s == pytest.approx(split.qss_lap_time_s, rel=1e-9)
    loaded = type(split).load(split.save(tmp_path / "gen"))
    assert loaded.pace_shape == (0.5, 1.7)


def test_fit_pace_shape_measures_a_drivers_envelope_usage_from_its_speeds(mean_line, env, tmp_path):
    from promod.generalize.speed import estimate_speed, offset_geometry

    rng = np.random.default_rng(3)
    dy = 0.3 * rng.standard_normal((4, mean_line.basis.n_basis)) @ mean_line.design.T
    lines = [(mean_line.x - np.sin(mean_line.phi) * d, mean_line.y + np.cos(mean_line.phi) * d) for d in dy]
    mu_dy = build_promp(mean_line, lines).mu_dy
    ceiling, truth = 0.95, (1.2, 0.5)  # f_lat 0.940, f_long 0.975: the aimed speeds' split
    kappa, step = offset_geometry(mean_line, (mean_line.design @ mu_dy)[None])
    v, lap = estimate_speed(kappa, step, reduced_envelope(env, ceiling, truth))
    track = build_promp(mean_line, lines, lap_time_s=float(lap[0]), envelope=env, speeds=[v[0]] * 4)
    assert track.speed_surface is not None and track.lap_surface is not None
    shape, fit = fit_pace_shape([track], ceiling, method="speed")
    assert fit["method"] == "speed" and fit["rms_pct"] < fit["one_share_rms_pct"], fit
    assert fit["lateral_share"] == pytest.approx(ceiling**1.2, abs=5e-3)
    assert fit["longitudinal_share"] == pytest.approx(ceiling**0.5, abs=1e-2)
    assert shape[0] > 1.0 > shape[1]
    # the lap-time fit stays the default and needs three tracks; old tracks (no speeds) fall back
    assert fit_pace_shape([track], ceiling) == ((1.0, 1.0), {})
    old = TrackExperience(track.name, track.basis, track.w_dy, track.mu_kappa, track.s_circuit)
    assert fit_pace_shape([old], ceiling, method="speed") == ((1.0, 1.0), {})
    # the speed surface travels with the file, and a track left out is refitted by the same method
    exp = Experience("synthetic", (track, track), pace_shape=shape, pace_fit=fit)
    back = Experience.load(exp.save(tmp_path / "exp.npz"))
    np.testing.assert_allclose(back.tracks[0].speed_surface, track.speed_surface)
    assert back.pace_fit["method"] == "speed"
