"""Drivers: the baseline tracking driver and the reference drivers (virtual professionals).

The ProMoD driver (`drivers.promod_driver`) and the DAgger blend (`drivers.blend`) are imported from
their modules: they need a trained model.
"""

from promod.drivers.baseline import BaselineDriver, CarMaps, identify_car
from promod.drivers.personas import PERSONAS, Persona, get_persona, load_persona, persona_names
from promod.drivers.reference import ReferenceDriver

__all__ = [
    "PERSONAS",
    "BaselineDriver",
    "CarMaps",
    "Persona",
    "ReferenceDriver",
    "get_persona",
    "identify_car",
    "load_persona",
    "persona_names",
]
