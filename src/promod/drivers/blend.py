"""A learner at the wheel with an expert beside it: what DAgger records (Ross et al. 2011).

A policy trained by imitation sees only the states its teacher visited, and in the closed loop
its own small errors take it elsewhere. `BlendedDriver` lets the learner drive with a share of
the expert's inputs blended in; the expert's own commands there (`ReferenceDriver.record_aims`)
become the labels.
"""

from __future__ import annotations

import numpy as np

from promod._types import FloatArray
from promod.errors import ConfigError
from promod.sim.driver import Driver, Observation

__all__ = ["BlendedDriver"]


class BlendedDriver:
    """Two drivers on one batch of cars; the cars get a blend of their inputs.

    Parameters
    ----------
    expert, learner : Driver
        Both act on every observation. Cars start where the expert starts them (its `line_n`
        and `speed_profile`, when it has them).
    share : float in [0, 1]
        The expert's share of the inputs (1: the expert drives, 0: the learner drives).
    """

    def __init__(self, expert: Driver, learner: Driver, share: float) -> None:
        if not 0.0 <= share <= 1.0:
            raise ConfigError(f"expert share must lie in [0, 1], got {share}")
        self.expert, self.learner, self.share = expert, learner, float(share)
        for name in ("line_n", "speed_profile"):
            if hasattr(expert, name):
                setattr(self, name, getattr(expert, name))
        self._out = np.zeros((0, 3))

    def reset(self, batch: int, *, rng: np.random.Generator) -> None:
        expert_rng, learner_rng = _children(rng)
        self.expert.reset(batch, rng=expert_rng)
        self.learner.reset(batch, rng=learner_rng)
        self._out = np.zeros((batch, 3))

    def act(self, obs: Observation) -> FloatArray:
        out = self._out
        np.multiply(self.expert.act(obs), self.share, out=out)
        out += (1.0 - self.share) * self.learner.act(obs)
        return out


def _children(rng: np.random.Generator) -> tuple[np.random.Generator, np.random.Generator]:
    seeds = rng.integers(0, 2**63 - 1, size=2)
    return np.random.default_rng(int(seeds[0])), np.random.default_rng(int(seeds[1]))
