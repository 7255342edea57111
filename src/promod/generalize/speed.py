"""EstimateSpeed: the QSS speed profile of each sampled line on the performance envelope P.

The paper gives each sampled line a speed from a conventional lap-time estimate on the car's
envelope rather than from the driver's data: speeds depend on the car and its setup, which the
demonstrations of other tracks do not carry over. Here that is `promod.lapsim.speed_profile` on
the line's own curvature, with `Envelope.scaled(fraction)` for the reduced envelope of the
preparation and warm-up laps. The (x, y, Δt) target trajectory fitted on the lines with these
speeds (`TargetTrajectory.fit_lines`) is what ProMoD then drives.
"""

from __future__ import annotations

import json

import numpy as np

from promod._types import FloatArray
from promod.errors import ModelError
from promod.lapsim.envelope import Envelope, envelope_from_vehicle
from promod.lapsim.qss import speed_profile
from promod.model.target_lines import TargetLines
from promod.vehicle import VehicleParams

__all__ = ["estimate_speed", "line_curvature", "vehicle_envelope"]

_ENVELOPES: dict[str, Envelope] = {}


def vehicle_envelope(params: VehicleParams) -> Envelope:
    """`envelope_from_vehicle(params)`, computed once per parameter set in this process (it
    takes seconds; a warm-up re-estimates speeds on the same car many times)."""
    key = json.dumps(params.model_dump(mode="json"), sort_keys=True)
    env = _ENVELOPES.get(key)
    if env is None:
        env = _ENVELOPES[key] = envelope_from_vehicle(params)
    return env


def line_curvature(x: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Signed curvature [1/m] and chord to the next point [m] of closed lines, each (B, K).

    Periodic central differences in the point index: κ = (x'y'' − y'x'')/(x'² + y'²)^{3/2} is
    independent of how the points are spaced along the line, so uneven spacing (a line inside a
    corner is shorter than the reference line) costs nothing.
    """
    x, y = np.atleast_2d(x), np.atleast_2d(y)
    dx = 0.5 * (np.roll(x, -1, axis=1) - np.roll(x, 1, axis=1))
    dy = 0.5 * (np.roll(y, -1, axis=1) - np.roll(y, 1, axis=1))
    ddx = np.roll(x, -1, axis=1) - 2.0 * x + np.roll(x, 1, axis=1)
    ddy = np.roll(y, -1, axis=1) - 2.0 * y + np.roll(y, 1, axis=1)
    kappa = (dx * ddy - dy * ddx) / np.maximum(np.hypot(dx, dy), 1e-9) ** 3
    chord = np.hypot(np.roll(x, -1, axis=1) - x, np.roll(y, -1, axis=1) - y)
    return kappa, chord


def estimate_speed(s: FloatArray, length: float, x: FloatArray, y: FloatArray, envelope: Envelope) -> tuple[TargetLines, FloatArray]:
    """Target lines with their QSS speeds on `envelope`, and each line's QSS lap time [s].

    Each line (points at the circuit's grid `s`) is resampled at uniform arc length (the QSS
    needs a uniform spacing), solved as a closed lap, and its speed read back at its points.

    Parameters
    ----------
    s : ndarray, shape (K,), m
        The circuit's grid the lines are given on.
    length : float, m
        The circuit's length.
    x, y : ndarray, shape (B, K), m
    envelope : Envelope
        P, or a reduced one (`Envelope.scaled`).

    Returns
    -------
    TargetLines, ndarray of shape (B,)
    """
    x, y = np.atleast_2d(np.asarray(x, float)), np.atleast_2d(np.asarray(y, float))
    kappa, chord = line_curvature(x, y)
    v = np.empty_like(x)
    laps = np.empty(x.shape[0])
    k = x.shape[1]
    for b in range(x.shape[0]):
        arc = np.concatenate([[0.0], np.cumsum(chord[b])])  # (K + 1,), arc[-1] closes the lap
        total = float(arc[-1])
        u = np.arange(k) * (total / k)
        ku = np.interp(u, arc, np.append(kappa[b], kappa[b, 0]))
        prof = speed_profile(ku, total / k, envelope, closed=True)
        v[b] = np.interp(arc[:-1], np.append(u, total), np.append(prof.v, prof.v[0]))
        laps[b] = prof.lap_time
    if not np.all(np.isfinite(v)) or np.any(v <= 0):
        raise ModelError("estimate speed: the QSS profile is not positive everywhere; is the envelope empty?")
    return TargetLines(np.asarray(s, float), float(length), x, y, v), laps
