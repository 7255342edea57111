"""The performance envelope P (a GGV diagram): acceleration limits over speed.

Per speed on a grid: the lateral limit, the net longitudinal acceleration (power- and
traction-limited, drag included) and the net deceleration (brakes and drag), all in m/s² on a
flat road in quasi-steady state. Combined use follows a superellipse of exponent p:
(|ax|/ax_lim)^p + (|ay|/ay_lim)^p ≤ 1. `scaled(f)` gives the reduced envelope a cautious driver
uses on a new track.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from promod._types import FloatArray


@dataclass(frozen=True, eq=False)
class Envelope:
    """GGV envelope tabulated on an ascending speed grid.

    Attributes
    ----------
    v : ndarray, shape (K,), m/s
        Speed grid, ascending, starting at or near 0.
    ay_max : ndarray, shape (K,), m/s²
        Largest steady lateral acceleration at each speed.
    ax_max : ndarray, shape (K,), m/s²
        Largest net forward acceleration at ay = 0 (≤ 0 beyond top speed).
    ax_min : ndarray, shape (K,), m/s²
        Largest net deceleration at ay = 0, as a positive magnitude.
    exponent : float
        Superellipse exponent p of the combined (ax, ay) limit.
    """

    v: FloatArray
    ay_max: FloatArray
    ax_max: FloatArray
    ax_min: FloatArray
    exponent: float = 2.0

    def lateral(self, v: FloatArray | float) -> FloatArray:
        """Lateral limit [m/s²] at speed v [m/s]."""
        return np.interp(v, self.v, self.ay_max)

    def accel(self, v: FloatArray | float, ay: FloatArray | float = 0.0) -> FloatArray:
        """Net forward acceleration available [m/s²] at speed v while using lateral ay."""
        return np.interp(v, self.v, self.ax_max) * self._longitudinal_share(v, ay)

    def decel(self, v: FloatArray | float, ay: FloatArray | float = 0.0) -> FloatArray:
        """Net deceleration available [m/s², positive] at speed v while using lateral ay."""
        return np.interp(v, self.v, self.ax_min) * self._longitudinal_share(v, ay)

    def _longitudinal_share(self, v: FloatArray | float, ay: FloatArray | float) -> FloatArray:
        ratio = np.clip(np.abs(ay) / self.lateral(v), 0.0, 1.0)
        return (1.0 - ratio**self.exponent) ** (1.0 / self.exponent)

    @property
    def top_speed(self) -> float:
        """Speed [m/s] where the forward acceleration reaches zero (grid end if it never does)."""
        neg = np.flatnonzero(self.ax_max <= 0.0)
        if neg.size == 0 or neg[0] == 0:
            return float(self.v[-1])
        i = neg[0]
        a0, a1 = self.ax_max[i - 1], self.ax_max[i]
        return float(self.v[i - 1] + (self.v[i] - self.v[i - 1]) * a0 / (a0 - a1))

    def scaled(self, factor: float) -> Envelope:
        """The envelope with every limit multiplied by `factor` (0 < factor ≤ 1.5)."""
        if not 0.0 < factor <= 1.5:
            raise ValueError(f"envelope scale must be in (0, 1.5], got {factor}")
        return replace(
            self,
            ay_max=self.ay_max * factor,
            ax_max=np.where(self.ax_max > 0, self.ax_max * factor, self.ax_max),
            ax_min=self.ax_min * factor,
        )
