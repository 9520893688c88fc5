"""``lapkit simulate``: a four-wheel plant driven by lapkit's NMPC and UKF, written as real logs."""

from lapkit.sim.plant import (
    PLANT_OUTPUT_NAMES,
    PLANT_PARAM_NAMES,
    PLANT_STATE_NAMES,
    PX,
    Plant,
    PlantSettings,
)

__all__ = ["PLANT_OUTPUT_NAMES", "PLANT_PARAM_NAMES", "PLANT_STATE_NAMES", "PX", "Plant",
           "PlantSettings"]
