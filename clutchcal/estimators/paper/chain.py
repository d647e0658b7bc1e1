"""The stages of :func:`~clutchcal.estimators.run.run_estimators`, in the order it calls
them, each taking what the one before produced:

1. :func:`prepare_inputs` (:class:`LogInputs`): the log-level inputs, the engine clutch
   state, the reverse-path equation per sample and the degraded-gain masks of eq. (28)
   (:func:`mode_and_degraded`), the calibrated C_i and its trajectory under the law of
   eq. (26)–(27);
2. :func:`engine_estimates` (:class:`EngineEstimates`): the engine side, the nominal
   torque (eq. 14, 26), the forward observer (eq. 15–16) and its form with the map
   feedforward (eq. 17–20);
3. :func:`wheel_estimate` (:class:`WheelEstimate`): the wheel side, the reverse balance
   of eq. (21)–(25), where it leaves its bound or is too coarse, and what the
   combination needs of it (:class:`WheelSide`);
4. :func:`combination` (:class:`Combination`): eq. (28), clutchcal's and the paper's.

Stages 2–4 run segment by segment (every filter restarts after a gap); the hot loops
are the compiled kernels of :mod:`._kernels`. The Kalman rows, the reference and the
result are assembled in :mod:`clutchcal.estimators.run`.

Measured and left out: running the forward and the reverse side on two threads. The
kernels release the GIL, but the chain is bound by memory traffic, and the two CPUs
of the benchmark machine share it: each side ran 1.6–1.7x slower beside the other, for
a 5–15 % gain at twice the run-to-run spread.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from clutchcal.errors import MissingSignalsError
from clutchcal.estimators import _buffers, _kernels, _wheel_kernels, modes
from clutchcal.estimators.paper.combined import (
    combination_gains,
    combined_estimate,
    combined_estimate_switched,
    fused_estimate,
    quantization_noise,
    settle_factor,
)
from clutchcal.estimators.paper.forward import (
    feedforward_form,
    feedforward_signal,
    forward_observer,
)
from clutchcal.estimators.paper.reverse import (
    alignment,
    filter_law,
    filter_time_constants,
    reverse_torque,
    wheel_speed_quantum,
)
from clutchcal.estimators.paper.scaling import (
    SCALING_SIGNALS,
    ScalingInputs,
    batch_torque_constant,
    scaling_inputs,
    calibrated_offset,
    corrected_engine_torque,
    offset_inputs,
    torque_constant_trajectory,
)
from clutchcal.params import Params
from clutchcal.signals import CLUTCH_SLIPPING, Log, log_dt, segment_dt

DEGRADING_FLAGS = modes.DEGRADING_FLAGS

def mode_and_degraded(log: Log, obs, params: Params | None = None, *,
                      paper: bool = False, with_paper: bool = False):
    """``(mode, degraded)``: :func:`.modes.reverse_mode` over the log (None if it lacks
    the gear or a clutch), and the degraded-gain mask of eq. (28) (None without
    ``obs``), the mode and the flag part in one compiled pass
    (:func:`._wheel_kernels.reverse_mode_degraded`; the numpy definitions are
    :func:`.modes.reverse_mode`, :func:`.modes.shifting`, :func:`.modes.unknown_gear`).

    clutchcal's mask (:func:`.modes.degraded`): brake, ABS, TCS, an unknown gear with a
    clutch engaged, DCT shifts with ``[observer] degrade_in_shifts``, and, with
    ``params``, wheel slip seen in the log (:func:`.modes.wheel_slip`); then extended by
    ``[observer] degraded_hold``. ``paper=True``: the paper's §3.4 condition, brake,
    ABS and TCS only, no hold. ``with_paper=True`` returns ``(mode, degraded,
    degraded_paper)``, both masks from the one pass.
    """
    n = len(log)
    f64 = _kernels.f64
    shifts = obs is not None and bool(obs.degrade_in_shifts) and not paper
    need = ("gear", "clutch1_engaged", "clutch2_engaged")
    have = all(s in log for s in need)
    if not have and (shifts or obs is None):
        raise MissingSignalsError([s for s in need if s not in log],
                                  needed_by="the reverse mode and the shift mask",
                                  path=log.source)
    flags = [log[f] for f in DEGRADING_FLAGS if f in log]
    degraded = None if obs is None else np.zeros(n, dtype=bool)
    flags_only = np.zeros(n, dtype=bool) if with_paper else None
    mode = None
    if have:
        mode = np.empty(n, dtype=np.int8)
        padded = [f64(f) for f in flags] + [_kernels.EMPTY] * (3 - len(flags))
        _wheel_kernels.reverse_mode_degraded(
            f64(log["gear"]), f64(log["clutch1_engaged"]), f64(log["clutch2_engaged"]),
            *padded, -1 if paper else int(shifts), mode,
            _kernels.EMPTY_MASK if degraded is None else degraded,
            _kernels.EMPTY_MASK if flags_only is None else flags_only)
    elif degraded is not None:                  # flags only: no shifts to find
        degraded |= modes.degraded(flags, n=n)
        if flags_only is not None:
            flags_only |= degraded
    if degraded is not None and not paper:
        if params is not None:
            slip = modes.wheel_slip(log, params)
            if slip is not None:
                degraded |= slip
        degraded = modes.hold(degraded, log.time, obs.degraded_hold)
    if with_paper:
        return mode, degraded, flags_only
    return mode, degraded


#: How a C_i fitted on the log it is applied to is labelled: the estimates that use it
#: are not causal (the fit uses the log's later samples).
CALIBRATED_ON_LOG = "calibrated on this log"


def initial_torque_constant(calibration, batch) -> tuple[float, str]:
    """The calibrated C_i (``nominal_scaled``, and the law's start) and its source."""
    if calibration is not None and getattr(calibration, "torque_constant", None):
        return float(calibration.torque_constant), "calibration file"
    if batch is not None:
        c, se, n = batch
        return c, (f"{CALIBRATED_ON_LOG}: batch least squares over its idle-charging "
                   f"windows ({n} samples, stderr {se:.3g})")
    return 1.0, "none available (no calibration, no idle-charging window): C_i = 1"


#: Rows that run the forward observer of eq. (15)–(16) (directly or as their slow path).
_ENGINE_OBSERVERS = frozenset({"forward", "forward_feedforward", "combined", "combined_paper"})
#: Rows that run the reverse path of eq. (21)–(25).
_WHEEL_ROWS = frozenset({"reverse", "combined", "combined_paper"})


def _segments(log: Log):
    """``(slice, dt)`` of every segment of at least two samples, in order, and the
    slices of the shorter ones (no estimate there: NaN)."""
    long, short = [], []
    for s, e in log.segments:
        if e - s < 2:
            short.append(slice(s, e))
        else:
            long.append((slice(s, e), segment_dt(log.time[s:e])))
    return long, short


# -- stage 1: the log-level inputs ---------------------------------------------------

@dataclass(frozen=True)
class LogInputs:
    """What both sides read of the log before any observer runs
    (:func:`prepare_inputs`).

    Attributes
    ----------
    clutch_state : (n,) int8 engine clutch state (:func:`.modes.log_clutch_state`), for
        C_i's idle-charging windows and the feedforward of eq. (17)–(20); None when no
        row needs C_i
    mode : (n,) int8 the reverse-path equation per sample (:func:`.modes.reverse_mode`);
        None when no wheel-side row is wanted
    degraded : (n,) bool clutchcal's degraded-gain mask of eq. (28) as known before the
        wheel side runs (:func:`mode_and_degraded`); None without ``combined``
    degraded_paper : (n,) bool the paper's mask (brake, ABS, TCS); None without
        ``combined_paper``
    torque_constant : the calibrated C_i (``nominal_scaled``, and the law's start;
        eq. 26)
    torque_constant_source : how it was obtained (:func:`initial_torque_constant`)
    torque_constant_stderr : σ of that C_i where known [-]
    trajectory : (n,) the online C_i of the scaling law, eq. (26)–(27); None when no row
        needs C_i
    scaling : the law's idle-charging window inputs, if learnt
    notes : what was assumed, one line each
    torque_offset : b of ``T_e = C_i T'_e,n + b`` [N m], the calibration file's
        ``[engine] torque_offset`` when its C_i is used, else 0
        (:func:`.scaling.corrected_engine_torque`)
    """

    clutch_state: np.ndarray | None
    mode: np.ndarray | None
    degraded: np.ndarray | None
    degraded_paper: np.ndarray | None
    torque_constant: float
    torque_constant_source: str
    torque_constant_stderr: float | None
    trajectory: np.ndarray | None
    scaling: ScalingInputs | None
    notes: tuple[str, ...] = ()
    torque_offset: float = 0.0


def prepare_inputs(log: Log, params: Params, wanted: set[str], calibration,
                   reference: bool) -> LogInputs:
    """Stage 1: the engine clutch state, C_i (its calibrated start and its trajectory
    under the law of eq. 26–27), the reverse-path equation per sample and the
    degraded-gain masks of eq. (28), for the rows in ``wanted``.

    Parameters
    ----------
    log, params : the log and the (calibrated) parameters
    wanted : the rows to compute
    calibration : its ``torque_constant`` (and stderr) is the calibrated C_i, else C_i
        is fitted on the log's idle-charging windows (:func:`initial_torque_constant`)
    reference : the per-sample reference implementation of the law

    Returns
    -------
    LogInputs
    """
    obs = params.observer
    n, t, get = len(log), log.time, log.get
    ten_raw = get("engine_torque_nominal")
    we, wm = get("engine_speed"), get("motor_speed")
    need_ci = bool(_ENGINE_OBSERVERS & wanted) or "nominal_scaled" in wanted
    notes: list[str] = []
    state = None                      # needed for C_i's windows and eq. (17)-(20) only
    if need_ci:
        state = modes.log_clutch_state(log, params.modes)

    # -- C_i: calibrated start, online law (26)-(27)
    dt_log = log_dt(log)
    can_scale = need_ci and all(s in log for s in SCALING_SIGNALS) and state is not None
    batch = inputs = None
    if can_scale:
        mask = modes.idle_charging(log["gear"], log["clutch1_engaged"], log["clutch2_engaged"],
                                   state, we, ten_raw, thresholds=params.modes)
        inputs = scaling_inputs(mask, log.segments, ten_raw, we, log["motor_torque"], wm,
                                dt_log, params, time=t, reference=reference)
        batch = batch_torque_constant(inputs)
    elif need_ci:
        notes.append("C_i is not learnt: the log lacks the signals of eq. (25)")
    c0, c0_source = initial_torque_constant(calibration, batch)
    c0_se = (getattr(calibration, "torque_constant_stderr", None)
             if c0_source == "calibration file" else
             None if batch is None or c0_source.startswith("none") else float(batch[1]))
    if c0_source.startswith("none"):
        notes.append(f"C_i: {c0_source}")
    # the offset goes with the calibration's C_i (a C_i fitted here is through the origin)
    b = calibrated_offset(calibration) if c0_source == "calibration file" else 0.0
    ci = None
    if need_ci:
        if inputs is not None:
            ci = torque_constant_trajectory(offset_inputs(inputs, b), n, dt_log,
                                            obs.scaling_gain, c0,
                                            reference=reference, out=_buffers.empty(n))
        else:
            ci = _buffers.empty(n)
            ci.fill(c0)

    # -- the reverse-path equation and the degraded masks of eq. (28)
    mode = degraded = degraded_paper = None
    if _WHEEL_ROWS & wanted:
        if "combined" in wanted and "combined_paper" in wanted:
            mode, degraded, degraded_paper = mode_and_degraded(log, obs, params,
                                                               with_paper=True)
        elif "combined" in wanted:
            mode, degraded = mode_and_degraded(log, obs, params)
        elif "combined_paper" in wanted:
            mode, degraded_paper = mode_and_degraded(log, obs, paper=True)
        if mode is None:
            mode = mode_and_degraded(log, None)[0]
    return LogInputs(state, mode, degraded, degraded_paper, c0, c0_source, c0_se, ci,
                     inputs, tuple(notes), b)


# -- stage 2: the engine side --------------------------------------------------------

@dataclass(frozen=True)
class EngineEstimates:
    """The engine side's rows (:func:`engine_estimates`), each (n,) [N m] or None when
    not computed: ``nominal_raw`` (eq. 14, C_i = 1: the log's own read-only array),
    ``nominal_scaled`` (eq. 14 and 26 with the calibrated C_i), ``forward`` (the PI
    unknown input observer, eq. 15–16, with the C_i trajectory; computed whenever a
    row needs it, a row of the table only when ``forward`` is wanted),
    ``forward_feedforward`` (with the clutch-map feedforward, eq. 17–20)."""

    nominal_raw: np.ndarray | None = None
    nominal_scaled: np.ndarray | None = None
    forward: np.ndarray | None = None
    forward_feedforward: np.ndarray | None = None
    notes: tuple[str, ...] = ()


def _observer(params: Params) -> dict[str, float]:
    obs = params.observer
    return {"engine_inertia": params.driveline.engine_inertia,
            "bandwidth": obs.forward_bandwidth, "damping": obs.forward_damping}


def engine_estimates(log: Log, params: Params, wanted: set[str], inputs: LogInputs, *,
                     reference: bool = False) -> EngineEstimates:
    """Stage 2: the nominal torque (eq. 14, 26), the forward observer (eq. 15–16) and
    its form with the map feedforward (eq. 17–20), segment by segment (every filter
    restarts after a gap), from the C_i of ``inputs``.

    Returns
    -------
    EngineEstimates
    """
    n = len(log)
    ten_raw = log.get("engine_torque_nominal")
    notes: list[str] = []
    raw = scaled = fwd = ffw = None
    if "nominal_raw" in wanted:   # C_i = 1: the log's own (read-only) array, not a copy
        raw = ten_raw.view()
    if "nominal_scaled" in wanted:
        scaled = corrected_engine_torque(
            ten_raw, inputs.torque_constant, inputs.torque_offset,
            out=_buffers.empty(n) if ten_raw.dtype == np.float64 else None)
    if not _ENGINE_OBSERVERS & wanted:
        return EngineEstimates(raw, scaled)
    if "forward_feedforward" in wanted and inputs.clutch_state is None:
        notes.append("engine clutch state unknown: the map feedforward is used throughout")
    ten, we, ci = log["engine_torque_nominal"], log["engine_speed"], inputs.trajectory
    fwd = _buffers.empty(n) if "forward" in wanted else np.empty(n)
    if "forward_feedforward" in wanted:   # unknown state: the feedforward throughout
        ffw = _buffers.empty(n)
        st = inputs.clutch_state if inputs.clutch_state is not None else np.full(
            n, CLUTCH_SLIPPING, np.int8)
    obs_kw = _observer(params)
    long, short = _segments(log)
    for sl in short:
        fwd[sl] = np.nan
        if ffw is not None:
            ffw[sl] = np.nan
    for sl, dt in long:
        target = fwd[sl]            # eq. (15)-(16), on C_i T'_e,n + b
        te = corrected_engine_torque(ten[sl], ci[sl], inputs.torque_offset)
        f_seg = forward_observer(te, we[sl], dt, out=target, reference=reference,
                                 **obs_kw)
        if f_seg is not target:
            target[...] = f_seg
        if ffw is not None:         # eq. (17)-(20)
            ctn = log["clutch_torque_nominal"][sl]
            if reference:
                ffw[sl] = forward_observer(
                    te, we[sl], dt, reference=True,
                    feedforward=feedforward_signal(ctn, st[sl]), **obs_kw)
            else:
                feedforward_form(f_seg, ctn, st[sl], dt, out=ffw[sl], **obs_kw)
    return EngineEstimates(raw, scaled, fwd, ffw, tuple(notes))


# -- stage 3: the wheel side ---------------------------------------------------------

def torque_bound(log: Log, params: Params) -> float:
    """|T̂_ec,r| [N m] beyond which the wheel side has left any physical range:
    ``[modes] torque_bound``, or (0) ``torque_bound_factor`` times the largest engine
    or motor torque of the log plus ``torque_bound_margin``."""
    b = params.modes.torque_bound
    if b > 0:
        return float(b)
    peak = 0.0
    for name in ("engine_torque_nominal", "motor_torque"):
        x = log.get(name)
        if x is not None and x.size:
            with warnings.catch_warnings():       # an all-NaN signal: no peak
                warnings.simplefilter("ignore", RuntimeWarning)
                m = max(float(np.nanmax(x)), -float(np.nanmin(x)))
            peak = max(peak, m) if np.isfinite(m) else peak
    return params.modes.torque_bound_factor * peak + params.modes.torque_bound_margin


@dataclass(frozen=True)
class WheelSide:
    """What clutchcal's combination needs of one segment's reverse path
    (:func:`.combined.fused_estimate`): its input delay ``delay`` [samples], its
    filter's lag ``tau`` per sample [s] (following the delayed sample's gear, like
    :func:`._wheel_kernels.balance`) and the wheel speed's quantization noise ``noise2`` at
    the clutch per sample [N² m²] (:func:`.combined.quantization_noise`)."""

    delay: int
    tau: np.ndarray
    noise2: np.ndarray


def wheel_side(mode: np.ndarray, ratio: np.ndarray, dt: float, params: Params,
               quantum: float, *, offline: bool = False,
               shaft_form: bool = False) -> WheelSide:
    """:class:`WheelSide` of one segment, as :func:`.reverse.reverse_torque` runs it
    (``mode``, ``ratio``: that segment's equation and engaged ratio). The shaft form
    delays nothing and keeps ``reverse_filter_time_constant``; the offline (zero-phase)
    form has no lag (and so no noise figure: the weight is then the innovation's)."""
    n = mode.shape[0]
    obs = params.observer
    d = 0 if shaft_form else alignment(dt, params)[1]
    # per run of one equation and ratio (a few per gear change), not per sample; then
    # delayed by d like the balance's inputs
    mode = np.asarray(mode)
    ratio = np.asarray(ratio, dtype=np.float64)
    change = np.empty(n, dtype=bool)
    change[0] = True
    np.not_equal(mode[1:], mode[:-1], out=change[1:])
    change[1:] |= ratio[1:] != ratio[:-1]
    starts = np.flatnonzero(change)
    lens = np.diff(np.append(starts, n))
    md, rt = mode[starts], ratio[starts]
    if shaft_form:
        tau_u = np.full(starts.size, float(obs.reverse_filter_time_constant))
    elif offline:
        tau_u = np.zeros(starts.size)
    else:
        tau_u = filter_time_constants(md, rt, filter_law(params, quantum))
    noise_u = quantization_noise(md, rt, tau_u, quantum, obs.wheel_speed_period,
                                 params.vehicle.equivalent_inertia)
    tau, noise2 = np.repeat(tau_u, lens), np.repeat(noise_u, lens)
    if d >= n:
        tau[:], noise2[:] = tau[0], noise2[0]
    elif d > 0:
        tau[d:], noise2[d:] = tau[:-d].copy(), noise2[:-d].copy()
        tau[:d], noise2[:d] = tau[0], noise2[0]
    return WheelSide(d, tau, noise2)


@dataclass(frozen=True)
class WheelEstimate:
    """The wheel side (:func:`wheel_estimate`).

    Attributes
    ----------
    reverse : (n,) the reverse estimate of eq. (21)–(25) [N m] (NaN on segments shorter
        than two samples); None when no wheel-side row is wanted
    quantum : the wheel speed's resolution q the reverse path was sized with [rad/s]
        (:func:`.reverse.wheel_speed_quantum`)
    bound : the physical bound of the reverse estimate [N m] (:func:`torque_bound`)
    fallback : (n,) bool where the reverse estimate left the bound, or, in a gear where
        the reverse filter at its shortest lag (``reverse_filter_time_constant``) leaves
        more quantization noise than ``[observer] reverse_torque_noise``, the wheel side
        is too coarse (:func:`~.reverse.filter_law`)
    unused : (n,) bool clutchcal's degraded mask of eq. (28) completed by ``fallback``:
        where the combination runs on the engine side; None without ``combined``
    sides : :class:`WheelSide` of every segment of at least two samples, in order,
        what clutchcal's combination needs of the reverse path; empty without
        ``combined``
    """

    reverse: np.ndarray | None = None
    quantum: float | None = None
    bound: float = np.inf
    fallback: np.ndarray | None = None
    unused: np.ndarray | None = None
    sides: tuple[WheelSide, ...] = ()


def wheel_estimate(log: Log, params: Params, wanted: set[str], inputs: LogInputs, *,
                   offline: bool = False, reference: bool = False) -> WheelEstimate:
    """Stage 3: the reverse balance of eq. (21)–(25) segment by segment (every filter
    restarts after a gap), where it leaves its bound or is too coarse, and, with
    ``combined`` wanted, each segment's :class:`WheelSide`.

    Parameters
    ----------
    log, params : the log and the (calibrated) parameters
    wanted : the rows to compute
    inputs : stage 1 (the reverse-path equation and the degraded mask)
    offline : zero-phase derivatives (non-causal)
    reference : the per-sample reference implementations

    Returns
    -------
    WheelEstimate
    """
    if not _WHEEL_ROWS & wanted:
        return WheelEstimate()
    n, get = len(log), log.get
    from clutchcal.estimators.kalman.sensors import measurement_samples, update_period

    quantum = wheel_speed_quantum(
        log["wheel_speed"], log_dt(log), params,
        update_samples=update_period(measurement_samples(log, "wheel_speed")))
    bound = torque_bound(log, params)
    fallback = np.zeros(n, dtype=bool)
    unused = None if inputs.degraded is None else inputs.degraded.copy()
    rev = _buffers.empty(n) if "reverse" in wanted else np.empty(n)
    s1, s2, grade = get("input_shaft1_speed"), get("input_shaft2_speed"), get("road_grade")
    tm, wm, ww, gear = (log["motor_torque"], log["motor_speed"], log["wheel_speed"],
                        log["gear"])
    mode, dl = inputs.mode, params.driveline
    law = filter_law(params, quantum or 0.0)
    # the wheel side is too coarse in a gear where even the shortest lag leaves
    # more than the noise target: c R^(-2/3) > τ_min  <=>  R < (c / τ_min)^(3/2)
    r_coarse = (law[1] / law[0]) ** 1.5 if law[0] > 0 else 0.0
    all_r = np.asarray(dl.gear_ratios) * np.asarray(dl.final_drive)
    check_coarse = r_coarse > 0 and bool(np.any(all_r < r_coarse))
    shaft_form = _shaft_form(log, params)
    sides = []
    long, short = _segments(log)
    for sl in short:
        rev[sl] = np.nan
    for sl, dt in long:
        sh1 = None if s1 is None else s1[sl]
        sh2 = None if s2 is None else s2[sl]
        ratio = modes.engaged_ratio(mode[sl], gear[sl], ww[sl], sh1, sh2,
                                    dl.gear_ratios, dl.final_drive,
                                    thresholds=params.modes)
        target = rev[sl]
        r_seg = reverse_torque(tm[sl], wm[sl], ww[sl], mode[sl], ratio, dt, params,
                               shaft1=sh1, shaft2=sh2,
                               road_grade=None if grade is None else grade[sl],
                               offline=offline, reference=reference,
                               quantum=quantum, out=target)
        if r_seg is not target:
            target[...] = r_seg
        # the wheel side out of its physical range, or too coarse in this gear
        fb = ~(np.abs(r_seg) <= bound)
        if check_coarse:
            fb |= (mode[sl] != modes.NEUTRAL) & (ratio < r_coarse)
        fallback[sl] = fb
        if unused is not None:
            unused[sl] |= fb
        if "combined" in wanted:
            sides.append(wheel_side(mode[sl], ratio, dt, params, quantum or 0.0,
                                    offline=offline, shaft_form=shaft_form))
    return WheelEstimate(rev, quantum, bound, fallback, unused, tuple(sides))


def _shaft_form(log: Log, params: Params) -> bool:
    return ("input_shaft1_speed" in log and "input_shaft2_speed" in log
            and params.observer.shaft_acceleration > 0.5)


# -- stage 4: the combination --------------------------------------------------------

def combine(forward: np.ndarray, reverse: np.ndarray, unused: np.ndarray, side: WheelSide,
            params: Params, dt: float, *, reference: bool = False,
            out: np.ndarray | None = None, weight: np.ndarray | None = None
            ) -> tuple[np.ndarray, np.ndarray]:
    """clutchcal's combination of one segment (:func:`.combined.fused_estimate`) with
    the ``[observer]`` gains of ``params``: ``(T̂_ec, K)``."""
    obs = params.observer
    order = int(round(obs.reverse_filter_order))
    return fused_estimate(forward, reverse, unused, side.tau, side.noise2, side.delay,
                          order, dt, obs.feedback_gain, obs.feedback_gain_degraded,
                          obs.fusion_gate, settle_factor(order, obs.fusion_settle_tolerance),
                          reference=reference, out=out, weight=weight)


@dataclass(frozen=True)
class Combination:
    """The combination of eq. (28) (:func:`combination`): ``combined`` (clutchcal's,
    :func:`.combined.fused_estimate`), ``combined_paper`` (the paper's, switched gains
    under brake, ABS, TCS), each (n,) [N m] or None; ``weight`` (n,) the wheel side's
    weight K in ``combined`` per sample (0 where ``unused``, in the reverse filter's
    settling after it, where gated, or where the innovation is within the wheel side's
    own noise)."""

    combined: np.ndarray | None = None
    combined_paper: np.ndarray | None = None
    weight: np.ndarray | None = None
    notes: tuple[str, ...] = ()


def combination(log: Log, params: Params, wanted: set[str], inputs: LogInputs,
                engine: EngineEstimates, wheel: WheelEstimate, *,
                reference: bool = False) -> Combination:
    """Stage 4: eq. (28) segment by segment, from the forward estimate (the slow path)
    and the reverse estimate (the fast one): clutchcal's combination with the degraded
    mask completed by the wheel side's fallback (:func:`combine`), and the paper's
    with its own condition only, no fallback.

    Returns
    -------
    Combination
    """
    if not {"combined", "combined_paper"} & wanted:
        return Combination()
    n = len(log)
    notes = []
    missing = [f for f in DEGRADING_FLAGS if f not in log]
    if missing:
        notes.append("combination: no " + ", ".join(missing) + " in the log, taken as inactive")
    obs = params.observer
    gains = (obs.feedforward_gain, obs.paper_feedback_gain, obs.feedback_gain_degraded)
    comb = paper = weight = None
    if "combined" in wanted:
        comb, weight = _buffers.empty(n), np.zeros(n)
    if "combined_paper" in wanted:
        paper = _buffers.empty(n)
    f, r = engine.forward, wheel.reverse
    long, short = _segments(log)
    for sl in short:
        for col in (comb, paper):
            if col is not None:
                col[sl] = np.nan
    for k, (sl, dt) in enumerate(long):
        if comb is not None:      # clutchcal's: delay-matched, noise-weighted, fallback
            c_seg, k_seg = combine(f[sl], r[sl], wheel.unused[sl], wheel.sides[k], params,
                                   dt, reference=reference,
                                   out=None if reference else comb[sl],
                                   weight=None if reference else weight[sl])
            if reference:
                comb[sl] = c_seg
                weight[sl] = k_seg
        if paper is not None:     # the paper's row: its own condition only, no fallback
            mask = inputs.degraded_paper
            if reference:
                lff, lfb = combination_gains(mask[sl], *gains)
                paper[sl] = combined_estimate(f[sl], r[sl], lff, lfb, dt, reference=True)
            else:
                combined_estimate_switched(f[sl], r[sl], mask[sl], *gains, dt,
                                           out=paper[sl])
    return Combination(comb, paper, weight, tuple(notes))
