"""Closed-loop simulation: drivers acting on a batch of cars, lap results and failures.

One loop for every driver and vehicle model, so that their laps are measured the same way.
"""

from promod.sim.checks import check_driver
from promod.sim.driver import Driver, Observation, StartingDriver
from promod.sim.results import TRACE_FIELDS, Failure, LapResult, SimResult, Trace
from promod.sim.rollout import FailureCriteria, simulate_laps, start_pose

__all__ = [
    "TRACE_FIELDS",
    "Driver",
    "Failure",
    "FailureCriteria",
    "LapResult",
    "Observation",
    "SimResult",
    "StartingDriver",
    "Trace",
    "check_driver",
    "simulate_laps",
    "start_pose",
]
