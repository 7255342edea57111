"""Lap-time simulation: the performance envelope and the quasi-steady-state speed profile.

The drivers' speed targets and the lap-time yardstick both come from here.
"""

from promod.lapsim.envelope import Envelope
from promod.lapsim.qss import SpeedProfile, lap_time_estimate, lateral_limit, speed_profile

__all__ = ["Envelope", "SpeedProfile", "lap_time_estimate", "lateral_limit", "speed_profile"]
