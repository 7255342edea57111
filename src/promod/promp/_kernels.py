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
    v : (k, D), C-contiguous, Vᵀ (one downdate vector a row); overwritten (consumed).
    start : the first column of v that is not zero (rows and columns of R before it stay).

    Returns False (R partly overwritten) when Σ' is not positive definite to working precision.
    """
    k, n = v.shape
    for j in range(start, n):
        for p in range(k):  # the rank-1 downdates of row j, in sequence
            rjj = upper[j, j]
            x = v[p, j]
            r2 = rjj * rjj - x * x
            if not r2 > 0.0:
                return False
            r = np.sqrt(r2)
            c, sn, ic = r / rjj, x / rjj, rjj / r  # cos, sin, 1 / cos
            upper[j, j] = r
            for i in range(j + 1, n):
                a = (upper[j, i] - sn * v[p, i]) * ic
                upper[j, i] = a
                v[p, i] = c * v[p, i] - sn * a
    return True
