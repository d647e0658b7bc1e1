"""The calibration file (TOML): what ``calibrate`` found, with provenance.

Public keys (DESIGN.md): ``[sensor] inertia``, ``[engine] torque_constant``, the tuned
``[observer]`` keys (names as in the parameter file), each with a ``*_stderr`` beside
it where known, and ``[provenance]``. Written deterministically, so identical inputs
give byte-identical files.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from clutchcal.errors import ParameterError
from clutchcal.outputs import write_text_atomic
from clutchcal.params import Observer, Params, dumps_toml

_OBSERVER_KEYS = tuple(Observer.__dataclass_fields__)


@dataclass(frozen=True)
class Calibration:
    """Calibrated quantities; ``None`` where not calibrated.

    Attributes
    ----------
    sensor_inertia : J_s of the flywheel torque sensor [kg m²] (§5.2)
    sensor_inertia_stderr : its standard error [kg m²]
    torque_constant : C_i of eq. (26) [-]
    torque_constant_stderr : its standard error [-]
    observer : tuned observer gains, by parameter-file key
    observer_stderr : their standard errors, by key
    provenance : version, inputs and their SHA-256, parameters, command line
    extra : further tables written as they are (fit reports)
    """

    sensor_inertia: float | None = None
    sensor_inertia_stderr: float | None = None
    torque_constant: float | None = None
    torque_constant_stderr: float | None = None
    observer: dict[str, float] = field(default_factory=dict)
    observer_stderr: dict[str, float] = field(default_factory=dict)
    provenance: dict[str, Any] = field(default_factory=dict)
    extra: dict[str, dict[str, Any]] = field(default_factory=dict)

    def apply(self, params: Params) -> Params:
        """``params`` with the tuned observer gains."""
        return params.with_observer(**self.observer) if self.observer else params

    def to_tables(self) -> dict[str, dict[str, Any]]:
        """TOML tables in the public layout."""
        def pair(value, stderr, key):
            out = {}
            if value is not None:
                out[key] = float(value)
                if stderr is not None and math.isfinite(stderr):
                    out[f"{key}_stderr"] = float(stderr)
            return out

        tables: dict[str, dict[str, Any]] = {
            "sensor": pair(self.sensor_inertia, self.sensor_inertia_stderr, "inertia"),
            "engine": pair(self.torque_constant, self.torque_constant_stderr,
                           "torque_constant"),
        }
        if self.observer:
            obs = {}
            for k in _OBSERVER_KEYS:
                if k in self.observer:
                    obs.update(pair(self.observer[k], self.observer_stderr.get(k), k))
            tables["observer"] = obs
        tables.update(self.extra)
        tables["provenance"] = dict(self.provenance)
        return {k: v for k, v in tables.items() if v or k == "provenance"}


def write_calibration(cal: Calibration, path: str | Path, *, force: bool = False) -> Path:
    """Write ``cal`` as TOML, atomically."""
    return write_text_atomic(path, dumps_toml(cal.to_tables()), force=force)


def _float(table: dict, key: str, path: Path) -> float | None:
    if key not in table:
        return None
    v = table[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ParameterError(f"{key} must be a finite number, got {v!r}", path=path)
    return float(v)


def load_calibration(path: str | Path | None) -> Calibration | None:
    """Read a calibration file; ``None`` gives ``None``."""
    if path is None:
        return None
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as e:
        raise ParameterError(f"cannot read calibration file: {e.strerror}", path=p) from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ParameterError(f"not valid TOML: {e}", path=p) from None
    sensor, engine = data.get("sensor", {}), data.get("engine", {})
    obs_table = data.get("observer", {})
    unknown = [k for k in obs_table if k.removesuffix("_stderr") not in _OBSERVER_KEYS]
    if unknown:
        raise ParameterError(f"unknown key [observer] {unknown[0]}", path=p)
    observer = {k: _float(obs_table, k, p) for k in _OBSERVER_KEYS if k in obs_table}
    stderr = {k: _float(obs_table, f"{k}_stderr", p) for k in _OBSERVER_KEYS
              if f"{k}_stderr" in obs_table}
    ji = _float(sensor, "inertia", p)
    if ji is not None and ji < 0:
        raise ParameterError(f"[sensor] inertia must be >= 0, got {ji:g}", path=p)
    ci = _float(engine, "torque_constant", p)
    if ci is not None and ci <= 0:
        raise ParameterError(f"[engine] torque_constant must be > 0, got {ci:g}", path=p)
    extra = {k: v for k, v in data.items()
             if k not in ("sensor", "engine", "observer", "provenance") and isinstance(v, dict)}
    return Calibration(ji, _float(sensor, "inertia_stderr", p), ci,
                       _float(engine, "torque_constant_stderr", p), observer, stderr,
                       dict(data.get("provenance", {})), extra)
