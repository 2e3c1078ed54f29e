"""Calibration (layer 6): sensor offsets fitted through the differentiable simulation."""

from ._calibrate import CALIBRATION_PARAMETERS as CALIBRATION_PARAMETERS
from ._calibrate import CalibrationResult as CalibrationResult
from ._calibrate import calibrate as calibrate
from ._calibrate import synthetic_recording as synthetic_recording
from ._levenberg_marquardt import LevenbergMarquardtState as LevenbergMarquardtState
from ._levenberg_marquardt import levenberg_marquardt as levenberg_marquardt
