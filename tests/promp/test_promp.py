"""ProMP fit, sampling and conditioning against independent numpy computations."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from promod.errors import ModelError
from promod.promp import Basis, ProMP, factor_matrix, ridge_weights

L = 120.0


def random_promp(rng, n_basis=12, n_vars=2, names=None) -> ProMP:
    """A full-rank prior with random mean and correlated covariance."""
    basis = Basis(L, n_basis)
    d = n_basis * n_vars
    a = rng.standard_normal((d, d)) / np.sqrt(d)
    names = names or ("x", "y", "dt")[:n_vars]
    return ProMP(basis, names, rng.standard_normal(d), a @ a.T + 0.05 * np.eye(d))


def information_form(prior: ProMP, h, y, r):
    """Posterior N(m, P⁻¹) with P = Σ⁻¹ + HᵀR⁻¹H, m = P⁻¹(Σ⁻¹μ + HᵀR⁻¹y): no gain matrix."""
    sinv = np.linalg.inv(prior.cov)
    p = sinv + h.T @ np.linalg.solve(r, h)
    mean = np.linalg.solve(p, sinv @ prior.mean + h.T @ np.linalg.solve(r, y))
    return mean, np.linalg.inv(p)


def h_rows(prior: ProMP, s, var_idx):
    """Observation rows built by hand from the block Ψ (variable-major rows → point-major)."""
    s = np.atleast_1d(s)
    psi = prior.basis.block(s, prior.n_vars)  # (n_vars·m, D)
    rows = [psi[v * s.size + i] for i in range(s.size) for v in var_idx]
    return np.array(rows)


# --------------------------------------------------------------------------- fit


def test_ridge_weights_reconstruct_trajectories_in_the_span(rng):
    basis = Basis(L, 10)
    s = np.linspace(0.0, L, 90, endpoint=False)
    w_true = rng.standard_normal((4, 3 * 10))
    demos = np.einsum("ij,bvj->biv", basis.at(s), w_true.reshape(4, 3, 10))
    w = ridge_weights(basis, demos, s, ridge=1e-12)
    assert w.shape == (4, 30)
    assert_allclose(w, w_true, atol=1e-6)  # recovered (well-conditioned Gram, ε tiny)
    prior = ProMP(basis, ("x", "y", "dt"), w.mean(0), np.eye(30), ridge=1e-12)
    assert_allclose(prior.trajectories(s, w), demos, atol=1e-9)


def test_ridge_weights_match_the_paper_formula(rng):
    basis = Basis(L, 8)
    s = np.linspace(0.0, L, 40, endpoint=False)
    demos = rng.standard_normal((3, 40, 2))
    psi = basis.block(s, 2)
    eps = 1e-3
    for i in range(3):
        tau = demos[i].T.reshape(-1)  # variable-major τ_i
        w = np.linalg.solve(psi.T @ psi + eps * np.eye(16), psi.T @ tau)  # Eq. (3)
        assert_allclose(ridge_weights(basis, demos, s, ridge=eps)[i], w, rtol=1e-10, atol=1e-12)


def test_fit_mean_and_shrunk_covariance(rng):
    basis = Basis(L, 6)
    s = np.linspace(0.0, L, 60, endpoint=False)
    demos = rng.standard_normal((5, 60, 2))
    p = ProMP.fit(basis, demos, s=s, variables=("x", "dt"), shrinkage=0.3, floor=1e-4)
    w = ridge_weights(basis, demos, s)
    samp = np.cov(w.T, bias=True)  # 1/N as in Eq. (5)
    expect = 0.7 * samp + 0.3 * np.diag(np.diag(samp)) + 1e-4 * np.eye(12)
    assert_allclose(p.mean, w.mean(0), rtol=1e-12)
    assert_allclose(p.cov, expect, rtol=1e-10, atol=1e-14)
    assert np.linalg.eigvalsh(p.cov).min() > 0  # rank of samp ≤ 4 < 12, still PD


def test_fit_single_demo_gets_only_the_floor(rng):
    basis = Basis(L, 6)
    s = np.linspace(0.0, L, 60, endpoint=False)
    demo = 100.0 + rng.standard_normal((1, 60, 3))
    p = ProMP.fit(basis, demo, s=s)
    assert_allclose(p.cov, np.diag(np.diag(p.cov)))
    assert np.all(np.diag(p.cov) > 0)
    assert np.all(np.diag(p.cov) < 1e-5)
    p.sample(3, rng=rng)  # Cholesky works


def test_std_and_marginal_cov_match_full_psi_sigma_psi(rng):
    prior = random_promp(rng, n_basis=9, n_vars=3)
    s = np.linspace(-10.0, 130.0, 23)
    full = prior.basis.block(s, 3) @ prior.cov @ prior.basis.block(s, 3).T
    m = s.size
    mc = prior.marginal_cov(s)
    for a in range(3):
        assert_allclose(prior.std(s)[:, a], np.sqrt(np.diag(full)[a * m : (a + 1) * m]), rtol=1e-12)
        for b in range(3):
            assert_allclose(mc[:, a, b], np.diag(full[a * m : (a + 1) * m, b * m : (b + 1) * m]), rtol=1e-10)


def test_sampling_statistics(rng):
    prior = random_promp(rng, n_basis=5, n_vars=2)
    n = 40000
    w = prior.sample(n, rng=rng)
    assert w.shape == (n, 10)
    se_mean = np.sqrt(np.diag(prior.cov) / n)
    assert np.all(np.abs(w.mean(0) - prior.mean) < 4.5 * se_mean)  # 4.5 SE over 10 entries
    sd = np.sqrt(np.diag(prior.cov))
    se_cov = np.sqrt((np.outer(sd, sd) ** 2 + prior.cov**2) / n)  # Var of a sample covariance
    assert np.all(np.abs(np.cov(w.T) - prior.cov) < 5.0 * se_cov)
    tr = prior.sample_trajectories(np.linspace(0, L, 7), 3, rng=np.random.default_rng(1))
    tr2 = prior.trajectories(np.linspace(0, L, 7), prior.sample(3, rng=np.random.default_rng(1)))
    assert tr.shape == (3, 7, 2)
    assert_allclose(tr, tr2)  # same seed, same samples


def test_promp_is_immutable(rng):
    prior = random_promp(rng)
    with pytest.raises(ValueError):
        prior.mean[0] = 1.0
    with pytest.raises(AttributeError):
        prior.mean = np.zeros(prior.dim)


# --------------------------------------------------------------------------- conditioning


def test_condition_equals_information_form(rng):
    prior = random_promp(rng, n_basis=12, n_vars=2)
    h, y, r = h_rows(prior, 37.0, (0, 1)), np.array([0.4, -1.0]), np.diag([1e-2, 4e-2])
    post = prior.condition(37.0, y, r)
    mean, cov = information_form(prior, h, y, r)
    assert_allclose(post.mean, mean, rtol=1e-9, atol=1e-12)
    assert_allclose(post.cov, cov, rtol=1e-8, atol=1e-12)
    assert_allclose(prior.observation_matrix(37.0), h)


def test_condition_on_subset_equals_joint_gaussian(rng):
    """The joint Gaussian of [w; y] = [w; Hw + e] conditioned on y, by block formulas."""
    prior = random_promp(rng, n_basis=10, n_vars=3)
    s = np.array([5.0, 61.0, 119.0])  # several points jointly, one near the seam
    h = h_rows(prior, s, (2,))
    y = np.array([0.3, -0.2, 1.0])
    r = np.diag([0.01, 0.02, 0.03])
    post = prior.condition(s, y[:, None], r, variables="dt")
    s_ww, s_wy, s_yy = prior.cov, prior.cov @ h.T, h @ prior.cov @ h.T + r
    mean = prior.mean + s_wy @ np.linalg.inv(s_yy) @ (y - h @ prior.mean)
    cov = s_ww - s_wy @ np.linalg.inv(s_yy) @ s_wy.T
    assert_allclose(post.mean, mean, rtol=1e-9, atol=1e-12)
    assert_allclose(post.cov, cov, rtol=1e-8, atol=1e-12)


def test_condition_on_two_of_three_variables_with_cov_matrix(rng):
    prior = random_promp(rng, n_basis=8, n_vars=3)
    r = np.array([[0.02, 0.005], [0.005, 0.03]])
    post = prior.condition(80.0, [1.0, 2.0], r, variables=("y", "x"))
    h = h_rows(prior, 80.0, (1, 0))
    mean, cov = information_form(prior, h, np.array([1.0, 2.0]), r)
    assert_allclose(post.mean, mean, rtol=1e-9, atol=1e-12)
    assert_allclose(post.cov, cov, rtol=1e-8, atol=1e-12)


def test_sequential_equals_joint(rng):
    prior = random_promp(rng, n_basis=12, n_vars=2)
    s = np.array([10.0, 50.0, 90.0])
    y = rng.standard_normal((3, 2))
    r = np.array([[0.05, 0.01], [0.01, 0.02]])
    joint = prior.condition(s, y, r)
    seq = prior
    for i in range(3):
        seq = seq.condition(s[i], y[i], r)
    assert_allclose(seq.mean, joint.mean, rtol=1e-8, atol=1e-10)
    assert_allclose(seq.cov, joint.cov, rtol=1e-7, atol=1e-10)


@settings(max_examples=20, deadline=None)
@given(st.floats(0.0, 2 * L), st.floats(-5.0, 5.0), st.floats(1e-3, 10.0))
def test_conditioned_mean_moves_towards_y_within_its_confidence(s0, y0, var):
    prior = random_promp(np.random.default_rng(7), n_basis=8, n_vars=2)
    post = prior.condition(s0, [y0], var, variables="y")
    before = prior.mean_trajectory([s0])[0, 1]
    after = post.mean_trajectory([s0])[0, 1]
    assert abs(after - y0) <= abs(before - y0) + 1e-12
    assert post.std([s0])[0, 1] <= min(np.sqrt(var), prior.std([s0])[0, 1]) + 1e-12


def test_exact_observation_passes_through_y(rng):
    prior = random_promp(rng, n_basis=12, n_vars=2)
    s = np.array([20.0, 70.0])
    y = np.array([[3.0, -4.0], [1.0, 2.0]])
    post = prior.condition(s, y, 1e-14)
    assert_allclose(post.mean_trajectory(s), y, atol=1e-6)
    assert np.all(post.std(s) < 1e-5)
    samples = post.sample_trajectories(s, 50, rng=rng)  # singular Σ: eigen route
    assert_allclose(samples, np.broadcast_to(y, samples.shape), atol=1e-4)


def test_taper_keeps_distant_s_still():
    """Long-range correlated prior: without a taper a far point moves as much as the near one."""
    basis = Basis(600.0, 40)
    v = np.ones(40)  # a common offset of the whole line: perfectly correlated weights
    cov = 1.0 * np.outer(v, v) + 0.01 * np.eye(40)
    prior = ProMP(basis, ("n",), np.zeros(40), cov)
    s_obs, s_far, bw = 100.0, 400.0, 60.0  # 300 m away > 2·bandwidth (chordal ≈ 165 m)
    f = factor_matrix(basis, bw)
    plain = prior.condition(s_obs, [2.0], 1e-2)
    local = prior.condition(s_obs, [2.0], 1e-2, taper=f)
    near_move = local.mean_trajectory([s_obs])[0, 0]
    far_move = abs(local.mean_trajectory([s_far])[0, 0])
    assert near_move > 1.0
    assert far_move < 0.05 * near_move
    assert abs(plain.mean_trajectory([s_far])[0, 0]) > 0.5 * plain.mean_trajectory([s_obs])[0, 0]
    # the result keeps the masked, conditioned covariance
    assert_allclose(local.cov, prior.masked(f).condition(s_obs, [2.0], 1e-2).cov, atol=1e-12)


def test_masked_cov(rng):
    prior = random_promp(rng, n_basis=12, n_vars=2)
    f = factor_matrix(prior.basis, 30.0)
    m = prior.masked(f)
    assert_allclose(np.diag(m.cov), np.diag(prior.cov))
    assert_allclose(m.cov[:12, 12:], prior.cov[:12, 12:] * f)
    assert_allclose(m.mean, prior.mean)


# --------------------------------------------------------------------------- errors


def test_bad_inputs_raise(rng):
    prior = random_promp(rng, n_basis=8, n_vars=2)
    with pytest.raises(ModelError, match="unknown variables"):
        prior.condition(1.0, [1.0], 0.1, variables="speed")
    with pytest.raises(ModelError, match="y must have shape"):
        prior.condition(1.0, [1.0, 2.0, 3.0], 0.1)
    with pytest.raises(ModelError, match="y must have shape"):
        prior.condition([1.0, 2.0], [[1.0, 2.0]], 0.1)
    with pytest.raises(ModelError, match="cov must be"):
        prior.condition(1.0, [1.0, 2.0], np.eye(3))
    with pytest.raises(ModelError, match="not positive definite"):
        prior.condition(1.0, [1.0, 2.0], [0.1, -0.1])
    with pytest.raises(ModelError, match="not symmetric"):
        prior.condition(1.0, [1.0, 2.0], [[0.1, 0.05], [0.0, 0.1]])
    with pytest.raises(ModelError, match="shape"):
        prior.condition(1.0, [1.0, 2.0], 0.1, taper=np.eye(5))
    with pytest.raises(ModelError, match="demos must have shape"):
        ProMP.fit(prior.basis, np.zeros((3, 10, 2)), s=np.arange(10.0))  # 3 variables named
    with pytest.raises(ModelError, match="n_s = len"):
        ProMP.fit(prior.basis, np.zeros((3, 10, 3)), s=np.arange(11.0))
    with pytest.raises(ModelError, match="non-finite"):
        ProMP.fit(prior.basis, np.full((3, 10, 3), np.nan), s=np.arange(10.0))
    with pytest.raises(ModelError, match="shrinkage"):
        ProMP.fit(prior.basis, np.zeros((3, 10, 3)), s=np.arange(10.0), shrinkage=2.0)
    with pytest.raises(ModelError, match="mean and cov"):
        ProMP(prior.basis, ("x",), prior.mean, prior.cov)
    with pytest.raises(ModelError, match="weights must have shape"):
        prior.trajectories([1.0], np.zeros(3))
    bad = ProMP(prior.basis, ("x", "y"), prior.mean, -np.eye(16))
    with pytest.raises(ModelError, match="not positive semi-definite"):
        bad.sample(2, rng=rng)
