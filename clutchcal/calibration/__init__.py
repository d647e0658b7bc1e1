"""Calibration: torque-sensor inertia (§5.2), engine torque constant C_i (§3.3) and
observer gains, by least squares; and the calibration file."""

from clutchcal.calibration.file import Calibration, load_calibration, write_calibration

__all__ = ["Calibration", "load_calibration", "write_calibration"]
