"""``lapkit calibrate``: the load-transfer constant k from pitch and the tyres per axle from
the logged motion, each with its 95 % interval, into a vehicle TOML (docs/calibration.md)."""

from lapkit.calibrate.fits import ParameterFit, Segment
from lapkit.calibrate.output import check_calibration_outputs, write_calibration
from lapkit.calibrate.run import CalibrationResult, Part, calibrate

__all__ = ["CalibrationResult", "ParameterFit", "Part", "Segment", "calibrate",
           "check_calibration_outputs", "write_calibration"]
