"""The windows of the C_i and offset fit (:mod:`clutchcal.calibration.torque_constant`).

Per log, computed where the log is read (the spans carry their samples' indices, not
the log): the idle-charging windows of eq. (25) with the estimators' causal ``r``,
``p``; the spans where the engine fires with its clutch open (eq. 14 with ``T_ec = 0``,
through the same causal filter pair); and on a log with the flywheel torque sensor its
quasi-steady firing spans (zero-phase low-passed nominal torque and sensor torque, and
ω̇_e for the inertia terms, applied in the fit).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from clutchcal.calibration.windows import clutch_state_origin
from clutchcal.calibration.zero_phase import derivative, lowpass
from clutchcal.errors import CalibrationError
from clutchcal.estimators.paper.scaling import idle_charging_inputs, window_blocks
from clutchcal.params import Params
from clutchcal.signals import Log, log_dt

#: Default C_i when none is calibrated [-].
DEFAULT = 1.0
NEEDS = ("engine_torque_nominal", "motor_torque", "motor_speed", "engine_speed")
#: |dp/dt| [N m/s] of the low-passed nominal torque below which a firing sample of a
#: torque-sensor log is quasi-steady (the ECU's torque model leads the true torque in
#: transients by the difference of its lag and the engine's, 10-20 ms, and by the fuel
#: film, which it does not model: 100 N m/s × 20 ms = 2 N m).
SENSOR_MAX_TORQUE_RATE = 100.0
#: Time [s] left out before an open window ends (the clutch reaches its kiss point as
#: the TCU's flag changes).
OPEN_END_GUARD = 0.2
IDLE, OPEN, SENSOR = "idle charging", "clutch open", "flywheel torque sensor"
KINDS = (IDLE, OPEN, SENSOR)


@dataclass(frozen=True)
class _Span:
    source: str
    t: np.ndarray       # time [s] of the window's samples
    x: np.ndarray       # p = P[T'_e,n] [N m]
    y: np.ndarray       # r = D[J_m ω_m + J_d ω_e] + P[-T_m] [N m]
    log: int = 0        # which of the logs
    index: np.ndarray | None = None   # the samples in that log
    n_log: int = 0      # samples of that log
    dt: float = 0.01    # its sample interval [s]
    kind: str = IDLE    # IDLE: y = r of eq. (25); SENSOR: y = low-passed T_raw
    alpha: np.ndarray | None = None   # SENSOR: the zero-phase ω̇_e [rad/s²]


def log_idle_spans(lg: Log, params: Params, *, min_duration: float | None = None
                   ) -> tuple[list[_Span], str] | None:
    """One log's idle-charging windows with their causal ``r``, ``p``, followed by its
    clutch-open (:func:`open_spans`) and torque-sensor (:func:`sensor_spans`) spans,
    and where its clutch state came from; None when the log lacks a signal of
    :data:`NEEDS`. The
    per-log part of :func:`idle_spans`, so a fleet can compute it where each log is
    read (the spans carry their samples' indices, not the log)."""
    if not all(n in lg for n in NEEDS):
        return None
    inputs = idle_charging_inputs(lg, params)
    if min_duration is None:
        min_duration = params.identify.torque_constant_min_window
    if inputs is None:     # no idle charging to find (no gear or clutch flags): the rest
        return (open_spans(lg, params, min_duration=min_duration)
                + sensor_spans(lg, params, min_duration=min_duration)), ""
    origin = (clutch_state_origin(lg, thresholds=params.modes)[1]
              + "; neutral from gear, clutch1_engaged, clutch2_engaged")
    out = []
    for pos in window_blocks(inputs, min_torque=-math.inf):
        idx = inputs.index[pos]
        t = lg.time[idx]
        if t[-1] - t[0] < min_duration:
            continue
        # contiguous (see calibration.sensor): the same sums wherever the log was read
        out.append(_Span(lg.source, np.ascontiguousarray(t),
                         np.ascontiguousarray(inputs.p[pos]),
                         np.ascontiguousarray(inputs.r[pos]), 0,
                         np.ascontiguousarray(idx), len(lg), log_dt(lg)))
    idle = np.zeros(len(lg), dtype=bool)
    idle[inputs.index] = True
    out += open_spans(lg, params, min_duration=min_duration)
    out += sensor_spans(lg, params, exclude=idle, min_duration=min_duration)
    return out, origin


def open_spans(lg: Log, params: Params, *, min_duration: float | None = None
               ) -> list[_Span]:
    """The quasi-steady spans where the engine fires with its clutch open (module
    docstring): eq. (14) with ``T_ec = 0``, ``r = D[J_d ω_e]`` against ``p = P[T'_e,n]``
    through the same causal filter pair as the idle-charging windows
    (:func:`clutchcal.estimators.paper.scaling.scaling_inputs`, motor terms zero)."""
    from clutchcal.estimators import modes
    from clutchcal.estimators.paper.scaling import scaling_inputs
    from clutchcal.signals import CLUTCH_OPEN

    state = modes.log_clutch_state(lg, params.modes)
    if state is None:
        return []
    if min_duration is None:
        min_duration = params.identify.torque_constant_min_window
    te, we = lg["engine_torque_nominal"], lg["engine_speed"]
    ok = (state == CLUTCH_OPEN) & (te != 0.0) & (we > params.modes.engine_running_speed)
    ok &= np.isfinite(te) & np.isfinite(we)
    dt = log_dt(lg)
    guard = int(np.ceil(OPEN_END_GUARD / dt))
    for i0, i1 in _runs(ok):
        ok[max(i0, i1 - guard):i1] = False
    if not ok.any():
        return []
    zero = np.zeros(len(lg))
    inputs = scaling_inputs(ok, lg.segments, te, we, zero, zero, dt, params, time=lg.time)
    out = []
    for pos in window_blocks(inputs, min_torque=-math.inf):
        idx = inputs.index[pos]
        t = lg.time[idx]
        x, y = inputs.p[pos], inputs.r[pos]
        steady = np.abs(np.gradient(x, t)) < SENSOR_MAX_TORQUE_RATE if x.size > 1 \
            else np.zeros(x.size, bool)
        for j0, j1 in _runs(steady):
            if t[j1 - 1] - t[j0] < min_duration:
                continue
            out.append(_Span(lg.source, np.ascontiguousarray(t[j0:j1]),
                             np.ascontiguousarray(x[j0:j1]), np.ascontiguousarray(y[j0:j1]),
                             0, np.ascontiguousarray(idx[j0:j1]), len(lg), dt, OPEN))
    return out


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))


def sensor_spans(lg: Log, params: Params, *, exclude: np.ndarray | None = None,
                 min_duration: float | None = None) -> list[_Span]:
    """A torque-sensor log's quasi-steady firing spans (module docstring), each with
    the low-passed nominal torque ``x``, the low-passed ``flywheel_torque_raw`` ``y``
    and ω̇_e ``alpha`` (J_s and J_d are applied in the fit); none without the sensor.
    Samples in ``exclude`` (the idle-charging ones) are left out."""
    if "flywheel_torque_raw" not in lg or "engine_torque_nominal" not in lg \
            or "engine_speed" not in lg:
        return []
    cutoff = params.identify.sensor_cutoff
    if min_duration is None:
        min_duration = params.identify.torque_constant_min_window
    out = []
    for a, b in lg.segments:
        if b - a < 20:
            continue
        t = lg.time[a:b]
        dt = float(np.median(np.diff(t)))
        fs = 1.0 / dt
        te, we = lg["engine_torque_nominal"][a:b], lg["engine_speed"][a:b]
        raw = lg["flywheel_torque_raw"][a:b]
        if not (np.all(np.isfinite(te)) and np.all(np.isfinite(we))
                and np.all(np.isfinite(raw))):
            continue
        firing = (te != 0.0) & (we > params.modes.engine_running_speed)
        # the zero-phase filter's reach, and the sensor's latency, off each end
        k = int(np.ceil((1.0 / cutoff + 0.01) * fs))
        p = lowpass(te, fs, cutoff_hz=cutoff)
        ok = np.zeros(b - a, dtype=bool)
        for i0, i1 in _runs(firing):
            if i1 - i0 > 2 * k:
                ok[i0 + k:i1 - k] = True
        ok &= np.abs(np.gradient(p, t)) < SENSOR_MAX_TORQUE_RATE
        if exclude is not None:
            ok &= ~exclude[a:b]
        if not ok.any():
            continue
        y = lowpass(raw, fs, cutoff_hz=cutoff)
        alpha = derivative(t, we, cutoff_hz=cutoff)
        for i0, i1 in _runs(ok):
            if t[i1 - 1] - t[i0] < min_duration:
                continue
            out.append(_Span(lg.source, np.ascontiguousarray(t[i0:i1]),
                             np.ascontiguousarray(p[i0:i1]), np.ascontiguousarray(y[i0:i1]),
                             0, np.arange(a + i0, a + i1), len(lg), dt, SENSOR,
                             np.ascontiguousarray(alpha[i0:i1])))
    return out


def idle_spans(logs: Sequence[Log], params: Params, *, min_duration: float | None = None,
               per_log: Sequence[tuple[list[_Span], str] | None] | None = None,
               missing: Sequence[str] = ()) -> tuple[list[_Span], list[str]]:
    """The idle-charging windows of ``logs`` with their causal ``r``, ``p`` (the data of
    :func:`fit_torque_constant` and :func:`replay_scaling_law`, which take it as
    ``spans=`` so that it is computed once), and where each log's windows came from.
    Windows shorter than ``min_duration`` [s] after the settle time are left out
    (None: ``[identify] torque_constant_min_window``).

    ``per_log`` gives the logs' :func:`log_idle_spans` computed elsewhere (``logs`` is
    then not read), and ``missing`` the signals of :data:`NEEDS` some of them lack,
    for the error when none is usable.
    """
    if per_log is None:
        per_log = [log_idle_spans(lg, params, min_duration=min_duration) for lg in logs]
        missing = [n for n in NEEDS if any(n not in lg for lg in logs)]
    usable = [x for x in per_log if x is not None]
    if not usable:
        raise CalibrationError(
            f"no log has {', '.join(missing)}: C_i not calibrated, kept {DEFAULT:.2f}",
            hint="the §3.3 fit needs engine torque, motor torque and both speeds")
    out = [dataclasses.replace(s, log=j) for j, (spans, _) in enumerate(usable)
           for s in spans]
    return out, [origin for spans, origin in usable if origin]
