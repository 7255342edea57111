"""A sparse primal-dual interior-point solver for the convex QPs of the line optimisers.

The line QPs are very ill-conditioned (a fourth-difference Hessian over thousands of nodes), which
first-order methods such as ADMM (OSQP) do not resolve in thousands of iterations; Mehrotra's
predictor-corrector with sparse direct solves converges in 20-40 (`solve_qp`). A barrier weight
b > 0 gives a point on the central path, which the elastic band uses as its edge repulsion.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import scipy.sparse as sp
from scipy.linalg import LinAlgError, cho_solve_banded, cholesky_banded
from scipy.sparse.csgraph import reverse_cuthill_mckee
from scipy.sparse.linalg import splu

from promod._types import FloatArray
from promod.errors import ModelError

_FRACTION = 0.995  # of the step to the boundary of the positive orthant
_MAX_BAND = 64  # half-bandwidth up to which the Newton matrix is factored as a band


def solve_qp(
    p: sp.sparray,
    q: FloatArray,
    g: sp.sparray,
    h: FloatArray,
    *,
    x0: FloatArray | None = None,
    barrier: FloatArray | float = 0.0,
    tol: float = 1e-12,
    max_iter: int = 80,
    what: str = "QP",
) -> FloatArray:
    """Minimiser of ½ xᵀPx + qᵀx - Σ bᵢ log (G x - h)ᵢ subject to G x ≥ h.

    With b = 0 this is a QP; with b > 0 it is the point at barrier weight b on the interior-point
    method's central path (a potential infinite at the hard margin, whose force decays as
    b / distance). Mehrotra predictor-corrector (Nocedal & Wright, Numerical Optimization, 2nd
    ed., §16.6) on the normal equations (P + Gᵀ S⁻¹Z G) Δx = r, one sparse LU per iteration:
    the line QPs have condition numbers ~1e11, and this converges in 20-40 iterations regardless.
    P is symmetric positive semi-definite and P + GᵀG positive definite. The tolerance is tight
    on purpose: the line QPs are nearly flat along long straights (a straight can pivot metres at
    the cost of ~1e-6 of curvature energy), so a loose stop leaves the line there undetermined.

    Parameters
    ----------
    p : sparse, shape (N, N)
    q : ndarray, shape (N,)
    g : sparse, shape (C, N)
    h : ndarray, shape (C,)
    x0 : ndarray, shape (N,), optional
        A start; it need not be feasible.
    barrier : float or ndarray, shape (C,)
        Weights b ≥ 0 of the logarithmic barrier on each constraint.
    tol : float
        Relative tolerance on the dual and primal residuals and on the complementarity gap.

    Raises
    ------
    ModelError
        When the iteration does not converge (an infeasible or unbounded problem).
    """
    p = sp.csc_array(p)
    g = sp.csr_array(g)
    q = np.asarray(q, dtype=float)
    h = np.asarray(h, dtype=float)
    gt = sp.csr_array(g.T)
    x = np.zeros(q.size) if x0 is None else np.array(x0, dtype=float)
    m = h.size
    b = np.broadcast_to(np.asarray(barrier, dtype=float), (m,))
    barrier_on = bool(np.any(b > 0.0))
    # start: slacks and multipliers of one scale, strictly positive
    s = np.maximum(g @ x - h, 1.0)
    z = np.ones(m)
    qnorm = 1.0 + float(np.abs(q).max(initial=0.0))
    hnorm = 1.0 + float(np.abs(h).max(initial=0.0))
    reg = 1e-15 * max(float(np.abs(p.diagonal()).max(initial=0.0)), 1.0)
    newton = _NewtonMatrix(p, g, reg)
    mu_start = _mean_product(s, z)
    for _ in range(max_iter):
        r_d = p @ x + q - gt @ z  # dual residual
        r_p = g @ x - s - h  # primal residual
        mu = _mean_product(s, z)
        if not (np.isfinite(mu) and mu < 1e12 * mu_start and np.all(np.isfinite(x))):
            break  # diverging: an infeasible (or unbounded) problem
        if (
            np.abs(r_d).max() <= tol * qnorm
            and np.abs(r_p).max() <= tol * hnorm
            and np.abs(s * z - b).max() <= tol * qnorm * hnorm
        ):
            return x
        w = z / s
        try:
            solve = newton.factor(w)
        except RuntimeError as err:  # an exactly singular Newton matrix
            raise ModelError(f"{what}: singular Newton system in the QP ({err})") from err

        def direction(
            r_c: FloatArray, solve=solve, r_d=r_d, r_p=r_p, s=s, z=z
        ) -> tuple[FloatArray, FloatArray, FloatArray]:
            """Newton step (Δx, Δs, Δz) for the complementarity residual s∘z - target = r_c."""
            dx = solve(-r_d - gt @ ((r_c + z * r_p) / s))
            ds = g @ dx + r_p
            dz = -(r_c + z * ds) / s
            return dx, ds, dz

        if barrier_on:
            # path following to the barrier's central point: Newton on s∘z = max(μ/10, b)
            dx, ds, dz = direction(s * z - np.maximum(0.1 * mu, b))
        else:
            # predictor (affine scaling), then Mehrotra's centring and second-order correction
            dx, ds, dz = direction(s * z)
            a_aff = min(_max_step(s, ds), _max_step(z, dz))
            mu_aff = _mean_product(s + a_aff * ds, z + a_aff * dz)
            sigma = (mu_aff / mu) ** 3
            dx, ds, dz = direction(s * z + ds * dz - sigma * mu)
        a = min(1.0, _FRACTION * min(_max_step(s, ds), _max_step(z, dz)))  # one step: QP
        x = x + a * dx
        s = s + a * ds
        z = z + a * dz
    raise ModelError(
        f"{what}: the interior-point QP did not converge (is the problem infeasible, e.g. the "
        f"corridor empty somewhere?)"
    )


def _mean_product(u: FloatArray, v: FloatArray) -> float:
    """Mean of u∘v. Not `u @ v`: BLAS threads a dot product over ~10⁴ elements, which on a busy
    2-core machine costs milliseconds of synchronisation per call instead of microseconds."""
    return float(np.mean(u * v))


def _max_step(v: FloatArray, dv: FloatArray) -> float:
    """Largest a ≥ 0 with v + a·dv ≥ 0 (inf when dv ≥ 0)."""
    neg = dv < 0.0
    if not np.any(neg):
        return np.inf
    return float(np.min(-v[neg] / dv[neg]))


class _NewtonMatrix:
    """P + Gᵀ diag(w) G + reg·I for changing w ≥ 0, factored; fast when it is banded.

    A periodic band (the B-spline offsets of a closed line) becomes an ordinary band of about
    twice the width under the reverse Cuthill-McKee ordering; then the matrix is assembled
    straight into LAPACK's band storage (each row of G adds w_i·g_iᵀg_i) and factored by banded
    Cholesky in O(N·b²). Anything wider, or not numerically positive definite, goes to SuperLU.
    """

    def __init__(self, p: sp.csc_array, g: sp.csr_array, reg: float) -> None:
        self.p, self.g, self.gt, self.reg = p, g, sp.csr_array(g.T), reg
        n = p.shape[0]
        self.size = n
        eye = sp.identity(n, format="csc")
        pattern = sp.csr_array(abs(p) + self.gt @ abs(g) + eye)
        self.perm = reverse_cuthill_mckee(pattern, symmetric_mode=True)
        self.inv = np.empty_like(self.perm)
        self.inv[self.perm] = np.arange(n)
        coo = sp.coo_array(pattern)
        self.band = int(np.abs(self.inv[coo.row] - self.inv[coo.col]).max(initial=0))
        if self.band > _MAX_BAND:
            return
        b = self.band
        pc = sp.coo_array(p + reg * eye)
        self.p_band = np.zeros((b + 1) * n)
        i, j = self.inv[pc.row], self.inv[pc.col]
        up = i <= j
        np.add.at(self.p_band, (b + i[up] - j[up]) * n + j[up], pc.data[up])
        # every pair (a, c) of nonzeros in a row r of G: w_r·g_ra·g_rc goes to band cell (a, c)
        rows, cols, vals = [], [], []
        indptr, indices, data = g.indptr, g.indices, g.data
        counts = np.diff(indptr)
        for k in np.unique(counts):
            sel = np.flatnonzero(counts == k)
            if k == 0:
                continue
            start = indptr[sel][:, None] + np.arange(k)[None, :]
            ci, vi = self.inv[indices[start]], data[start]
            a, c = np.meshgrid(np.arange(k), np.arange(k), indexing="ij")
            ia, ic = ci[:, a.ravel()], ci[:, c.ravel()]
            keep = ia <= ic
            rows.append(np.broadcast_to(sel[:, None], ia.shape)[keep])
            cols.append(((b + ia - ic) * n + ic)[keep])
            vals.append((vi[:, a.ravel()] * vi[:, c.ravel()])[keep])
        self.pair_row = np.concatenate(rows) if rows else np.zeros(0, np.int64)
        self.pair_cell = np.concatenate(cols) if cols else np.zeros(0, np.int64)
        self.pair_val = np.concatenate(vals) if vals else np.zeros(0)

    def factor(self, w: FloatArray) -> Callable[[FloatArray], FloatArray]:
        """A solver r ↦ (P + Gᵀ diag(w) G + reg·I)⁻¹ r."""
        n, b = self.size, self.band
        if b <= _MAX_BAND:
            weights = w[self.pair_row] * self.pair_val
            ab = self.p_band + np.bincount(self.pair_cell, weights=weights, minlength=(b + 1) * n)
            try:
                chol = cholesky_banded(ab.reshape(b + 1, n), lower=False, check_finite=False)
            except LinAlgError:
                pass  # not numerically positive definite: let the LU pivot
            else:
                perm, inv = self.perm, self.inv

                def solve(r: FloatArray) -> FloatArray:
                    return cho_solve_banded((chol, False), r[perm], check_finite=False)[inv]

                return solve
        a = self.p + self.gt @ sp.diags_array(w) @ self.g + self.reg * sp.identity(n, format="csc")
        lu = splu(
            sp.csc_array(a),
            permc_spec="MMD_ATA",
            diag_pivot_thresh=0.0,
            options={"SymmetricMode": True},
        )
        return lu.solve
