"""Algorithm 1's steps: experience, variance estimation, reconstruction, the whole chain."""

import numpy as np
import pytest

from promod.errors import ModelError
from promod.generalize import (
    Experience,
    attach_experience,
    build_promp,
    estimate_variance,
    generalize_track,
    load_experience,
    reconstruct,
)
from promod.generalize.reconstruct import lines_on_grid
from promod.model.target_trajectory import TargetTrajectory
from promod.vehicle import load_preset


def _synthetic_lines(mean_line, n_laps=40, seed=0):
    """Lines around the mean line with a known dy weight covariance: larger spread in corners."""
    rng = np.random.default_rng(seed)
    k = np.abs(mean_line.kappa_at_centres())
    sigma = 0.05 + 0.4 * k / k.max()  # m per weight
    w = rng.standard_normal((n_laps, sigma.size)) * sigma + 0.3 * np.sign(mean_line.kappa_at_centres())
    dy = w @ mean_line.design.T
    x, y = reconstruct(mean_line.x, mean_line.y, mean_line.phi, dy)
    return [(x[i], y[i]) for i in range(n_laps)], sigma


@pytest.fixture(scope="module")
def own(mean_line):
    lines, sigma = _synthetic_lines(mean_line)
    return build_promp(mean_line, lines), sigma


def test_build_promp_recovers_the_offsets_it_was_given(own):
    track, sigma = own
    sd = np.sqrt(np.diag(track.cov_dy))
    # 40 laps: the sample std of each weight is within ~25 % of the true one
    assert np.median(np.abs(sd / sigma - 1.0)) < 0.15
    assert np.all(np.isfinite(track.mu_kappa)) and track.laps == 40


def test_a_known_track_presented_as_new_matches_its_own_corners_and_variance(mean_line, own):
    track, _ = own
    est = estimate_variance(mean_line, Experience("synthetic", (track,)))
    assert all(m.source_start == m.start and not m.mirrored for m in est.matches)
    assert all(m.distance == pytest.approx(0.0, abs=1e-12) for m in est.matches)
    np.testing.assert_allclose(np.diag(est.cov), np.diag(track.cov_dy), rtol=1e-9)
    np.testing.assert_allclose(est.mean_dy, track.mu_dy, atol=1e-12)


def test_the_variance_estimate_is_symmetric_positive_semidefinite(mean_line, mirrored_line, own):
    track, _ = own
    other = build_promp(mirrored_line, _synthetic_lines(mirrored_line, n_laps=6, seed=5)[0])  # rank-deficient
    exp = Experience("two", (track, other))
    for window, stride in ((180.0, 45.0), (100.0, 60.0), (60.0, 12.0)):
        cov = estimate_variance(
            mean_line, exp.without([track.name]) if window == 60.0 else exp, window_m=window, stride_m=stride
        ).cov
        np.testing.assert_array_equal(cov, cov.T)
        eig = np.linalg.eigvalsh(cov)
        assert eig.min() >= -1e-12 * eig.max()


def test_mirrored_corners_match(mirrored_line, own):
    track, _ = own
    est = estimate_variance(mirrored_line, Experience("synthetic", (track,)))
    corners = [
        m for m in est.matches if np.abs(mirrored_line.kappa_at_centres()[m.start : m.start + est.window]).max() > 0.01
    ]
    assert len(corners) >= 5
    hits = [m for m in corners if m.mirrored and abs(m.source_start - m.start) <= 1]
    assert len(hits) >= 0.9 * len(corners)
    # a right-hander there is a left-hander here: the mean offset comes back with its sign flipped
    i = np.array([m.start + est.window // 2 for m in hits]) % track.basis.n_basis
    assert np.mean(np.sign(est.mean_dy[i]) == -np.sign(track.mu_dy[i])) > 0.9


def test_reconstruction_is_the_frenet_round_trip_on_the_mean_line(mean_line):
    rng = np.random.default_rng(1)
    dy = (rng.standard_normal(mean_line.basis.n_basis) * 0.5) @ mean_line.design.T
    x, y = reconstruct(mean_line.x, mean_line.y, mean_line.phi, dy)
    xc, yc, _ = mean_line.line.to_cartesian(mean_line.s, dy)
    np.testing.assert_allclose(x, xc, atol=1e-6)
    np.testing.assert_allclose(y, yc, atol=1e-6)
    s_back, n_back = mean_line.line.to_frenet(x, y, s_hint=mean_line.s)
    length = mean_line.line.length
    ds = (np.asarray(s_back) - mean_line.s + 0.5 * length) % length - 0.5 * length
    assert np.abs(ds).max() < 1e-3
    np.testing.assert_allclose(n_back, dy, atol=1e-3)


def test_lines_on_the_circuit_grid_keep_their_offset(mean_line, circuit):
    s_grid = TargetTrajectory.grid(float(circuit.length))
    x, y, n, _ = lines_on_grid(mean_line, np.zeros((1, mean_line.s.size)), s_grid)
    band_n = np.interp(s_grid, circuit.s, mean_line.n, period=circuit.length)
    err = np.abs(n[0] - band_n)  # linear between knots vs. the band's spline: cm in the hairpin
    assert np.median(err) < 1e-3 and err.max() < 0.05


def test_generalize_track_contract(circuit, own, tmp_path):
    track, _ = own
    exp = Experience("synthetic", (track,))
    gen = generalize_track(
        circuit, exp, load_preset("av21"), samples=8, rng=np.random.default_rng(0), envelope_fraction=0.9
    )
    assert isinstance(gen.target, TargetTrajectory) and gen.target.track == circuit.name
    assert gen.line_std_m.shape == gen.target.s.shape and np.all(gen.line_std_m >= 0)
    assert gen.matches and set(gen.matches[0]) >= {"s_start_m", "s_end_m", "source_track", "source_s_m"}
    assert gen.envelope_fraction == 0.9 and gen.samples == 8
    slower = gen.with_envelope(circuit, 0.8, load_preset("av21"))
    assert slower.qss_lap_time_s > gen.qss_lap_time_s
    back = type(gen).load(gen.save(tmp_path / "gen"))
    np.testing.assert_allclose(back.target.promp.mean, gen.target.promp.mean)
    assert back.matches == gen.matches


def test_experience_round_trip_beside_a_model(own, tmp_path):
    track, _ = own
    exp = Experience("synthetic", (track,))
    model = tmp_path / "model"
    model.mkdir()
    (model / "ensemble.json").write_text('{"kind": "promod.ensemble", "members": ["a"]}')
    attach_experience(model, exp)
    back = Experience.load(model / "experience.npz")
    assert back.names == [track.name] and back.driver == "synthetic"
    np.testing.assert_allclose(back.tracks[0].w_dy, track.w_dy, atol=2e-3)
    np.testing.assert_allclose(np.diag(back.tracks[0].cov_dy), np.diag(track.cov_dy), rtol=0.02)


def test_the_shipped_model_carries_its_training_circuits_experience():
    exp = load_experience("smooth")
    assert len(exp.tracks) == 12 and exp.driver == "smooth"
    assert 0.8 < exp.envelope_ceiling() <= 1.0
    with pytest.raises(ModelError):
        exp.without(exp.names)
