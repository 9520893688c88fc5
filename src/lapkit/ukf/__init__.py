"""UKF friction estimation (paper section IV) and its offline tuning.

The filter state is ``(r, V, β, μ_f, μ_r)``; the prediction model is
:class:`lapkit.model.VehicleModel` (the NMPC's equations). Design and measured numbers:
docs/ukf.md.
"""

from lapkit.ukf.estimator import FrictionUKF, UkfEstimates, log_arrays, repair_covariance
from lapkit.ukf.settings import (
    MEASUREMENT_NAMES,
    UKF_INPUT_NAMES,
    UKF_STATE_NAMES,
    UkfError,
    UkfSettings,
)
from lapkit.ukf.tune import TuneResult, TuneSettings, TuningRun, tune, tuning_cost

__all__ = [
    "MEASUREMENT_NAMES",
    "UKF_INPUT_NAMES",
    "UKF_STATE_NAMES",
    "FrictionUKF",
    "TuneResult",
    "TuneSettings",
    "TuningRun",
    "UkfError",
    "UkfEstimates",
    "UkfSettings",
    "log_arrays",
    "repair_covariance",
    "tune",
    "tuning_cost",
]
