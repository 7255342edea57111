"""BuildProMP: a driver's corner experience, (dy, κ) per known track, stored beside a model.

Per known track: ridge weights of each lap's lateral offset dy(s) from the track's mean line
(`build_driving_line`) and of that line's curvature κ(s), and the share of the envelope the
driver used there. One .npz, named by an ensemble's ensemble.json or a bundle's manifest.json.
"""

from __future__ import annotations

import json
import os
import zipfile
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from promod._io import atomic_file, dumps_json, write_atomic
from promod._types import FloatArray
from promod.data import Dataset
from promod.data.records import LapData
from promod.errors import DataError, ModelError
from promod.generalize.driving_line import DEFAULT_SPACING, RIDGE, MeanLine, build_driving_line
from promod.generalize.speed import estimate_speed, offset_geometry, reduced_envelope
from promod.lapsim.envelope import Envelope
from promod.lapsim.qss import speed_profile
from promod.model.demonstrations import aim_line
from promod.model.target_trajectory import TargetTrajectory
from promod.promp import Basis, ProMP
from promod.track import Circuit

__all__ = [
    "EXPERIENCE_FILE",
    "Experience",
    "TrackExperience",
    "attach_experience",
    "build_experience",
    "build_promp",
    "fit_pace_shape",
    "lap_surface",
    "experience_from_dataset",
    "experience_path",
    "load_experience",
]

EXPERIENCE_FILE = "experience.npz"
EXPERIENCE_KEY = "experience"
FORMAT = "promod.experience"
FORMAT_VERSION = 1
#: Shrinkage λ of Σ_w^dy towards its diagonal, as `ProMP.fit`: 25 laps give a rank-24 sample
#: covariance of ~300 weights.
SHRINKAGE = 0.1
#: Variance floor of the dy weights [m²]: keeps Σ_w^dy positive definite where laps agree.
FLOOR = 1e-6
#: Elastic-band stiffnesses (bending weight, m²) tried for a driver's mean line. The one nearest
#: the driver's lines in position is kept (1e6 for the shipped driver). Nearest in lap time
#: instead (the band's QSS lap against the driver's own mean line's, 0.998 median for 1e4 and
#: 0.994 for 1e6 on the 12 training circuits) centres the 23 TUMFTM circuits better (median ratio
#: 1.0012 against 1.0044, 18 of 23 within 0.5 % against 15), but its lap-time pace fit puts the
#: lateral share at 0.991: Suzuka completes 81 % of its laps, and IMS runs +1.14 %; so position it is.
BENDINGS = (1.0e4, 1.0e5, 1.0e6)
#: Bracket of the envelope share searched for a driver's pace (Envelope.scaled allows ≤ 1.5).
FRACTION_RANGE = (0.5, 1.5)
#: Lateral and longitudinal shares over which each known track's lap-time surface is tabulated
#: (`lap_surface`, a 5 × 5 grid) and within which the pace shape is fitted.
SURFACE_RANGE = (0.82, 0.999)
#: What `fit_pace_shape` fits the driver's split on by default: "lap_time", the QSS lap on lines
#: sampled about the band against the driver's lap time (a lap-time equivalent), or "speed", the
#: known tracks' aimed speed traces on the driver's own lines (its envelope usage; falls back to
#: "lap_time" where a file carries no speed surfaces). "speed" gave the shipped driver 0.938
#: lateral, 0.976 longitudinal at the 0.946 ceiling (lap time on the band alone: 0.971, 0.910),
#: and on the 23 TUMFTM circuits it did worse: 99.2 % of laps completed (Monza 93.8, Shanghai
#: 87.5; lap time 100 %), median ratio 1.0061 (1.0044), 9 of 23 within 0.5 % (15), 20 within
#: 1 % (22); so it is not the default.
PACE_METHOD = "lap_time"


def dy_covariance(w_dy: FloatArray) -> FloatArray:
    """Σ_w^dy of laps' dy weights (N, n_basis) as `ProMP.fit` forms it: 1/N sample covariance
    shrunk towards its diagonal, plus a floor, so it is positive definite with few laps.

    About the laps' own mean, not about the band. The second moment about the band (the lap
    variance plus the driver's offset from the band: the predictive variance when a new track's
    mean is the band, μ_w^dy' = 0) was tried with a reference driver of human-scale line
    variation: the corridor held 65–80 % of the reference's points on Spa, Norisring, Budapest and
    Sochi instead of 57–69 %, but the pace fitted on lines sampled that way failed (rms 2.3 %, the
    lateral share at its bound 0.999): where band and driver's line are different optima, metres
    apart (kestrevale), the samples swing across the track."""
    w = np.atleast_2d(np.asarray(w_dy, dtype=float))
    dev = w - w.mean(axis=0)
    sample = dev.T @ dev / max(w.shape[0], 1)
    cov = (1.0 - SHRINKAGE) * sample
    cov[np.diag_indices_from(cov)] += SHRINKAGE * np.diag(sample) + FLOOR
    return 0.5 * (cov + cov.T)


@dataclass(frozen=True, eq=False)
class TrackExperience:
    """One known track: the driver's dy weights per lap and the mean line's κ weights.

    Lines are what the driver aimed at when every lap records it (reference drivers), the driven
    paths otherwise (imported logs): `model.demonstrations.fit_target`'s rule (`driver_lines`).

    Attributes
    ----------
    name : str
        The track.
    basis : Basis
        Periodic basis over the track's mean-line length (centres ~`spacing` m apart).
    w_dy : ndarray, shape (N, n_basis), m
        Ridge weights of each lap's dy(s).
    mu_kappa : ndarray, shape (n_basis,), 1/m
        μ_w^κ of the mean line.
    s_circuit : ndarray, shape (n_basis,), m
        The track's reference-line s at each basis centre (to say where a match lies).
    envelope_fraction : float
        The share of the envelope at which the QSS lap on the mean line takes the driver's
        median lap time (NaN when unknown): how hard this driver pushed here.
    lap_time_s : float
        The driver's median lap time on its lines (NaN when unknown).
    lap_surface : ndarray, shape (6,), or None
        The QSS lap on the mean line as a function of the lateral and the longitudinal share
        (`lap_surface`): what `fit_pace_shape` fits the driver's split on, also without the
        track's own laps when it is left out. None when unknown.
    speed_surface : ndarray, shape (6,), or None
        The mean squared relative difference between the QSS speed on the driver's own mean line
        (the band plus μ^dy) and the driver's mean aimed speed there, as a function of the two
        shares (`speed_surface`): what `fit_pace_shape` fits the driver's envelope usage on
        (method "speed"). None when unknown (files that predate it, imported logs).
    """

    name: str
    basis: Basis
    w_dy: FloatArray
    mu_kappa: FloatArray
    s_circuit: FloatArray
    envelope_fraction: float = float("nan")
    lap_time_s: float = float("nan")
    lap_surface: FloatArray | None = None
    speed_surface: FloatArray | None = None

    def __post_init__(self) -> None:
        nb = self.basis.n_basis
        w = np.atleast_2d(np.asarray(self.w_dy, dtype=float))
        if w.shape[1] != nb or np.asarray(self.mu_kappa).shape != (nb,) or np.asarray(self.s_circuit).shape != (nb,):
            raise ModelError(f"experience of {self.name!r}: weights do not match its {nb} basis functions")
        object.__setattr__(self, "w_dy", w)
        object.__setattr__(self, "mu_kappa", np.asarray(self.mu_kappa, dtype=float))
        object.__setattr__(self, "s_circuit", np.asarray(self.s_circuit, dtype=float))
        if self.lap_surface is not None:
            object.__setattr__(self, "lap_surface", np.asarray(self.lap_surface, dtype=float).reshape(6))
        if self.speed_surface is not None:
            object.__setattr__(self, "speed_surface", np.asarray(self.speed_surface, dtype=float).reshape(6))

    @property
    def laps(self) -> int:
        return int(self.w_dy.shape[0])

    @cached_property
    def mu_dy(self) -> FloatArray:
        """μ_w^dy: the mean dy weights (the driver's systematic offset from the band) [m]."""
        return self.w_dy.mean(axis=0)

    @cached_property
    def cov_dy(self) -> FloatArray:
        """Σ_w^dy of the laps (`dy_covariance`)."""
        return dy_covariance(self.w_dy)

    @cached_property
    def kappa_centres(self) -> FloatArray:
        """Φ μ_w^κ at the basis centres [1/m]: the corner shapes windows are compared by."""
        return self.basis.at(self.basis.centres) @ self.mu_kappa

    def promp(self) -> ProMP:
        """The track's ProMP over ("dy", "kappa"): dy with its lap-to-lap covariance, κ with the
        mean line's weights (deterministic: only the floor as variance, no cross terms)."""
        nb = self.basis.n_basis
        cov = np.zeros((2 * nb, 2 * nb))
        cov[:nb, :nb] = self.cov_dy
        cov[nb:, nb:] = FLOOR * np.eye(nb)
        return ProMP(self.basis, ("dy", "kappa"), np.concatenate([self.mu_dy, self.mu_kappa]), cov, RIDGE)


@dataclass(frozen=True, eq=False)
class Experience:
    """A driver's experience: one `TrackExperience` per known track, on one basis spacing.

    Attributes
    ----------
    driver : str
    tracks : tuple of TrackExperience
    spacing : float, m
        Basis-centre spacing used on every track (a new track must use the same).
    band : dict
        Keyword arguments of the elastic band used for every mean line.
    pace_shape : (float, float)
        How the driver splits an envelope share f between the lateral limit (f^a) and the
        longitudinal ones (f^b) (`reduced_envelope`): fitted on the known tracks' speed traces or lap times
        (`fit_pace_shape`); (1, 1), one share for all, in files that predate it.
    pace_fit : dict
        How that fit went: {"lateral_share", "longitudinal_share" (at the ceiling),
        "rms_pct", "one_share_rms_pct", "method", "tracks"}.
    """

    driver: str
    tracks: tuple[TrackExperience, ...]
    spacing: float = DEFAULT_SPACING
    band: Mapping[str, Any] = field(default_factory=dict)
    pace_shape: tuple[float, float] = (1.0, 1.0)
    pace_fit: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.tracks:
            raise ModelError(f"experience of {self.driver!r}: no known track")
        object.__setattr__(self, "tracks", tuple(self.tracks))
        object.__setattr__(self, "band", dict(self.band))
        object.__setattr__(self, "pace_shape", (float(self.pace_shape[0]), float(self.pace_shape[1])))
        object.__setattr__(self, "pace_fit", dict(self.pace_fit))

    @property
    def names(self) -> list[str]:
        return [t.name for t in self.tracks]

    def without(self, names: Iterable[str]) -> Experience:
        """The experience less some tracks (a leave-one-out check); ModelError if none is left.
        The pace shape is fitted again on the tracks kept (from their lap surfaces), so that a
        track left out gives nothing to its own speeds; one share when a surface is missing."""
        drop = set(names)
        kept = tuple(t for t in self.tracks if t.name not in drop)
        if len(kept) == len(self.tracks):
            return self
        exp = Experience(self.driver, kept, self.spacing, self.band)
        if self.pace_shape == (1.0, 1.0) and not self.pace_fit:
            return exp
        method = str(self.pace_fit.get("method", "lap_time"))
        shape, fit = fit_pace_shape(kept, exp.envelope_ceiling(), method=method)
        return replace(exp, pace_shape=shape, pace_fit=fit)

    def envelope_ceiling(self) -> float:
        """The share of the envelope the driver used on its known tracks (median; 1.0 unknown)."""
        f = np.array([t.envelope_fraction for t in self.tracks], dtype=float)
        f = f[np.isfinite(f)]
        return float(np.median(f)) if f.size else 1.0

    # ------------------------------------------------------------------------------- files

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write to one .npz atomically (temporary file, rename).

        dy weights are stored as their mean (float32) plus each lap's deviation (float16, about
        1 mm resolution at ±2 m): a dozen tracks stay within a few hundred kB.
        """
        path = Path(path)
        meta = {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "driver": self.driver,
            "spacing": self.spacing,
            "band": self.band,
            "pace_shape": list(self.pace_shape),
            "pace_fit": self.pace_fit,
            "tracks": [],
        }
        arrays: dict[str, np.ndarray] = {}
        for i, t in enumerate(self.tracks):
            b = t.basis
            meta["tracks"].append(
                {
                    "name": t.name,
                    "length": b.length,
                    "n_basis": b.n_basis,
                    "width": b.width,
                    "envelope_fraction": _json_float(t.envelope_fraction),
                    "lap_time_s": _json_float(t.lap_time_s),
                    "lap_surface": None if t.lap_surface is None else [float(c) for c in t.lap_surface],
                    "speed_surface": None if t.speed_surface is None else [float(c) for c in t.speed_surface],
                    "laps": t.laps,
                }
            )
            arrays[f"t{i}_mu_dy"] = t.mu_dy.astype(np.float32)
            arrays[f"t{i}_dev_dy"] = (t.w_dy - t.mu_dy).astype(np.float16)
            arrays[f"t{i}_mu_kappa"] = t.mu_kappa.astype(np.float32)
            arrays[f"t{i}_s_circuit"] = t.s_circuit.astype(np.float32)
        with atomic_file(path, "wb") as fh:
            np.savez_compressed(fh, meta=np.array(json.dumps(meta)), **arrays)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Experience:
        """Read a file written by `save`; ModelError if it is missing, broken or another format."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
                arrays = {k: np.asarray(z[k], dtype=float) for k in z.files if k != "meta"}
        except FileNotFoundError as exc:
            raise ModelError(f"{path}: no such experience file; build it with `promod models experience`") from exc
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
            raise ModelError(f"{path}: not a readable experience file ({exc}); build it again") from exc
        if not isinstance(meta, dict) or meta.get("format") != FORMAT:
            fmt = meta.get("format") if isinstance(meta, dict) else None
            raise ModelError(f"{path}: not an experience file (format {fmt!r})")
        if meta.get("version") != FORMAT_VERSION:
            raise ModelError(
                f"{path}: experience format version {meta.get('version')}, this promod reads "
                f"{FORMAT_VERSION}; build it again"
            )
        try:
            tracks = []
            for i, tm in enumerate(meta["tracks"]):
                basis = Basis(float(tm["length"]), int(tm["n_basis"]), float(tm["width"]), True)
                w = arrays[f"t{i}_mu_dy"][None] + arrays[f"t{i}_dev_dy"]
                tracks.append(
                    TrackExperience(
                        str(tm["name"]),
                        basis,
                        w,
                        arrays[f"t{i}_mu_kappa"],
                        arrays[f"t{i}_s_circuit"],
                        _nan(tm.get("envelope_fraction")),
                        _nan(tm.get("lap_time_s")),
                        None if tm.get("lap_surface") is None else np.asarray(tm["lap_surface"], dtype=float),
                        None if tm.get("speed_surface") is None else np.asarray(tm["speed_surface"], dtype=float),
                    )
                )
            shape = tuple(float(x) for x in meta.get("pace_shape") or (1.0, 1.0))  # older files: one share
            return cls(
                str(meta["driver"]),
                tuple(tracks),
                float(meta["spacing"]),
                dict(meta.get("band") or {}),
                (shape[0], shape[1]),
                dict(meta.get("pace_fit") or {}),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ModelError(f"{path}: experience file is incomplete ({exc!r}); build it again") from exc


def _json_float(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def _nan(x: Any) -> float:
    return float("nan") if x is None else float(x)


# ----------------------------------------------------------------------------------- building


def build_promp(
    mean_line: MeanLine,
    lines_xy: Sequence[tuple[FloatArray, FloatArray]],
    *,
    lap_time_s: float = float("nan"),
    envelope: Envelope | None = None,
    speeds: Sequence[FloatArray] | None = None,
) -> TrackExperience:
    """BuildProMP of Algorithm 1 on one known track.

    dy is each line's offset along the band's normal at the band's own arc length, which is how
    `reconstruct` puts it back on a new band. κ is the band's curvature, not each lap's: on a new
    track only the band exists, so band is compared with band (and a known track presented as
    new matches itself exactly, a test).

    Parameters
    ----------
    mean_line : MeanLine
        The track's BuildDrivingLine (`build_driving_line`), the reference of dy.
    lines_xy : sequence of (x, y) arrays, m
        Each lap's line as points in order around the lap (any sampling that resolves it).
    lap_time_s : float, s
        The driver's median lap time on these lines (NaN: unknown).
    envelope : Envelope, optional
        The car's full envelope: with a lap time it gives `envelope_fraction` and `lap_surface`.
    speeds : sequence of arrays, m/s, optional
        The driver's speed at each point of each line (aimed speeds): with `envelope` they give
        `speed_surface`.

    Returns
    -------
    TrackExperience
    """
    if len(lines_xy) < 2:
        raise DataError(f"experience on {mean_line.circuit.name!r}: needs at least 2 lines, got {len(lines_xy)}")
    line = mean_line.line
    dy = np.stack([_offsets_on(line, mean_line.s, np.asarray(x, float), np.asarray(y, float)) for x, y in lines_xy])
    w = mean_line.fit_weights(dy)
    fraction, surface = float("nan"), None
    if envelope is not None and np.isfinite(lap_time_s):
        lines = sampled_lines(mean_line, w)
        fraction = pace_fraction(lines, envelope, lap_time_s)
        surface = lap_surface(lines, envelope)
    v_surface = None
    if envelope is not None and speeds is not None and len(speeds) == len(lines_xy):
        v_drv = np.mean(
            [
                _values_on(line, mean_line.s, np.asarray(x, float), np.asarray(y, float), np.asarray(v, float))
                for (x, y), v in zip(lines_xy, speeds, strict=True)
            ],
            axis=0,
        )
        v_surface = speed_surface(mean_line, w.mean(axis=0), v_drv, envelope)
    return TrackExperience(
        mean_line.circuit.name,
        mean_line.basis,
        w,
        mean_line.mu_kappa,
        mean_line.circuit_s_at(mean_line.basis.centres),
        fraction,
        float(lap_time_s),
        surface,
        v_surface,
    )


def _offsets_on(line: Circuit, s_grid: FloatArray, x: FloatArray, y: FloatArray) -> FloatArray:
    """dy [m] of the closed line through (x, y) from `line` at its arc lengths `s_grid` (periodic)."""
    s, n = line.to_frenet(x, y)
    order = np.argsort(s)
    return np.interp(s_grid, np.asarray(s)[order], np.asarray(n)[order], period=line.length)


def _values_on(line: Circuit, s_grid: FloatArray, x: FloatArray, y: FloatArray, v: FloatArray) -> FloatArray:
    """`v` at the points (x, y) of a closed line, read at `line`'s arc lengths `s_grid` (periodic)."""
    s, _ = line.to_frenet(x, y)
    order = np.argsort(s)
    return np.interp(s_grid, np.asarray(s)[order], v[order], period=line.length)


def speed_surface(mean_line: MeanLine, mu_dy: FloatArray, v_driver: FloatArray, envelope: Envelope) -> FloatArray:
    """The mean squared relative speed difference between the QSS on the driver's own mean line
    (the band offset by μ_w^dy) and the driver's speeds `v_driver` at the band's grid, as a
    quadratic in (ln f_lat, ln f_long): 6 coefficients, least squares on a 5 × 5 grid over
    SURFACE_RANGE. Its minimum is the share of each limit the driver used there."""
    kappa, step = offset_geometry(mean_line, (mean_line.design @ np.asarray(mu_dy, float))[None])
    g = np.linspace(*SURFACE_RANGE, 5)
    a, b = np.meshgrid(g, g, indexing="ij")
    mse = []
    for fl, fx in zip(a.ravel(), b.ravel(), strict=True):
        v, _ = estimate_speed(kappa, step, _shape_envelope(envelope, fl, fx))
        mse.append(float(np.mean(np.square(v[0] / v_driver - 1.0))))
    coef, *_ = np.linalg.lstsq(_surface_terms(a.ravel(), b.ravel()), np.array(mse), rcond=None)
    return coef


#: Lines `sampled_lines` draws on a known track (and its seed): the pace is fitted on the mean
#: QSS lap over lines drawn the way Algorithm 1 draws them on a new track.
PACE_SAMPLES = 8
PACE_SEED = 0

#: Lines as the pace fits read them: a closed line as a Circuit, or (curvature, arc length per
#: step), each (B, K), of B lines (`speed.offset_geometry`).
PaceLines = Circuit | tuple[FloatArray, FloatArray]


def sampled_lines(
    mean_line: MeanLine, w_dy: FloatArray, *, samples: int = PACE_SAMPLES
) -> tuple[FloatArray, FloatArray]:
    """`samples` lines about a known track's band, dy ~ N(0, Σ_w^dy) of the driver's laps there
    (`dy_covariance`, a fixed seed), as (curvature, step) for the pace fits.

    Algorithm 1 drives the mean of such lines' QSS laps on a new track (μ_w^dy' = 0, Σ from the
    matched corners), and a line off the band is slower; so the driver's lap time on a known track
    is compared with the same mean, not with the band's own lap, or the warm-up's ceiling would
    count the cost of the driver's line-to-line variation twice.
    """
    rng = np.random.default_rng(PACE_SEED)
    w = rng.multivariate_normal(np.zeros(mean_line.basis.n_basis), dy_covariance(w_dy), size=samples, method="cholesky")
    return offset_geometry(mean_line, w @ mean_line.design.T)


def _mean_lap(lines: PaceLines, envelope: Envelope) -> float:
    """The QSS lap [s] on `lines` (one Circuit, or the mean over (curvature, step) lines)."""
    if isinstance(lines, Circuit):
        return speed_profile(np.asarray(lines.curvature), lines.ds, envelope, closed=True).lap_time
    return float(np.mean(estimate_speed(*lines, envelope)[1]))


def pace_fraction(lines: PaceLines, envelope: Envelope, lap_time_s: float, *, iterations: int = 30) -> float:
    """The envelope share f at which the QSS lap on `lines` takes `lap_time_s` (bisection; the
    QSS lap time falls as f grows). Clipped to FRACTION_RANGE."""
    lo, hi = FRACTION_RANGE

    def lap(f: float) -> float:
        return _mean_lap(lines, reduced_envelope(envelope, f))

    if lap(hi) >= lap_time_s:
        return hi
    if lap(lo) <= lap_time_s:
        return lo
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if lap(mid) > lap_time_s:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def _shape_envelope(envelope: Envelope, f_lat: float, f_long: float) -> Envelope:
    """P with lateral share f_lat and longitudinal share f_long (`reduced_envelope` at share
    f_lat with the shape that gives f_long)."""
    return reduced_envelope(envelope, f_lat, (1.0, float(np.log(f_long) / np.log(f_lat))))


def _surface_terms(f_lat: FloatArray | float, f_long: FloatArray | float) -> FloatArray:
    u, w = np.log(f_lat), np.log(f_long)
    return np.stack(np.broadcast_arrays(np.ones_like(u), u, w, u * u, u * w, w * w), axis=-1)


def lap_surface(lines: PaceLines, envelope: Envelope) -> FloatArray:
    """ln of the QSS lap [s] on `lines` (`_mean_lap`) as a quadratic in (ln f_lat, ln f_long),
    the lateral and the longitudinal share: 6 coefficients, least squares on a 5 × 5 grid over
    SURFACE_RANGE (within about 1e-4 of the exact lap there)."""
    g = np.linspace(*SURFACE_RANGE, 5)
    a, b = np.meshgrid(g, g, indexing="ij")
    laps = [_mean_lap(lines, _shape_envelope(envelope, fl, fx)) for fl, fx in zip(a.ravel(), b.ravel(), strict=True)]
    coef, *_ = np.linalg.lstsq(_surface_terms(a.ravel(), b.ravel()), np.log(laps), rcond=None)
    return coef


def fit_pace_shape(
    tracks: Sequence[TrackExperience], ceiling: float, *, method: str = PACE_METHOD
) -> tuple[tuple[float, float], dict[str, Any]]:
    """How the driver splits its share of the envelope between cornering and the pedals.

    The one share (`pace_fraction` per track, median: `ceiling`) scales the lateral and the
    longitudinal limits alike; a driver need not: near the grip limit in a corner, further from
    the limits under braking and while combining braking with turning (trail braking) or power
    with it. Two shares (lateral f_lat, longitudinal f_long) are fitted by least squares of the
    known tracks' QSS lap on each mean line (`TrackExperience.lap_surface`) against the
    driver's median lap time there, within SURFACE_RANGE; as the exponents of
    `reduced_envelope`'s shape, f_lat = ceiling^a and f_long = ceiling^b, so the share 1 stays P
    itself and the warm-up's lower shares reduce both limits. Kept only when it fits the known
    tracks better than the one share; else (1, 1).

    Lap times identify the split weakly: the 12 training tracks' fit (0.972, 0.909) is carried by
    a few short ones (without ironmere it turns to (0.93, 0.98)), and a fit of the aimed speed
    traces on the driver's own lines splits the other way (0.94 lateral, 0.96–0.99
    longitudinal). The shape is what makes band lines, the lines Algorithm 1 drives, take the
    driver's lap times: a lap-time equivalent, not the driver's g-g diagram, and it also absorbs
    how much faster the band is than the driver's own line on the known tracks (0.73 % on the
    built-in training circuits, 0.21 % on real ones), a property of those tracks.

    Method "speed" (an option; `PACE_METHOD` says why it is not the default) measures the
    driver's envelope usage instead: the two shares minimise the squared relative difference
    between the QSS speed on the driver's own mean line and its aimed speeds over all the known
    tracks' points (`speed_surface`, weighted by track length), kept when they fit those speeds
    better than the one share. Files without speed surfaces fall back to "lap_time".

    Parameters
    ----------
    tracks : sequence of TrackExperience
        The known tracks; those without a lap surface or a lap time are left out.
    ceiling : float
        The one share (`Experience.envelope_ceiling`).
    method : {"speed", "lap_time"}

    Returns
    -------
    shape : (a, b)
    fit : dict
        {"lateral_share", "longitudinal_share", "rms_pct", "one_share_rms_pct", "tracks", "method"}.
    """

    if method not in ("speed", "lap_time"):
        raise ModelError(f"pace shape: unknown method {method!r}; use 'speed' or 'lap_time'")
    if method == "speed":
        with_v = [t for t in tracks if t.speed_surface is not None]
        if with_v and len(with_v) == len(tracks) and SURFACE_RANGE[0] < ceiling < 1.0:
            return _fit_speed_shape(with_v, ceiling)

    known = [t for t in tracks if t.lap_surface is not None and np.isfinite(t.lap_time_s)]
    if len(known) < 3 or not SURFACE_RANGE[0] < ceiling < 1.0:  # two shares need tracks to tell them apart
        return (1.0, 1.0), {}
    coef = np.stack([t.lap_surface for t in known])
    times = np.array([t.lap_time_s for t in known])
    lo, hi = SURFACE_RANGE

    def rms(shares: FloatArray) -> float:
        f = np.clip(shares, lo, hi)
        return float(np.sqrt(np.mean(np.square(np.exp(coef @ _surface_terms(f[0], f[1])) / times - 1.0))))

    return _best_shares(rms, ceiling, tracks=len(known), method="lap_time", fatol=1e-9)


def _fit_speed_shape(tracks: Sequence[TrackExperience], ceiling: float) -> tuple[tuple[float, float], dict[str, Any]]:
    """`fit_pace_shape`'s method "speed": least squares of the known tracks' speed surfaces."""

    coef = np.stack([t.speed_surface for t in tracks])  # type: ignore[misc]
    weight = np.array([t.basis.length for t in tracks])
    weight = weight / weight.sum()
    lo, hi = SURFACE_RANGE

    def rms(shares: FloatArray) -> float:
        f = np.clip(shares, lo, hi)
        return float(np.sqrt(max(float(weight @ (coef @ _surface_terms(f[0], f[1]))), 0.0)))

    return _best_shares(rms, ceiling, tracks=len(tracks), method="speed", fatol=1e-10)


def _best_shares(
    rms: Callable[[FloatArray], float], ceiling: float, *, tracks: int, method: str, fatol: float
) -> tuple[tuple[float, float], dict[str, Any]]:
    """The (lateral, longitudinal) shares minimising `rms` from one share at `ceiling`, as the
    pace shape's exponents (one share, (1, 1), unless two fit better) and the fit's record."""
    from scipy.optimize import minimize

    lo, hi = SURFACE_RANGE
    one = rms(np.array([ceiling, ceiling]))
    res = minimize(rms, np.array([ceiling, ceiling]), method="Nelder-Mead", options={"xatol": 1e-5, "fatol": fatol})
    f_lat, f_long = (float(x) for x in np.clip(res.x, lo, hi))
    two = rms(np.array([f_lat, f_long]))
    fit = {
        "lateral_share": f_lat,
        "longitudinal_share": f_long,
        "rms_pct": 100.0 * two,
        "one_share_rms_pct": 100.0 * one,
        "tracks": tracks,
        "method": method,
    }
    if not two < one:
        return (1.0, 1.0), fit
    return (float(np.log(f_lat) / np.log(ceiling)), float(np.log(f_long) / np.log(ceiling))), fit


def driver_lines(laps: Sequence[LapData], circuit: Circuit, *, with_speeds: bool = False) -> tuple[Any, ...]:
    """The lines of a driver's completed laps and their median lap time [s].

    The aims when every lap recorded one (their time from the aim speeds), else the driven
    paths (their recorded lap times): `fit_target`'s rule. `with_speeds`: a third item, the aimed
    speed [m/s] at each point of each line (None for driven paths).
    """
    done = [lap for lap in laps if lap.completed]
    s_grid = TargetTrajectory.grid(float(circuit.length))
    aims = [aim_line(lap, circuit, s_grid) for lap in done]
    if done and all(a is not None for a in aims):
        times = [float(a.steps()[1].sum()) for a in aims]
        out = [(a.x[0], a.y[0]) for a in aims], float(np.median(times))
        return (*out, [np.asarray(a.v[0], float) for a in aims]) if with_speeds else out
    paths = (
        [(np.asarray(lap.x, float), np.asarray(lap.y, float)) for lap in done],
        float(np.median([lap.lap_time for lap in done])) if done else float("nan"),
    )
    return (*paths, None) if with_speeds else paths


Lines = Sequence[tuple[FloatArray, FloatArray]]


def build_experience(
    driver: str,
    per_track: Mapping[str, tuple[Any, ...]],
    *,
    envelope: Envelope | None = None,
    spacing: float = DEFAULT_SPACING,
    bendings: Sequence[float] = BENDINGS,
    pace_method: str = PACE_METHOD,
    **band,
) -> Experience:
    """The experience of `driver` from {track: (circuit, lines, lap_time_s[, speeds])}, speeds
    the driver's speed at each point of each line (or None); `pace_method` as `fit_pace_shape`.

    The mean line's stiffness is part of the experience: of `bendings` (the elastic band's
    bending weight, m²) the one whose bands lie nearest the driver's lines on the known tracks
    (least mean |μ_w^dy|) is kept, and every new track's band is built with it. Algorithm 1 takes
    the band as the mean line (μ_w^dy' = 0), so the band should be the driver's kind of line: a
    stiff band is close to the minimum-curvature line, a soft one cuts towards the shortest
    path. (On the 12 training circuits the `smooth` driver's lines lie a median 0.14 m from the
    1e4 band and 0.05 m from the 1e6 one, p90 1.3 m and 0.4 m.)
    """
    if "bending" in band:
        bendings = (float(band.pop("bending")),)
    best: tuple[float, list[TrackExperience], float] | None = None
    for bending in bendings:
        tracks = []
        for _, (circuit, lines, lap_time, *rest) in per_track.items():
            mean_line = build_driving_line(circuit, spacing=spacing, bending=bending, **band)
            speeds = rest[0] if rest else None
            tracks.append(build_promp(mean_line, lines, lap_time_s=lap_time, envelope=envelope, speeds=speeds))
        offset = float(np.mean(np.concatenate([np.abs(t.mu_dy) for t in tracks])))
        if best is None or offset < best[0]:
            best = (offset, tracks, bending)
    assert best is not None
    exp = Experience(driver, tuple(best[1]), spacing, {**band, "bending": best[2]})
    shape, fit = fit_pace_shape(exp.tracks, exp.envelope_ceiling(), method=pace_method)
    return replace(exp, pace_shape=shape, pace_fit=fit)


def experience_from_dataset(
    dataset: Dataset | str | os.PathLike[str],
    driver: str,
    circuits: Mapping[str, Circuit],
    *,
    envelope: Envelope | None = None,
    spacing: float = DEFAULT_SPACING,
    pace_method: str = PACE_METHOD,
) -> Experience:
    """The experience of `driver` on each of `circuits` (track name → circuit) from a dataset.

    The aimed speeds (for the speed surfaces of `fit_pace_shape`'s method "speed", about 5 s a
    track) are read only when `pace_method` is "speed"."""
    ds = dataset if isinstance(dataset, Dataset) else Dataset.open(dataset)
    per_track = {}
    for name, circuit in circuits.items():
        laps = ds.laps(driver=driver, track=name, completed=True)
        if len(laps) < 2:
            raise DataError(f"{ds.path}: {driver!r} needs at least 2 completed laps on {name!r} for its experience")
        per_track[name] = (circuit, *driver_lines(laps, circuit, with_speeds=pace_method == "speed"))
    return build_experience(driver, per_track, envelope=envelope, spacing=spacing, pace_method=pace_method)


# ----------------------------------------------------------------------------------- beside a model


def experience_path(model_path: str | os.PathLike[str]) -> Path:
    """Where the experience of the model at `model_path` is (bundle or ensemble directory);
    ModelError when the model names none."""
    path = Path(model_path)
    for spec_name in ("ensemble.json", "manifest.json"):
        spec_path = path / spec_name
        if spec_path.is_file():
            try:
                spec = json.loads(spec_path.read_text(encoding="utf-8"))
            except ValueError as exc:
                raise ModelError(f"{spec_path}: invalid JSON: {exc}") from None
            name = spec.get(EXPERIENCE_KEY) if isinstance(spec, dict) else None
            if name:
                return path / str(name)
            raise ModelError(
                f"{path}: the model carries no experience (no {EXPERIENCE_KEY!r} in {spec_name}); "
                "build it with `promod models experience`"
            )
    raise ModelError(f"{path}: not a model (no ensemble.json, no manifest.json)")


def load_experience(model_path: str | os.PathLike[str]) -> Experience:
    """The experience a model carries: a bundle dir, an ensemble dir, or a shipped model name."""
    from promod.model.library import resolve_model

    return Experience.load(experience_path(resolve_model(model_path)))


def attach_experience(model_path: str | os.PathLike[str], experience: Experience) -> Path:
    """Store `experience` beside the model at `model_path` and name it in the model's
    ensemble.json or manifest.json (both rewritten atomically). Returns the file written."""
    path = Path(model_path)
    spec_path = path / ("ensemble.json" if (path / "ensemble.json").is_file() else "manifest.json")
    if not spec_path.is_file():
        raise ModelError(f"{path}: not a model (no ensemble.json, no manifest.json)")
    out = experience.save(path / EXPERIENCE_FILE)
    spec = json.loads(spec_path.read_text(encoding="utf-8"))
    spec[EXPERIENCE_KEY] = EXPERIENCE_FILE
    files = spec.get("files") if spec_path.name == "manifest.json" else None
    if isinstance(files, list) and EXPERIENCE_FILE not in files:
        files.append(EXPERIENCE_FILE)
    text = dumps_json(spec, indent=2, sort_keys=spec_path.name == "manifest.json") + "\n"
    write_atomic(spec_path, text)
    return out


def experience_for_model(
    model_path: str | os.PathLike[str],
    demos: str | os.PathLike[str],
    *,
    driver: str | None = None,
    tracks: Sequence[str] | None = None,
    track_files: Sequence[str] = (),
    envelope: Envelope | None = None,
) -> dict[str, Any]:
    """Build the experience of a model's driver from its demonstrations and store it beside the
    model (`attach_experience`). Default driver and tracks: those the model was trained on.

    Returns
    -------
    dict
        {"path", "driver", "tracks", "laps", "bytes", "envelope_ceiling"}.
    """
    from promod.model.demonstrations import dataset_circuits
    from promod.model.ensemble import load_model

    path = Path(model_path)
    bundle = load_model(path)[0]
    driver = driver or bundle.extra.get("driver")
    if not driver:
        raise DataError(f"{path}: the model names no driver; pass --driver")
    ds = Dataset.open(demos)
    names = list(tracks) if tracks else list(bundle.extra.get("tracks") or ds.tracks)
    missing = [t for t in names if t not in ds.tracks]
    if missing:
        raise DataError(f"{ds.path}: no laps on {missing[0]!r}; tracks: {', '.join(ds.tracks)}")
    exp = experience_from_dataset(ds, driver, dataset_circuits(ds, names, track_files), envelope=envelope)
    out = attach_experience(path, exp)
    return {
        "path": str(out),
        "driver": driver,
        "tracks": exp.names,
        "laps": sum(t.laps for t in exp.tracks),
        "bytes": out.stat().st_size,
        "envelope_ceiling": exp.envelope_ceiling(),
    }
