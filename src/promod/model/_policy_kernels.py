"""Compiled kernels of `NumpyPolicy.step`: one call per layer, single-threaded, no allocation.

The closed loop steps the policy every control step for a small batch of cars, where BLAS calls
cost more than they compute: gate pre-activations are blocked dot products (4 cars × 3 weight
rows, torch's layout) that vectorize, with a rational tanh for float32 gates (error < 3e-7).
"""

from __future__ import annotations

import numpy as np
from numba import njit

# Blocking 4 cars × 3 weight rows lets each weight load serve four cars; single-threaded, it beat
# single-threaded sgemm on the 2-core development machine and never waits on BLAS threads.
# `error_model="numpy"`: a float division may not raise, or loops with one do not vectorize.
# reassoc lets the dot products vectorize (a reordered sum: round-off only); no nnan/ninf, so a
# non-finite feature still gives non-finite actions (a failure for the simulator, not a crash).
_FASTMATH = {"contract", "reassoc", "nsz", "arcp"}
_EXP_CAP = 80.0  # exp(80) is finite in float32: σ never overflows (error < 1e-34)

# Rational tanh on [−c, c] (Eigen's `generic_fast_tanh_float`), float32 constants so that
# float32 arithmetic stays float32 (a float64 literal would widen every lane).
_F = np.float32
_TANH_CLAMP = _F(7.90531110763549805)
_A1, _A3, _A5 = _F(4.89352455891786e-03), _F(6.37261928875436e-04), _F(1.48572235717979e-05)
_A7, _A9 = _F(5.12229709037114e-08), _F(-8.60467152213735e-11)
_A11, _A13 = _F(2.00018790482477e-13), _F(-2.76076847742355e-16)
_B0, _B2 = _F(4.89352518554385e-03), _F(2.26843463243900e-03)
_B4, _B6 = _F(1.18534705686654e-04), _F(1.19825839466702e-06)
_HALF = _F(0.5)


@njit(cache=True, inline="always")
def _cap(a):
    return _EXP_CAP if a > _EXP_CAP else a


@njit(cache=True, error_model="numpy", fastmath=_FASTMATH, inline="always")
def _tanh_f32(u):
    """tanh(u) for float32 u, branch-free (vectorizes); NaN stays NaN."""
    if u > _TANH_CLAMP:
        u = _TANH_CLAMP
    elif u < -_TANH_CLAMP:
        u = -_TANH_CLAMP
    u2 = u * u
    p = u2 * _A13 + _A11
    p = p * u2 + _A9
    p = p * u2 + _A7
    p = p * u2 + _A5
    p = p * u2 + _A3
    p = p * u2 + _A1
    q = u2 * _B6 + _B4
    q = q * u2 + _B2
    q = q * u2 + _B0
    return u * p / q


@njit(cache=True, error_model="numpy", fastmath=_FASTMATH)
def _project(xh, w, bias, out, j0):  # pragma: no cover - compiled
    """out[b, j0 + j] = bias[j] + Σ_i xh[b, i] w[j, i] for every car b and row j of w.

    xh (B, n), w (J, n) C-contiguous; blocks of 4 cars × 3 rows, then the rows and cars left
    over. Inner indices start at 0 so that numba's negative-index wrap folds away."""
    B, J, n = xh.shape[0], w.shape[0], w.shape[1]
    b = 0
    while b + 4 <= B:
        j = 0
        while j + 3 <= J:
            a00 = bias[j]
            a01 = bias[j + 1]
            a02 = bias[j + 2]
            a10, a11, a12 = a00, a01, a02
            a20, a21, a22 = a00, a01, a02
            a30, a31, a32 = a00, a01, a02
            for i in range(n):
                w0, w1, w2 = w[j, i], w[j + 1, i], w[j + 2, i]
                x0 = xh[b, i]
                a00 += x0 * w0
                a01 += x0 * w1
                a02 += x0 * w2
                x1 = xh[b + 1, i]
                a10 += x1 * w0
                a11 += x1 * w1
                a12 += x1 * w2
                x2 = xh[b + 2, i]
                a20 += x2 * w0
                a21 += x2 * w1
                a22 += x2 * w2
                x3 = xh[b + 3, i]
                a30 += x3 * w0
                a31 += x3 * w1
                a32 += x3 * w2
            out[b, j0 + j], out[b, j0 + j + 1], out[b, j0 + j + 2] = a00, a01, a02
            out[b + 1, j0 + j], out[b + 1, j0 + j + 1], out[b + 1, j0 + j + 2] = a10, a11, a12
            out[b + 2, j0 + j], out[b + 2, j0 + j + 1], out[b + 2, j0 + j + 2] = a20, a21, a22
            out[b + 3, j0 + j], out[b + 3, j0 + j + 1], out[b + 3, j0 + j + 2] = a30, a31, a32
            j += 3
        for jj in range(j, J):
            a0 = bias[jj]
            a1, a2, a3 = a0, a0, a0
            for i in range(n):
                wi = w[jj, i]
                a0 += xh[b, i] * wi
                a1 += xh[b + 1, i] * wi
                a2 += xh[b + 2, i] * wi
                a3 += xh[b + 3, i] * wi
            out[b, j0 + jj], out[b + 1, j0 + jj] = a0, a1
            out[b + 2, j0 + jj], out[b + 3, j0 + jj] = a2, a3
        b += 4
    for bb in range(b, B):
        j = 0
        while j + 3 <= J:
            a0 = bias[j]
            a1 = bias[j + 1]
            a2 = bias[j + 2]
            for i in range(n):
                xi = xh[bb, i]
                a0 += xi * w[j, i]
                a1 += xi * w[j + 1, i]
                a2 += xi * w[j + 2, i]
            out[bb, j0 + j], out[bb, j0 + j + 1], out[bb, j0 + j + 2] = a0, a1, a2
            j += 3
        for jj in range(j, J):
            a0 = bias[jj]
            for i in range(n):
                a0 += xh[bb, i] * w[jj, i]
            out[bb, j0 + jj] = a0


@njit(cache=True, error_model="numpy", fastmath=_FASTMATH)
def _load(x, h, xh):  # pragma: no cover - compiled
    """xh = [x, h] row by row (x float32 or float64: cast here, not in a copy beforehand)."""
    n_in = x.shape[1]
    for b in range(x.shape[0]):
        for i in range(n_in):
            xh[b, i] = x[b, i]
        for i in range(h.shape[1]):
            xh[b, n_in + i] = h[b, i]


@njit(cache=True, error_model="numpy", fastmath=_FASTMATH)
def gru_layer(x, w_rz, b_rz, wi_n, bi_n, wh_n, bh_n, h, xh, g, fast):  # pragma: no cover
    """One GRU step for B cars, h (B, H) updated in place.

    Rows are negated (r, z) or ×−2 (n) so that σ(u) = 1/(1 + exp(a)) and tanh(u) = 2σ(·) − 1:
    w_rz (2H, n_in + H) on [x, h] with b_rz = −(b_i + b_h); wi_n (H, n_in), wh_n (H, H) with
    b_hn kept inside r ⊙ (W_hn h + b_hn). x (B, n_in) is only read into xh (B, n_in + H), so
    it may be float64 for float32 weights; g (B, 4H) scratch; `fast`: the rational tanh
    (float32) instead of exp."""
    H = h.shape[1]
    _load(x, h, xh)
    _project(xh, w_rz, b_rz, g, 0)
    _project(xh, wi_n, bi_n, g, 2 * H)  # the first n_in columns of xh: x
    _project(h, wh_n, bh_n, g, 3 * H)
    if fast:
        for b in range(x.shape[0]):
            for j in range(H):  # σ(u) = ½ − ½ tanh(a/2), tanh(u) = −tanh(a/2) with a = −u, −2u
                r = _HALF - _HALF * _tanh_f32(_HALF * g[b, j])
                z = _HALF - _HALF * _tanh_f32(_HALF * g[b, H + j])
                n = -_tanh_f32(_HALF * (g[b, 2 * H + j] + r * g[b, 3 * H + j]))
                h[b, j] = n + z * (h[b, j] - n)  # h' = (1 − z) ⊙ n + z ⊙ h
    else:
        for b in range(x.shape[0]):
            for j in range(H):
                r = 1.0 / (1.0 + np.exp(_cap(g[b, j])))
                z = 1.0 / (1.0 + np.exp(_cap(g[b, H + j])))
                n = 2.0 / (1.0 + np.exp(_cap(g[b, 2 * H + j] + r * g[b, 3 * H + j]))) - 1.0
                h[b, j] = n + z * (h[b, j] - n)


@njit(cache=True, error_model="numpy", fastmath=_FASTMATH)
def lstm_layer(x, w, bias, h, c, xh, g, fast):  # pragma: no cover - compiled
    """One LSTM step (gates i, f, o negated, g ×−2) for B cars: w (4H, n_in + H) on [x, h];
    h, c (B, H) updated in place; x read only into xh (B, n_in + H); g (B, 4H) scratch."""
    H = h.shape[1]
    _load(x, h, xh)
    _project(xh, w, bias, g, 0)
    if fast:
        for b in range(x.shape[0]):
            for j in range(H):
                ig = _HALF - _HALF * _tanh_f32(_HALF * g[b, j])
                fg = _HALF - _HALF * _tanh_f32(_HALF * g[b, H + j])
                og = _HALF - _HALF * _tanh_f32(_HALF * g[b, 2 * H + j])
                gg = -_tanh_f32(_HALF * g[b, 3 * H + j])
                cj = fg * c[b, j] + ig * gg  # c' = f ⊙ c + i ⊙ g
                c[b, j] = cj
                h[b, j] = og * _tanh_f32(cj)  # h' = o ⊙ tanh(c')
    else:
        for b in range(x.shape[0]):
            for j in range(H):
                ig = 1.0 / (1.0 + np.exp(_cap(g[b, j])))
                fg = 1.0 / (1.0 + np.exp(_cap(g[b, H + j])))
                og = 1.0 / (1.0 + np.exp(_cap(g[b, 2 * H + j])))
                gg = 2.0 / (1.0 + np.exp(_cap(g[b, 3 * H + j]))) - 1.0
                cj = fg * c[b, j] + ig * gg
                c[b, j] = cj
                h[b, j] = og * (2.0 / (1.0 + np.exp(_cap(-2.0 * cj))) - 1.0)


@njit(cache=True, error_model="numpy", fastmath=_FASTMATH)
def head(h, wo, bo, steer_scale, out):  # pragma: no cover - compiled
    """Actions from the last layer: wo (3, H) negated (steer ×2); out (B, 3)."""
    for b in range(h.shape[0]):
        for k in range(3):
            a = bo[k]
            for i in range(h.shape[1]):
                a += h[b, i] * wo[k, i]
            out[b, k] = 1.0 / (1.0 + np.exp(_cap(a)))
        out[b, 0] = steer_scale * (2.0 * out[b, 0] - 1.0)  # δ = S tanh(y0) = S (2σ(2y0) − 1)
