"""The estimate chain of :func:`~clutchcal.estimators.run_estimators`, in its parts.

- the *forward half*: the engine clutch state, C_i (batch fit and the law of eq.
  26–27), ``nominal_scaled``, the forward observer of eq. (15)–(16);
- the *reverse half*: the reverse-path equation per sample, the degraded-gain mask of
  eq. (28), the reverse balance of eq. (21)–(25);
- the combination of eq. (28), which needs both halves, and the feedforward form of
  eq. (17)–(20), which needs the forward observer.

Each part writes only its own output columns. Everything runs segment by segment
(every filter restarts after a gap) on segment-sized slices, writing straight into the
log-sized output columns: the only log-sized arrays are the outputs and the small
integer/boolean modes. The hot loops are the compiled kernels of :mod:`._kernels`.

(Running the two halves on two threads was measured and left out: the kernels release
the GIL, but every return from one waits for the other thread's Python to let go of it,
so on the 1 h benchmark log two threads bought 15 % at twice the run-to-run spread.)
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from clutchcal.errors import MissingSignalsError
from clutchcal.estimators import _buffers, _kernels, modes
from clutchcal.estimators.combined import combination_gains, combined_estimate
from clutchcal.estimators.forward import (
    feedforward_form,
    feedforward_signal,
    forward_observer,
)
from clutchcal.estimators.nominal import nominal_torque
from clutchcal.estimators.reverse import reverse_torque
from clutchcal.estimators.scaling import (
    batch_torque_constant,
    scaling_inputs,
    torque_constant_trajectory,
)
from clutchcal.params import Params
from clutchcal.signals import Log

#: Flags that switch eq. (28) to its degraded gains.
DEGRADING_FLAGS = ("brake_active", "abs_active", "tcs_active")
#: Signals the C_i law of eq. (26)-(27) needs (eq. 25 in the idle-charging windows).
SCALING_SIGNALS = ("engine_torque_nominal", "engine_speed", "motor_torque", "motor_speed", "gear",
            "clutch1_engaged", "clutch2_engaged")


def segment_dt(t: np.ndarray) -> float:
    """Mean sample interval of a segment [s] (a log has one time base; ingest resamples)."""
    return float((t[-1] - t[0]) / (t.shape[0] - 1)) if t.shape[0] > 1 else 0.01


def mode_and_degraded(log: Log, obs) -> tuple[np.ndarray | None, np.ndarray | None]:
    """``(mode, degraded)``: :func:`.modes.reverse_mode` over the log (None if it lacks
    the gear or a clutch), and the degraded-gain mask of eq. (28) (None without
    ``obs``), in one compiled pass (:func:`._kernels.reverse_mode_degraded`; the numpy
    definitions are :func:`.modes.reverse_mode` and :func:`.modes.shifting`)."""
    n = len(log)
    f64 = modes._f64
    shifts = obs is not None and bool(obs.degrade_in_shifts)
    need = ("gear", "clutch1_engaged", "clutch2_engaged")
    have = all(s in log for s in need)
    if not have and (shifts or obs is None):
        raise MissingSignalsError([s for s in need if s not in log],
                                  needed_by="the reverse mode and the shift mask",
                                  path=log.source)
    flags = [log[f] for f in DEGRADING_FLAGS if f in log]
    degraded = None if obs is None else np.zeros(n, dtype=bool)
    mode = None
    if have:
        mode = np.empty(n, dtype=np.int8)
        padded = [f64(f) for f in flags] + [modes._EMPTY] * (3 - len(flags))
        _kernels.reverse_mode_degraded(
            f64(log["gear"]), f64(log["clutch1_engaged"]), f64(log["clutch2_engaged"]),
            *padded, shifts, mode, _NO_MASK if degraded is None else degraded)
    elif degraded is not None:                  # flags only: no shifts to find
        for f in flags:
            degraded |= f > 0.5
    if degraded is not None:
        degraded = modes.hold(degraded, log.time, obs.degraded_hold)
    return mode, degraded


_NO_MASK = np.empty(0, dtype=bool)


@dataclass
class ForwardHalf:
    """What the forward half hands on: columns, C_i, and the slow path of eq. (28)."""

    columns: dict[str, np.ndarray]
    torque_constant: float
    torque_constant_source: str
    forward: np.ndarray | None = None          # T̂_ec,f over the log (eq. 28, 17-20)
    clutch_state: np.ndarray | None = None     # engine clutch state (for eq. 17-20)
    notes: list[str] = field(default_factory=list)


@dataclass
class ReverseHalf:
    """What the reverse half hands on: the reverse estimate and the degraded mask."""

    reverse: np.ndarray | None = None           # T̂_ec,r over the log (for eq. 28)
    degraded: np.ndarray | None = None
    notes: list[str] = field(default_factory=list)


def initial_torque_constant(calibration, batch) -> tuple[float, str]:
    """The calibrated C_i (``nominal_scaled``, and the law's start) and its source."""
    if calibration is not None and getattr(calibration, "torque_constant", None):
        return float(calibration.torque_constant), "calibration file"
    if batch is not None:
        c, se, n = batch
        return c, (f"batch least squares over this log's idle-charging windows ({n} "
                   f"samples, stderr {se:.3g})")
    return 1.0, "none available (no calibration, no idle-charging window): C_i = 1"


def forward_half(log: Log, params: Params, wanted: set[str], out: dict[str, np.ndarray],
                 calibration, reference: bool) -> ForwardHalf:
    """C_i, ``nominal_raw``/``nominal_scaled``, and ``forward`` into ``out`` (computed,
    if not wanted, for eq. 28 and 17–20: see :func:`feedforward`)."""
    obs = params.observer
    n, t, get = len(log), log.time, log.get
    ten_raw = get("engine_torque_nominal")
    we, wm = get("engine_speed"), get("motor_speed")
    need_fwd = bool({"forward", "forward_feedforward", "combined"} & wanted)
    need_ci = need_fwd or "nominal_scaled" in wanted
    notes: list[str] = []
    state = None
    if we is not None and wm is not None:
        state = modes.clutch_state(we, wm, get("clutch_torque_nominal"),
                                   get("engine_clutch_state"))
    elif "engine_clutch_state" in log:
        state = np.rint(log["engine_clutch_state"]).astype(np.int8)

    # -- C_i: calibrated start, online law (26)-(27)
    dt_log = segment_dt(t)
    can_scale = need_ci and all(s in log for s in SCALING_SIGNALS) and state is not None
    batch = inputs = None
    if can_scale:
        mask = modes.idle_charging(log["gear"], log["clutch1_engaged"], log["clutch2_engaged"],
                                   state, we, ten_raw)
        inputs = scaling_inputs(mask, log.segments, ten_raw, we, log["motor_torque"], wm,
                                dt_log, params, time=t, reference=reference)
        batch = batch_torque_constant(inputs)
    elif need_ci:
        notes.append("C_i is not learnt: the log lacks the signals of eq. (25)")
    c0, c0_source = initial_torque_constant(calibration, batch if can_scale else None)
    if c0_source.startswith("none"):
        notes.append(f"C_i: {c0_source}")
    cols: dict[str, np.ndarray] = {}
    if "nominal_raw" in wanted:   # C_i = 1: the log's own (read-only) array, not a copy
        cols["nominal_raw"] = ten_raw.view()
    if "nominal_scaled" in wanted:
        cols["nominal_scaled"] = nominal_torque(
            ten_raw, c0, out=_buffers.empty(n) if ten_raw.dtype == np.float64 else None)
    half = ForwardHalf(cols, c0, c0_source, notes=notes)
    if not need_ci:
        return half
    if inputs is not None:
        ci = torque_constant_trajectory(inputs, n, dt_log, obs.scaling_gain, c0,
                                        reference=reference)
    else:
        ci = _buffers.empty(n)
        ci.fill(c0)
    cols["torque_constant"] = ci
    if not need_fwd:
        return half

    # -- the forward observer of eq. (15)-(16), segment by segment
    fwd_all = out["forward"] if "forward" in out else np.empty(n)
    for s, e in log.segments:
        sl = slice(s, e)
        if e - s < 2:
            fwd_all[sl] = np.nan
            continue
        fwd = forward_observer(ten_raw[sl], we[sl], segment_dt(t[sl]), scale=ci[sl],
                               out=fwd_all[sl], reference=reference, **_observer(params))
        if reference:
            fwd_all[sl] = fwd
    half.forward, half.clutch_state = fwd_all, state
    if "forward_feedforward" in wanted and state is None:
        notes.append("engine clutch state unknown: the map feedforward is used throughout")
    return half


def _observer(params: Params) -> dict[str, float]:
    obs = params.observer
    return {"engine_inertia": params.driveline.engine_inertia,
            "bandwidth": obs.forward_bandwidth, "damping": obs.forward_damping}


def feedforward(log: Log, params: Params, fwd: ForwardHalf, target: np.ndarray,
                reference: bool) -> None:
    """The observer with the clutch-map feedforward of eq. (17)–(20) into ``target``:
    the plain observer plus the feedforward's part (the observer is linear)."""
    n, t = len(log), log.time
    ctn = log["clutch_torque_nominal"]
    st = fwd.clutch_state if fwd.clutch_state is not None else np.full(n, 1, np.int8)
    ci = fwd.columns["torque_constant"]
    for s, e in log.segments:
        sl = slice(s, e)
        if e - s < 2:
            target[sl] = np.nan
            continue
        dt = segment_dt(t[sl])
        if reference:
            g_ff = feedforward_signal(ctn[sl], st[sl])
            target[sl] = forward_observer(log["engine_torque_nominal"][sl],
                                          log["engine_speed"][sl], dt, scale=ci[sl],
                                          feedforward=g_ff, reference=True,
                                          **_observer(params))
        else:
            feedforward_form(fwd.forward[sl], ctn[sl], st[sl], dt, out=target[sl],
                             **_observer(params))


def reverse_half(log: Log, params: Params, wanted: set[str], out: dict[str, np.ndarray],
                 offline: bool, reference: bool) -> ReverseHalf:
    """``reverse`` into ``out``, and the degraded mask when ``combined`` is wanted."""
    half = ReverseHalf()
    if not {"reverse", "combined"} & wanted:
        return half
    obs, dl = params.observer, params.driveline
    n, t, get = len(log), log.time, log.get
    if "combined" in wanted:
        mode, half.degraded = mode_and_degraded(log, obs)
        missing = [f for f in DEGRADING_FLAGS if f not in log]
        if missing:
            half.notes.append("combination: no " + ", ".join(missing)
                              + " in the log, taken as inactive")
    else:
        mode = mode_and_degraded(log, None)[0]
    s1, s2 = get("input_shaft1_speed"), get("input_shaft2_speed")
    grade = get("road_grade")
    rev_all = out["reverse"] if "reverse" in out else np.empty(n)
    tm, wm, ww, gear = (log["motor_torque"], log["motor_speed"], log["wheel_speed"],
                        log["gear"])
    for s, e in log.segments:
        sl = slice(s, e)
        if e - s < 2:
            rev_all[sl] = np.nan
            continue
        dt = segment_dt(t[sl])
        sh1 = None if s1 is None else s1[sl]
        sh2 = None if s2 is None else s2[sl]
        ratio = modes.engaged_ratio(mode[sl], gear[sl], ww[sl], sh1, sh2, dl.gear_ratios,
                                    dl.final_drive)
        target = rev_all[sl]
        rev = reverse_torque(tm[sl], wm[sl], ww[sl], mode[sl], ratio, dt, params,
                             shaft1=sh1, shaft2=sh2,
                             road_grade=None if grade is None else grade[sl],
                             offline=offline, reference=reference, out=target)
        if rev is not target:
            target[...] = rev
    half.reverse = rev_all
    return half


def combine(log: Log, params: Params, fwd: ForwardHalf, rev: ReverseHalf,
            target: np.ndarray, reference: bool) -> None:
    """Eq. (28) segment by segment into ``target``, from the two halves."""
    obs = params.observer
    for s, e in log.segments:
        sl = slice(s, e)
        if e - s < 2:
            target[sl] = np.nan
            continue
        lff, lfb = combination_gains(rev.degraded[sl], obs.feedforward_gain,
                                     obs.feedback_gain, obs.feedback_gain_degraded)
        res = combined_estimate(fwd.forward[sl], rev.reverse[sl], lff, lfb,
                                segment_dt(log.time[sl]), reference=reference,
                                out=target[sl])
        if reference:
            target[sl] = res
