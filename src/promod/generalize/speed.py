"""EstimateSpeed: the QSS speed profile of each sampled line on the performance envelope P.

Speeds come from the car's envelope, not the driver's data (they depend on the car and its setup);
the warm-up uses a reduced envelope (`reduced_envelope`). The (x, y, Δt) target fitted on the
lines with these speeds is what ProMoD drives.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np

from promod._types import FloatArray
from promod.errors import ModelError
from promod.generalize.driving_line import MeanLine
from promod.lapsim.envelope import Envelope, envelope_from_vehicle
from promod.lapsim.qss import speed_profile
from promod.vehicle import VehicleParams

__all__ = ["estimate_speed", "offset_geometry", "reduced_envelope", "vehicle_envelope"]

_ENVELOPES: dict[str, Envelope] = {}


def vehicle_envelope(params: VehicleParams) -> Envelope:
    """`envelope_from_vehicle(params)`, computed once per parameter set in this process (it
    takes seconds; a warm-up re-estimates speeds on the same car many times)."""
    key = json.dumps(params.model_dump(mode="json"), sort_keys=True)
    env = _ENVELOPES.get(key)
    if env is None:
        env = _ENVELOPES[key] = envelope_from_vehicle(params)
    return env


def reduced_envelope(
    envelope: Envelope, fraction: float, shape: tuple[float, float] = (1.0, 1.0), *, flat_out: bool = False
) -> Envelope:
    """The share `fraction` of P for the preparation and warm-up laps.

    `shape` = (a, b) splits the share between the limits the way the driver does: the lateral
    limit gets f_lat = fraction^a, the longitudinal ones f_long = fraction^b (`Experience.pace_shape`,
    fitted on the driver's known tracks; (1, 1): one share for all, and fraction 1 is P itself
    whatever the shape).

    Longitudinal limits as `Envelope.scaled` (forward and braking acceleration times f_long, top
    speed kept). The lateral limit is scaled in speed, a_y'(v) = f · a_y(v / √f) with f = f_lat:
    at every speed the tightest curvature allowed is the full envelope's at v / √f, so every
    corner's QSS speed falls by √f, hairpins included. `Envelope.scaled` multiplies a_y instead,
    which at the lowest speeds, where the limit is the turning circle at full lock (a_y ∝ v²),
    makes a hairpin that needs full lock undriveable at any speed: the QSS crawls through
    Spielberg's Remus at 8 m/s where the reference drives 18 m/s, and the car stalls. Keeping the
    lock part whole instead (as the reference drivers' own reduced envelopes do) leaves the
    hairpin at full speed on every warm-up lap.

    `flat_out`: forward acceleration of P itself, the share on cornering and braking only: the
    speeds a target trajectory is built from (`generalize_track`). The driver's aims lead the car
    on the straights (0.75 m/s median in the training laps) and the policy learnt to answer that;
    with the forward acceleration scaled, the target trails what the car does flat out, leads it
    by 0.2-0.65 m/s above 230 km/h, and the car-policy loop weaves at 2.7 Hz there (the
    steering's 1.8-4 Hz band 10-12 deg std on Hockenheim's and Montreal's straights, 0.4-1.0 deg
    flat out; `benchmarks/steer_weave.py`). The pace fit (`Experience.pace_shape`) keeps the
    scaled forward acceleration: it is a model of the driver's lap time, and refitted flat out it
    moves the braking share to 0.82 and the laps get slower (+0.9 to +1.3 %).
    """
    if not 0.0 < fraction <= 1.5:
        raise ModelError(f"envelope share must be in (0, 1.5], got {fraction}")
    a, b = (float(x) for x in shape)
    if not (a > 0.0 and b > 0.0):
        raise ModelError(f"envelope shape exponents must be > 0, got {shape}")
    f_lat, f_long = fraction**a, fraction**b
    if not (0.0 < f_lat <= 1.5 and 0.0 < f_long <= 1.5):
        raise ModelError(f"envelope share {fraction} with shape {shape} leaves (0, 1.5]: {f_lat:.3f}, {f_long:.3f}")
    out = envelope.scaled(f_long)
    v = np.asarray(envelope.v, dtype=float)
    ay = f_lat * np.interp(v / np.sqrt(f_lat), v, np.asarray(envelope.ay_max, dtype=float))
    if flat_out:
        out = replace(out, ax_max=np.asarray(envelope.ax_max, dtype=float).copy())
    return replace(out, ay_max=ay)


def offset_geometry(mean_line: MeanLine, dy: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Curvature [1/m] and arc length per grid step [m] of the lines dy left of the mean line,
    each (B, K) at the mean line's grid.

    Exact for a curve offset by d(s) along the normal of a base curve of curvature k(s):

        κ = [(1 − k d)(k (1 − k d) + d'') + d' (2 k d' + k' d)] / ((1 − k d)² + d'²)^{3/2}

    with |p'| = √((1 − k d)² + d'²) the arc length per unit s. k is the band's own (spline)
    curvature and d', d'' central differences of the smooth RBF offsets, so no noise is added:
    finite differences of the sampled points instead overestimate a hairpin's curvature by a
    third (their spacing shrinks on the inside) and the QSS then crawls through it.
    """
    d = np.atleast_2d(np.asarray(dy, dtype=float))
    h = mean_line.line.length / mean_line.s.size
    k = np.asarray(mean_line.kappa, dtype=float)[None, :]
    k1 = (np.roll(k, -1, axis=1) - np.roll(k, 1, axis=1)) / (2.0 * h)
    d1 = (np.roll(d, -1, axis=1) - np.roll(d, 1, axis=1)) / (2.0 * h)
    d2 = (np.roll(d, -1, axis=1) - 2.0 * d + np.roll(d, 1, axis=1)) / h**2
    a = 1.0 - k * d
    speed = np.sqrt(a**2 + d1**2)
    kappa = (a * (k * a + d2) + d1 * (2.0 * k * d1 + k1 * d)) / np.maximum(speed, 1e-9) ** 3
    return kappa, speed * h


def estimate_speed(kappa: FloatArray, step: FloatArray, envelope: Envelope) -> tuple[FloatArray, FloatArray]:
    """EstimateSpeed: the QSS speed [m/s] at each point of each line, and its lap time [s].

    Each line (curvature and arc length per step at its points, as `offset_geometry` gives) is
    resampled at uniform arc length (the QSS needs a uniform spacing), solved as a closed lap
    on `envelope`, and its speed read back at its own points.

    Parameters
    ----------
    kappa, step : ndarray, shape (B, K)
        Curvature [1/m] at each point and arc length [m] from it to the next (periodic).
    envelope : Envelope
        P, or a reduced one (`reduced_envelope`).

    Returns
    -------
    v : ndarray, shape (B, K), m/s
    lap_time : ndarray, shape (B,), s
    """
    kappa, step = np.atleast_2d(kappa), np.atleast_2d(step)
    v = np.empty_like(kappa)
    laps = np.empty(kappa.shape[0])
    k = kappa.shape[1]
    for b in range(kappa.shape[0]):
        arc = np.concatenate([[0.0], np.cumsum(step[b])])  # (K + 1,), arc[-1] closes the lap
        total = float(arc[-1])
        u = np.arange(k) * (total / k)
        ku = np.interp(u, arc, np.append(kappa[b], kappa[b, 0]))
        prof = speed_profile(ku, total / k, envelope, closed=True)
        v[b] = np.interp(arc[:-1], np.append(u, total), np.append(prof.v, prof.v[0]))
        laps[b] = prof.lap_time
    if not np.all(np.isfinite(v)) or np.any(v <= 0):
        raise ModelError("estimate speed: the QSS profile is not positive everywhere; is the envelope empty?")
    return v, laps
