"""Drivers: the baseline line- and speed-profile-tracking driver (reference drivers follow)."""

from promod.drivers.baseline import BaselineDriver, CarMaps, identify_car

__all__ = ["BaselineDriver", "CarMaps", "identify_car"]
