"""Probabilistic movement primitive over track distance: fit, sample, condition.

Each demonstration τ_i (n_vars variables over s) is projected onto weights w_i by ridge regression
(Eq. (3)); a Gaussian N(μ_w, Σ_w) over the weights (Eq. (4)–(5)) describes the driver's lines,
sampled by τ* = Ψ w* (Eq. (6)) and moved by Gaussian conditioning on an observation (Eq. (10)–(12),
Paraschos et al. 2018 §2.2), optionally with a masked covariance (Eq. (13), `promp.taper`).
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.linalg as sla

from promod._types import FloatArray
from promod.errors import ModelError
from promod.promp._kernels import chol_downdate
from promod.promp.basis import Basis
from promod.promp.taper import mask_covariance

__all__ = ["ProMP", "ridge_weights"]

DEFAULT_SHRINKAGE = 0.1
FLOOR_REL = 1e-6  # default variance floor: this share of the variable's mean sample variance …
FLOOR_ABS = 1e-10  # … or, without any spread (N = 1), this share of 1 + its mean square weight
PSD_TOL = 1e-9  # eigenvalues above -PSD_TOL·max|λ| count as round-off of a PSD matrix


def ridge_weights(basis: Basis, demos: FloatArray, s: FloatArray, *, ridge: float = 1e-6) -> FloatArray:
    """Ridge-regression weights of each demonstration (Eq. (3)).

    w_i = (ΨᵀΨ + εI)⁻¹ Ψᵀ τ_i. Ψ is block-diagonal with equal blocks Φ, so this is one Cholesky
    factorization of ΦᵀΦ + εI (n_basis × n_basis) solved for every demonstration and variable.

    Parameters
    ----------
    basis : Basis
    demos : ndarray, shape (N, n_s, n_vars)
        N demonstrations, each n_vars variables at the n_s points `s`.
    s : ndarray, shape (n_s,), m
    ridge : float
        Regularization ε ≥ 0 (absolute, in the units of ΦᵀΦ, whose diagonal is about the number
        of grid points per basis function).

    Returns
    -------
    ndarray, shape (N, n_vars·n_basis)
        Weights, variable-major (all weights of variable 0, then variable 1, …).
    """
    demos = np.asarray(demos, dtype=float)
    s = np.atleast_1d(np.asarray(s, dtype=float))
    if demos.ndim != 3 or demos.shape[1] != s.shape[0] or s.ndim != 1:
        raise ModelError(
            f"ridge weights: demos must have shape (N, n_s, n_vars) with n_s = len(s) = {s.shape[0]}, got {demos.shape}"
        )
    if demos.shape[0] < 1:
        raise ModelError("ridge weights: no demonstrations")
    if not np.all(np.isfinite(demos)):
        raise ModelError("ridge weights: demos have non-finite values; drop or fill them first")
    if not (np.isfinite(ridge) and ridge >= 0):
        raise ModelError(f"ridge weights: ridge must be ≥ 0, got {ridge}")
    phi = basis.at(s)
    gram = phi.T @ phi + ridge * np.eye(basis.n_basis)
    try:
        factor = sla.cho_factor(gram, lower=True)
    except np.linalg.LinAlgError as exc:
        raise ModelError(
            f"ridge weights: ΦᵀΦ + εI is singular ({s.shape[0]} points for {basis.n_basis} basis "
            "functions); sample s more densely over the whole interval or raise ridge"
        ) from exc
    n, n_s, n_vars = demos.shape
    rhs = phi.T @ demos.transpose(1, 0, 2).reshape(n_s, n * n_vars)  # Φᵀτ for all at once
    w = sla.cho_solve(factor, rhs)  # Eq. (3), (n_basis, N·n_vars)
    return w.reshape(basis.n_basis, n, n_vars).transpose(1, 2, 0).reshape(n, n_vars * basis.n_basis)


@dataclass(frozen=True, eq=False)
class ProMP:
    """A Gaussian N(μ_w, Σ_w) over basis weights of n_vars trajectory variables.

    Weights are variable-major: w = [w_v0 (n_basis), w_v1 (n_basis), …], so Σ_w is an
    n_vars × n_vars grid of n_basis × n_basis blocks (the paper's Σ_xx, Σ_xy, …). Instances are
    immutable (arrays read-only); `condition` and `masked` return new ones.

    Attributes
    ----------
    basis : Basis
    variables : tuple of str
        Names of the trajectory variables, e.g. ("x", "y", "dt").
    mean : ndarray, shape (D,)
        μ_w, D = n_vars·n_basis.
    cov : ndarray, shape (D, D)
        Σ_w, symmetric positive semi-definite.
    ridge : float
        ε of Eq. (3), reused by `weights`.
    """

    basis: Basis
    variables: tuple[str, ...]
    mean: FloatArray
    cov: FloatArray
    ridge: float = 1e-6

    def __post_init__(self) -> None:
        variables = tuple(str(v) for v in self.variables)
        if not variables or len(set(variables)) != len(variables):
            raise ModelError(f"ProMP: variables must be distinct names, got {self.variables}")
        d = len(variables) * self.basis.n_basis
        mean = np.array(self.mean, dtype=float)
        cov = np.array(self.cov, dtype=float)
        if mean.shape != (d,) or cov.shape != (d, d):
            raise ModelError(
                f"ProMP: mean and cov must have shapes ({d},) and ({d}, {d}) for "
                f"{len(variables)} variables × {self.basis.n_basis} basis functions, got "
                f"{mean.shape} and {cov.shape}"
            )
        if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(cov))):
            raise ModelError("ProMP: mean or cov has non-finite values")
        cov = 0.5 * (cov + cov.T)
        mean.setflags(write=False)
        cov.setflags(write=False)
        object.__setattr__(self, "variables", variables)
        object.__setattr__(self, "mean", mean)
        object.__setattr__(self, "cov", cov)
        object.__setattr__(self, "ridge", float(self.ridge))

    # ----------------------------------------------------------------------------- fitting

    @classmethod
    def fit(
        cls,
        basis: Basis,
        demos: FloatArray,
        *,
        s: FloatArray,
        variables: Sequence[str] = ("x", "y", "dt"),
        ridge: float = 1e-6,
        shrinkage: float = DEFAULT_SHRINKAGE,
        floor: float | Sequence[float] | None = None,
    ) -> ProMP:
        """Fit the weight distribution to demonstrations (Eq. (3)–(5)).

        The sample covariance S (1/N, Eq. (5)) of N weight vectors has rank ≤ N-1, so it is
        shrunk towards its diagonal, Σ_w = (1-λ)·S + λ·diag(S), and a variance floor is added
        to the diagonal so that Σ_w is positive definite (for N = 1 only the floor remains).

        Parameters
        ----------
        basis : Basis
        demos : ndarray, shape (N, n_s, n_vars)
            Demonstrations at `s`; N ≥ 1.
        s : ndarray, shape (n_s,), m
        variables : sequence of str, length n_vars
        ridge : float
            ε of Eq. (3).
        shrinkage : float
            λ in [0, 1].
        floor : float or sequence of n_vars floats, optional
            Weight variance added to the diagonal, per variable [unit²]. Default: 1e-6 of the
            variable's mean sample variance of its weights or, where that is 0 (N = 1),
            1e-10·(1 + mean square weight).

        Returns
        -------
        ProMP
        """
        variables = tuple(variables)
        demos = np.asarray(demos, dtype=float)
        if demos.ndim != 3 or demos.shape[2] != len(variables):
            raise ModelError(
                f"ProMP.fit: demos must have shape (N, n_s, {len(variables)}) for variables "
                f"{variables}, got {demos.shape}"
            )
        if not (0.0 <= shrinkage <= 1.0):
            raise ModelError(f"ProMP.fit: shrinkage must be in [0, 1], got {shrinkage}")
        w = ridge_weights(basis, demos, s, ridge=ridge)
        n, nb, nv = w.shape[0], basis.n_basis, len(variables)
        mean = w.mean(axis=0)  # Eq. (4)
        dev = w - mean
        sample = dev.T @ dev / n  # Eq. (5), 1/N as in the paper
        cov = (1.0 - shrinkage) * sample
        cov[np.diag_indices_from(cov)] += shrinkage * np.diag(sample)
        cov[np.diag_indices_from(cov)] += np.repeat(_floor(floor, sample, w, nv, nb), nb)
        return cls(basis, variables, mean, cov, ridge)

    def weights(self, demos: FloatArray, s: FloatArray) -> FloatArray:
        """Each demonstration's own ridge weights (Eq. (3)) in this ProMP's basis.

        Parameters
        ----------
        demos : ndarray, shape (N, n_s, n_vars) or (n_s, n_vars)
        s : ndarray, shape (n_s,), m

        Returns
        -------
        ndarray, shape (N, D) (N = 1 for a single demonstration)
        """
        demos = np.asarray(demos, dtype=float)
        if demos.ndim == 2:
            demos = demos[None]
        if demos.ndim != 3 or demos.shape[2] != self.n_vars:
            raise ModelError(f"ProMP.weights: demos must have shape (N, n_s, {self.n_vars}), got {demos.shape}")
        return ridge_weights(self.basis, demos, s, ridge=self.ridge)

    # ----------------------------------------------------------------------------- shape

    @property
    def n_vars(self) -> int:
        """Number of trajectory variables."""
        return len(self.variables)

    @property
    def dim(self) -> int:
        """Weight dimension D = n_vars·n_basis."""
        return self.n_vars * self.basis.n_basis

    def var_index(self, variables: str | Sequence[str] | None = None) -> tuple[int, ...]:
        """Positions of the named variables (all when None); ModelError for an unknown name."""
        if variables is None:
            return tuple(range(self.n_vars))
        names = (variables,) if isinstance(variables, str) else tuple(variables)
        if not names:
            raise ModelError("ProMP: empty variable selection")
        unknown = [v for v in names if v not in self.variables]
        if unknown:
            raise ModelError(f"ProMP: unknown variables {unknown}; known: {self.variables}")
        if len(set(names)) != len(names):
            raise ModelError(f"ProMP: variables repeated in {names}")
        return tuple(self.variables.index(v) for v in names)

    # ----------------------------------------------------------------------------- trajectories

    def trajectories(self, s: FloatArray, weights: FloatArray) -> FloatArray:
        """τ = Ψ_s w for each weight vector (Eq. (6)).

        Parameters
        ----------
        s : ndarray, shape (n_s,), m
        weights : ndarray, shape (size, D) or (D,)

        Returns
        -------
        ndarray, shape (size, n_s, n_vars) (size = 1 for a single weight vector)
        """
        w = np.asarray(weights, dtype=float)
        if w.ndim == 1:
            w = w[None]
        if w.ndim != 2 or w.shape[1] != self.dim:
            raise ModelError(f"ProMP.trajectories: weights must have shape (size, {self.dim}), got {w.shape}")
        phi = self.basis.at(s)
        wv = w.reshape(w.shape[0], self.n_vars, self.basis.n_basis)
        return np.einsum("ij,bvj->biv", phi, wv)  # Eq. (6)

    def mean_trajectory(self, s: FloatArray) -> FloatArray:
        """Mean trajectory Ψ_s μ_w, shape (n_s, n_vars)."""
        return self.trajectories(s, self.mean)[0]

    def marginal_cov(self, s: FloatArray) -> FloatArray:
        """Covariance between the variables at each s: n_vars × n_vars diagonal blocks of Ψ Σ Ψᵀ.

        Computed per point, without the n_s × n_s matrix, and only over the basis functions
        that are not exactly 0 at any of the points (all of them on a whole lap, a few near a
        handful of points).

        Returns
        -------
        ndarray, shape (n_s, n_vars, n_vars), variable units products
        """
        phi = self.basis.at(s)
        nv, nb = self.n_vars, self.basis.n_basis
        blocks = self.cov.reshape(nv, nb, nv, nb)
        cols = _support(phi)
        if cols.size < nb:
            phi, blocks = phi[:, cols], blocks[:, cols][:, :, :, cols]
        tmp = np.tensordot(phi, blocks, axes=([1], [1]))  # (n_s, nv, nv, nb): Φ Σ_ab
        return np.einsum("iabk,ik->iab", tmp, phi)

    def std(self, s: FloatArray) -> FloatArray:
        """Standard deviation of each variable at each s, shape (n_s, n_vars)."""
        phi = self.basis.at(s)
        nv, nb = self.n_vars, self.basis.n_basis
        out = np.empty((phi.shape[0], nv))
        for v in range(nv):
            block = self.cov[v * nb : (v + 1) * nb, v * nb : (v + 1) * nb]
            out[:, v] = np.einsum("ij,ij->i", phi @ block, phi)
        return np.sqrt(np.clip(out, 0.0, None))

    # ----------------------------------------------------------------------------- sampling

    def sample(self, size: int, *, rng: np.random.Generator) -> FloatArray:
        """Weight vectors w* ~ N(μ_w, Σ_w).

        Uses the Cholesky factor of Σ_w, or, for a singular (PSD) Σ_w such as one conditioned
        on an exact observation, its eigen-decomposition with round-off negatives set to 0.

        Returns
        -------
        ndarray, shape (size, D)
        """
        if int(size) != size or size < 0:
            raise ModelError(f"ProMP.sample: size must be a non-negative integer, got {size}")
        z = rng.standard_normal((int(size), self.dim))
        return self.mean + z @ self._root.T

    @property
    def _root(self) -> FloatArray:
        """A square root A of Σ_w (A Aᵀ = Σ_w), see `_factor`."""
        return self._factor[0]

    @cached_property
    def _factor(self) -> tuple[FloatArray, bool]:
        """(A, is_cholesky): a square root of Σ_w, computed once (Σ_w never changes): a closed
        loop that draws a line per car and lap would otherwise factor a ~1000×1000 matrix at
        every start line. `condition` hands its posterior the downdated factor when this one is
        a Cholesky factor and was computed already, and `with_mean` hands it on unchanged."""
        return _sqrt_psd(self.cov, "ProMP.sample")

    @classmethod
    def _own(cls, basis: Basis, variables: tuple[str, ...], mean: FloatArray, cov: FloatArray, ridge: float) -> ProMP:
        """A ProMP on arrays this module just made (finite, cov exactly symmetric): taken as
        they are, made read-only, without __post_init__'s copies."""
        out = object.__new__(cls)
        mean.setflags(write=False)
        cov.setflags(write=False)
        for name, value in (("basis", basis), ("variables", variables), ("mean", mean), ("cov", cov)):
            object.__setattr__(out, name, value)
        object.__setattr__(out, "ridge", ridge)
        return out

    def _cov_times_obs(
        self, cov: FloatArray, s: FloatArray | float, variables: str | Sequence[str] | None
    ) -> FloatArray:
        """Σ Ψ_{s'} (D, m·q, point-major columns, as `observation_matrix`ᵀ) from the blocks of Σ
        that Ψ_{s'} does not zero: Σ[:, block v] Φ_{s'}ᵀ per observed variable v (1/n_vars of
        the flops of the dense product)."""
        idx = self.var_index(variables)
        phi = self.basis.at(s)
        nb = self.basis.n_basis
        cols = _support(phi)  # the other basis functions are exactly 0 at every s'
        out = np.empty((self.dim, phi.shape[0], len(idx)))
        for a, v in enumerate(idx):
            out[:, :, a] = cov[:, v * nb + cols] @ phi[:, cols].T
        return out.reshape(self.dim, phi.shape[0] * len(idx))

    def with_mean(self, mean: FloatArray) -> ProMP:
        """This ProMP with another mean μ_w and the same Σ_w: the read-only array itself and its
        factor, if computed (no copy, no new factorization)."""
        mean = np.array(mean, dtype=float)
        if mean.shape != (self.dim,) or not np.all(np.isfinite(mean)):
            raise ModelError(f"ProMP.with_mean: mean must have shape ({self.dim},) and be finite, got {mean.shape}")
        mean.setflags(write=False)
        out = copy.copy(self)  # the fields and the cached factor, shared
        object.__setattr__(out, "mean", mean)
        return out

    def sample_trajectories(self, s: FloatArray, size: int, *, rng: np.random.Generator) -> FloatArray:
        """Sampled trajectories Ψ_s w*, shape (size, n_s, n_vars) (Eq. (6))."""
        return self.trajectories(s, self.sample(size, rng=rng))

    # ----------------------------------------------------------------------------- conditioning

    def observation_matrix(self, s: FloatArray | float, variables: str | Sequence[str] | None = None) -> FloatArray:
        """Ψ_{s'}ᵀ: maps weights to the selected variables at the points s'.

        Rows are point-major: (point 0, variable 0), (point 0, variable 1), …, (point 1, …).

        Returns
        -------
        ndarray, shape (m·q, D) for m points and q selected variables
        """
        idx = self.var_index(variables)
        phi = self.basis.at(s)
        m, nb, q = phi.shape[0], self.basis.n_basis, len(idx)
        h = np.zeros((m, q, self.dim))
        for a, v in enumerate(idx):
            h[:, a, v * nb : (v + 1) * nb] = phi
        return h.reshape(m * q, self.dim)

    def masked(self, factor: FloatArray) -> ProMP:
        """This ProMP with Σ_w masked block-wise by the factor matrix F_k (Eq. (13))."""
        cov = mask_covariance(self.cov, factor, self.n_vars)
        return ProMP(self.basis, self.variables, self.mean, cov, self.ridge)

    def condition(
        self,
        s: FloatArray | float,
        y: FloatArray,
        cov: FloatArray | float,
        variables: str | Sequence[str] | None = None,
        taper: FloatArray | None = None,
        joseph: bool = True,
    ) -> ProMP:
        """Condition on observing y (with covariance Σ*_y) at s' (Eq. (10)–(12)).

        μ_new = μ + L (y - Ψᵀμ), Σ_new = Σ - L Ψᵀ Σ, L = Σ Ψ (Σ*_y + Ψᵀ Σ Ψ)⁻¹, with Ψᵀ the
        `observation_matrix` of the selected variables at all points s' (observed jointly).
        Σ_new is evaluated in Joseph form (I - LΨᵀ) Σ (I - LΨᵀ)ᵀ + L Σ*_y Lᵀ, equal in exact
        arithmetic and PSD under round-off. With `taper`, Σ is first masked (Eq. (13)); the
        result keeps the masked, conditioned covariance.

        Parameters
        ----------
        s : float or ndarray, shape (m,), m
            Observation point(s) s'.
        y : ndarray, shape (q,) or (m, q)
            Observed values of the q selected variables (in their units) at each point.
        cov : float, ndarray shape (q,), (q, q), (m, q, q) or (m·q, m·q)
            Σ*_y: one variance for all, variances per variable, a covariance shared by all
            points, one per point, or the joint covariance (point-major, like y.ravel()).
            Must be positive definite.
        variables : str or sequence of str, optional
            Observed variables (default all, in this ProMP's order).
        taper : ndarray, shape (n_basis, n_basis), optional
            Factor matrix F_k from `promod.promp.taper.factor_matrix`.
        joseph : bool
            Evaluate Σ_new in Joseph form (default, PSD under round-off, two D×D×D products);
            False: the paper's Σ - L Ψᵀ Σ, symmetrized, which costs D²·m·q and is what a loop
            conditioning a 1000-weight ProMP many times a lap can afford (feature adaptation).

        Returns
        -------
        ProMP
        """
        h = self.observation_matrix(s, variables)
        q = len(self.var_index(variables))
        m = h.shape[0] // q
        y = np.asarray(y, dtype=float)
        if y.size != m * q or y.ndim > 2 or (y.ndim == 2 and y.shape != (m, q)):
            raise ModelError(
                f"ProMP.condition: y must have shape ({q},) or ({m}, {q}) for {m} points × {q} variables, got {y.shape}"
            )
        y = y.reshape(m * q)
        if not np.all(np.isfinite(y)):
            raise ModelError("ProMP.condition: y has non-finite values")
        r = _observation_cov(cov, m, q)
        prior = self.cov if taper is None else mask_covariance(self.cov, taper, self.n_vars)
        try:
            sla.cholesky(r, lower=True)
        except np.linalg.LinAlgError as exc:
            raise ModelError(
                "ProMP.condition: observation covariance Σ*_y is not positive definite; give "
                "each observed value a variance > 0"
            ) from exc
        sh = self._cov_times_obs(prior, s, variables)  # Σ Ψ, (D, mq)
        innov = r + h @ sh  # Σ*_y + Ψᵀ Σ Ψ
        innov = 0.5 * (innov + innov.T)
        try:
            factor = sla.cho_factor(innov, lower=True)
        except np.linalg.LinAlgError as exc:
            raise ModelError(
                "ProMP.condition: Σ*_y + ΨᵀΣΨ is not positive definite (observation points too "
                "close for their confidence?); raise the observation variance"
            ) from exc
        gain = sla.cho_solve(factor, sh.T, check_finite=False).T  # Eq. (12): L = ΣΨ(Σ*_y + ΨᵀΣΨ)⁻¹
        mean = self.mean + gain @ (y - h @ self.mean)  # Eq. (10)
        if not joseph:
            post = _minus_low_rank(prior, gain, sh)  # Eq. (11): Σ - L Ψᵀ Σ, symmetrized
        else:
            a = np.eye(self.dim) - gain @ h
            post = _symmetrized(a @ prior @ a.T + gain @ r @ gain.T)  # Eq. (11), Joseph form
        if not np.all(np.isfinite(mean)):
            raise ModelError("ProMP.condition: the posterior has non-finite values")
        out = ProMP._own(self.basis, self.variables, mean, post, self.ridge)
        if taper is None:
            _hand_on_factor(self, out, sh, factor[0])
        return out


# --------------------------------------------------------------------------- helpers


def _floor(floor: float | Sequence[float] | None, sample: FloatArray, w: FloatArray, nv: int, nb: int) -> FloatArray:
    """Per-variable variance floor, shape (nv,)."""
    if floor is not None:
        f = np.broadcast_to(np.asarray(floor, dtype=float), (nv,)).copy()
        if not np.all(np.isfinite(f)) or np.any(f <= 0):
            raise ModelError(f"ProMP.fit: floor must be > 0 per variable, got {floor}")
        return f
    d = np.diag(sample).reshape(nv, nb).mean(axis=1)
    ms = (w.reshape(w.shape[0], nv, nb) ** 2).mean(axis=(0, 2))
    return np.where(d > 0, FLOOR_REL * d, FLOOR_ABS * (1.0 + ms))


def _observation_cov(cov: FloatArray | float, m: int, q: int) -> FloatArray:
    """Σ*_y as the joint (m·q, m·q) matrix, point-major."""
    c = np.asarray(cov, dtype=float)
    if c.ndim == 0:
        r = np.eye(m * q) * float(c)
    elif c.shape == (q,):
        r = np.diag(np.tile(c, m))
    elif c.shape == (q, q):
        r = np.kron(np.eye(m), c)
    elif c.shape == (m, q, q):
        r = sla.block_diag(*c)
    elif c.shape == (m * q, m * q):
        r = c.copy()
    else:
        raise ModelError(
            f"ProMP.condition: cov must be a scalar or have shape ({q},), ({q}, {q}), "
            f"({m}, {q}, {q}) or ({m * q}, {m * q}), got {c.shape}"
        )
    if not np.all(np.isfinite(r)):
        raise ModelError("ProMP.condition: cov has non-finite values")
    if not np.allclose(r, r.T, rtol=1e-10, atol=1e-14 * max(1.0, np.abs(r).max())):
        raise ModelError("ProMP.condition: observation covariance Σ*_y is not symmetric")
    return 0.5 * (r + r.T)


def _support(phi: FloatArray) -> FloatArray:
    """Indices of the columns of Φ that are not all exactly 0."""
    return np.flatnonzero(np.any(phi != 0.0, axis=0))


def _symmetrized(a: FloatArray) -> FloatArray:
    """(A + Aᵀ)/2 in place (symmetric to the last bit, as __post_init__ makes it); ModelError
    when A has non-finite values."""
    a += a.T
    a *= 0.5
    if not np.all(np.isfinite(a)):
        raise ModelError("ProMP.condition: the posterior has non-finite values")
    return a


def _minus_low_rank(prior: FloatArray, gain: FloatArray, sh: FloatArray) -> FloatArray:
    """Σ - L (ΣΨ)ᵀ symmetrized (`_symmetrized`), a new array, computed only where it differs
    from Σ.

    A row of ΣΨ, and so of L = ΣΨ(…)⁻¹, is exactly 0 for a weight whose covariance with every
    weight Ψ sees is exactly 0 (beyond the taper's reach of the observation points); there the
    dense product is exactly 0 too, and Σ (symmetric, finite) stays as it was bit for bit.
    """
    rows = np.flatnonzero(np.any(sh != 0.0, axis=1))
    if rows.size > 0.8 * prior.shape[0]:
        return _symmetrized(prior - gain @ sh.T)
    post = prior.copy()
    block = np.ix_(rows, rows)
    post[block] = _symmetrized(prior[block] - gain[rows] @ sh[rows].T)
    return post


def _hand_on_factor(prior: ProMP, post: ProMP, sh: FloatArray, innov_lower: FloatArray) -> None:
    """Give `post` the Cholesky factor of its Σ_w from the prior's, if the prior has one.

    Σ_new = Σ - ΣΨ (Σ*_y + ΨᵀΣΨ)⁻¹ ΨᵀΣ = Σ - VᵀV with V = C⁻¹ (ΣΨ)ᵀ, C the lower factor of
    Σ*_y + ΨᵀΣΨ: k = m·q rank-1 downdates of the prior's factor (`chol_downdate`, O(k·D²)),
    the factor of Σ_new to round-off. Nothing when the prior's factor was never computed (no
    draw, no cost) or is an eigen root, or when the downdate finds Σ_new not positive definite
    (the next draw then factorizes Σ_new itself).
    """
    if "_factor" not in prior.__dict__:
        return
    root, is_chol = prior.__dict__["_factor"]
    if not is_chol:
        return
    v = sla.solve_triangular(innov_lower, sh.T, lower=True, check_finite=False)  # (k, D)
    nz = np.flatnonzero(np.any(v != 0.0, axis=0))
    if nz.size == 0:
        post.__dict__["_factor"] = (root, True)
        return
    upper = np.array(root.T, order="C")  # R = Lᵀ (a copy), rows contiguous for the kernel
    if not chol_downdate(upper, np.ascontiguousarray(v), int(nz[0])):
        return
    upper.setflags(write=False)
    post.__dict__["_factor"] = (upper.T, True)


def _sqrt_psd(cov: FloatArray, where: str) -> tuple[FloatArray, bool]:
    """(A, is_cholesky): A Aᵀ = cov for a symmetric PSD cov (the lower Cholesky factor, else an
    eigen root)."""
    try:
        return np.linalg.cholesky(cov), True
    except np.linalg.LinAlgError:
        lam, vec = np.linalg.eigh(cov)
        scale = max(float(np.abs(lam).max()), np.finfo(float).tiny)
        if lam.min() < -PSD_TOL * scale:
            raise ModelError(
                f"{where}: covariance is not positive semi-definite (eigenvalue "
                f"{lam.min():.3g}, largest {scale:.3g}); mask it with a PSD taper "
                "(promod.promp.taper) and raise shrinkage"
            ) from None
        return vec * np.sqrt(np.clip(lam, 0.0, None)), False
