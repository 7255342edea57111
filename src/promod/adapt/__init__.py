"""Feature adaptation (Algorithm 2 of Löckel et al.): ProMoD learns lap by lap from its mistakes.

After each simulated lap the target trajectory, never the policy, is conditioned: the line back
into the corridor and the speed lower where the car left the track, then more speed on the
straights it under-used. `adapt` runs the loop, `artifact` writes and reads its result.
"""

from promod.adapt.lap_analysis import (
    Corridor,
    analyse_driving_line,
    balance,
    check_in_envelope,
    corridor_of,
    is_completed,
    slip_check,
)
from promod.adapt.process import AdaptConfig, AdaptState, IterationLog, adapt, simulate, start_state, summary
from promod.adapt.speed import adapt_speed, speed_scaling
from promod.adapt.track_analysis import Corner, MeanTrajectory, TrackInfo, analyse_track, calc_mean_trajectory
from promod.adapt.variance import DEFAULT_BANDWIDTH, Observation, cond, process_variance

__all__ = [
    "DEFAULT_BANDWIDTH",
    "AdaptConfig",
    "AdaptState",
    "Corner",
    "Corridor",
    "IterationLog",
    "MeanTrajectory",
    "Observation",
    "TrackInfo",
    "adapt",
    "adapt_speed",
    "analyse_driving_line",
    "analyse_track",
    "balance",
    "calc_mean_trajectory",
    "check_in_envelope",
    "cond",
    "corridor_of",
    "is_completed",
    "process_variance",
    "simulate",
    "slip_check",
    "speed_scaling",
    "start_state",
    "summary",
]
