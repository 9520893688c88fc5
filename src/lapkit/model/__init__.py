"""The single source of the physics: tyre, topology, load transfer, brake split, dynamics.

Every optimiser, estimator and simulator in lapkit builds on :class:`VehicleModel`; numpy
callers go through :class:`NumericModel`.
"""

from lapkit.model.dynamics import (
    INPUT_NAMES,
    IP,
    IU,
    IX,
    NP,
    NU,
    NX,
    OUTPUT_NAMES,
    PARAM_NAMES,
    STATE_NAMES,
    VehicleModel,
    default_parameters,
)
from lapkit.model.numeric import NumericModel, state_vector

__all__ = [
    "INPUT_NAMES",
    "IP",
    "IU",
    "IX",
    "NP",
    "NU",
    "NX",
    "OUTPUT_NAMES",
    "PARAM_NAMES",
    "STATE_NAMES",
    "NumericModel",
    "VehicleModel",
    "default_parameters",
    "state_vector",
]
