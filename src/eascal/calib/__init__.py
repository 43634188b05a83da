"""The calibration: offsets from the data of many showers.

- :mod:`eascal.calib.config`: :class:`CalibrationConfig`, the settings.
- :mod:`eascal.calib.calibration`: :func:`calibrate`, the residual and CP
  steps, the pre-modulation step, detector health, the result.
- :mod:`eascal.calib.solver`: the global least-squares solvers ('cg', 'direct').
- :mod:`eascal.calib.windows`: calibration per time window, jumps.
- :mod:`eascal.calib.truth`: a calibration against the truth of a simulation.
"""

from eascal.calib.calibration import CalibrationResult, calibrate
from eascal.calib.config import CalibrationConfig

__all__ = ["CalibrationConfig", "CalibrationResult", "calibrate"]
