"""Fixtures of the adaptation tests: a synthetic target on a built-in circuit, synthetic laps."""

import numpy as np
import pytest

from promod.adapt import analyse_track, calc_mean_trajectory, process_variance
from promod.model.target_lines import TargetLines
from promod.model.target_trajectory import TargetTrajectory
from promod.sim.results import TRACE_FIELDS, Failure, LapResult, Trace
from promod.track import builtin

A_LAT, A_LONG, V_TOP = 25.0, 9.0, 80.0  # m/s²: a simple point-mass car for the synthetic speeds


def point_mass_speed(kappa: np.ndarray, ds: float) -> np.ndarray:
    """A periodic point-mass speed profile: lateral limit, then accelerate and brake at A_LONG."""
    v = np.minimum(V_TOP, np.sqrt(A_LAT / np.maximum(np.abs(kappa), 1e-6)))
    m = v.size
    for _ in range(2):  # two laps around settle the periodic passes
        for k in range(2 * m):
            i, j = k % m, (k + 1) % m
            v[j] = min(v[j], np.sqrt(v[i] ** 2 + 2 * A_LONG * ds))
        for k in range(2 * m, 0, -1):
            i, j = k % m, (k - 1) % m
            v[j] = min(v[j], np.sqrt(v[i] ** 2 + 2 * A_LONG * ds))
    return v


@pytest.fixture(scope="session")
def circuit():
    return builtin("halvorsund")


@pytest.fixture(scope="session")
def target(circuit):
    """A target fitted on 8 synthetic lines: the reference line with smooth random offsets
    (σ ≈ 0.3 m) and a point-mass speed profile varied by ±1 % per line."""
    rng = np.random.default_rng(7)
    s = TargetTrajectory.grid(circuit.length)
    kappa = circuit.curvature_at(s)
    v0 = point_mass_speed(kappa, s[1] - s[0])
    xs, ys, vs = [], [], []
    for _ in range(8):
        phase = rng.uniform(0, 2 * np.pi, 3)
        n = sum(0.15 * np.sin(2 * np.pi * k * s / circuit.length * 7 + phase[k - 1]) for k in (1, 2, 3))
        n = n + 0.5 * np.tanh(kappa * 80.0)  # a little inside at corners
        x, y, _ = circuit.to_cartesian(s, n)
        xs.append(x)
        ys.append(y)
        vs.append(v0 * (1.0 + 0.01 * rng.standard_normal()))
    lines = TargetLines(s, circuit.length, np.array(xs), np.array(ys), np.array(vs))
    return TargetTrajectory.fit_lines(lines, circuit, driver="synthetic")


@pytest.fixture(scope="session")
def processed(target):
    return process_variance(target)


@pytest.fixture(scope="session")
def tau(processed, circuit):
    return calc_mean_trajectory(processed, circuit)


@pytest.fixture(scope="session")
def info(tau):
    return analyse_track(tau)


def make_lap(tau, *, n=None, speed=None, throttle=None, end_s=None, failure=None, sideslip=None):
    """A lap driven exactly on the mean line at its target speed (100 Hz), with optional
    replacements of n, speed, throttle, sideslip (functions of s) and an end before the line."""
    L = tau.length
    s_end = L if end_s is None else end_s
    s_path = np.linspace(0.0, s_end, int(s_end / 0.5) + 1)
    v_path = tau.at(tau.v, s_path) if speed is None else speed(s_path)
    t = np.concatenate([[0.0], np.cumsum(np.diff(s_path) / np.maximum(0.5 * (v_path[1:] + v_path[:-1]), 1.0))])
    grid = np.arange(0.0, t[-1], 0.01)
    s = np.interp(grid, t, s_path)
    cols = {k: np.zeros_like(grid) for k in TRACE_FIELDS}
    cols["t"], cols["s"] = grid, np.mod(s, L)
    cols["n"] = tau.at(tau.n, s) if n is None else n(s)
    cols["vx"] = np.interp(grid, t, v_path)
    cols["x"], cols["y"] = tau.at(tau.x, s), tau.at(tau.y, s)
    cols["throttle"] = np.ones_like(grid) if throttle is None else throttle(s)
    if sideslip is not None:
        cols["sideslip"] = sideslip(s)
    trace = Trace(**cols)
    if end_s is None:
        return LapResult(True, float(grid[-1]), None, float("nan"), trace)
    return LapResult(False, float("nan"), failure or Failure.OFF_TRACK, float(np.mod(end_s, L)), trace)


@pytest.fixture(scope="session")
def synthetic_lap():
    """`make_lap`: a synthetic lap on the mean line, with planted faults."""
    return make_lap
