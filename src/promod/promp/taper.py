"""Covariance taper: the factor matrix F_k that masks long-range weight correlations (Eq. (13)).

Conditioning one corner should not move distant corners, so every n_basis × n_basis block of Σ_w
is multiplied element-wise by F_k (Löckel et al., "Feature Adaptation"): a compactly supported
positive-definite function of the distance between basis centres (chordal on a periodic basis),
so by the Schur product theorem Σ_w stays PSD and keeps its diagonal; a hard 0/1 band does not.
"""

from __future__ import annotations

import math

import numpy as np

from promod._types import FloatArray
from promod.errors import ModelError
from promod.promp.basis import Basis

__all__ = ["TAPER_KINDS", "centre_distance", "factor_matrix", "mask_covariance", "taper_function"]

TAPER_KINDS = ("wendland", "gaspari_cohn", "gaussian")


def centre_distance(basis: Basis) -> FloatArray:
    """Distance between every pair of basis centres, shape (n_basis, n_basis), m.

    Open basis: |c_i - c_j|. Periodic basis: the chordal distance d = (L/π)·sin(π|Δc|/L), the
    Euclidean distance of the centres placed on a circle of circumference L in the plane. Positive
    definite functions of Euclidean distance in R² stay positive definite on that circle; of the
    geodesic (wrapped) distance, in general they do not. For |Δc| ≪ L both distances agree.
    """
    c = basis.centres
    dc = np.abs(c[:, None] - c[None, :])
    if basis.periodic:
        return (basis.length / np.pi) * np.sin(np.pi * dc / basis.length)
    return dc


def taper_function(d: FloatArray, bandwidth: float, kind: str = "wendland") -> FloatArray:
    """Correlation taper ρ(d) with ρ(0) = 1, positive definite in up to 3 dimensions.

    Parameters
    ----------
    d : array_like, m
        Distances, ≥ 0.
    bandwidth : float, m
        "wendland", "gaspari_cohn": support radius (ρ = 0 for d ≥ bandwidth);
        "gaussian": standard deviation k of exp(-d²/(2k²)) (never exactly 0).
    kind : {"wendland", "gaspari_cohn", "gaussian"}
        Wendland ψ_{3,1}(r) = (1-r)⁴₊(4r+1), r = d/bandwidth; Gaspari & Cohn (1999) eq. (4.10)
        with c = bandwidth/2; Gaussian.

    Returns
    -------
    ndarray, the shape of d
    """
    if not (math.isfinite(bandwidth) and bandwidth > 0):
        raise ModelError(f"taper: bandwidth must be finite and > 0 m, got {bandwidth}")
    d = np.abs(np.asarray(d, dtype=float))
    if kind == "wendland":
        r = d / bandwidth
        return np.clip(1.0 - r, 0.0, None) ** 4 * (4.0 * r + 1.0)
    if kind == "gaspari_cohn":
        z = d / (0.5 * bandwidth)
        inner = -0.25 * z**5 + 0.5 * z**4 + 0.625 * z**3 - 5.0 / 3.0 * z**2 + 1.0
        zs = np.where(z > 0, z, 1.0)
        outer = z**5 / 12.0 - 0.5 * z**4 + 0.625 * z**3 + 5.0 / 3.0 * z**2 - 5.0 * z + 4.0 - 2.0 / (3.0 * zs)
        return np.where(z <= 1.0, inner, np.where(z < 2.0, outer, 0.0))
    if kind == "gaussian":
        return np.exp(-(d**2) / (2.0 * bandwidth**2))
    raise ModelError(f"taper: unknown kind {kind!r}; known: {TAPER_KINDS}")


def factor_matrix(basis: Basis, bandwidth: float, kind: str = "wendland") -> FloatArray:
    """The factor matrix F_k of the paper's Fig. 8 (b): ones on the diagonal, fading with distance.

    F_k[i, j] = ρ(d(c_i, c_j)) with ρ from `taper_function` and d from `centre_distance`; it is
    symmetric positive semi-definite by construction, so masking with it keeps Σ_w PSD.

    Parameters
    ----------
    basis : Basis
    bandwidth : float, m
        Taper bandwidth k (support radius of the compact kinds; chordal metres when periodic).
    kind : {"wendland", "gaspari_cohn", "gaussian"}

    Returns
    -------
    ndarray, shape (n_basis, n_basis)
    """
    f = taper_function(centre_distance(basis), bandwidth, kind)
    np.fill_diagonal(f, 1.0)
    return 0.5 * (f + f.T)


def mask_covariance(cov: FloatArray, factor: FloatArray, n_vars: int) -> FloatArray:
    """Σ_w masked block-wise by F_k: F_k ∘ Σ_ab for every pair of variables (Eq. (13)).

    Parameters
    ----------
    cov : ndarray, shape (n_vars·n_basis, n_vars·n_basis)
        Weight covariance Σ_w, variable-major blocks.
    factor : ndarray, shape (n_basis, n_basis)
        F_k (e.g. from `factor_matrix`).
    n_vars : int

    Returns
    -------
    ndarray, the shape of cov
        A new array; PSD if cov and factor are (Schur product theorem), same diagonal as cov
        when diag(F_k) = 1.
    """
    cov = np.asarray(cov, dtype=float)
    factor = np.asarray(factor, dtype=float)
    nb = factor.shape[0] if factor.ndim == 2 else -1
    if factor.ndim != 2 or factor.shape != (nb, nb):
        raise ModelError(f"mask_covariance: factor must be square, got shape {factor.shape}")
    if cov.shape != (n_vars * nb, n_vars * nb):
        raise ModelError(
            f"mask_covariance: cov must have shape ({n_vars * nb}, {n_vars * nb}) for {n_vars} "
            f"variables and a {nb}×{nb} factor, got {cov.shape}"
        )
    return cov * np.kron(np.ones((n_vars, n_vars)), factor)  # Eq. (13)
