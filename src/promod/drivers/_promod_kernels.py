"""Compiled step of the ProMoD driver: the policy's actions as commands, in one call.

NaN actions become straight steering and no pedals, so a car in numerical trouble ends as a result.
"""

import numpy as np
from numba import njit


@njit(cache=True)
def commands(actions, out, prev):
    """out = prev = actions (B, 3) with NaN → 0 and the pedals clipped to [0, 1].

    A NaN action (a car in numerical trouble) becomes straight steering and no pedals; the
    policy's steering is bounded (S·tanh), so only the pedals need clipping.
    """
    for b in range(actions.shape[0]):
        for k in range(3):
            a = actions[b, k]
            if np.isnan(a):
                a = 0.0
            elif k > 0:
                a = min(max(a, 0.0), 1.0)
            out[b, k] = a
            prev[b, k] = a
