"""analyseDL, checkInEnvelope and slipCheck on synthetic laps with planted faults."""

import numpy as np

from promod.adapt import analyse_driving_line, check_in_envelope, corridor_of, slip_check
from promod.sim.results import Failure
from promod.vehicle import load_preset


def _bump(tau, s0, height, width=8.0):
    """n of the mean line with a Gaussian bump of `height` m at s0."""
    return lambda s: tau.at(tau.n, s) + height * np.exp(-0.5 * ((s - s0) / width) ** 2)


def test_analyse_driving_line_finds_a_planted_excursion(processed, tau, info, circuit, synthetic_lap):
    corridor = corridor_of(processed, circuit)
    c = info.corners[3]
    s0 = c.entry_s - 0.5 * info.ahead(c.brake_s, c.entry_s)  # in the braking zone, before the apex
    s_fail = c.exit_s + 10.0
    lo, hi = corridor.at(np.array([s0]))
    height = float(hi[0] - tau.at(tau.n, s0)) + 1.2  # 1.2 m beyond the corridor's left edge
    lap = synthetic_lap(tau, n=_bump(tau, s0, height), end_s=s_fail)
    obs = analyse_driving_line(lap, info, corridor, processed, tau, circuit)
    assert obs is not None and obs.kind == "line" and obs.info["corner"] == c.index
    assert abs(obs.s_ref - s0) < 2.0
    assert obs.info["excursion_m"] > 1.0
    assert obs.info["n_to_m"] < obs.info["n_from_m"]  # moved right, back into the corridor
    assert lo[0] < obs.info["n_to_m"] < hi[0]
    # the same failed lap without the excursion: nothing for the line to fix
    assert analyse_driving_line(synthetic_lap(tau, end_s=s_fail), info, corridor, processed, tau, circuit) is None


def test_an_excursion_after_the_apex_is_not_the_lines_fault(processed, tau, info, circuit, synthetic_lap):
    corridor = corridor_of(processed, circuit)
    c = info.corners[3]
    s0 = c.apex_s + 0.5 * info.ahead(c.apex_s, c.exit_s)
    lap = synthetic_lap(tau, n=_bump(tau, s0, -3.0), end_s=c.exit_s + 10.0)
    assert analyse_driving_line(lap, info, corridor, processed, tau, circuit) is None


def test_check_in_envelope_turns_small_excursions_into_control_points(processed, tau, info, circuit, synthetic_lap):
    corridor = corridor_of(processed, circuit)
    c = info.corners[1]
    s0 = c.apex_s
    lo, _ = corridor.at(np.array([s0]))
    lap = synthetic_lap(tau, n=_bump(tau, s0, float(lo[0] - tau.at(tau.n, s0)) - 0.8))
    obs = check_in_envelope(lap, info, corridor, processed, tau, circuit)
    assert [o.kind for o in obs] == ["envelope"] and obs[0].info["corner"] == c.index
    assert obs[0].info["n_to_m"] > obs[0].info["n_from_m"]
    assert check_in_envelope(synthetic_lap(tau), info, corridor, processed, tau, circuit) == []


def test_slip_check_sees_extreme_sideslip_before_the_failure(tau, info, synthetic_lap):
    params = load_preset("av21")
    c = info.corners[2]
    calm = synthetic_lap(tau, end_s=c.exit_s, failure=Failure.OFF_TRACK)
    sliding = synthetic_lap(
        tau, end_s=c.exit_s, failure=Failure.SPIN, sideslip=lambda s: 0.15 * np.exp(-0.5 * ((s - c.apex_s) / 10.0) ** 2)
    )
    assert not slip_check(calm, params)
    assert slip_check(sliding, params)
