"""Quasi-steady-state speed profile: the lap-time estimate on a performance envelope P.

The fastest v(s) the envelope allows along a path of known curvature: the lateral limit per point,
a forward pass that accelerates and a backward pass that brakes within the combined limit, and
their minimum (Siegler et al. 2000/2002, the paper's "conventional lap time estimation
approach"). Closed laps are solved periodic by starting both passes at the slowest point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from promod._types import FloatArray
from promod.errors import ConfigError, TrackError
from promod.lapsim.envelope import Envelope
from promod.track import Circuit

__all__ = ["SpeedProfile", "lap_time_estimate", "lateral_limit", "speed_profile"]


@dataclass(frozen=True, eq=False)
class SpeedProfile:
    """A speed profile v(s) on a path sampled at uniform spacing.

    Attributes
    ----------
    s : ndarray, shape (M,), m
        Distance of each point from the path start (i·ds).
    v : ndarray, shape (M,), m/s
        Speed at each point.
    t : ndarray, shape (M,), s
        Time at each point, t[0] = 0 (constant acceleration between points).
    lap_time : float, s
        Time to the end of the path: for a closed lap including the closing segment back to s = 0.
    ax, ay : ndarray, shape (M,), m/s²
        Longitudinal acceleration dv/dt (central difference of v²/2 over s) and lateral v²κ.
    closed : bool
        Whether the path is a closed lap (then point M-1 is followed by point 0).
    """

    s: FloatArray
    v: FloatArray
    t: FloatArray
    lap_time: float
    ax: FloatArray
    ay: FloatArray
    closed: bool = True

    @property
    def ds(self) -> float:
        """Point spacing [m]."""
        return float(self.s[1] - self.s[0])

    @property
    def length(self) -> float:
        """Path length [m]: M·ds when closed, (M-1)·ds when open."""
        return float(self.s.size * self.ds if self.closed else self.s[-1])

    def speed_at(self, s: FloatArray | float) -> FloatArray:
        """Speed [m/s] at distances s (wrapped on a closed lap), linearly interpolated."""
        s = np.asarray(s, dtype=float)
        if self.closed:
            grid = np.append(self.s, self.length)
            return np.interp(np.mod(s, self.length), grid, np.append(self.v, self.v[0]))
        return np.interp(s, self.s, self.v)


# --------------------------------------------------------------------------- kernels


@njit(cache=True)
def _locate(x, xp, hinv):
    """Interval lo and weight w of x on the ascending grid xp (clamped): f = f[lo] + w·Δf.

    hinv > 0 marks a uniform grid of spacing 1/hinv (direct index); otherwise bisection.
    """
    k = xp.shape[0]
    if x <= xp[0]:
        return 0, 0.0
    if x >= xp[k - 1]:
        return k - 2, 1.0
    if hinv > 0.0:
        lo = int((x - xp[0]) * hinv)
        if lo > k - 2:
            lo = k - 2
    else:
        lo, hi = 0, k - 1
        while hi - lo > 1:
            mid = (lo + hi) >> 1
            if xp[mid] <= x:
                lo = mid
            else:
                hi = mid
    return lo, (x - xp[lo]) / (xp[lo + 1] - xp[lo])


@njit(cache=True)
def _lateral_limit(kappa, ev, eay, v_cap, out):
    """Lowest v with v²|κ| = a_y,max(v) per point (a_y,max piecewise linear on ev), capped.

    Grid point j is at or past the limit for curvature c iff c ≥ crit_j = a_y,max(v_j)/v_j²;
    the prefix minimum of crit is non-increasing, so the first such j is found by bisection and
    the root solved exactly in the interval before it.
    """
    k = ev.shape[0]
    pm = np.empty(k)
    run = np.inf
    for j in range(k):
        crit = eay[j] / (ev[j] * ev[j]) if ev[j] > 0.0 else np.inf
        if crit < run:
            run = crit
        pm[j] = run
    for i in range(kappa.shape[0]):
        c = abs(kappa[i])
        res = v_cap
        if c > 0.0:
            if c >= pm[0]:
                res = np.sqrt(max(eay[0], 0.0) / c)
            elif c < pm[k - 1]:
                res = np.sqrt(eay[k - 1] / c)  # beyond the grid a_y,max stays at its last value
            else:
                lo, hi = 0, k - 1  # pm[lo] > c ≥ pm[hi]
                while hi - lo > 1:
                    mid = (lo + hi) >> 1
                    if pm[mid] <= c:
                        hi = mid
                    else:
                        lo = mid
                # a(v) = a_lo + m (v - v_lo) on [v_lo, v_hi]: c v² - m v - (a_lo - m v_lo) = 0
                m = (eay[hi] - eay[lo]) / (ev[hi] - ev[lo])
                q = eay[lo] - m * ev[lo]
                res = (m + np.sqrt(max(m * m + 4.0 * c * q, 0.0))) / (2.0 * c)
                if res < ev[lo]:
                    res = ev[lo]
                elif res > ev[hi]:
                    res = ev[hi]
            if res > v_cap:
                res = v_cap
        out[i] = res


@njit(cache=True)
def _long_limit(v, ay, ev, hinv, eay, elong, p):
    """Longitudinal limit elong(v) reduced by the superellipse share of the used lateral ay."""
    lo, w = _locate(v, ev, hinv)
    lat = eay[lo] + w * (eay[lo + 1] - eay[lo])
    a = elong[lo] + w * (elong[lo + 1] - elong[lo])
    if a <= 0.0:
        return a  # beyond top speed: drag is not relieved by cornering
    if lat <= 0.0:
        return 0.0
    r = abs(ay) / lat
    if r >= 1.0:
        return 0.0
    if p == 2.0:
        return a * np.sqrt(1.0 - r * r)
    return a * (1.0 - r**p) ** (1.0 / p)


@njit(cache=True)
def _pass(kappa, vlim, ds, ev, hinv, eay, elong, p, start, v0, step, n_steps, out):
    """One sweep from index `start` in direction `step` (±1) over n_steps (wrapping modulo M).

    dv²/ds = 2·a(v, v²κ) with a the longitudinal limit (forward: net acceleration; backward: net
    deceleration, so v² grows against the driving direction), integrated by Heun's method on v²
    and clipped to the lateral limit vlim. Writes out[start] = min(v0, vlim) and the swept points.
    """
    m = kappa.shape[0]
    i = start
    v = min(v0, vlim[i])
    out[i] = v
    for _ in range(n_steps):
        j = (i + step) % m
        a0 = _long_limit(v, v * v * kappa[i], ev, hinv, eay, elong, p)
        w2 = v * v + 2.0 * ds * a0
        if w2 < 0.0:
            w2 = 0.0
        w = np.sqrt(w2)
        a1 = _long_limit(w, w2 * kappa[j], ev, hinv, eay, elong, p)
        v2 = v * v + ds * (a0 + a1)  # Heun on v²: trapezoid of the two slopes 2a
        if v2 < 0.0:
            v2 = 0.0
        v = np.sqrt(v2)
        if v > vlim[j]:
            v = vlim[j]
        out[j] = v
        i = j


@njit(cache=True)
def _profile(kappa, ds, ev, hinv, eay, eax, eaxn, p, p_accel, v_cap, closed, v_start, v_end, vlat, vf, vb, v):
    """Lateral limit, forward and backward passes and their minimum, written into the outputs.

    p, p_accel: superellipse exponents of the braking (backward) and accelerating (forward) pass.

    Closed laps: the slowest point i0 of the lateral limit is attained by the periodic solution
    (no pass can undercut the global minimum of the limit, since the net forward acceleration is
    ≥ 0 below top speed and braking only raises v backwards), so both passes start exact there and
    sweep once round the lap; the last step of each lands back on i0 continuously.
    """
    m = kappa.shape[0]
    _lateral_limit(kappa, ev, eay, v_cap, vlat)
    if closed:
        i0 = 0
        for i in range(m):
            if vlat[i] < vlat[i0]:
                i0 = i
        _pass(kappa, vlat, ds, ev, hinv, eay, eax, p_accel, i0, vlat[i0], 1, m - 1, vf)
        _pass(kappa, vlat, ds, ev, hinv, eay, eaxn, p, i0, vlat[i0], -1, m - 1, vb)
    else:
        _pass(kappa, vlat, ds, ev, hinv, eay, eax, p_accel, 0, v_start, 1, m - 1, vf)
        _pass(kappa, vlat, ds, ev, hinv, eay, eaxn, p, m - 1, v_end, -1, m - 1, vb)
    for i in range(m):
        v[i] = min(vf[i], vb[i])


# --------------------------------------------------------------------------- Python face


def _grid_hinv(ev: FloatArray) -> float:
    """1/spacing for a uniform speed grid (fast lookup in the kernels), else 0."""
    h = np.diff(ev)
    return float(1.0 / h[0]) if np.allclose(h, h[0], rtol=1e-9, atol=0.0) else 0.0


def _envelope_arrays(envelope: Envelope) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    ev = np.ascontiguousarray(envelope.v, dtype=float)
    eay = np.ascontiguousarray(envelope.ay_max, dtype=float)
    eax = np.ascontiguousarray(envelope.ax_max, dtype=float)
    eaxn = np.ascontiguousarray(envelope.ax_min, dtype=float)
    return ev, eay, eax, eaxn


def _speed_cap(envelope: Envelope) -> float:
    return float(min(envelope.top_speed, envelope.v[-1]))


def lateral_limit(curvature: FloatArray, envelope: Envelope) -> FloatArray:
    """Speed [m/s] per point at which v²|κ| = a_y,max(v), capped at the envelope's top speed.

    With downforce a_y,max grows with v, so this is the lowest root of the fixed point, solved
    exactly per envelope grid interval (a_y,max is piecewise linear there). shape (M,) → (M,).
    """
    kappa = np.ascontiguousarray(curvature, dtype=float)
    ev, eay, _, _ = _envelope_arrays(envelope)
    out = np.empty_like(kappa)
    _lateral_limit(kappa, ev, eay, _speed_cap(envelope), out)
    return out


def speed_profile(
    curvature: FloatArray,
    ds: float,
    envelope: Envelope,
    *,
    closed: bool = True,
    v_start: float | None = None,
    v_end: float | None = None,
) -> SpeedProfile:
    """Quasi-steady-state speed profile of a path given by its curvature at uniform spacing.

    Parameters
    ----------
    curvature : ndarray, shape (M,), 1/m
        Signed path curvature at points s = i·ds (only |κ| matters on a flat road).
    ds : float, m
        Point spacing.
    envelope : Envelope
        The performance envelope P; pass `envelope.scaled(f)` for a reduced one.
    closed : bool
        A closed lap (point M-1 is followed by point 0): solved periodic, v_start/v_end unused.
    v_start, v_end : float or None, m/s
        Open paths only: upper bounds on the speed at the first and the last point (None: only
        the lateral limit). v_start = 0 is a standing start; v_end = 0 stops at the end.

    Returns
    -------
    SpeedProfile
        s, v, t, ax, ay of shape (M,) and the lap time [s].
    """
    kappa = np.ascontiguousarray(curvature, dtype=float)
    if kappa.ndim != 1 or kappa.size < (3 if closed else 2):
        raise TrackError(f"curvature must be a 1-D array of at least 3 points, got shape {kappa.shape}")
    if not np.all(np.isfinite(kappa)):
        raise TrackError("curvature must be finite everywhere")
    if not (np.isfinite(ds) and ds > 0.0):
        raise ConfigError(f"ds must be a positive spacing in m, got {ds}")
    if closed and (v_start is not None or v_end is not None):
        raise ConfigError("v_start/v_end apply to open paths only (closed=False)")
    for name, val in (("v_start", v_start), ("v_end", v_end)):
        if val is not None and not (np.isfinite(val) and val >= 0.0):
            raise ConfigError(f"{name} must be a speed ≥ 0 in m/s, got {val}")
    ev, eay, eax, eaxn = _envelope_arrays(envelope)
    cap = _speed_cap(envelope)
    m = kappa.size
    vlat, vf, vb, v = (np.empty(m) for _ in range(4))
    _profile(
        kappa,
        float(ds),
        ev,
        _grid_hinv(ev),
        eay,
        eax,
        eaxn,
        float(envelope.exponent),
        envelope.accel_exponent,
        cap,
        bool(closed),
        np.inf if v_start is None else float(v_start),
        np.inf if v_end is None else float(v_end),
        vlat,
        vf,
        vb,
        v,
    )
    return _assemble(kappa, float(ds), v, closed)


def _assemble(kappa: FloatArray, ds: float, v: FloatArray, closed: bool) -> SpeedProfile:
    m = v.size
    s = np.arange(m) * ds
    v2 = v * v
    if closed:
        v_next = np.roll(v, -1)
        seg = 2.0 * ds / np.maximum(v + v_next, 1e-9)
        t = np.concatenate([[0.0], np.cumsum(seg[:-1])])
        lap_time = float(t[-1] + seg[-1])
        ax = (np.roll(v2, -1) - np.roll(v2, 1)) / (4.0 * ds)
    else:
        seg = 2.0 * ds / np.maximum(v[:-1] + v[1:], 1e-9)
        t = np.concatenate([[0.0], np.cumsum(seg)])
        lap_time = float(t[-1])
        ax = np.gradient(v2, ds) / 2.0
    return SpeedProfile(s=s, v=v, t=t, lap_time=lap_time, ax=ax, ay=v2 * kappa, closed=closed)


def lap_time_estimate(line_circuit: Circuit, envelope: Envelope) -> SpeedProfile:
    """QSS lap on a closed line given as a Circuit (e.g. `line_as_circuit`): its own κ and ds."""
    return speed_profile(line_circuit.curvature, line_circuit.ds, envelope, closed=True)
