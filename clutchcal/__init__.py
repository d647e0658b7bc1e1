"""clutchcal: engine clutch torque estimation and calibration for P2 hybrid vehicles.

The estimators implement Oh et al., "Engine clutch torque estimation for
parallel-type hybrid electric vehicles" (the paper in ``shared/paper``); equation
numbers in docstrings refer to it.
"""

__all__ = ["__version__"]


def __getattr__(name: str) -> str:
    # ``__version__`` is looked up when asked for: importlib.metadata costs a command
    # 30-60 ms at every start otherwise
    if name != "__version__":
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    from importlib.metadata import PackageNotFoundError, version

    try:
        v = version("clutchcal")
    except PackageNotFoundError:  # running from a source tree that is not installed
        v = "0.0.0+unknown"
    globals()["__version__"] = v
    return v
