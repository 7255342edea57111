"""analyseTrack on a target whose braking zones ring at two basis spacings (a fitted steep profile)."""

from dataclasses import replace

import numpy as np

from promod.adapt import analyse_track


def test_ringing_in_a_braking_zone_is_no_corner(tau, info):
    c = max(info.corners, key=lambda c: c.v_peak - c.v_apex)  # the hardest braking zone
    u = (tau.s - c.brake_s) % tau.length
    zone = (u > 20.0) & (u < info.ahead(c.brake_s, c.apex_s) - 20.0)
    ripple = np.where(zone, 4.0 * np.sin(2 * np.pi * u / (2 * tau.spacing)), 0.0)  # ±4 m/s every 2 spacings
    rung = analyse_track(replace(tau, v=tau.v + ripple))
    assert len(rung.corners) == len(info.corners)
    same = min(rung.corners, key=lambda k: abs(k.apex_s - c.apex_s))
    assert abs(same.apex_s - c.apex_s) < tau.spacing
    assert abs(same.brake_s - c.brake_s) < 2 * tau.spacing  # the braking point stays at the peak before the zone
