"""calcMeanTrajectory and analyseTrack: the mean target line and where its corners are.

Algorithm 2 reasons in corners (braking point, entry, apex, exit) and straights, found on the
mean target (its speed dips at every corner), not on the reference line.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.signal import find_peaks

from promod._types import FloatArray
from promod.model.target_trajectory import V_MAX, V_MIN, TargetTrajectory
from promod.promp import Basis
from promod.track import Circuit

__all__ = ["Corner", "MeanTrajectory", "TrackInfo", "analyse_track", "calc_mean_trajectory"]

#: Least drop [m/s] of the target speed from the peak before a corner to its minimum for the
#: dip to count as a corner (a kink taken flat out is no corner to adapt).
MIN_DIP = 3.0
#: Least |curvature| [1/m] of the mean line at a corner's apex (R ≤ 250 m).
MIN_APEX_CURVATURE = 1.0 / 250.0
#: A corner's entry and exit: where |κ| of the mean line falls below this share of the apex's.
EDGE_SHARE = 0.25
#: Shortest acceleration interval [m] worth scaling (from the apex to the next braking point).
MIN_STRAIGHT = 120.0
#: Smoothing window [m] of the curvature (grid noise of the mean line's second derivative).
SMOOTH_M = 20.0


@dataclass(frozen=True, eq=False)
class MeanTrajectory:
    """τ^ref: the mean target line and speed on the target's grid.

    Attributes
    ----------
    s : ndarray, shape (M,), m
        The target's grid of reference-line distance.
    x, y, n : ndarray, shape (M,), m
        World position and lateral offset (> 0 left) of the mean line.
    v : ndarray, shape (M,), m/s
        Target speed.
    dt : ndarray, shape (M,), s
        Time from grid point k to k+1 (the ProMP's third variable).
    kappa : ndarray, shape (M,), 1/m
        Signed curvature of the mean line (> 0 turning left), smoothed over `SMOOTH_M`.
    length : float, m
    spacing : float, m
        Spacing of the target's basis functions (0: unknown), the finest detail it represents.
    """

    s: FloatArray
    x: FloatArray
    y: FloatArray
    n: FloatArray
    v: FloatArray
    dt: FloatArray
    kappa: FloatArray
    length: float
    spacing: float = 0.0

    @property
    def ds(self) -> float:
        return self.length / self.s.size

    def at(self, values: FloatArray, s: FloatArray | float) -> FloatArray:
        """`values` on the grid, interpolated periodically at s."""
        return np.interp(np.mod(s, self.length), np.append(self.s, self.length), np.append(values, values[0]))

    @property
    def lap_time(self) -> float:
        """Σ dt [s]: the lap time the target asks for."""
        return float(self.dt.sum())


def calc_mean_trajectory(target: TargetTrajectory, circuit: Circuit) -> MeanTrajectory:
    """calcMeanTrajectory: the mean line of the target (Ψ μ_w) with its offsets and curvature.

    The speed is `TargetTrajectory.mean_lines`' (each grid point's two segments over their two
    steps, dt clipped as there); Φ at the grid is cached per basis and grid, as an adaptation
    evaluates the mean of a new posterior several times a lap on the same grid.
    """
    p = target.promp
    phi = _grid_basis(p.basis, target.s.size, target.length)
    w = p.mean.reshape(p.n_vars, p.basis.n_basis)
    ix, iy, it = p.var_index(("x", "y", "dt"))
    x, y, dt = phi @ w[ix], phi @ w[iy], phi @ w[it]
    dtc = np.clip(dt, target.ds / V_MAX, None)
    seg = np.hypot(np.roll(x, -1) - x, np.roll(y, -1) - y)
    v = np.clip((seg + np.roll(seg, 1)) / (dtc + np.roll(dtc, 1)), V_MIN, None)
    _, n = circuit.to_frenet(x, y, s_hint=target.s)
    return MeanTrajectory(
        target.s.copy(), x, y, n, v, dt, _curvature(x, y, target.ds), target.length, float(p.basis.spacing)
    )


@lru_cache(maxsize=8)
def _grid_basis(basis: Basis, m: int, length: float) -> FloatArray:
    phi = basis.at(np.arange(m) * (length / m))
    phi.setflags(write=False)
    return phi


def _curvature(x: FloatArray, y: FloatArray, ds: float) -> FloatArray:
    """Signed curvature of a closed polyline, smoothed by a periodic moving average."""
    dx = (np.roll(x, -1) - np.roll(x, 1)) / 2.0
    dy = (np.roll(y, -1) - np.roll(y, 1)) / 2.0
    ddx = np.roll(x, -1) - 2 * x + np.roll(x, 1)
    ddy = np.roll(y, -1) - 2 * y + np.roll(y, 1)
    k = (dx * ddy - dy * ddx) / np.maximum(np.hypot(dx, dy) ** 3, 1e-12)
    w = max(1, int(round(SMOOTH_M / ds)))
    kern = np.ones(2 * w + 1) / (2 * w + 1)
    return np.convolve(np.concatenate([k[-w:], k, k[:w]]), kern, mode="valid")


@dataclass(frozen=True)
class Corner:
    """One corner of the mean target: braking from `brake_s`, turning in at `entry_s`, the
    apex (least target speed) at `apex_s`, out of it at `exit_s` (all m, periodic; a corner's
    points may wrap past the start line, so `entry_s` can exceed `apex_s` numerically).

    Attributes
    ----------
    index : int
        Turn number in driving order from the start line (T1 = 0).
    brake_s, entry_s, apex_s, exit_s, next_brake_s : float, m
        `next_brake_s` ends the acceleration interval after this corner (the next corner's
        braking point).
    direction : int
        +1 left, -1 right (sign of the apex curvature).
    v_peak, v_apex : float, m/s
        Target speed at `brake_s` and at the apex.
    """

    index: int
    brake_s: float
    entry_s: float
    apex_s: float
    exit_s: float
    next_brake_s: float
    direction: int
    v_peak: float
    v_apex: float


@dataclass(frozen=True, eq=False)
class TrackInfo:
    """𝓘^track: the corners of the mean target in driving order and the lap length.

    Braking zones are [brake_s, apex_s] of each corner; acceleration intervals (straights)
    [apex_s, next_brake_s].
    """

    corners: tuple[Corner, ...]
    length: float

    def ahead(self, a: float, b: float) -> float:
        """Distance [m] from a forward to b along the lap, in [0, length)."""
        return float((b - a) % self.length)

    def corner_at(self, s: float) -> Corner | None:
        """The corner a failure at s belongs to: the one whose braking zone or corner (brake_s
        to exit_s + 40 m) holds s; else the last corner whose apex lies before s."""
        if not self.corners:
            return None
        for c in self.corners:
            if self.ahead(c.brake_s, s) <= self.ahead(c.brake_s, c.exit_s) + 40.0:
                return c
        return min(self.corners, key=lambda c: self.ahead(c.apex_s, s))

    def accelerations(self) -> list[tuple[float, float, Corner]]:
        """Acceleration intervals (start, end, the corner they leave) at least `MIN_STRAIGHT`
        long: from a corner's apex to the next corner's braking point."""
        return [
            (c.apex_s, c.next_brake_s, c) for c in self.corners if self.ahead(c.apex_s, c.next_brake_s) >= MIN_STRAIGHT
        ]

    def to_json(self) -> list[dict]:
        return [dict(c.__dict__) for c in self.corners]


def analyse_track(tau: MeanTrajectory) -> TrackInfo:
    """analyseTrack: corners (braking point, entry, apex, exit), braking zones and straights.

    An apex is a local minimum of the target speed that lies at least `MIN_DIP` below the
    speed peak before it, where the line turns (|κ| ≥ `MIN_APEX_CURVATURE`); its braking point
    is that peak; entry and exit are where |κ| falls below `EDGE_SHARE` of the apex's (searched
    between the neighbouring peaks). The lap is periodic: the profile is tiled three times so
    corners across the start line are found once.

    Peaks and dips are searched on the speed averaged over two basis spacings, then placed at
    the raw profile's extreme within a spacing: a basis cannot represent detail finer than its
    spacing, and a steep braking profile fitted with it rings at two spacings (a generalized
    target braking from 80 to 13 m/s rose and fell by 3-4 m/s every 24 m, and each dip was
    taken for a corner, the hairpin's braking point put 10 m before its apex).
    """
    m, ds, L = tau.s.size, tau.ds, tau.length
    half = int(round(tau.spacing / ds))  # the moving average spans 2·half + 1 ≈ two spacings
    v_avg = np.convolve(np.concatenate([tau.v[m - half :], tau.v, tau.v[:half]]), np.ones(2 * half + 1), "valid")
    v3 = np.tile(v_avg / (2 * half + 1), 3)
    raw3 = np.tile(tau.v, 3)
    mins, _ = find_peaks(-v3, prominence=MIN_DIP)
    maxs, _ = find_peaks(v3, prominence=0.5)
    mins = mins[(mins >= m) & (mins < 2 * m)]
    mins = np.array([i - half + int(np.argmin(raw3[i - half : i + half + 1])) for i in mins], dtype=int)
    maxs = np.array([i - half + int(np.argmax(raw3[max(i - half, 0) : i + half + 1])) for i in maxs], dtype=int)
    corners = []
    for i in mins:
        k = i % m
        # the apex of the line: largest |κ| near the speed minimum
        w = int(round(30.0 / ds))
        near = np.arange(i - w, i + w + 1) % m
        ka = tau.kappa[near[np.argmax(np.abs(tau.kappa[near]))]]
        if abs(ka) < MIN_APEX_CURVATURE:
            continue
        before = maxs[maxs < i]
        after = maxs[maxs > i]
        pk = before[-1] if before.size else i - m // 4
        nk = after[0] if after.size else i + m // 4
        if v3[pk] - v3[i] < MIN_DIP:
            continue
        thr = EDGE_SHARE * abs(ka)
        seg_in = np.arange(pk, i + 1)
        weak_in = seg_in[np.abs(tau.kappa[seg_in % m]) < thr]
        entry = weak_in[-1] if weak_in.size else pk
        seg_out = np.arange(i, nk + 1)
        weak_out = seg_out[np.abs(tau.kappa[seg_out % m]) < thr]
        exit_ = weak_out[0] if weak_out.size else nk
        corners.append([pk % m, entry % m, k, exit_ % m, int(np.sign(ka)), float(tau.v[pk % m]), float(tau.v[k])])
    corners.sort(key=lambda c: c[2])
    out = []
    for j, c in enumerate(corners):
        nxt = corners[(j + 1) % len(corners)][0]
        out.append(Corner(j, c[0] * ds, c[1] * ds, c[2] * ds, c[3] * ds, nxt * ds, c[4], c[5], c[6]))
    return TrackInfo(tuple(out), L)
