"""adaptSpeed lowers the target only in its window; speedScaling only on acceleration intervals."""

import numpy as np

from promod.adapt import adapt_speed, calc_mean_trajectory, cond, speed_scaling
from promod.adapt.variance import DEFAULT_BANDWIDTH


def _in(info, a, b, s):
    return (s - a) % info.length <= info.ahead(a, b)


def test_adapt_speed_lowers_the_target_only_in_its_window(processed, tau, info, circuit, synthetic_lap):
    c = info.corners[4]
    obs = adapt_speed(processed, tau, info, c, c.exit_s - 5.0, 0.93)
    assert obs.kind == "speed" and obs.s.size >= 3
    after = calc_mean_trajectory(cond(processed, [obs]), circuit)
    ratio = after.v / tau.v
    start, total = obs.info["window_m"]
    inside = _in(info, start + 120.0, start + total - 60.0, tau.s)  # past the ramps
    near = ~_in(info, start - 40.0, start + total + 40.0, tau.s)
    beyond = ~_in(info, start - DEFAULT_BANDWIDTH, start + total + DEFAULT_BANDWIDTH, tau.s)  # the taper's reach
    assert np.all(np.abs(ratio[inside] - 0.93) < 0.01)
    assert after.v[int(round(c.brake_s / tau.ds))] < 0.94 * tau.v[int(round(c.brake_s / tau.ds))]  # peak lowered
    assert np.max(np.abs(ratio[near] - 1.0)) < 5e-3
    assert np.max(np.abs(ratio[beyond] - 1.0)) < 1e-3
    assert np.max(np.abs(after.n - tau.n)[inside]) < 0.05  # the line stays where it was


def test_speed_scaling_touches_only_acceleration_intervals(processed, tau, info, circuit, synthetic_lap):
    wobbly = synthetic_lap(tau, throttle=lambda s: 0.85 + 0.1 * np.sin(s / 7.0))
    obs = speed_scaling(processed, tau, wobbly, info, scaled={}, blocked=set(), step=1.03)
    assert obs and all(o.kind == "scaling" for o in obs)
    after = calc_mean_trajectory(cond(processed, obs), circuit)
    ratio = after.v / tau.v
    scaled = {o.info["corner"] for o in obs}
    n = len(info.corners)
    for c in info.corners:
        nxt = info.corners[(c.index + 1) % n]
        if c.index in scaled:  # the middle of the straight after c is faster
            a, b = c.exit_s, c.next_brake_s
            mid = _in(info, a + 0.3 * info.ahead(a, b), b - 0.1 * info.ahead(a, b), tau.s)
            assert np.all(ratio[mid] > 1.02)
        # braking into a corner past its first half, and the corner to its apex, are untouched
        a = nxt.brake_s + 0.5 * info.ahead(nxt.brake_s, nxt.apex_s) + 40.0
        keep = (
            _in(info, a, nxt.apex_s, tau.s)
            if info.ahead(nxt.brake_s, a) < info.ahead(nxt.brake_s, nxt.apex_s)
            else np.zeros_like(tau.s, bool)
        )
        if keep.any():
            assert np.max(np.abs(ratio[keep] - 1.0)) < 3e-3, nxt.index
    # full throttle everywhere: nothing to scale; blocked straights are left alone
    assert speed_scaling(processed, tau, synthetic_lap(tau), info, scaled={}, blocked=set()) == []
    rest = speed_scaling(processed, tau, wobbly, info, scaled={}, blocked=scaled)
    assert not ({o.info["corner"] for o in rest} & scaled)
