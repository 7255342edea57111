"""The Global Target Trajectory: one driver's distribution of driving lines on one track.

A ProMP over the reference-line distance s with the variables x, y (world position, m) and dt (the
time from grid point k to k+1, s), fitted on the driver's completed laps, each re-spaced along its
own line first (`smooth_line`), with a periodic basis (Löckel et al., "Global Target Trajectory",
Eq. (1)–(6)). Samples, the mean and each lap's own reconstruction are handed on as `TargetLines`.
"""

from __future__ import annotations

import json
import os
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import cached_property
from pathlib import Path

import numpy as np
import scipy.linalg as sla

from promod._io import atomic_file, dumps_json
from promod._types import FloatArray
from promod.data.records import LapData
from promod.errors import DataError, ModelError
from promod.model.target_lines import TargetLines
from promod.promp import Basis, ProMP
from promod.track import Circuit

__all__ = ["SMOOTHING", "VARIABLES", "TargetTrajectory", "smooth_line", "smooth_weights"]

VARIABLES = ("x", "y", "dt")
#: Basis-centre spacing [m]. x, y are world coordinates, which bend sharply in a hairpin: at
#: 30 m a lap's reconstruction misses halvorsund's 17 m hairpin by 1.2 m (12 % in speed), at
#: 15 m by 0.2 m (2 %), at 10 m by 0.06 m (0.9 %).
DEFAULT_SPACING = 12.0
V_MAX = 150.0  # m/s: a sampled dt is clipped at ds / V_MAX, so a target line never outruns this
V_MIN = 1e-3  # m/s: lower clip of the target speed (TargetLines needs v > 0)
LENGTH_TOL = 1e-3  # relative: a lap's track_length must match the circuit's length this well
MIN_COVER = 0.9  # a completed lap must cover at least this share of the lap in s
#: Second-difference penalty on the x, y weights that place the re-spaced points, relative to
#: the mean diagonal of ΦᵀΦ (`smooth_line`). At 12 m spacing on a 2 m grid the mean speed is off
#: the aimed one by 1.6 % rms / 17.6 % max at Shanghai unsmoothed, 0.93 / 9.8 at 1e-5 and
#: 0.62 / 6.4 at 2e-4; on the 12 built-in circuits 0.27–0.72 / 2.0–6.2 unsmoothed and
#: 0.08–0.22 / 0.8–2.4 at 2e-4 (apex speeds −1.1 … +0.8 % off, −3.2 … +2.2 % unsmoothed). The
#: line stays the laps' (halvorsund's 17 m hairpin at 10 m spacing: 0.057 m off, 0.055 m
#: unsmoothed).
SMOOTHING = 2e-4
RETIME_REACH = 8  # grid steps either side searched for the segment a smoothed point lies on
FORMAT = "promod.target_trajectory"
FORMAT_VERSION = 1


@dataclass(frozen=True, eq=False)
class TargetTrajectory:
    """A driver's Global Target Trajectory on a track: a ProMP over (x, y, dt) on a grid of s.

    Attributes
    ----------
    promp : ProMP
        Weight distribution with variables ("x", "y", "dt") on a periodic basis over [0, length).
    s : ndarray, shape (M,), m
        Uniform grid 0, ds, …, length - ds of the circuit's reference-line distance.
    length : float, m
        The circuit's length (period of s).
    driver, track : str
        Whose lines, on which circuit.
    smoothing : float
        How the laps were re-spaced and re-timed before the fit (`smooth_line`; 0: not at all,
        as in targets saved before it existed); `reconstruct` treats laps the same way.
    """

    promp: ProMP
    s: FloatArray
    length: float
    driver: str
    track: str
    smoothing: float = 0.0

    def __post_init__(self) -> None:
        s = np.array(self.s, dtype=float)
        m = s.shape[0] if s.ndim == 1 else 0
        if m < 8 or not np.allclose(s, np.arange(m) * (self.length / m), atol=1e-9 * self.length):
            raise ModelError(
                f"target trajectory: s must be the uniform grid k·length/M (M ≥ 8) over "
                f"[0, {self.length}), got shape {s.shape}"
            )
        missing = [v for v in VARIABLES if v not in self.promp.variables]
        if missing:
            raise ModelError(f"target trajectory: the ProMP lacks variables {missing}")
        if not (self.promp.basis.periodic and np.isclose(self.promp.basis.length, self.length)):
            raise ModelError("target trajectory: the ProMP needs a periodic basis over the lap length")
        s.setflags(write=False)
        object.__setattr__(self, "s", s)
        object.__setattr__(self, "length", float(self.length))
        object.__setattr__(self, "driver", str(self.driver))
        object.__setattr__(self, "track", str(self.track))
        if not (np.isfinite(self.smoothing) and self.smoothing >= 0):
            raise ModelError(f"target trajectory: smoothing must be ≥ 0, got {self.smoothing}")
        object.__setattr__(self, "smoothing", float(self.smoothing))

    # ----------------------------------------------------------------------------- fitting

    @classmethod
    def fit(
        cls,
        laps: Sequence[LapData],
        circuit: Circuit,
        *,
        spacing: float = DEFAULT_SPACING,
        ds_grid: float = 2.0,
        ridge: float = 1e-6,
        shrinkage: float = 0.1,
        floor: float | Sequence[float] | None = None,
        smoothing: float = SMOOTHING,
        driver: str | None = None,
        track: str | None = None,
    ) -> TargetTrajectory:
        """Fit the target trajectory on a driver's completed laps of `circuit`.

        Each completed lap is put on the grid s_k = k·ds (M = round(length / ds_grid) points):
        x, y and the time t are linear in s (s unwrapped and made non-decreasing; grid points
        the lap's samples do not reach, just after or before the start line, are taken from the
        other end of the lap, shifted by a lap and a lap time), and dt_k = t(s_{k+1}) - t(s_k),
        the last step closing at t(s_0) + lap_time, so Σ dt = lap_time. Laps that are not
        completed are left out.

        Parameters
        ----------
        laps : sequence of LapData
            Demonstration laps with s [m] the circuit's reference-line distance, t [s], x, y [m].
        circuit : Circuit
            The circuit driven; its length fixes the grid and the basis period.
        spacing : float, m
            Basis-centre spacing (rounded to a whole number of basis functions per lap).
        ds_grid : float, m
            Grid spacing (rounded so that the grid closes the lap).
        ridge, shrinkage, floor
            See `ProMP.fit`.
        smoothing : float
            Each lap's points re-spaced along its line and re-timed before the fit
            (`smooth_line`); 0: the laps as they are.
        driver, track : str, optional
            Names to record; default the laps' (single) driver and the circuit's name.

        Returns
        -------
        TargetTrajectory
        """
        length = float(circuit.length)
        done = [lap for lap in laps if lap.completed]
        if not done:
            raise DataError(
                f"target trajectory on {circuit.name!r}: no completed laps among {len(laps)}; "
                "select clean laps (LapData.completed) of this track"
            )
        if driver is None:
            names = sorted({lap.driver for lap in done})
            if len(names) != 1:
                raise DataError(
                    f"target trajectory on {circuit.name!r}: laps of several drivers {names}; "
                    "fit one driver at a time, or pass driver= to pool them"
                )
            driver = names[0]
        if not (np.isfinite(ds_grid) and 0 < ds_grid <= length / 8):
            raise ModelError(f"target trajectory: ds_grid must be in (0, {length / 8:.1f}] m, got {ds_grid}")
        s = cls.grid(length, ds_grid)
        demos = np.stack([_lap_on_grid(lap, s, length) for lap in done])
        return cls._fit_grid(
            demos,
            s,
            length,
            spacing,
            ridge,
            shrinkage,
            floor,
            smoothing,
            driver,
            circuit.name if track is None else track,
        )

    @classmethod
    def fit_lines(
        cls,
        lines: TargetLines,
        circuit: Circuit,
        *,
        driver: str,
        track: str | None = None,
        spacing: float = DEFAULT_SPACING,
        ridge: float = 1e-6,
        shrinkage: float = 0.1,
        floor: float | Sequence[float] | None = None,
        smoothing: float = SMOOTHING,
    ) -> TargetTrajectory:
        """Fit the target trajectory on lines with their speed profiles (e.g. the lines a
        driver aimed at, `model.demonstrations.aim_line`), on their own grid `lines.s`.

        dt_k is segment k's length over the mean of its two end speeds, so the lines' speeds
        come back from the fitted distribution (`_lines` inverts this).
        """
        length = float(circuit.length)
        if lines.batch < 2:
            raise DataError(f"target trajectory on {circuit.name!r}: needs at least 2 lines, got {lines.batch}")
        if not np.isclose(lines.length, length, rtol=LENGTH_TOL):
            raise ModelError(
                f"target trajectory: lines of a {lines.length:.1f} m lap on {circuit.name!r} ({length:.1f} m)"
            )
        _, dt = lines.steps()
        demos = np.stack([lines.x, lines.y, dt], axis=2)
        return cls._fit_grid(
            demos,
            lines.s.copy(),
            length,
            spacing,
            ridge,
            shrinkage,
            floor,
            smoothing,
            driver,
            circuit.name if track is None else track,
        )

    @staticmethod
    def grid(length: float, ds_grid: float = 2.0) -> FloatArray:
        """The grid of s a fit uses: M = max(8, round(length / ds_grid)) points over [0, length)."""
        m = max(8, round(length / ds_grid))
        return np.arange(m) * (length / m)

    @classmethod
    def _fit_grid(
        cls,
        demos: FloatArray,
        s: FloatArray,
        length: float,
        spacing: float,
        ridge: float,
        shrinkage: float,
        floor,
        smoothing: float,
        driver: str,
        track: str,
    ) -> TargetTrajectory:
        basis = Basis.with_spacing(length, spacing, periodic=True)
        demos = smooth_line(basis, demos, s, ridge=ridge, smoothing=smoothing)
        promp = ProMP.fit(basis, demos, s=s, variables=VARIABLES, ridge=ridge, shrinkage=shrinkage, floor=floor)
        return cls(promp, s, length, driver, track, smoothing)

    # ----------------------------------------------------------------------------- lines

    @property
    def ds(self) -> float:
        """Grid spacing [m]."""
        return self.length / self.s.shape[0]

    def sample(self, size: int, *, rng: np.random.Generator) -> TargetLines:
        """`size` target lines sampled from the distribution (w* ~ N(μ_w, Σ_w), Eq. (6))."""
        w = self.promp.sample(size, rng=rng)
        wv = w.reshape(w.shape[0], self.promp.n_vars, self.promp.basis.n_basis)
        return self._lines(np.einsum("ij,bvj->biv", self._phi, wv))  # Eq. (6) on the grid

    @cached_property
    def _phi(self) -> FloatArray:
        """Φ at the grid, computed once: a closed loop draws a line per car and lap."""
        return self.promp.basis.at(self.s)

    def mean_lines(self) -> TargetLines:
        """The mean line and its speed profile, a batch of one."""
        return self._lines(self.promp.mean_trajectory(self.s)[None])

    def reconstruct(self, laps: Sequence[LapData]) -> TargetLines:
        """Each lap's own ProMP reconstruction Ψ w_i from its ridge weights (Eq. (3)).

        The target a demonstration lap was following, as the features of training data see it.
        Laps are gridded as in `fit` (all of them must be completed laps of this track).

        Returns
        -------
        TargetLines
            Batch of len(laps), in the order given.
        """
        if not laps:
            raise DataError("target trajectory: reconstruct needs at least one lap")
        bad = [lap.lap for lap in laps if not lap.completed]
        if bad:
            raise DataError(f"target trajectory: laps {bad} are not completed; reconstruct needs clean laps")
        demos = np.stack([_lap_on_grid(lap, self.s, self.length) for lap in laps])
        demos = smooth_line(self.promp.basis, demos, self.s, ridge=self.promp.ridge, smoothing=self.smoothing)
        w = self.promp.weights(demos, self.s)
        return self._lines(self.promp.trajectories(self.s, w))

    def corridor(self, circuit: Circuit, k: float = 2.0) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Lateral offset of the mean line and of its ±kσ band on the circuit's reference line.

        σ is the standard deviation of the lateral position: the per-point covariance of (x, y)
        (diagonal blocks of Ψ Σ_w Ψᵀ) projected onto the reference line's left normal at the
        mean line's s, σ_n² = nᵀ C n.

        Parameters
        ----------
        circuit : Circuit
            The circuit the trajectory was fitted on.
        k : float
            Band half-width in standard deviations, ≥ 0.

        Returns
        -------
        n_mean, n_lo, n_hi : ndarray, shape (M,), m
            Offsets (> 0 left) at the grid `s`: n_mean, n_mean - kσ, n_mean + kσ.
        """
        if not np.isclose(circuit.length, self.length, rtol=LENGTH_TOL):
            raise ModelError(
                f"target trajectory ({self.track!r}, {self.length:.1f} m): corridor on "
                f"{circuit.name!r} of another length ({circuit.length:.1f} m)"
            )
        if not k >= 0:
            raise ModelError(f"target trajectory: corridor k must be ≥ 0, got {k}")
        ix, iy = self.promp.var_index(("x", "y"))
        mean = self.promp.mean_trajectory(self.s)
        s_p, n_mean = circuit.to_frenet(mean[:, ix], mean[:, iy], s_hint=self.s)
        normal = circuit.normal_at(s_p)  # (M, 2)
        c = self.promp.marginal_cov(self.s)[:, [ix, iy]][:, :, [ix, iy]]  # (M, 2, 2)
        sigma = np.sqrt(np.clip(np.einsum("ia,iab,ib->i", normal, c, normal), 0.0, None))
        return n_mean, n_mean - k * sigma, n_mean + k * sigma

    def condition(
        self,
        s: FloatArray | float,
        y: FloatArray,
        cov: FloatArray | float,
        *,
        variables: str | Sequence[str] | None = None,
        taper: FloatArray | None = None,
        joseph: bool = True,
    ) -> TargetTrajectory:
        """A new target trajectory conditioned on an observation; see `ProMP.condition`.

        Parameters
        ----------
        s : float or ndarray, shape (m,), m
            Reference-line distances s' of the observations.
        y : ndarray, shape (q,) or (m, q)
            Observed values of `variables` (x, y in m, dt in s per grid step).
        cov : float or ndarray
            Confidence Σ*_y (positive definite).
        variables : str or sequence of str, optional
            Subset of ("x", "y", "dt"); default all three.
        taper : ndarray, shape (n_basis, n_basis), optional
            Factor matrix F_k (`promod.promp.factor_matrix(self.promp.basis, bandwidth)`).
        joseph : bool
            See `ProMP.condition` (False: the cheaper form feature adaptation uses).
        """
        post = self.promp.condition(s, y, cov, variables=variables, taper=taper, joseph=joseph)
        return replace(self, promp=post)

    def _lines(self, traj: FloatArray) -> TargetLines:
        """TargetLines from trajectories (B, M, n_vars) on the grid."""
        ix, iy, it = self.promp.var_index(VARIABLES)
        x, y = traj[:, :, ix], traj[:, :, iy]
        dt = np.clip(traj[:, :, it], self.ds / V_MAX, None)
        seg = np.hypot(np.roll(x, -1, axis=1) - x, np.roll(y, -1, axis=1) - y)  # k → k+1
        # speed at grid point k: the two segments around it over their two steps
        v = (seg + np.roll(seg, 1, axis=1)) / (dt + np.roll(dt, 1, axis=1))
        return TargetLines(self.s.copy(), self.length, x, y, np.clip(v, V_MIN, None))

    # ----------------------------------------------------------------------------- files

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write to one .npz (arrays plus JSON metadata), atomically (temporary file, rename).

        Returns
        -------
        Path
            The file written (`path` as given; no suffix is added).
        """
        path = Path(path)
        b = self.promp.basis
        meta = {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "length": self.length,
            "driver": self.driver,
            "track": self.track,
            "variables": list(self.promp.variables),
            "ridge": self.promp.ridge,
            "smoothing": self.smoothing,
            "basis": {"length": b.length, "n_basis": b.n_basis, "width": b.width, "periodic": b.periodic},
        }
        with atomic_file(path, "wb") as fh:
            np.savez(fh, mean=self.promp.mean, cov=self.promp.cov, s=self.s, meta=np.array(dumps_json(meta)))
        return path

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> TargetTrajectory:
        """Read a file written by `save`; ModelError if it is missing, broken or another format."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
                mean, cov, s = z["mean"], z["cov"], z["s"]
        except FileNotFoundError as exc:
            raise ModelError(f"{path}: no such target-trajectory file") from exc
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
            raise ModelError(f"{path}: not a readable target-trajectory file ({exc}); save it again") from exc
        fmt = meta.get("format") if isinstance(meta, dict) else None
        if fmt != FORMAT:
            raise ModelError(f"{path}: not a target-trajectory file (format {fmt!r})")
        if meta.get("version") != FORMAT_VERSION:
            raise ModelError(
                f"{path}: target-trajectory format version {meta.get('version')}, this promod "
                f"reads {FORMAT_VERSION}; fit it again"
            )
        try:
            bm = meta["basis"]
            basis = Basis(float(bm["length"]), int(bm["n_basis"]), float(bm["width"]), bool(bm["periodic"]))
            promp = ProMP(basis, tuple(meta["variables"]), mean, cov, float(meta["ridge"]))
            smoothing = float(meta.get("smoothing", 0.0))  # files saved before it: plain ridge weights
            return cls(promp, s, float(meta["length"]), meta["driver"], meta["track"], smoothing)
        except (KeyError, TypeError, ValueError) as exc:
            raise ModelError(f"{path}: target-trajectory metadata is incomplete ({exc!r}); save it again") from exc


# --------------------------------------------------------------------------- weights


def smooth_weights(
    basis: Basis, demos: FloatArray, s: FloatArray, *, ridge: float = 1e-6, smoothing: float = SMOOTHING
) -> FloatArray:
    """Each demonstration's weights with a second-difference penalty (P-splines; `smooth_line`).

    w = argmin ‖Φ w - τ‖² + ε‖w‖² + λ·c·‖D₂ w‖², per variable, with D₂ the periodic second
    difference of neighbouring weights and c the mean diagonal of ΦᵀΦ (so `smoothing` λ does
    not depend on how many grid points a basis function spans). D₂ vanishes on constant and
    linear weight patterns and is 16 on the alternating one, the pattern ΦᵀΦ barely sees: the
    penalty removes the ringing at two centre spacings and leaves the band the basis resolves
    (at 12 m spacing and 2e-4: a 24 m wave keeps 10 % of its amplitude, 30 m 71 %, 36 m 96 %,
    48 m 99.8 %).

    Parameters
    ----------
    basis : Basis
        Periodic.
    demos : ndarray, shape (N, n_s, n_vars)
    s : ndarray, shape (n_s,), m
    ridge, smoothing : float
        ε (absolute, as `promp.ridge_weights`) and λ, both ≥ 0.

    Returns
    -------
    ndarray, shape (N, n_vars, n_basis)
    """
    demos = np.asarray(demos, dtype=float)
    if demos.ndim != 3 or demos.shape[1] != np.shape(s)[0]:
        raise ModelError(f"smooth weights: demos must have shape (N, {np.shape(s)[0]}, n_vars), got {demos.shape}")
    if not (np.isfinite(smoothing) and smoothing >= 0 and np.isfinite(ridge) and ridge >= 0):
        raise ModelError(f"smooth weights: ridge and smoothing must be ≥ 0, got {ridge} and {smoothing}")
    if not np.all(np.isfinite(demos)):
        raise ModelError("smooth weights: demos have non-finite values; drop or fill them first")
    phi = basis.at(s)
    nb = basis.n_basis
    d2 = 2.0 * np.eye(nb) - np.roll(np.eye(nb), 1, axis=1) - np.roll(np.eye(nb), -1, axis=1)
    gram = phi.T @ phi
    gram += ridge * np.eye(nb) + smoothing * float(np.mean(np.diag(gram))) * (d2.T @ d2)
    n, n_s, n_vars = demos.shape
    rhs = phi.T @ demos.transpose(1, 0, 2).reshape(n_s, n * n_vars)
    w = sla.cho_solve(sla.cho_factor(gram, lower=True), rhs)  # (n_basis, N·n_vars)
    return w.reshape(nb, n, n_vars).transpose(1, 2, 0)


def smooth_line(
    basis: Basis, demos: FloatArray, s: FloatArray, *, ridge: float = 1e-6, smoothing: float = SMOOTHING
) -> FloatArray:
    """Each lap's points re-spaced smoothly along its own line, and its dt re-timed to them.

    Why: where the reference line turns tightly, the grid of s spaces a line's points unevenly
    along it (2 m of s carry 0.7 m and then 2.4 m of line at Shanghai's T14 apex), so x, y and
    dt all have a kink there that the Gaussian basis cannot follow. An exact fit rings at two
    centre spacings (24 m), the pattern ΦᵀΦ barely sees (eigenvalues 1e-4 of the largest); the
    ringing of x, y along the line and that of dt do not cancel in the speed (chord over dt),
    which then weaved by ±15–20 % in T14's braking zone. Smoothing dt alone makes it worse. So
    each point moves along the lap's own line to where a smoothed fit of x, y puts it (a
    second-difference penalty on the weights, P-splines, Eilers & Marx 1996), and dt becomes the
    time the lap took between the moved points: the line is the lap's, its points are spaced
    smoothly, the speed at a point is the lap's, and dt is as smooth as the speed.

    Φ w with the penalised weights of `smooth_weights` is a smoothed x, y; each of its points is
    projected onto the lap's own polyline (the segment nearest within `RETIME_REACH` grid steps)
    and the projection, with the lap's time there (interpolated along that segment), replaces
    the lap's point; dt_k is the difference of those times (the last closing with the lap time,
    so Σ dt is unchanged).

    Parameters
    ----------
    basis : Basis
        Periodic.
    demos : ndarray, shape (N, M, 3)
        x, y [m] and dt [s] of N laps on the grid `s` (M points).
    s : ndarray, shape (M,), m
    ridge, smoothing : float
        See `smooth_weights`; smoothing 0 returns `demos` unchanged.

    Returns
    -------
    ndarray, shape (N, M, 3)
    """
    demos = np.asarray(demos, dtype=float)
    if smoothing == 0:
        return demos
    w = smooth_weights(basis, demos[:, :, :2], s, ridge=ridge, smoothing=smoothing)
    f = np.einsum("ij,nvj->niv", basis.at(s), w)  # (N, M, 2) smoothed x, y
    x, y, dt = demos[:, :, 0], demos[:, :, 1], demos[:, :, 2]
    n, m = x.shape
    t0 = np.concatenate([np.zeros((n, 1)), np.cumsum(dt, axis=1)[:, :-1]], axis=1)  # time at point k
    k = np.arange(m)
    best = np.full((n, m), np.inf)
    t_new, x_new, y_new = np.zeros((n, m)), np.zeros((n, m)), np.zeros((n, m))
    for j in range(-RETIME_REACH, RETIME_REACH + 1):
        a = (k + j) % m
        lap_shift = np.floor_divide(k + j, m)  # segments past the lap's end: a lap later
        ax, ay = x[:, a], y[:, a]
        bx, by = np.roll(x, -1, axis=1)[:, a] - ax, np.roll(y, -1, axis=1)[:, a] - ay
        u = ((f[:, :, 0] - ax) * bx + (f[:, :, 1] - ay) * by) / np.maximum(bx * bx + by * by, 1e-12)
        u = np.clip(u, 0.0, 1.0)
        px, py = ax + u * bx, ay + u * by
        dist = np.hypot(px - f[:, :, 0], py - f[:, :, 1])
        t = t0[:, a] + u * dt[:, a] + lap_shift * dt.sum(axis=1, keepdims=True)
        closer = dist < best
        best[closer], t_new[closer] = dist[closer], t[closer]
        x_new[closer], y_new[closer] = px[closer], py[closer]
    dt_new = np.diff(np.concatenate([t_new, t_new[:, :1] + dt.sum(axis=1, keepdims=True)], axis=1), axis=1)
    if not np.all(dt_new > 0):
        raise ModelError(
            f"target trajectory: smoothing {smoothing} moves a line's points past each other "
            f"(min re-timed dt {dt_new.min():.3g} s); fit with a smaller smoothing"
        )
    return np.stack([x_new, y_new, dt_new], axis=2)


# --------------------------------------------------------------------------- gridding


def _lap_on_grid(lap: LapData, grid: FloatArray, length: float) -> FloatArray:
    """One completed lap's x, y, dt at the grid points, shape (M, 3)."""
    where = f"lap {lap.lap} of {lap.driver!r}/{lap.track!r}/{lap.session!r}"
    if np.isfinite(lap.track_length) and not np.isclose(lap.track_length, length, rtol=LENGTH_TOL):
        raise DataError(
            f"{where}: track_length {lap.track_length:.1f} m, the circuit is {length:.1f} m long; "
            "is it a lap of another track?"
        )
    if not (np.isfinite(lap.lap_time) and lap.lap_time > 0):
        raise DataError(f"{where}: a completed lap needs a lap_time > 0, got {lap.lap_time}")
    s, t, x, y = lap.s, lap.t, lap.x, lap.y
    ok = np.isfinite(s) & np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 8:
        raise DataError(f"{where}: fewer than 8 samples with finite s, x and y")
    s, t, x, y = s[ok], t[ok], x[ok], y[ok]
    if not np.isfinite(lap.track_length) and (s.min() < -LENGTH_TOL * length or s.max() > (1 + LENGTH_TOL) * length):
        raise DataError(
            f"{where}: s spans [{s.min():.1f}, {s.max():.1f}] m, outside the circuit's "
            f"[0, {length:.1f}); is it distance travelled or another track?"
        )
    d = (np.diff(s) + 0.5 * length) % length - 0.5 * length  # unwrap across s = 0
    su = s[0] + np.concatenate([[0.0], np.cumsum(d)])
    su -= length * np.round(su[0] / length)  # the lap starts at the start line: su[0] ≈ 0 (or ≈ 0⁻)
    su = np.maximum.accumulate(su)
    keep = np.concatenate([[True], np.diff(su) > 0])
    su, t, x, y = su[keep], t[keep], x[keep], y[keep]
    cover = su[-1] - su[0]
    if not (MIN_COVER * length <= cover <= (2 - MIN_COVER) * length):
        raise DataError(
            f"{where}: covers {cover:.1f} m of s on a {length:.1f} m lap; a completed lap runs "
            "start line to start line once"
        )
    lt = lap.lap_time
    before = su - length < su[0]  # samples of the lap's end, placed before its start
    after = su + length > su[-1]
    ss = np.concatenate([su[before] - length, su, su[after] + length])
    tt = np.concatenate([t[before] - lt, t, t[after] + lt])
    xx = np.concatenate([x[before], x, x[after]])
    yy = np.concatenate([y[before], y, y[after]])
    times = np.interp(grid, ss, tt)
    dt = np.diff(np.append(times, times[0] + lt))
    if np.any(dt <= 0) or not np.all(np.isfinite(dt)):
        raise DataError(
            f"{where}: time does not increase along s on the grid (lap_time {lt:.3f} s vs. the "
            f"samples' span {t[-1] - t[0]:.3f} s?)"
        )
    return np.column_stack([np.interp(grid, ss, xx), np.interp(grid, ss, yy), dt])
