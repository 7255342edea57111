"""The `VehicleModel` protocol: what drivers and the simulator need of any car model.

Structural (numba single-track, no-JIT, an FMU adapter): batch-first float64 arrays, a state
layout named by `state_fields` that starts with ("x", "y", "yaw", "vx", "vy", "r"), and inputs
(B, 3) = steering-wheel angle [rad], throttle, brake [0, 1].
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from promod._types import FloatArray

__all__ = ["VehicleModel"]


@runtime_checkable
class VehicleModel(Protocol):
    """A batch of cars advanced in time by fixed substeps of `dt` seconds."""

    state_fields: tuple[str, ...]
    dt: float

    @property
    def steering_ratio(self) -> float:
        """Steering-wheel angle per road-wheel angle [-]."""
        ...

    @property
    def max_steer(self) -> float:
        """Road-wheel angle limit [rad]."""
        ...

    @property
    def wheelbase(self) -> float:
        """Axle distance [m]."""
        ...

    def initial_state(
        self,
        speed: FloatArray | float,
        *,
        x: FloatArray | float = 0.0,
        y: FloatArray | float = 0.0,
        yaw: FloatArray | float = 0.0,
    ) -> FloatArray:
        """States (B, n_state) of cars driving straight at `speed` (B,) [m/s]."""
        ...

    def advance(self, state: FloatArray, inputs: FloatArray, n_substeps: int) -> FloatArray:
        """New states (B, n_state) after n_substeps·dt with inputs (B, 3) held."""
        ...

    def advance_into(self, state: FloatArray, inputs: FloatArray, n_substeps: int, out: FloatArray) -> None:
        """`advance` without validation into `out` (may be `state`)."""
        ...
