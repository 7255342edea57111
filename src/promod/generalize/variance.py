"""EstimateVariance: Σ_w^dy' of a new track from the most similar corners of the known tracks.

A window slides over the new mean line's curvature; each takes the dy covariance of the known
window (any track, any place, also mirrored) with the least curvature difference, and the
windows blend into one symmetric positive semi-definite Σ_w^dy' (`estimate_variance`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from promod._types import FloatArray
from promod.errors import ModelError
from promod.generalize.driving_line import MeanLine
from promod.generalize.experience import Experience

__all__ = ["DEFAULT_STRIDE_M", "DEFAULT_WINDOW_M", "Match", "VarianceEstimate", "estimate_variance"]

#: Window length [m]: about one corner with its entry and exit (15 centres at 12 m).
DEFAULT_WINDOW_M = 180.0
#: Stride [m] between window starts: a quarter window, so every basis function lies in four
#: windows and the blend is smooth.
DEFAULT_STRIDE_M = 45.0


@dataclass(frozen=True)
class Match:
    """Which known corner a window of the new track was matched to.

    Attributes
    ----------
    start : int
        First basis index of the window on the new track.
    source : int
        Index of the known track in the experience.
    source_start : int
        First basis index of the matched window there.
    mirrored : bool
        Matched with the known curvature's sign flipped.
    distance : float, 1/m
        Taper-weighted mean absolute curvature difference.
    """

    start: int
    source: int
    source_start: int
    mirrored: bool
    distance: float


@dataclass(frozen=True, eq=False)
class VarianceEstimate:
    """Σ_w^dy' of a new track and where it came from.

    Attributes
    ----------
    cov : ndarray, shape (n_basis, n_basis), m²
        Σ_w^dy', symmetric positive semi-definite.
    mean_dy : ndarray, shape (n_basis,), m
        The matched corners' blended mean offsets (not used by Algorithm 1 itself).
    matches : list of Match
        One per window, in order of `start`.
    window, stride : int
        In basis functions.
    """

    cov: FloatArray
    mean_dy: FloatArray
    matches: list[Match]
    window: int
    stride: int


def _taper(window: int) -> FloatArray:
    """Periodic Hann taper τ of `window` points, all > 0 (τ_k = sin(π(k + ½)/window))."""
    return np.sin(np.pi * (np.arange(window) + 0.5) / window)


def estimate_variance(
    mean_line: MeanLine,
    experience: Experience,
    *,
    window_m: float = DEFAULT_WINDOW_M,
    stride_m: float = DEFAULT_STRIDE_M,
    mirror: bool = True,
) -> VarianceEstimate:
    """EstimateVariance of Algorithm 1.

    Windows of `window` basis centres, `stride` apart, slide over the new mean line's fitted
    curvature Φ μ_w^κ' at the centres. Each is compared with every window of every known track,
    at every position and mirrored (κ → −κ: a right-hander is a left-hander in a mirror, and a
    driver's spread in it is the same), by the mean absolute curvature difference weighted by
    a periodic Hann taper τ (the window's middle counts most); the best match's dy covariance
    block Σ_j[J, J] is the window's.

    Blending: window i adds D_i Σ_j[J, J] D_i at its own indices, D_i = diag(τ / √(Σ_i' τ_i'²))
    over the windows covering each index. Every term is a congruence of a covariance, so the sum
    is symmetric positive semi-definite by construction, and because the squared weights at an
    index sum to one its variance is a weighted mean of the matched variances (a known track
    presented as new gives back its own). A mirrored match takes the block unchanged (flipping
    the sign of dy leaves a covariance as it is). The matched means μ_j[J] blend the same way
    (weights τ²/Σ τ², sign flipped when mirrored) into `mean_dy`; Algorithm 1 sets μ_w^dy' = 0
    and so does `generalize_track` unless asked (`mean_offset`: on Shanghai, Suzuka, Brands
    Hatch and Budapest it made laps 0.4–0.8 % slower and Shanghai's hairpin fail every lap).

    Parameters
    ----------
    mean_line : MeanLine
        The new track's BuildDrivingLine with μ_w^κ' (`build_driving_line`, the experience's
        spacing).
    experience : Experience
        The driver's known tracks.
    window_m, stride_m : float, m
        Window length and stride along the mean line (rounded to whole basis functions).
    mirror : bool
        Also match the known corners mirrored.

    Returns
    -------
    VarianceEstimate
    """
    basis = mean_line.basis
    nb = basis.n_basis
    if not np.isclose(basis.spacing, experience.spacing, rtol=0.1):
        raise ModelError(
            f"estimate variance on {mean_line.circuit.name!r}: basis spacing {basis.spacing:.1f} m, the "
            f"experience's is {experience.spacing:.1f} m; build the mean line with "
            f"spacing={experience.spacing}"
        )
    window = int(np.clip(round(window_m / basis.spacing), 2, nb))
    stride = int(np.clip(round(stride_m / basis.spacing), 1, window))
    tau = _taper(window)
    weight = tau / tau.sum()
    k_new = mean_line.kappa_at_centres()
    starts = np.arange(0, nb, stride)
    new_win = k_new[(starts[:, None] + np.arange(window)[None, :]) % nb]  # (Wn, window)
    # all windows of all known tracks, at every position: (Wk, window) with their origin
    known, origin = [], []
    for j, t in enumerate(experience.tracks):
        m = t.basis.n_basis
        if m < window:
            continue
        idx = (np.arange(m)[:, None] + np.arange(window)[None, :]) % m
        known.append(t.kappa_centres[idx])
        origin.append(np.column_stack([np.full(m, j), np.arange(m)]))
    if not known:
        raise ModelError(f"estimate variance: no known track is longer than one window ({window_m:.0f} m)")
    kw, org = np.concatenate(known), np.concatenate(origin)
    best = np.empty(starts.size, dtype=np.int64)
    best_d = np.empty(starts.size)
    flipped = np.zeros(starts.size, dtype=bool)
    for i, win in enumerate(new_win):  # one window at a time: (Wk, window) stays small
        d = np.abs(kw - win) @ weight
        k = int(np.argmin(d))
        best[i], best_d[i] = k, d[k]
        if mirror:
            dm = np.abs(kw + win) @ weight
            km = int(np.argmin(dm))
            if dm[km] < best_d[i]:
                best[i], best_d[i], flipped[i] = km, dm[km], True
    # blend: squared taper weights of the windows covering each basis function sum to one
    cover = np.zeros(nb)
    for st in starts:
        cover[(st + np.arange(window)) % nb] += tau**2
    cov = np.zeros((nb, nb))
    mean = np.zeros(nb)
    matches = []
    for i, st in enumerate(starts):
        j, src = (int(v) for v in org[best[i]])
        flip = bool(flipped[i])
        t = experience.tracks[j]
        idx_new = (st + np.arange(window)) % nb
        idx_src = (src + np.arange(window)) % t.basis.n_basis
        d = tau / np.sqrt(cover[idx_new])
        block = t.cov_dy[np.ix_(idx_src, idx_src)]
        cov[np.ix_(idx_new, idx_new)] += d[:, None] * block * d[None, :]
        mean[idx_new] += (d**2) * (-1.0 if flip else 1.0) * t.mu_dy[idx_src]
        matches.append(Match(int(st), j, src, flip, float(best_d[i])))
    return VarianceEstimate(0.5 * (cov + cov.T), mean, matches, window, stride)
