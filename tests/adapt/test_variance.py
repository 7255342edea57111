"""processVariance and cond: local conditioning of the target trajectory."""

import numpy as np
from numpy.testing import assert_allclose

from promod.adapt import Observation, calc_mean_trajectory, cond
from promod.promp import Basis, ProMP


def _line_obs(tau, circuit, s, shift, std=0.05):
    n = float(tau.at(tau.n, s)) + shift
    x, y, _ = circuit.to_cartesian(np.array([s]), np.array([n]))
    return Observation("line", [s], ("x", "y"), [[x[0], y[0]]], [std**2, std**2], s)


def test_conditioning_moves_the_mean_there_and_leaves_far_corners(target, processed, tau, info, circuit):
    corner = info.corners[2]
    s0 = corner.entry_s
    obs = _line_obs(tau, circuit, s0, 1.0)
    post = cond(processed, [obs])
    after = calc_mean_trajectory(post, circuit)
    k = int(round(s0 / tau.ds)) % tau.s.size
    # the mean reaches the observation within two of its standard deviations (0.05 m), and the
    # posterior there is at least as sure as the observation
    assert np.hypot(after.x[k] - obs.y[0, 0], after.y[k] - obs.y[0, 1]) < 2 * 0.05
    assert abs(after.n[k] - (tau.n[k] + 1.0)) < 2 * 0.05
    ix = post.promp.var_index("x")[0]
    assert post.promp.marginal_cov(np.array([s0]))[0, ix, ix] <= 0.05**2
    # corners beyond the taper's reach (its bandwidth, plus three basis widths on either side:
    # the observation's basis functions and the far point's) do not move
    reach = 150.0 + 6 * target.promp.basis.width
    far = np.abs((tau.s - s0 + 0.5 * tau.length) % tau.length - 0.5 * tau.length) > reach
    assert far.sum() > 0.5 * far.size
    assert np.max(np.hypot(after.x - tau.x, after.y - tau.y)[far]) < 1e-6
    assert np.max(np.abs(after.v - tau.v)[far]) < 1e-6
    # without the mask the demonstrations' long-range correlations do move them
    raw = calc_mean_trajectory(cond(target, [obs]), circuit)
    assert np.max(np.hypot(raw.x - tau.x, raw.y - tau.y)[far]) > 1e3 * max(
        np.max(np.hypot(after.x - tau.x, after.y - tau.y)[far]), 1e-9
    )


def test_process_variance_keeps_the_diagonal_and_psd(target, processed):
    assert_allclose(np.diag(processed.promp.cov), np.diag(target.promp.cov), rtol=1e-12)
    cov = processed.promp.cov
    np.linalg.cholesky(cov + 1e-9 * np.trace(cov) / cov.shape[0] * np.eye(cov.shape[0]))  # PSD to round-off
    assert_allclose(processed.promp.mean, target.promp.mean)


def test_cheap_conditioning_form_equals_joseph(rng):
    basis = Basis.with_spacing(100.0, 10.0, periodic=True)
    d = 2 * basis.n_basis
    a = rng.standard_normal((d, d))
    prior = ProMP(basis, ("a", "b"), rng.standard_normal(d), a @ a.T / d + 0.1 * np.eye(d))
    y, r = np.array([[0.3, -0.2], [1.0, 0.5]]), np.diag([1e-2, 4e-2])
    joseph = prior.condition([12.0, 47.0], y, r)
    plain = prior.condition([12.0, 47.0], y, r, joseph=False)
    assert_allclose(plain.mean, joseph.mean, rtol=1e-10, atol=1e-12)
    assert_allclose(plain.cov, joseph.cov, rtol=1e-8, atol=1e-10)


def test_observation_round_trips_through_json():
    obs = Observation("speed", [10.0, 22.0, 34.0], ("dt",), [[0.1], [0.11], [0.12]], [1e-6], 22.0, {"corner": 3})
    back = Observation.from_json(obs.to_json())
    assert back.kind == "speed" and back.s_ref == 22.0 and back.info == {"corner": 3}
    assert_allclose(back.y, obs.y)
    assert_allclose(back.s, obs.s)


def test_keep_spread_shifts_the_distribution_without_narrowing_it(processed, tau, info, circuit):
    s0 = info.corners[1].entry_s
    obs = _line_obs(tau, circuit, s0, 0.8)
    narrowed, shifted = cond(processed, [obs]), cond(processed, [obs], keep_spread=True)
    assert_allclose(shifted.promp.mean, narrowed.promp.mean)
    assert np.array_equal(shifted.promp.cov, processed.promp.cov)
    ix = processed.promp.var_index("x")[0]
    c = lambda t: t.promp.marginal_cov(np.array([s0]))[0, ix, ix]  # noqa: E731
    assert c(narrowed) < 0.5 * c(processed) and c(shifted) == c(processed)


def test_separate_moves_only_the_variables_an_observation_is_for(processed, tau, info, circuit):
    s0 = info.corners[1].entry_s
    p = processed.promp
    nb = p.basis.n_basis
    (ix, iy), (it,) = p.var_index(("x", "y")), p.var_index(("dt",))
    block = lambda m, i: m[i * nb : (i + 1) * nb]  # noqa: E731
    joint = cond(processed, [_line_obs(tau, circuit, s0, 0.8)])
    line = cond(processed, [_line_obs(tau, circuit, s0, 0.8)], separate=True)
    assert np.max(np.abs(block(joint.promp.mean, it) - block(p.mean, it))) > 0  # the line drags the speed along
    assert np.array_equal(block(line.promp.mean, it), block(p.mean, it))
    assert_allclose(block(line.promp.mean, ix), block(joint.promp.mean, ix))
    dt = float(tau.at(tau.dt, s0))
    speed = Observation("speed", [s0], ("dt",), [[0.9 * dt]], [(0.001 * dt) ** 2], s0)
    quick = cond(processed, [speed], separate=True)
    assert np.array_equal(block(quick.promp.mean, ix), block(p.mean, ix))
    assert np.array_equal(block(quick.promp.mean, iy), block(p.mean, iy))
    after = calc_mean_trajectory(quick, circuit)
    assert abs(float(after.at(after.dt, s0)) - 0.9 * dt) < 0.02 * dt  # the speed itself moved
