"""clutchcal: engine clutch torque estimation and calibration for P2 hybrid vehicles.

The estimators implement Oh et al., "Engine clutch torque estimation for
parallel-type hybrid electric vehicles" (the paper in ``shared/paper``); equation
numbers in docstrings refer to it.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("clutchcal")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
