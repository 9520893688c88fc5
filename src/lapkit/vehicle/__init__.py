"""Vehicle parameters (typed, TOML) and the powertrain/gear logic."""

from lapkit.vehicle.params import (
    Brakes,
    Chassis,
    LoadTransfer,
    Powertrain,
    Resistance,
    Steering,
    Tyres,
    VehicleParams,
    list_presets,
    load_preset,
    load_vehicle,
    resolve_vehicle,
    save_vehicle,
    vehicle_from_dict,
)
from lapkit.vehicle.powertrain import PowertrainModel

__all__ = [
    "Brakes",
    "Chassis",
    "LoadTransfer",
    "Powertrain",
    "PowertrainModel",
    "Resistance",
    "Steering",
    "Tyres",
    "VehicleParams",
    "list_presets",
    "load_preset",
    "load_vehicle",
    "resolve_vehicle",
    "save_vehicle",
    "vehicle_from_dict",
]
