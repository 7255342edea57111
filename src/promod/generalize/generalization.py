"""Algorithm 1 end to end: a target trajectory for a circuit the driver has never seen.

`generalize_track` runs BuildDrivingLine, EstimateVariance, sampling and Reconstruct and
EstimateSpeed, and fits the (x, y, Δt) target on the lines: only the circuit's boundaries, the
driver's experience elsewhere and the car's envelope go in, never the circuit's demonstrations.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from promod._io import atomic_dir, dumps_json
from promod._types import FloatArray
from promod.errors import ModelError
from promod.generalize.driving_line import build_driving_line
from promod.generalize.experience import Experience
from promod.generalize.reconstruct import dy_promp, lines_on_grid, sample_dy, to_grid
from promod.generalize.speed import estimate_speed, offset_geometry, reduced_envelope, vehicle_envelope
from promod.generalize.variance import DEFAULT_STRIDE_M, DEFAULT_WINDOW_M, estimate_variance
from promod.lapsim.envelope import Envelope
from promod.model.target_lines import TargetLines
from promod.model.target_trajectory import TargetTrajectory
from promod.track import Circuit
from promod.vehicle import VehicleParams

__all__ = ["Generalization", "generalize_track"]

FORMAT = "promod.generalization"
FORMAT_VERSION = 1
TARGET_FILE = "target.npz"
LINES_FILE = "lines.npz"
META_FILE = "generalization.json"


@dataclass(frozen=True, eq=False)
class Generalization:
    """A predicted target trajectory on a new circuit and where it came from.

    Attributes
    ----------
    track : str
    target : TargetTrajectory
        The (x, y, Δt) target fitted on the sampled lines with their QSS speeds on the envelope
        scaled by `envelope_fraction`.
    matches : list of dict
        Per window {s_start_m, s_end_m, source_track, source_s_m, mirrored, distance}: the
        stretch of this circuit (its reference-line s) where the window dominates the blend,
        the known track it matched and where there.
    line_std_m : ndarray, shape (K,), m
        Standard deviation of the predicted lateral offset at each grid point of `target.s`.
    envelope_fraction : float
        Share of the envelope of the speeds.
    qss_lap_time_s : float
        Median QSS lap time of the sampled lines at that share.
    windows : int
        Number of windows of EstimateVariance.
    lines_x, lines_y : ndarray, shape (samples, K), m
        The sampled lines at the grid `target.s`.
    line_kappa, line_step, line_s : ndarray, shape (samples, K_line)
        Each sampled line's curvature [1/m], arc length to its next point [m] and circuit s [m]
        at the mean line's grid: what EstimateSpeed needs to give the lines other speeds.
    mean_n : ndarray, shape (K,), m
        The mean line's offset from the reference line at `target.s`.
    driver : str
    time_s : float
        Wall time of `generalize_track` (all steps to the fitted target).
    pace_shape : (float, float)
        The driver's split of a share between the lateral and the longitudinal limits
        (`Experience.pace_shape`), which every share's speeds use.
    """

    track: str
    target: TargetTrajectory
    matches: list[dict[str, Any]]
    line_std_m: FloatArray
    envelope_fraction: float
    qss_lap_time_s: float
    windows: int
    lines_x: FloatArray
    lines_y: FloatArray
    line_kappa: FloatArray
    line_step: FloatArray
    line_s: FloatArray
    mean_n: FloatArray
    driver: str
    time_s: float = float("nan")
    pace_shape: tuple[float, float] = (1.0, 1.0)

    @property
    def samples(self) -> int:
        return int(self.lines_x.shape[0])

    def with_envelope(
        self,
        circuit: Circuit,
        fraction: float,
        params: VehicleParams | None = None,
        *,
        envelope: Envelope | None = None,
    ) -> Generalization:
        """The same lines on `circuit` with the speeds of another envelope share (EstimateSpeed
        again, no new samples): what each warm-up lap drives."""
        if not np.isclose(circuit.length, self.target.length, rtol=1e-6):
            raise ModelError(
                f"generalization of {self.track!r} ({self.target.length:.1f} m) does not fit "
                f"{circuit.name!r} ({circuit.length:.1f} m)"
            )
        env = envelope if envelope is not None else vehicle_envelope(_need(params))
        target, laps = _fit_target(
            circuit,
            self.target.s,
            self.lines_x,
            self.lines_y,
            self.line_kappa,
            self.line_step,
            self.line_s,
            _target_envelope(env, fraction, self.pace_shape),
            self.driver,
        )
        return replace(self, target=target, envelope_fraction=float(fraction), qss_lap_time_s=float(np.median(laps)))

    def summary(self) -> dict[str, Any]:
        """JSON figures of `promod generalize` (less its time, which the caller measures)."""
        std = np.asarray(self.line_std_m)
        return {
            "track": self.track,
            "length_m": float(self.target.length),
            "samples": self.samples,
            "windows": self.windows,
            "line_std_m": {"median": float(np.median(std)), "p90": float(np.percentile(std, 90))},
            "qss_lap_time_s": float(self.qss_lap_time_s),
            "envelope_fraction": float(self.envelope_fraction),
            "pace_shape": [float(x) for x in self.pace_shape],
            "matches": [
                {k: m[k] for k in ("s_start_m", "s_end_m", "source_track", "source_s_m", "mirrored")}
                for m in self.matches
            ],
        }

    # ------------------------------------------------------------------------------- files

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the directory `path` (target.npz, lines.npz, generalization.json) atomically:
        built beside it under a temporary name, then renamed over it."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.exists() and not (path / META_FILE).is_file():
            raise ModelError(f"{path}: exists and is not a generalization directory; choose another --out")
        with atomic_dir(path) as tmp:
            self.target.save(tmp / TARGET_FILE)
            np.savez_compressed(
                tmp / LINES_FILE,
                x=self.lines_x,
                y=self.lines_y,
                line_std_m=self.line_std_m,
                mean_n=self.mean_n,
                kappa=self.line_kappa,
                step=self.line_step,
                s=self.line_s,
            )
            meta = {
                "format": FORMAT,
                "version": FORMAT_VERSION,
                "track": self.track,
                "driver": self.driver,
                "envelope_fraction": self.envelope_fraction,
                "pace_shape": list(self.pace_shape),
                "qss_lap_time_s": self.qss_lap_time_s,
                "windows": self.windows,
                "matches": self.matches,
                "time_s": self.time_s if np.isfinite(self.time_s) else None,
            }
            (tmp / META_FILE).write_text(dumps_json(meta, indent=2) + "\n", encoding="utf-8")
        return path

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Generalization:
        """Read a directory written by `save`; ModelError when it is missing or broken."""
        path = Path(path)
        try:
            meta = json.loads((path / META_FILE).read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise ModelError(f"{path}: no {META_FILE}; write it with `promod generalize TRACK --out {path}`") from None
        except ValueError as exc:
            raise ModelError(f"{path / META_FILE}: invalid JSON: {exc}") from None
        if meta.get("format") != FORMAT or meta.get("version") != FORMAT_VERSION:
            raise ModelError(f"{path}: not a generalization of format {FORMAT} v{FORMAT_VERSION}; generalize again")
        target = TargetTrajectory.load(path / TARGET_FILE)
        try:
            with np.load(path / LINES_FILE, allow_pickle=False) as z:
                arrays = {k: np.asarray(z[k], dtype=float) for k in z.files}
            return cls(
                meta["track"],
                target,
                list(meta["matches"]),
                arrays["line_std_m"],
                float(meta["envelope_fraction"]),
                float(meta["qss_lap_time_s"]),
                int(meta["windows"]),
                arrays["x"],
                arrays["y"],
                arrays["kappa"],
                arrays["step"],
                arrays["s"],
                arrays["mean_n"],
                str(meta["driver"]),
                float("nan") if meta.get("time_s") is None else float(meta["time_s"]),
                _shape(meta.get("pace_shape")),
            )
        except (OSError, KeyError, ValueError) as exc:
            raise ModelError(f"{path}: generalization is incomplete ({exc!r}); generalize again") from exc


def _shape(x: Any) -> tuple[float, float]:
    """A stored pace shape; (1, 1) in directories that predate it."""
    a, b = (float(v) for v in (x or (1.0, 1.0)))
    return a, b


def _need(params: VehicleParams | None) -> VehicleParams:
    if params is None:
        raise ModelError("generalization: pass the vehicle parameters or its envelope")
    return params


def _fit_target(
    circuit: Circuit,
    s_grid: FloatArray,
    x: FloatArray,
    y: FloatArray,
    kappa: FloatArray,
    step: FloatArray,
    s_line: FloatArray,
    envelope: Envelope,
    driver: str,
) -> tuple[TargetTrajectory, FloatArray]:
    """EstimateSpeed on each line, its speeds put on the circuit's grid, and the target fitted."""
    v, laps = estimate_speed(kappa, step, envelope)
    lines = TargetLines(
        np.asarray(s_grid, float), float(circuit.length), x, y, to_grid(s_line, v, s_grid, circuit.length)
    )
    return TargetTrajectory.fit_lines(lines, circuit, driver=driver, track=circuit.name), laps


def generalize_track(
    circuit: Circuit,
    experience: Experience,
    params: VehicleParams,
    *,
    samples: int = 32,
    rng: np.random.Generator,
    envelope_fraction: float = 1.0,
    window_m: float = DEFAULT_WINDOW_M,
    stride_m: float = DEFAULT_STRIDE_M,
    mean_offset: bool = False,
    envelope: Envelope | None = None,
) -> Generalization:
    """Algorithm 1 on `circuit`: the driver's predicted target trajectory there.

    Parameters
    ----------
    circuit : Circuit
        The new circuit (only its boundaries are used).
    experience : Experience
        The driver's corner experience on known tracks (`load_experience`).
    params : VehicleParams
        The car; its envelope P gives the speeds.
    samples : int
        N_samples lines drawn (≥ 2).
    rng : numpy Generator
        The draws.
    envelope_fraction : float
        Share of P for the speeds (the warm-up starts below 1), split between the limits by the
        experience's `pace_shape`.
    window_m, stride_m : float, m
        EstimateVariance's window and stride.
    mean_offset : bool
        Centre the samples on the matched corners' mean offset instead of on the mean line
        (Algorithm 1: μ_w^dy' = 0, False).
    envelope : Envelope, optional
        P itself, when already computed (else from `params`, once per process).

    Returns
    -------
    Generalization
    """
    t0 = time.perf_counter()
    if samples < 2:
        raise ModelError(f"generalize {circuit.name!r}: needs at least 2 samples, got {samples}")
    env = envelope if envelope is not None else vehicle_envelope(params)
    mean_line = build_driving_line(circuit, spacing=experience.spacing, **experience.band)
    est = estimate_variance(mean_line, experience, window_m=window_m, stride_m=stride_m)
    promp = dy_promp(mean_line, est.cov, est.mean_dy if mean_offset else None)
    dy = sample_dy(promp, mean_line, samples, rng=rng)
    s_grid = TargetTrajectory.grid(float(circuit.length))
    x, y, _, s_line = lines_on_grid(mean_line, dy, s_grid)
    kappa, step = offset_geometry(mean_line, dy)
    target, laps = _fit_target(
        circuit,
        s_grid,
        x,
        y,
        kappa,
        step,
        s_line,
        _target_envelope(env, envelope_fraction, experience.pace_shape),
        experience.driver,
    )
    # σ of dy at the band's knots, put on the circuit's grid
    phi = mean_line.design
    std_line = np.sqrt(np.clip(np.einsum("ij,ij->i", phi @ promp.cov, phi), 0.0, None))
    order = np.argsort(mean_line.circuit_s)
    std = np.interp(s_grid, mean_line.circuit_s[order], std_line[order], period=circuit.length)
    mean_n = np.interp(s_grid, circuit.s, mean_line.n, period=circuit.length)
    if mean_offset:
        _, _, mean_n, _ = lines_on_grid(mean_line, (mean_line.design @ est.mean_dy)[None], s_grid)
        mean_n = mean_n[0]
    matches = _matches(mean_line, experience, est)
    return Generalization(
        circuit.name,
        target,
        matches,
        std,
        float(envelope_fraction),
        float(np.median(laps)),
        len(est.matches),
        x,
        y,
        kappa,
        step,
        s_line,
        mean_n,
        experience.driver,
        time.perf_counter() - t0,
        experience.pace_shape,
    )


def _target_envelope(env: Envelope, fraction: float, shape: tuple[float, float]) -> Envelope:
    """The envelope a target's speeds come from: the share on cornering and braking, flat out
    where the car accelerates (`reduced_envelope`'s `flat_out`, which says why)."""
    return reduced_envelope(env, fraction, shape, flat_out=True)


def _matches(mean_line, experience: Experience, est) -> list[dict[str, Any]]:
    """Each window's core (where it dominates the blend: `stride` centres about its middle) on
    the circuit's s, with its source track and the source's s there."""
    nb = mean_line.basis.n_basis
    centres = mean_line.basis.centres
    lead = (est.window - est.stride) // 2
    out = []
    for m in est.matches:
        a = (m.start + lead) % nb
        b = (m.start + lead + est.stride) % nb
        src = experience.tracks[m.source]
        s0, s1 = mean_line.circuit_s_at(
            np.array([centres[a] - 0.5 * mean_line.basis.spacing, centres[b] - 0.5 * mean_line.basis.spacing])
        )
        out.append(
            {
                "s_start_m": float(s0),
                "s_end_m": float(s1),
                "source_track": src.name,
                "source_s_m": float(src.s_circuit[(m.source_start + lead) % src.basis.n_basis]),
                "mirrored": bool(m.mirrored),
                "distance": float(m.distance),
            }
        )
    return out
