"""Race-car models: parameters and presets, compiled dynamics, the `VehicleModel` protocol.

Drivers and the simulator see a car only through that protocol, so any model that keeps it fits.
"""

from promod.vehicle.checks import check_vehicle_model
from promod.vehicle.layout import (
    BRAKE,
    INPUT_FIELDS,
    N_INPUT,
    N_STATE,
    PARAM_FIELDS,
    STATE_FIELDS,
    STEER,
    THROTTLE,
    params_to_array,
)
from promod.vehicle.model import SingleTrack
from promod.vehicle.params import (
    AeroParams,
    BrakeParams,
    ChassisParams,
    PowertrainParams,
    Setup,
    SteeringParams,
    TireParams,
    TractionControlParams,
    VehicleParams,
    load_preset,
    preset_names,
)
from promod.vehicle.protocol import VehicleModel

__all__ = [
    "BRAKE",
    "INPUT_FIELDS",
    "N_INPUT",
    "N_STATE",
    "PARAM_FIELDS",
    "STATE_FIELDS",
    "STEER",
    "THROTTLE",
    "AeroParams",
    "BrakeParams",
    "ChassisParams",
    "PowertrainParams",
    "Setup",
    "SingleTrack",
    "SteeringParams",
    "TireParams",
    "TractionControlParams",
    "VehicleModel",
    "VehicleParams",
    "check_vehicle_model",
    "load_preset",
    "params_to_array",
    "preset_names",
]
