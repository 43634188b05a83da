"""The calibration: offsets from the data of many showers.

- :mod:`eascal.calib.config`: :class:`CalibrationConfig`, the settings.
- :mod:`eascal.calib.driver`: :func:`calibrate`, the algorithm as named steps.
- :mod:`eascal.calib.state`: what a calibration knows between passes.
- :mod:`eascal.calib.steps`: the steps (residual, CP, health, pre-modulation).
- :mod:`eascal.calib.cp`: the Characteristic Plane, Eq. 3-4.
- :mod:`eascal.calib.premodulation`: the pre-modulation step, Sec. 3.2.
- :mod:`eascal.calib.health`: which detectors get no offset, and why.
- :mod:`eascal.calib.pair`: two-detector stations, the offset from ⟨Δt⟩.
- :mod:`eascal.calib.result`: :class:`CalibrationResult`, offsets with errors.
- :mod:`eascal.calib.verdict`: whether the result is to be trusted (ok, warning, failed).
- :mod:`eascal.calib.solver`: the global least-squares solvers ('cg', 'direct').
- :mod:`eascal.calib.windows`: calibration per time window, jumps.
- :mod:`eascal.calib.truth`: a calibration against the truth of a simulation.
"""

from eascal.calib.config import CalibrationConfig
from eascal.calib.driver import calibrate
from eascal.calib.result import CalibrationResult

__all__ = ["CalibrationConfig", "CalibrationResult", "calibrate"]
