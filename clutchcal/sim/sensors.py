"""Sensor models: the plant's 1 kHz trace becomes the bus log a vehicle records.

Each sensor updates every ``period`` with the physical value of ``latency`` earlier,
plus white noise, quantized to its ``resolution``; the logger records the last value on
the bus at each log instant (sample and hold). Flags, states and the ground truth are
recorded as they are, but the engine-clutch state is the TCU's flag
(:func:`engine_clutch_flag`), delayed on the bus like a sensor.
"""

from __future__ import annotations

import numpy as np

from clutchcal.signals import CLUTCH_LOCKED, CLUTCH_OPEN, CLUTCH_SLIPPING, Log
from clutchcal.sim.control import ENGAGING, LOCKED, RELEASING, SYNCING
from clutchcal.sim.plant import H, Trace
from clutchcal.sim.truth import ModelErrors, Sensor, SensorSet, TrueVehicle

#: A DCT clutch counts as engaged above this capacity [N m].
DCT_ENGAGED_CAPACITY = 20.0


def engine_clutch_flag(phase: np.ndarray, capacity: np.ndarray) -> np.ndarray:
    """The TCU's engine-clutch state, as it would put it on the bus, from its phase.

    Locked in the LOCKED phase (entered after 30 ms of lock seen: the flag's debounce),
    slipping while synchronising, engaging or releasing with a capacity request
    ``capacity`` > 0, open otherwise; so it lags the plant's exact lock
    (``Trace["ec_locked"]``). As float codes of :data:`clutchcal.signals.CLUTCH_OPEN`...
    """
    slipping = np.isin(phase, (SYNCING, ENGAGING, RELEASING)) & (capacity > 0)
    return np.where(phase == LOCKED, float(CLUTCH_LOCKED),
                    np.where(slipping, float(CLUTCH_SLIPPING), float(CLUTCH_OPEN)))


def physical_signals(trace: Trace, truth: TrueVehicle, errors: ModelErrors
                     ) -> dict[str, np.ndarray]:
    """The canonical signals as the vehicle's ECUs know them, at 1 kHz, before sensors."""
    tr = trace
    alpha_d = np.gradient(tr["wd"], H)
    return {
        "engine_speed": tr["we"],
        "motor_speed": tr["wm"],
        "input_shaft1_speed": tr["R1"] * tr["wt"],
        "input_shaft2_speed": tr["R2"] * tr["wt"],
        "wheel_speed": tr["ww"],
        "engine_torque_nominal": errors.engine_torque_scale * tr["Tecu"],
        "motor_torque": errors.motor_torque_scale * tr["Tm"],
        "clutch_torque_nominal": errors.clutch_map_scale * tr["cap_ec"],
        "gear": tr["gear"],
        "clutch1_engaged": (tr["c1cap"] > DCT_ENGAGED_CAPACITY).astype(float),
        "clutch2_engaged": (tr["c2cap"] > DCT_ENGAGED_CAPACITY).astype(float),
        "engine_clutch_state": engine_clutch_flag(tr["ec_phase"], tr["ec_cmd"]),
        "brake_active": tr["brake_active"],
        "abs_active": tr["abs"],
        "tcs_active": tr["tcs"],
        "flywheel_torque_raw": tr["Tec"] + truth.sensor_inertia * alpha_d,
        "clutch_torque_true": tr["Tec"],
        "vehicle_speed": tr["wv"] * truth.wheel_radius,
        "soc": tr["soc"],
        "throttle": tr["throttle"],
        "brake_pedal": tr["brake"],
    }


def _sense(x: np.ndarray, t_log: np.ndarray, s: Sensor, rng: np.random.Generator
           ) -> np.ndarray:
    t_update = np.floor(t_log / s.period + 1e-9) * s.period
    idx = np.clip(np.rint((t_update - s.latency) / H).astype(np.int64), 0, x.size - 1)
    y = x[idx]
    if s.noise > 0:
        # one noise draw per bus update, so held samples repeat it
        upd = np.rint(t_update / s.period).astype(np.int64)
        draws = rng.standard_normal(int(upd.max()) + 1) * s.noise
        y = y + draws[upd]
    if s.resolution > 0:
        y = np.round(y / s.resolution) * s.resolution
    return y


def sense(trace: Trace, truth: TrueVehicle, errors: ModelErrors, sensors: SensorSet,
          rate: float, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Log the trace at ``rate`` [Hz] through ``sensors``; returns time and signals."""
    phys = physical_signals(trace, truth, errors)
    t_end = trace.time[-1]
    t_log = np.arange(int(np.floor(t_end * rate + 1e-9)) + 1) / rate
    idx = np.clip(np.rint(t_log / H).astype(np.int64), 0, trace.time.size - 1)
    out = {"time": t_log}
    for name, x in phys.items():
        s = sensors.sensors.get(name)
        y = x[idx] if s is None else _sense(x, t_log, s, rng)
        out[name] = y + 0.0  # no negative zeros in the files
    return out


def to_log(signals: dict[str, np.ndarray], *, source: str, meta: dict) -> Log:
    """Wrap sensed signals in a :class:`Log`."""
    t = signals["time"]
    return Log(t, {k: v for k, v in signals.items() if k != "time"}, source=source,
               meta=meta)
