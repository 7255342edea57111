"""Gymnasium environments: importing this package registers ``promod/Race-v0`` (`RaceEnv`).

import gymnasium, promod.gym
env = gymnasium.make("promod/Race-v0", track="halvorsund")
"""

import gymnasium

from promod.gym.race import TERMINAL_FAILURES, RaceEnv, baseline_target

__all__ = ["ENV_ID", "TERMINAL_FAILURES", "RaceEnv", "baseline_target"]

ENV_ID = "promod/Race-v0"

if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="promod.gym.race:RaceEnv")
