"""The interior-point QP against independent solvers, on small dense and on banded problems."""

import numpy as np
import pytest
import scipy.sparse as sp
from numpy.testing import assert_allclose
from scipy.optimize import lsq_linear, minimize

from promod.errors import ModelError
from promod.lines import _qp
from promod.lines._qp import solve_qp


def _box(n):
    eye = sp.identity(n, format="csr")
    return sp.vstack([eye, -eye], format="csr")


def test_box_qp_equals_bounded_least_squares(rng):
    a = rng.normal(size=(40, 12))
    b = rng.normal(size=40) * 3.0
    lo, hi = -0.2 * np.ones(12), 0.3 * np.ones(12)
    p, q = sp.csr_array(a.T @ a), -a.T @ b  # ½|Ax - b|² = ½xᵀPx + qᵀx + const
    x = solve_qp(p, q, _box(12), np.concatenate([lo, -hi]))
    ref = lsq_linear(a, b, bounds=(lo, hi), method="bvls", tol=1e-14).x  # independent: BVLS
    assert np.sum((x <= lo + 1e-9) | (x >= hi - 1e-9)) >= 2  # some bounds are active
    assert_allclose(x, ref, atol=1e-8)  # IPM stops at a relative residual of 1e-12


def test_general_constraints_satisfy_kkt(rng):
    n, m = 8, 14
    a = rng.normal(size=(n, n))
    p = sp.csr_array(a @ a.T + 0.1 * np.eye(n))
    q = rng.normal(size=n)
    g = sp.csr_array(rng.normal(size=(m, n)))
    h = -np.abs(rng.normal(size=m))  # x = 0 is feasible
    x = solve_qp(p, q, g, h)
    # independent route: SLSQP on the same problem
    ref = minimize(
        lambda v: 0.5 * v @ (p @ v) + q @ v,
        np.zeros(n),
        jac=lambda v: p @ v + q,
        constraints=[{"type": "ineq", "fun": lambda v: g @ v - h, "jac": lambda v: g.toarray()}],
        method="SLSQP",
        options={"ftol": 1e-14, "maxiter": 500},
    ).x
    assert np.all(g @ x - h >= -1e-10)
    assert_allclose(x, ref, atol=1e-6)  # SLSQP's own accuracy


def test_barrier_point_is_the_barrier_minimiser(rng):
    n = 6
    a = rng.normal(size=(n, n))
    p = sp.csr_array(a @ a.T + np.eye(n))
    q = 3.0 * rng.normal(size=n)
    g, h = _box(n), -np.ones(2 * n)  # -1 ≤ x ≤ 1
    weight = 0.05
    x = solve_qp(p, q, g, h, barrier=weight)

    def f(v):
        slack = g @ v - h
        return 0.5 * v @ (p @ v) + q @ v - weight * np.sum(np.log(slack)) if np.all(slack > 0) else np.inf

    ref = minimize(
        f,
        np.zeros(n),
        method="Nelder-Mead",
        options={"xatol": 1e-10, "fatol": 1e-14, "maxiter": 40000, "maxfev": 40000},
    ).x
    assert np.all(np.abs(x) < 1.0)
    assert_allclose(x, ref, atol=1e-5)  # Nelder-Mead's accuracy


def _periodic_problem(rng, k=300):
    """A periodic pentadiagonal least-squares problem, like the line QPs (second differences)."""
    j = np.arange(k)
    d2 = sp.csr_array(
        (np.tile([1.0, -2.0, 1.0], k), (np.repeat(j, 3), np.stack([(j - 1) % k, j, (j + 1) % k], 1).ravel())),
        shape=(k, k),
    )
    target = np.cos(2 * np.pi * j / k * 3) * 0.01 + rng.normal(size=k) * 1e-3
    p = sp.csr_array(d2.T @ d2 + 1e-6 * sp.identity(k))
    return p, -(d2.T @ target), _box(k), np.concatenate([-np.ones(k), -0.5 * np.ones(k)])


def test_banded_and_sparse_lu_paths_agree(rng, monkeypatch):
    p, q, g, h = _periodic_problem(rng)
    banded = solve_qp(p, q, g, h)
    monkeypatch.setattr(_qp, "_MAX_BAND", -1)  # force SuperLU
    general = solve_qp(p, q, g, h)
    assert_allclose(banded, general, atol=1e-9)


def test_infeasible_problem_raises():
    g = sp.csr_array(np.array([[1.0], [-1.0]]))
    with pytest.raises(ModelError, match="did not converge.*infeasible"):
        solve_qp(sp.csr_array(np.eye(1)), np.zeros(1), g, np.array([1.0, 0.0]), max_iter=40)  # x≥1, x≤0
