"""Compiled kernel of the ProMP: a rank-k downdate of a Cholesky factor.

Conditioning on a few points lowers Σ_w by a rank-k term, Σ' = Σ - V Vᵀ (k = points × variables),
so the factor of Σ' follows from the factor of Σ in O(k·D²) flops, one core, instead of a new
O(D³) factorization (LAPACK's, multi-threaded, stalls when the other core is busy).
"""

import numpy as np
from numba import njit


@njit(cache=True)
def chol_downdate(upper: np.ndarray, v: np.ndarray, start: int) -> bool:
    """R'ᵀR' = RᵀR - VᵀV in place: k hyperbolic rank-1 downdates of the upper factor R = Lᵀ.

    upper : (D, D), C-contiguous, R (upper triangular, positive diagonal); overwritten with R'.
    v : (k, D), C-contiguous, V (one downdate vector a row); overwritten (consumed).
    start : the first column of v that is not zero (rows and columns of R before it stay).

    Row j of R takes the k downdates in turn, each a rotation of (R[j, j], V[p, j]) applied
    along row j of R and row p of V (a contiguous pair: the loop vectorizes).

    Returns False (R partly overwritten) when Σ' is not positive definite to working precision.
    """
    k, n = v.shape
    for j in range(start, n):
        for p in range(k):
            rjj = upper[j, j]
            x = v[p, j]
            r2 = rjj * rjj - x * x
            if not r2 > 0.0:
                return False
            r = np.sqrt(r2)
            upper[j, j] = r
            _rotate(upper[j, j + 1 :], v[p, j + 1 :], r / rjj, x / rjj, rjj / r)  # cos, sin, 1/cos
    return True


@njit(cache=True)
def _rotate(u: np.ndarray, w: np.ndarray, c: float, sn: float, ic: float) -> None:
    """u ← (u - sn·w)/c, then w ← c·w - sn·u (the new u), element-wise; u, w: same length."""
    for i in range(u.shape[0]):
        a = (u[i] - sn * w[i]) * ic
        u[i] = a
        w[i] = c * w[i] - sn * a
