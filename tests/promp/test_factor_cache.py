"""The cached factor of Σ_w: conditioning downdates it, the draws stay those of a fresh factor."""

from __future__ import annotations

import numpy as np
from numpy.testing import assert_allclose

from promod.promp import Basis, ProMP, _kernels, factor_matrix
from promod.promp._kernels import chol_downdate

L = 240.0


def tapered_promp(rng, n_basis=24, names=("x", "y", "dt")) -> ProMP:
    """A prior as feature adaptation has it: correlated variables, masked with a taper."""
    basis = Basis(L, n_basis)
    d = n_basis * len(names)
    a = rng.standard_normal((d, d)) / np.sqrt(d)
    prior = ProMP(basis, names, rng.standard_normal(d), a @ a.T + 0.05 * np.eye(d))
    return prior.masked(factor_matrix(basis, 60.0))


def fresh(p: ProMP) -> ProMP:
    """The same distribution without any cached factor."""
    return ProMP(p.basis, p.variables, p.mean, p.cov, p.ridge)


def test_conditioning_hands_on_the_factor_and_draws_do_not_change(rng):
    prior = tapered_promp(rng)
    prior.sample(1, rng=np.random.default_rng(0))  # the factor is computed by a draw
    post = prior.condition([30.0, 35.0, 40.0], rng.standard_normal((3, 3)), 0.01, joseph=False)
    post = post.condition(200.0, [0.3], 1e-3, variables="dt")  # in turn, as cond does
    post = post.condition([100.0, 110.0], rng.standard_normal((2, 2)), [0.02, 0.05], variables=("x", "y"))
    assert "_factor" in post.__dict__  # handed on, not computed
    root, is_chol = post.__dict__["_factor"]
    assert is_chol
    assert_allclose(root, np.linalg.cholesky(post.cov), rtol=0, atol=1e-12 * np.abs(root).max())
    a = post.sample(16, rng=np.random.default_rng(7))
    b = fresh(post).sample(16, rng=np.random.default_rng(7))
    assert_allclose(a, b, rtol=0, atol=1e-10 * np.abs(b).max())


def test_joseph_form_and_with_mean_keep_the_factor_too(rng):
    prior = tapered_promp(rng)
    prior.sample(1, rng=np.random.default_rng(0))
    post = prior.condition(120.0, rng.standard_normal(3), 0.01)  # joseph=True
    moved = post.with_mean(post.mean + 1.0)
    assert moved.__dict__["_factor"][0] is post.__dict__["_factor"][0]
    assert moved.cov is post.cov
    a = moved.sample(8, rng=np.random.default_rng(3))
    b = fresh(moved).sample(8, rng=np.random.default_rng(3))
    assert_allclose(a, b, rtol=0, atol=1e-10 * np.abs(b).max())


def test_nothing_is_factorized_before_a_draw(rng):
    prior = tapered_promp(rng)
    post = prior.condition(50.0, rng.standard_normal(3), 0.01, joseph=False)
    assert "_factor" not in prior.__dict__ and "_factor" not in post.__dict__
    assert "_factor" not in post.with_mean(post.mean).__dict__


def test_a_taper_at_conditioning_gets_a_fresh_factor(rng):
    prior = tapered_promp(rng)
    prior.sample(1, rng=np.random.default_rng(0))
    post = prior.condition(50.0, rng.standard_normal(3), 0.01, taper=factor_matrix(prior.basis, 30.0))
    assert "_factor" not in post.__dict__  # its prior was the masked Σ, not this one's
    a = post.sample(4, rng=np.random.default_rng(1))
    assert_allclose(a, fresh(post).sample(4, rng=np.random.default_rng(1)), rtol=0, atol=0)


def test_an_eigen_root_is_not_downdated(rng):
    basis = Basis(L, 12)
    v = rng.standard_normal((12, 4))
    singular = ProMP(basis, ("x",), np.zeros(12), v @ v.T)  # rank 4: no Cholesky factor
    singular.sample(1, rng=np.random.default_rng(0))
    assert not singular.__dict__["_factor"][1]
    post = singular.condition(10.0, [0.5], 0.1)
    assert "_factor" not in post.__dict__
    a = post.sample(4, rng=np.random.default_rng(2))
    assert_allclose(a, fresh(post).sample(4, rng=np.random.default_rng(2)), rtol=0, atol=0)


def test_downdate_kernel_against_cholesky_and_its_interpreted_twin(rng, monkeypatch):
    d, k = 30, 4
    a = rng.standard_normal((d, d))
    cov = a @ a.T + d * np.eye(d)
    v = 0.5 * rng.standard_normal((k, d))
    v[:, :7] = 0.0  # rows before `start` stay
    upper = np.ascontiguousarray(np.linalg.cholesky(cov).T)
    compiled, interpreted = upper.copy(), upper.copy()
    assert chol_downdate(compiled, v.copy(), 7)
    monkeypatch.setattr(_kernels, "_rotate", _kernels._rotate.py_func)  # all of it interpreted
    assert chol_downdate.py_func(interpreted, v.copy(), 7)
    assert_allclose(compiled, interpreted, rtol=1e-13, atol=1e-13)
    assert_allclose(compiled.T, np.linalg.cholesky(cov - v.T @ v), rtol=1e-12, atol=1e-12)
    assert_allclose(compiled[:7], upper[:7], rtol=0, atol=0)


def test_downdate_kernel_says_when_the_result_is_not_positive_definite(rng):
    upper = np.eye(5)
    assert not chol_downdate(upper, np.full((1, 5), 2.0), 0)


def test_posterior_arrays_are_read_only_and_exactly_symmetric(rng):
    prior = tapered_promp(rng)
    for joseph in (False, True):
        post = prior.condition([20.0, 90.0], rng.standard_normal((2, 2)), 0.01, variables=("x", "dt"), joseph=joseph)
        assert np.array_equal(post.cov, post.cov.T)
        assert not (post.cov.flags.writeable or post.mean.flags.writeable)
        h = prior.observation_matrix([20.0, 90.0], ("x", "dt"))
        assert_allclose(
            prior._cov_times_obs(prior.cov, [20.0, 90.0], ("x", "dt")), prior.cov @ h.T, rtol=1e-12, atol=1e-14
        )


def test_local_products_on_a_long_lap_equal_the_dense_ones(rng):
    """Far from a few points Φ is exactly 0 and the tapered Σ_w exactly 0: marginal_cov and the
    posterior skip those products, the values are the dense formulas' (bit for bit far away)."""
    basis = Basis(3000.0, 250)  # 12 m spacing: Φ is exactly 0 beyond ~460 m
    d = 2 * basis.n_basis
    a = rng.standard_normal((d, d)) / np.sqrt(d)
    prior = ProMP(basis, ("x", "y"), rng.standard_normal(d), a @ a.T + 0.05 * np.eye(d))
    prior = prior.masked(factor_matrix(basis, 150.0))
    s = np.array([1000.0, 1010.0, 1030.0])
    psi = basis.block(s, 2)  # variable-major rows
    full = psi @ prior.cov @ psi.T
    mc = prior.marginal_cov(s)
    for i in range(3):
        assert_allclose(mc[i], full[np.ix_([i, 3 + i], [i, 3 + i])], rtol=1e-12, atol=1e-14)
    post = prior.condition(s, rng.standard_normal((3, 2)), 0.01, joseph=False)
    h = prior.observation_matrix(s)
    sh = prior.cov @ h.T
    gain = np.linalg.solve(0.01 * np.eye(6) + h @ sh, sh.T).T
    dense = prior.cov - gain @ sh.T
    assert_allclose(post.cov, 0.5 * (dense + dense.T), rtol=1e-12, atol=1e-12)
    far = np.r_[0:30, 220:250]  # weights of each variable ≥ 660 m from the points
    far = np.r_[far, 250 + far]
    assert np.array_equal(post.cov[np.ix_(far, far)], prior.cov[np.ix_(far, far)])
