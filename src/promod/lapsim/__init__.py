"""Lap-time simulation: the performance envelope and the quasi-steady-state speed profile."""

from promod.lapsim.envelope import Envelope

__all__ = ["Envelope"]
