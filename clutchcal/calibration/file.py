"""The calibration file (TOML): what ``calibrate`` found, with provenance.

Public keys (docs/reference/calibration.md): ``[sensor] inertia``, ``[engine] torque_constant``
and ``torque_offset`` (the convention ``T_e = C_i T'_e,n + torque_offset`` while the
engine fires, :func:`clutchcal.estimators.paper.scaling.corrected_engine_torque`; no
offset key: 0, the paper's eq. 26), the tuned
``[observer]`` keys (names as in the parameter file; the identified
``wheel_speed_period`` and ``wheel_speed_latency`` among them), the identified
``[driveline] shaft_stiffness, shaft_damping``, ``[vehicle] equivalent_inertia,
rolling_resistance, drag_area`` (:mod:`clutchcal.calibration.identify`) and the σ of one
speed measurement ``[kalman] engine_speed_std, motor_speed_std, wheel_speed_std``
(:mod:`clutchcal.calibration.noise`), each with a ``*_stderr`` beside it where known,
and ``[provenance]`` (with ``gain_tuning = "tuned on ground truth (simulation only)"``
when the gains were fitted to ``clutch_torque_true``, :attr:`Calibration.notes`). Applying a calibration
(:meth:`Calibration.apply`) overrides those parameter-file keys. Written deterministically, so identical inputs
give byte-identical files.

Beside those, ``[fit.*]`` tables report each fit (success, message, evaluations,
residual RMS, R², windows used) and ``[provenance]`` has sub-tables
(``[[provenance.inputs]]``, ``[provenance.params.*]``); :func:`dumps_nested_toml`
writes such nested tables.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from clutchcal.errors import ParameterError
from clutchcal.outputs import write_text_atomic
from clutchcal.params import Driveline, Observer, Params, Vehicle, read_toml
from clutchcal.params.fields import key, key_metadata
from clutchcal.params.checks import check_value

_OBSERVER_KEYS = tuple(Observer.__dataclass_fields__)
#: The [driveline], [vehicle] and [kalman] keys a calibration file may set (identified
#: from logs; [kalman] the σ of one speed measurement and the process noise,
#: calibration.noise: ALS).
IDENTIFIED_KEYS = {"driveline": ("shaft_stiffness", "shaft_damping"),
                   "vehicle": ("equivalent_inertia", "rolling_resistance", "drag_area"),
                   "kalman": ("engine_speed_std", "motor_speed_std", "wheel_speed_std",
                              "engine_torque_noise", "motor_torque_noise",
                              "wheel_torque_noise", "engine_error_std", "road_load_std")}
#: Keys only a parameter file has in those tables (a parameter file given as a
#: calibration is named as such).
_PARAMETER_FILE_KEYS = frozenset(Driveline.__dataclass_fields__) | frozenset(
    Vehicle.__dataclass_fields__)


@dataclass(frozen=True)
class Calibration:
    """Calibrated quantities; ``None`` where not calibrated.

    Attributes
    ----------
    sensor_inertia : J_s of the flywheel torque sensor [kg m²] (§5.2)
    sensor_inertia_stderr : its standard error [kg m²]
    torque_constant : C_i of eq. (26) [-]
    torque_constant_stderr : its standard error [-]
    torque_offset : b of ``T_e = C_i T'_e,n + b`` while the engine fires [N m]; None: 0
        (not identified, or the paper's convention)
    torque_offset_stderr : its standard error [N m]
    observer : tuned observer gains, by parameter-file key
    observer_stderr : their standard errors, by key
    provenance : version, inputs and their SHA-256, parameters, command line
    extra : further tables written as they are (fit reports)
    """

    sensor_inertia: float | None = key(None, "kg m^2", "J_s of the flywheel torque sensor (section 5.2)", "calibrate: fitted on clutch-open windows (calibration.sensor)")
    sensor_inertia_stderr: float | None = key(None, "kg m^2", "standard error of J_s", "calibrate: the fit's HAC standard error")
    torque_constant: float | None = key(None, "-", "C_i of eq. (26)", "calibrate: fitted on idle-charging windows (calibration.torque_constant)")
    torque_constant_stderr: float | None = key(None, "-", "standard error of C_i", "calibrate: the fit's standard error")
    observer: dict[str, float] = field(default_factory=dict, metadata=key_metadata("as [observer]", "tuned or identified [observer] keys, by parameter-file key", "calibrate: --tune-gains against the reference named in [provenance], and the identified wheel-speed timing"))
    observer_stderr: dict[str, float] = field(default_factory=dict, metadata=key_metadata("as [observer]", "their standard errors, by key", "calibrate"))
    provenance: dict[str, Any] = field(default_factory=dict, metadata=key_metadata("-", "version, inputs and their SHA-256, parameters, command line, gain-tuning reference", "calibrate"))
    extra: dict[str, dict[str, Any]] = field(default_factory=dict, metadata=key_metadata("-", "further tables written as they are (fit reports)", "calibrate"))
    driveline: dict[str, float] = field(default_factory=dict, metadata=key_metadata("as [driveline]", "identified shaft_stiffness, shaft_damping", "calibrate: drive-shaft fit (calibration.shaft)"))
    driveline_stderr: dict[str, float] = field(default_factory=dict, metadata=key_metadata("as [driveline]", "their standard errors", "calibrate"))
    vehicle: dict[str, float] = field(default_factory=dict, metadata=key_metadata("as [vehicle]", "identified equivalent_inertia, rolling_resistance, drag_area", "calibrate: road-load balance (calibration.vehicle_inertia)"))
    vehicle_stderr: dict[str, float] = field(default_factory=dict, metadata=key_metadata("as [vehicle]", "their standard errors", "calibrate"))
    kalman: dict[str, float] = field(default_factory=dict, metadata=key_metadata("as [kalman]", "sigma of one engine, motor and wheel speed measurement (engine_speed_std, ...) and the identified process noise (engine_torque_noise, motor_torque_noise, wheel_torque_noise, engine_error_std, road_load_std)", "calibrate: autocovariance least squares on the Kalman filter's innovations, else the new samples of the log (calibration.noise)"))
    kalman_stderr: dict[str, float] = field(default_factory=dict, metadata=key_metadata("as [kalman]", "their standard errors", "calibrate"))
    torque_offset: float | None = key(None, "N m", "offset b of true engine torque = C_i x nominal + b while the engine fires (absent: 0, the paper's eq. 26)", "calibrate: fitted with C_i where the windows separate scale from offset (calibration.torque_constant), else not written")
    torque_offset_stderr: float | None = key(None, "N m", "standard error of the offset b", "calibrate: the fit's HAC standard error")

    @property
    def notes(self) -> tuple[str, ...]:
        """What every result computed with this calibration must say: ``[provenance]
        gain_tuning`` when its gains were fitted to the simulator's truth
        (:data:`clutchcal.calibration.gains.TRUTH_NOTE`)."""
        note = self.provenance.get("gain_tuning")
        return (f"calibration: observer gains {note}",) if isinstance(note, str) \
            and self.observer else ()

    def apply(self, params: Params) -> Params:
        """``params`` with the tuned observer gains and the identified driveline,
        vehicle and speed-noise keys (:data:`IDENTIFIED_KEYS`). The calibrated
        ``wheel_speed_std`` is applied times ``[kalman] wheel_noise_factor``, as the
        filter treats a σ it estimates from the log (its quantization error is not
        white)."""
        out = params.with_observer(**self.observer) if self.observer else params
        if self.driveline or self.vehicle:
            out = replace(out, driveline=replace(out.driveline, **self.driveline),
                          vehicle=replace(out.vehicle, **self.vehicle))
        if self.kalman:
            k = dict(self.kalman)
            if "wheel_speed_std" in k:
                k["wheel_speed_std"] *= out.kalman.wheel_noise_factor
            out = replace(out, kalman=out.kalman.replace(**k))
        return out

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
            "engine": {**pair(self.torque_constant, self.torque_constant_stderr,
                              "torque_constant"),
                       **pair(self.torque_offset, self.torque_offset_stderr,
                              "torque_offset")},
        }
        if self.observer:
            obs = {}
            for k in _OBSERVER_KEYS:
                if k in self.observer:
                    obs.update(pair(self.observer[k], self.observer_stderr.get(k), k))
            tables["observer"] = obs
        for name in IDENTIFIED_KEYS:
            values, errs = getattr(self, name), getattr(self, f"{name}_stderr")
            table = {}
            for k in IDENTIFIED_KEYS[name]:
                if k in values:
                    table.update(pair(values[k], errs.get(k), k))
            if table:
                tables[name] = table
        tables.update(self.extra)
        tables["provenance"] = dict(self.provenance)
        return {k: v for k, v in tables.items() if v or k == "provenance"}


def _toml_key(k: str) -> str:
    return k if k and k.replace("_", "").replace("-", "").isalnum() and k.isascii() \
        else _toml_value(k)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isfinite(v):
            return repr(float(v))    # (a numpy float's repr is not TOML)
        return "nan" if v != v else ("inf" if v > 0 else "-inf")
    if isinstance(v, str):
        out = []
        for ch in v:
            if ch == "\\":
                out.append("\\\\")
            elif ch == '"':
                out.append('\\"')
            elif ord(ch) < 0x20 or ord(ch) == 0x7F:
                out.append(f"\\u{ord(ch):04x}")
            else:
                out.append(ch)
        return '"' + "".join(out) + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if hasattr(v, "item"):  # numpy scalar
        return _toml_value(v.item())
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _is_table_list(v: Any) -> bool:
    return isinstance(v, (list, tuple)) and bool(v) and all(isinstance(x, dict) for x in v)


def dumps_nested_toml(tables: dict[str, Any]) -> str:
    """Write nested tables as TOML, deterministically.

    Values may be numbers, strings, booleans, lists of those (nested lists too),
    dicts (written as sub-tables ``[a.b]``) and lists of dicts (arrays of tables
    ``[[a.b]]``). ``None`` values are left out. Keys keep the given order; floats are
    written with ``repr`` (shortest round trip).
    """
    lines: list[str] = []

    def emit(path: list[str], table: dict[str, Any], array: bool) -> None:
        scalars = [(k, v) for k, v in table.items()
                   if v is not None and not isinstance(v, dict) and not _is_table_list(v)]
        children = [(k, v) for k, v in table.items() if isinstance(v, dict) or _is_table_list(v)]
        if array or scalars or not children:
            if lines:
                lines.append("")
            name = ".".join(_toml_key(p) for p in path)
            lines.append(f"[[{name}]]" if array else f"[{name}]")
            lines.extend(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in scalars)
        for k, v in children:
            if isinstance(v, dict):
                emit([*path, k], v, False)
            else:
                for item in v:
                    emit([*path, k], item, True)

    for name, table in tables.items():
        emit([name], table, False)
    return "\n".join(lines) + "\n"


def write_calibration(cal: Calibration, path: str | Path, *, force: bool = False) -> Path:
    """Write ``cal`` as TOML, atomically (see :func:`dumps_nested_toml`)."""
    return write_text_atomic(path, dumps_nested_toml(cal.to_tables()), force=force)


def _float(table: dict, key: str, path: Path, section: str = "") -> float | None:
    if key not in table:
        return None
    v = table[key]
    name = f"[{section}] {key}" if section else key
    if isinstance(v, int) and not isinstance(v, bool) and abs(v) >= 2**1023:
        raise ParameterError(f"{name} must be a finite number, got an integer of "
                             f"{v.bit_length()} bits", path=path)  # beyond any float
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ParameterError(f"{name} must be a finite number, got {v!r}", path=path)
    return float(v)


#: The tables of a calibration file and the keys of its value tables (``[fit]`` and
#: ``[provenance]`` are reports: free-form tables).
TABLES = ("sensor", "engine", "observer", "driveline", "vehicle", "kalman", "fit",
          "provenance")
_KEYS = {"sensor": ("inertia", "inertia_stderr"),
         "engine": ("torque_constant", "torque_constant_stderr", "torque_offset",
                    "torque_offset_stderr")}
#: Tables that mark a file as something else, and what to use it as.
_OTHER_FILES = {"signals": "a channel map: give it with --map",
                "plant": "a simulator plant file: give it to simulate --plant",
                "errors": "a simulator plant file: give it to simulate --plant"}


def _check_layout(data: dict, p: Path) -> None:
    """Unknown tables or keys and values of the wrong type are errors naming them,
    as in a parameter file (:func:`clutchcal.params.load_params`)."""
    unknown = [k for k in data if k not in TABLES]
    if unknown:
        k = unknown[0]
        what = "key" if not isinstance(data[k], dict) else "table"
        hint = _OTHER_FILES.get(k, "a calibration file from `clutchcal calibrate` has "
                                   f"[{'], ['.join(TABLES)}]")
        if k in _OTHER_FILES:
            hint = f"this looks like {hint}"
        raise ParameterError(f"unknown {what} [{k}]" if what == "table" else
                             f"unknown top-level key {k!r}", path=p, hint=hint)
    for k in TABLES:
        if k in data and not isinstance(data[k], dict):
            raise ParameterError(f"[{k}] must be a table, got {type(data[k]).__name__}",
                                 path=p)
    for tab, keys in _KEYS.items():
        bad = [k for k in data.get(tab, {}) if k not in keys]
        if bad:
            raise ParameterError(f"unknown key [{tab}] {bad[0]}", path=p,
                                 hint=f"known: {', '.join(keys)}")
    if not any(data.get(t) for t in ("sensor", "engine", "observer", *IDENTIFIED_KEYS)):
        raise ParameterError("no calibrated quantity in the calibration file", path=p,
                             hint="it needs [sensor] inertia, [engine] torque_constant, "
                             "[observer] gains or identified [driveline]/[vehicle]/[kalman] "
                             "keys, as "
                             "`clutchcal calibrate` writes")


def load_calibration(path: str | Path | None) -> Calibration | None:
    """Read a calibration file; ``None`` gives ``None``.

    Raises
    ------
    ParameterError
        For unknown tables or keys, values of the wrong type or out of range, and a
        file without any calibrated quantity (an empty file, a channel map, a
        parameter file), naming the key.
    """
    if path is None:
        return None
    p = Path(path)
    data = read_toml(p, what="calibration file")
    _check_layout(data, p)
    sensor, engine = data.get("sensor", {}), data.get("engine", {})
    obs_table = data.get("observer", {})
    unknown = [k for k in obs_table if k.removesuffix("_stderr") not in _OBSERVER_KEYS]
    if unknown:
        raise ParameterError(f"unknown key [observer] {unknown[0]}", path=p)
    observer = {k: _float(obs_table, k, p, "observer") for k in _OBSERVER_KEYS
                if k in obs_table}
    stderr = {k: _float(obs_table, f"{k}_stderr", p, "observer") for k in _OBSERVER_KEYS
              if f"{k}_stderr" in obs_table}
    ji = _float(sensor, "inertia", p, "sensor")
    if ji is not None and ji < 0:
        raise ParameterError(f"[sensor] inertia must be >= 0, got {ji:g}", path=p)
    ci = _float(engine, "torque_constant", p, "engine")
    if ci is not None and ci <= 0:
        raise ParameterError(f"[engine] torque_constant must be > 0, got {ci:g}", path=p)
    if "torque_offset" in engine and ci is None:
        raise ParameterError("[engine] torque_offset without torque_constant", path=p,
                             hint="the offset is fitted with C_i: T_e = C_i T'_e,n + "
                             "torque_offset")
    for k, v in observer.items():
        check_value(k, v, str(p), "observer")
    identified = {}
    for name, keys in IDENTIFIED_KEYS.items():
        table = data.get(name, {})
        if not isinstance(table, dict):
            raise ParameterError(f"[{name}] must be a table", path=p)
        bad = [k for k in table if k.removesuffix("_stderr") not in keys]
        if bad:
            hint = f"a calibration file sets {', '.join(keys)}"
            if bad[0] in _PARAMETER_FILE_KEYS:
                hint = "this looks like a parameter file: give it with --params"
            raise ParameterError(f"unknown key [{name}] {bad[0]}", path=p, hint=hint)
        vals = {k: _float(table, k, p, name) for k in keys if k in table}
        for k, v in vals.items():
            check_value(k, v, str(p), name)
        identified[name] = vals
        identified[f"{name}_stderr"] = {k: _float(table, f"{k}_stderr", p, name)
                                        for k in keys if f"{k}_stderr" in table}
    extra = {k: v for k, v in data.items()
             if k not in ("sensor", "engine", "observer", "provenance", *IDENTIFIED_KEYS)
             and isinstance(v, dict)}
    return Calibration(ji, _float(sensor, "inertia_stderr", p, "sensor"), ci,
                       _float(engine, "torque_constant_stderr", p, "engine"), observer,
                       stderr, dict(data.get("provenance", {})), extra, **identified,
                       torque_offset=_float(engine, "torque_offset", p, "engine"),
                       torque_offset_stderr=_float(engine, "torque_offset_stderr", p,
                                                   "engine"))
