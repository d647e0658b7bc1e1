"""Units of log sources and their conversion to the SI units of the canonical signals.

A unit string is normalised (``"N·m"``, ``"Nm"``, ``"N*m"`` are one unit) and looked up
in :data:`UNITS`, which gives its dimension and the factor (and offset) to the SI unit of
that dimension. A linear speed (``km/h``, ``m/s``) becomes a wheel speed [rad/s] through
the wheel radius of the parameter file.
"""

from __future__ import annotations

import math

import numpy as np

from clutchcal.errors import ChannelMapError

# dimension names
ANGULAR_SPEED, LINEAR_SPEED, TORQUE, TIME, ANGLE, POWER, PRESSURE, NONE = (
    "angular speed", "linear speed", "torque", "time", "angle", "power", "pressure",
    "dimensionless")

#: normalised unit -> (dimension, factor to the SI unit of the dimension)
UNITS: dict[str, tuple[str, float]] = {
    "rad/s": (ANGULAR_SPEED, 1.0),
    "rpm": (ANGULAR_SPEED, 2 * math.pi / 60),
    "1/min": (ANGULAR_SPEED, 2 * math.pi / 60),
    "r/min": (ANGULAR_SPEED, 2 * math.pi / 60),
    "min-1": (ANGULAR_SPEED, 2 * math.pi / 60),
    "rev/s": (ANGULAR_SPEED, 2 * math.pi),
    "deg/s": (ANGULAR_SPEED, math.pi / 180),
    "m/s": (LINEAR_SPEED, 1.0),
    "km/h": (LINEAR_SPEED, 1 / 3.6),
    "kph": (LINEAR_SPEED, 1 / 3.6),
    "mph": (LINEAR_SPEED, 0.44704),
    "n*m": (TORQUE, 1.0),
    "kn*m": (TORQUE, 1000.0),
    "lbf*ft": (TORQUE, 1.3558179483314004),
    "s": (TIME, 1.0),
    "ms": (TIME, 1e-3),
    "us": (TIME, 1e-6),
    "ns": (TIME, 1e-9),
    "min": (TIME, 60.0),
    "h": (TIME, 3600.0),
    "rad": (ANGLE, 1.0),
    "deg": (ANGLE, math.pi / 180),
    "-": (NONE, 1.0),
    "%": (NONE, 0.01),
    "w": (POWER, 1.0),
    "kw": (POWER, 1000.0),
    "pa": (PRESSURE, 1.0),
    "kpa": (PRESSURE, 1000.0),
    "bar": (PRESSURE, 1e5),
    "mbar": (PRESSURE, 100.0),
}

_ALIASES = {
    "nm": "n*m", "n.m": "n*m", "n-m": "n*m", "n m": "n*m", "knm": "kn*m",
    "rad/sec": "rad/s", "rad s-1": "rad/s", "u/min": "1/min", "rev/min": "rpm",
    "km/hr": "km/h", "kmh": "km/h", "m/sec": "m/s", "sec": "s", "µs": "us",
    "degree": "deg", "degrees": "deg", "°": "deg", "": "-", "1": "-", "bool": "-",
    "percent": "%", "ratio": "-", "/": "-", "msec": "ms", "ft*lbf": "lbf*ft",
    "lb*ft": "lbf*ft", "ft*lb": "lbf*ft",
}

#: dimension of each canonical SI unit
_SI_DIMENSION = {"rad/s": ANGULAR_SPEED, "n*m": TORQUE, "s": TIME, "rad": ANGLE,
                 "m/s": LINEAR_SPEED, "-": NONE}


def normalize(unit: str | None) -> str:
    """The unit in the spelling of :data:`UNITS` (``"N·m"`` -> ``"n*m"``).

    Unknown spellings are returned lower-cased, stripped of brackets.
    """
    u = (unit or "").strip().strip("[]").strip().lower()
    u = u.replace("·", "*").replace("⋅", "*").replace("×", "*").replace("^-1", "-1")
    u = u.replace(" * ", "*")
    return _ALIASES.get(u, u)


def dimension(unit: str | None) -> str | None:
    """The dimension of a unit, or None if the unit is unknown."""
    u = normalize(unit)
    return UNITS[u][0] if u in UNITS else None


def same_unit(a: str | None, b: str | None) -> bool:
    """True when two spellings name the same unit (or the same factor of a dimension)."""
    na, nb = normalize(a), normalize(b)
    if na == nb:
        return True
    return na in UNITS and nb in UNITS and UNITS[na] == UNITS[nb]


def check_unit(unit: str | None, si_unit: str, *, signal: str, path: object = None
               ) -> tuple[str, float]:
    """The one check of a source unit against a canonical signal's SI unit.

    :func:`to_si` converts through it, and the channel map (``--map``, as ``clutchcal
    channels`` reads it) and ``channels``' resolution call it, so what one accepts the
    others accept. Returns ``(how, factor)``: ``how`` is ``"same"`` (no conversion),
    ``"factor"`` (multiply), ``"wheel"`` (a linear speed: ``factor`` / wheel radius)
    or ``"grade"`` (percent: arctan of ``factor`` times the value).

    Raises
    ------
    ChannelMapError
        The unit is unknown or of another dimension than the signal.
    """
    target = normalize(si_unit)
    u = normalize(unit)
    if unit is None or u == target:
        return "same", 1.0
    if u not in UNITS:
        raise ChannelMapError(f"signal {signal}: unknown unit {unit!r}", path=path,
                              hint="known units: " + ", ".join(sorted(UNITS)))
    dim, factor = UNITS[u]
    want = _SI_DIMENSION.get(target, NONE)
    if dim == want:
        return "factor", factor
    if dim == LINEAR_SPEED and want == ANGULAR_SPEED and signal == "wheel_speed":
        return "wheel", factor
    if u == "%" and want == ANGLE:  # a road grade in percent
        return "grade", factor
    raise ChannelMapError(
        f"signal {signal}: unit {unit!r} ({dim}) cannot become {si_unit} ({want})",
        path=path, hint=f"give the unit of the source, convertible to {si_unit}")


def to_si(values: np.ndarray, unit: str | None, si_unit: str, *, signal: str,
          wheel_radius: float | None = None, path: object = None) -> np.ndarray:
    """Convert ``values`` from ``unit`` to the canonical ``si_unit`` of ``signal``.

    Parameters
    ----------
    values
        Source values.
    unit
        The source unit (None or empty: already in ``si_unit``).
    si_unit
        The canonical unit (``SIGNALS[signal].unit``).
    signal
        Canonical signal name, for messages.
    wheel_radius
        r_w [m], converts a linear speed (km/h, m/s) into a wheel speed [rad/s].
    path
        The channel map or log, for error messages.

    Raises
    ------
    ChannelMapError
        The unit is unknown or of another dimension than the signal.
    """
    how, factor = check_unit(unit, si_unit, signal=signal, path=path)
    v = np.asarray(values, dtype=np.float64)
    if how == "same":
        return v
    if how == "factor":
        return v * factor if factor != 1.0 else v
    if how == "wheel":
        if not wheel_radius or wheel_radius <= 0:
            raise ChannelMapError(f"signal {signal}: unit {unit} needs a wheel radius",
                                  path=path, hint="give --params with [vehicle] wheel_radius")
        return v * (factor / wheel_radius)
    return np.arctan(v * factor)  # grade
