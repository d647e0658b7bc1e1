"""The mode-switched linear driveline model behind the Kalman filter and smoother.

The paper's driveline (eq. 1–13) is linear between switches of the engine clutch, the
DCT and the brake/ABS/TCS flags. This module turns a log into that model: one discrete
LTI system per *mode*, the mode of every sample, the input and measurement sequences.

States (``STATES``; SI units)

====  ===========  =========================================================================
 0    ω_e          engine speed [rad/s] (engine and damper lumped, J_d of eq. 14)
 1    ω_m          motor speed [rad/s]
 2    ω_w          wheel speed [rad/s]
 3    θ            drive-shaft twist at the wheel [rad], θ̇ = ω_m / (i_t i_f) − ω_w (eq. 12)
 4    T_ec         engine clutch torque [N m]: random walk while slipping; the algebraic
                   value of the locked driveline while locked; 0 while open
 5    ΔT_e         engine torque error [N m] on C_i T'_e,n (eq. 14, 26): first-order
                   Gauss–Markov (the ECU's map leads and misses the real torque)
 6    T_L          road-load disturbance at the wheel [N m] beyond eq. (13): first-order
                   Gauss–Markov, slow (grade, wind, J_v error); fast while braking
 7    T_c          transmission torque on the motor during a DCT shift [N m] (random
                   walk while a shift runs; while coupled the algebraic shaft torque at
                   the motor T_s / R, so that a shift starts from it; 0 in neutral)
 8    ω_w,s        the wheel-speed sensor's view of ω_w [rad/s]: a first-order lag of
                   ``[observer] wheel_speed_latency`` + ½ ``wheel_speed_period`` (a
                   pulse count over its period, reported late); with ``[kalman]
                   wheel_delay_clone`` a pure delay of that time instead: a clone of
                   ω_w taken at each measurement's capture instant and held until it
                   arrives (stochastic cloning, :func:`delay_captures`; the capture
                   is a mode of its own, one step long, so the compiled kernels and
                   their state count are unchanged)
====  ===========  =========================================================================

Inputs ``u = [C_i T'_e,n, T_m, T_v]`` [N m] (T_v: eq. 13 evaluated at the measured wheel
speed and ``road_grade``); measurements ``y = [ω_e, ω_m, ω_w]`` [rad/s].

Dynamics (continuous time, then zero-order-hold discretised with the log's step):

- engine clutch open or slipping: ``J_d ω̇_e = u0 + ΔT_e − T_ec`` (eq. 14 with the error
  state), ``J_M ω̇_m = T_ec + u1 − T_s / R − T_c`` (eq. 21–23), with
  ``J_M = J_m + J_e1|J_e2`` in gear and ``J_m`` in neutral;
- locked: one body, ``(J_d + J_M) ω̇ = u0 + ΔT_e + u1 − T_s / R − T_c``, and the clutch
  torque is algebraic, ``T_ec = u0 + ΔT_e − J_d ω̇`` (the engine side of eq. 14; its
  engine-torque error is what the open phases, neutral idle charging and the wheel side
  pin down);
- in gear: ``T_s = k_o θ + b_o (ω_m / R − ω_w)`` (eq. 12, R = i_t i_f; k_o, b_o are
  ``[driveline] shaft_stiffness``, ``shaft_damping``) and
  ``J_v ω̇_w = T_s − u2 − T_L`` (eq. 6, 24); in neutral and during shifts the wheel is cut
  from the motor (T_s = 0, θ reset) and a shift's unknown torque is T_c.

Brake, ABS or TCS active (*degraded*): the wheel-speed measurement is de-weighted by
``degraded_deweight`` (its variance multiplied) and the road-load disturbance may move
``degraded_load_factor`` times faster (brake torque).

Noise: the ``[kalman]`` table of the parameter file (:class:`clutchcal.params.Kalman`,
continuous-time process intensities). A measurement is a new bus value only
(:mod:`.kalman_sensors`: held and interpolated samples are not measurements, ``mask``),
its σ per measurement defaults to the signal's quantisation step over √12 combined
with white noise, both estimated on the new samples.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla

from clutchcal.estimators.kalman.modes import (
    COUPLED, NEUTRAL, SHIFT, estimate_torque_constant, median_step, mode_code, mode_runs,
    mode_signals)
from clutchcal.estimators.kalman.sensors import (measurement_noise, measurement_samples,
                                                 update_period)
from clutchcal.estimators.paper.scaling import corrected_engine_torque
from clutchcal.estimators.road_load import road_load
from clutchcal.params import Kalman, Params
from clutchcal.signals import CLUTCH_LOCKED, CLUTCH_OPEN, CLUTCH_SLIPPING, Log

STATES = ("engine_speed", "motor_speed", "wheel_speed", "shaft_twist", "clutch_torque",
          "engine_torque_error", "road_load", "shift_torque", "wheel_speed_sensor")
INPUTS = ("engine_torque_scaled", "motor_torque", "road_load_model")
MEASUREMENTS = ("engine_speed", "motor_speed", "wheel_speed")
N_STATE, N_INPUT, N_MEAS = len(STATES), len(INPUTS), len(MEASUREMENTS)
IWE, IWM, IWW, ITH, IEC, IDE, ITL, ITC, IWS = range(N_STATE)

#: Canonical signals the Kalman filter and smoother cannot run without.
REQUIRED_SIGNALS = ("engine_speed", "motor_speed", "wheel_speed", "engine_torque_nominal",
                    "motor_torque")
_KPH = 1 / 3.6


@dataclass(frozen=True)
class Mode:
    """One mode's discrete system ``x+ = F x + G u + w``, ``y = H x + v``.

    ``key`` is ``(engine_clutch_state, gear, kind, degraded)`` with kind 0 neutral,
    1 coupled, 2 shift; the clutch torque output is ``h @ x + d @ u``.
    """

    key: tuple[int, int, int, int]
    F: np.ndarray
    G: np.ndarray
    H: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    h: np.ndarray
    d: np.ndarray


@dataclass(frozen=True)
class ModelData:
    """A log segment as the filter sees it.

    Attributes
    ----------
    modes : the distinct modes, by index
    mode : (n,) int, each sample's mode index
    u : (n, 3) inputs [N m]; y : (n, 3) measurements [rad/s]
    x0, P0 : initial state and covariance
    torque_constant : C_i used to scale T'_e,n
    noise : σ of one measurement [rad/s], by name
    dt : step [s]
    meta : ``runs`` (mode-run edges), ``periods`` (update period of each measured
        speed [samples])
    mask : (n,) uint8, bit j set where measurement j is new (a bus value, not a
        held or interpolated sample); None: every sample
    """

    modes: list[Mode]
    mode: np.ndarray
    u: np.ndarray
    y: np.ndarray
    x0: np.ndarray
    P0: np.ndarray
    torque_constant: float
    noise: dict[str, float]
    dt: float
    meta: dict = field(default_factory=dict)
    mask: np.ndarray | None = None


def road_load_model(log: Log, params: Params, sl: slice = slice(None), *,
                    out: np.ndarray | None = None) -> np.ndarray:
    """T_v of eq. (13) at the measured wheel speed [N m]: the road load of every
    estimator (:func:`clutchcal.estimators.road_load.road_load`), with the log's
    ``road_grade`` where it has one; written into ``out`` when given."""
    grade = log["road_grade"][sl] if "road_grade" in log else None
    return road_load(log["wheel_speed"][sl], params.vehicle, grade, out=out)


def build_mode(key: tuple[int, int, int, int], params: Params, tuning: Kalman,
               dt: float, sigma: np.ndarray, capture: int | None = None) -> Mode:
    """The discrete system of one mode (see the module docstring).

    ``capture`` None: the wheel-speed sensor state is a first-order lag of ω_w; 0 or
    1: it is a clone (a pure delay, :func:`delay_captures`): held (0), or taking the
    value of ω_w at the end of the step (1: the step into a measurement's capture
    instant). The key then carries it as a fifth entry.
    """
    ec, gear, kind, deg = key[:4]
    dl, tu = params.driveline, tuning
    jd, jv = dl.engine_inertia, params.vehicle.equivalent_inertia
    n, m = N_STATE, N_INPUT
    if kind != NEUTRAL:
        ratio = dl.total_ratio(gear)
        jm = dl.motor_inertia + dl.input_inertia[0 if gear % 2 == 1 else 1]
    else:
        ratio, jm = 1.0, dl.motor_inertia
    k, b = dl.shaft_stiffness, dl.shaft_damping
    wheel_lag = tu.wheel_lag(params.observer)
    # shaft torque T_s = ts @ x
    ts = np.zeros(n)
    if kind == COUPLED:
        ts[ITH], ts[IWM], ts[IWW] = k, b / ratio, -b
    # torque on the motor body beyond T_ec: T_m - T_s/R - T_c  (row over x, row over u)
    mot_x = -ts / ratio
    if kind == SHIFT:
        mot_x[ITC] -= 1.0
    mot_u = np.array([0.0, 1.0, 0.0])
    eng_x = np.zeros(n)
    eng_x[IDE] = 1.0
    eng_u = np.array([1.0, 0.0, 0.0])
    A = np.zeros((n, n))
    B = np.zeros((n, m))
    h = np.zeros(n)
    d = np.zeros(m)
    if ec == CLUTCH_LOCKED:
        jt = jd + jm
        A[IWM] = (eng_x + mot_x) / jt
        B[IWM] = (eng_u + mot_u) / jt
        A[IWE], B[IWE] = A[IWM], B[IWM]
        # T_ec = u0 + ΔT_e − J_d ω̇
        h = eng_x - jd * A[IWM]
        d = eng_u - jd * B[IWM]
    else:
        A[IWE] = eng_x / jd
        A[IWE, IEC] -= 1.0 / jd
        B[IWE] = eng_u / jd
        A[IWM] = mot_x / jm
        A[IWM, IEC] += 1.0 / jm
        B[IWM] = mot_u / jm
        if ec == CLUTCH_SLIPPING:
            h[IEC] = 1.0
    A[IWW] = ts / jv
    A[IWW, ITL] -= 1.0 / jv
    if kind == SHIFT:  # the slipping DCT clutch's torque reaches the wheel through R
        A[IWW, ITC] += ratio / jv
    B[IWW, 2] = -1.0 / jv
    if kind == COUPLED:
        A[ITH, IWM], A[ITH, IWW] = 1.0 / ratio, -1.0
    A[IDE, IDE] = -1.0 / tu.engine_error_time
    A[ITL, ITL] = -1.0 / tu.road_load_time
    if capture is None:
        A[IWS, IWW], A[IWS, IWS] = 1.0 / wheel_lag, -1.0 / wheel_lag
    # zero-order hold
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A * dt, B * dt
    E = sla.expm(M)
    F, Gm = E[:n, :n].copy(), E[:n, n:].copy()
    # algebraic and reset rows
    if ec == CLUTCH_LOCKED:
        F[IWE], Gm[IWE] = F[IWM], Gm[IWM]
        F[IEC], Gm[IEC] = h, d
    elif ec == CLUTCH_OPEN:
        F[IEC], Gm[IEC] = 0.0, 0.0
    if kind == NEUTRAL:
        F[ITH], Gm[ITH] = 0.0, 0.0
    elif kind == SHIFT:  # the twist that carries the slipping clutch's torque
        F[ITH], Gm[ITH] = 0.0, 0.0
        F[ITH, ITC] = ratio / k
    if kind == COUPLED:  # T_c shadows the shaft torque at the motor (see below)
        F[ITC], Gm[ITC] = ts @ F / ratio, ts @ Gm / ratio
    elif kind != SHIFT:
        F[ITC], Gm[ITC] = 0.0, 0.0
    # process noise: white continuous intensities of the dynamic states, integrated
    # exactly over the step (Van Loan), so that a log at 1 kHz and one at 50 Hz carry
    # the same noise between two measurements
    qc = np.zeros(n)
    qc[IWE] = (tu.engine_torque_noise / jd) ** 2
    qc[IWM] = (tu.motor_torque_noise / jm) ** 2
    if ec == CLUTCH_LOCKED:
        qc[IWE] = qc[IWM] = (np.hypot(tu.engine_torque_noise, tu.motor_torque_noise)
                             / (jd + jm)) ** 2
    qc[IWW] = (tu.wheel_torque_noise / jv) ** 2
    if kind == COUPLED:
        qc[ITH] = 1e-8
    if ec == CLUTCH_SLIPPING:
        qc[IEC] = tu.clutch_torque_rate ** 2
    qc[IDE] = 2 * tu.engine_error_std ** 2 / tu.engine_error_time
    qc[ITL] = 2 * tu.road_load_std ** 2 / tu.road_load_time
    if deg:
        qc[ITL] *= tu.degraded_load_factor
    if kind == SHIFT:
        qc[ITC] = tu.shift_torque_rate ** 2
    qc[IWS] = 1e-6 if capture is None else 0.0
    Qc = np.diag(qc)
    if ec == CLUTCH_LOCKED:  # ω_e and ω_m are one body: one noise
        Qc[IWE, IWM] = Qc[IWM, IWE] = qc[IWM]
    V = np.zeros((2 * n, 2 * n))
    V[:n, :n], V[:n, n:], V[n:, n:] = -A * dt, Qc * dt, A.T * dt
    EV = sla.expm(V)
    Q = EV[n:, n:].T @ EV[:n, n:]
    Q = 0.5 * (Q + Q.T)
    # algebraic and reset states: a deviation per step, not an increment
    step = {}
    if kind != COUPLED:
        step[ITH] = tu.pinned_twist_std ** 2
    if ec == CLUTCH_LOCKED:
        step[IEC] = tu.locked_clutch_noise ** 2
    elif ec == CLUTCH_OPEN:
        step[IEC] = 1e-6
    if kind == NEUTRAL:
        step[ITC] = tu.neutral_torque_std ** 2
    for i, v in step.items():
        Q[i, :] = 0.0
        Q[:, i] = 0.0
        Q[i, i] = v
    if ec == CLUTCH_LOCKED:  # plus the damper's twist rate
        Q[IWE, :] = Q[IWM, :]
        Q[:, IWE] = Q[:, IWM]
        Q[IWE, IWE] = Q[IWM, IWM] + tu.damper_speed_noise ** 2
    if capture:      # the clone takes ω_w at the end of the step, with its noise
        F[IWS], Gm[IWS] = F[IWW], Gm[IWW]
        Q[IWS, :] = Q[IWW, :]
        Q[:, IWS] = Q[:, IWW]
        Q[IWS, IWS] = Q[IWW, IWW] + 1e-6     # (1e-3 rad/s)²: keeps P regular
    elif capture is not None:
        Q[IWS, IWS] = 1e-12                  # held: a constant (kept positive)
    if kind == COUPLED:
        # consistent state at a switch into a shift: while coupled, T_c is the
        # algebraic T_s / R of the predicted state (F and G rows above, and its noise
        # ts w / R here, plus the 0.5 N m reset), so that a shift starts with the
        # torque the motor was transmitting instead of 0; nothing in a coupled mode
        # depends on T_c, so its other states and its output are unchanged
        c = ts / ratio
        qc = Q @ c
        Q[ITC], Q[:, ITC] = qc, qc
        Q[ITC, ITC] = c @ qc + tu.shift_start_std ** 2
    H = np.zeros((N_MEAS, n))
    H[0, IWE], H[1, IWM], H[2, IWS] = 1.0, 1.0, 1.0
    r = np.asarray(sigma, dtype=np.float64) ** 2
    if deg:
        r = r * np.array([1.0, 1.0, tu.degraded_deweight])
    full = tuple(int(v) for v in key[:4]) + (() if capture is None else (int(capture),))
    return Mode(full, F, Gm, H, Q, np.diag(r), h, d)


def delay_captures(wheel_new: np.ndarray, delay: int) -> tuple[np.ndarray, np.ndarray]:
    """The wheel-speed measurements one cloned state can carry, and their captures.

    A measurement arriving at sample k was taken ``delay`` samples before (its
    latency plus half its counting period, on the raster): the clone copies ω_w in
    the step into sample ``k − delay`` and holds it until k. One clone carries one
    measurement at a time: a measurement whose capture comes before the previous used
    one has arrived is not used (with a delay beyond the update period, every m-th
    measurement). Returns ``(used, step)``: (n,) bool, the measurements kept, and
    (n,) bool, the steps (from sample i to i+1) that capture.
    """
    n = wheel_new.size
    used = np.zeros(n, dtype=bool)
    step = np.zeros(n, dtype=bool)
    last = 0
    for k in np.flatnonzero(wheel_new).tolist():
        c = k - delay
        if c >= 1 and c > last:
            used[k] = True
            step[c - 1] = True
            last = k
    return used, step


def prepare(log: Log, params: Params, *, torque_constant: float | None = None,
            tuning: Kalman | None = None, segment: tuple[int, int] | None = None,
            noise: dict[str, float] | None = None, masks: dict | None = None,
            signals: tuple[np.ndarray, np.ndarray] | None = None,
            _starts: np.ndarray | None = None, torque_offset: float = 0.0) -> ModelData:
    """The model data of one segment of ``log`` (the whole log by default).

    ``tuning`` None: ``params.kalman``. ``torque_constant`` None:
    :func:`estimate_torque_constant` over the whole log (1.0 when the log has no
    neutral idle charging). ``masks``: the new samples of each measured speed over the
    whole log (:func:`measurement_masks`; computed when None). ``signals``: the engine
    clutch state and degraded condition of the whole log (:func:`mode_signals`;
    computed when None); ``_starts``, when given, must include their change points.
    ``torque_offset``: b of the engine torque input ``C_i T'_e,n + b``
    (:func:`clutchcal.estimators.paper.scaling.corrected_engine_torque`).
    """
    log.require(REQUIRED_SIGNALS, needed_by="the driveline Kalman filter")
    tu = tuning or params.kalman
    a, b = segment if segment is not None else (0, len(log))
    sl = slice(a, b)
    ci = estimate_torque_constant(log, params) if torque_constant is None \
        else float(torque_constant)
    t = log.time[sl]
    dt = median_step(t) if t.size > 1 else log.dt
    if masks is None:
        masks = measurement_masks(log)
    if noise is None:
        noise = noise_levels(log, tu, masks)
    sigma = np.array([noise[k] for k in MEASUREMENTS])
    # the runs of equal mode keys (the keys are evaluated per run, not per sample)
    if signals is None:
        signals = mode_signals(log, params)
    edges, rkeys = mode_runs(log, params, sl, starts=_starts, signals=signals)
    rcode = mode_code(rkeys)
    ucode, first = np.unique(rcode, return_index=True)
    run_idx = np.searchsorted(ucode, rcode)
    idx = np.repeat(run_idx.astype(np.int64), np.diff(edges))
    gears = len(params.driveline.gear_ratios)
    top = max((int(rkeys[f][1]) for f in first), default=0)
    if top > gears:      # a gear the parameter file does not have: another vehicle's?
        from clutchcal.errors import ClutchcalError

        raise ClutchcalError(f"the log is in gear {top}, the parameter file "
                             f"({params.source}) has {gears} gears", path=log.source,
                             hint="give this vehicle's parameter file with --params")
    m = b - a
    clone = tu.wheel_delay_clone > 0
    y_new = masks["wheel_speed"][sl]
    if clone:
        dly = int(round(tu.wheel_lag(params.observer) / dt)) if dt > 0 else 0
        used, cap = delay_captures(y_new, dly)
        used[0] = y_new[0]
        y_new = used
        code = idx * 2 + cap
        ucode2, idx = np.unique(code, return_inverse=True)
        idx = idx.astype(np.int64)
        modes = [build_mode(tuple(rkeys[first[c // 2]]), params, tu, dt, sigma,
                            capture=int(c % 2)) for c in ucode2.tolist()]
    else:
        modes = [build_mode(tuple(rkeys[f]), params, tu, dt, sigma) for f in first]
    # the engine signals' delay behind the motor's, as a pure delay: the sample logged
    # at t + delay is the physical value at t (non-causal by the delay). A held report's
    # measurement instants move with it; an interpolated export's stay where they are:
    # moved (the exact filter alike), the upsampled paper log (1 kHz, interpolated)
    # went from 5.45 to 7.76-14.8 N m (test_upsampled_log_not_more_informative), kept
    # 5.44, for reasons not found (a model defect with interleaved instants?)
    se, st = signal_shifts(log, params, tu, signals, dt, sl)
    u = np.empty((m, 3))
    corrected_engine_torque(shifted(log["engine_torque_nominal"], sl, st), ci, torque_offset,
                            out=u[:, 0])
    u[:, 1] = log["motor_torque"][sl]
    u[:, 2] = road_load_model(log, params, sl)
    y = np.empty((m, 3))
    mask = np.zeros(m, dtype=np.uint8)
    for i, k in enumerate(MEASUREMENTS):
        if k == "engine_speed" and se:
            y[:, i] = shifted(log[k], sl, se)
            held = is_held(log[k][sl], masks[k][sl])
            mask |= (shifted(masks[k], sl, se) if held else masks[k][sl]).astype(np.uint8) << i
            continue
        y[:, i] = log[k][sl]
        mask |= (y_new if k == "wheel_speed" else masks[k][sl]).astype(np.uint8) << i
    mask[0] |= np.uint8(sum(1 << i for i in range(3) if np.isfinite(y[0, i])))
    y0 = np.where(np.isfinite(y[0]), y[0], 0.0)
    x0 = np.zeros(N_STATE)
    x0[IWE], x0[IWM], x0[IWW], x0[IWS] = y0[0], y0[1], y0[2], y0[2]
    p0 = np.zeros(N_STATE)
    p0[[IWE, IWM, IWW, IWS]] = np.maximum(sigma[[0, 1, 2, 2]], 0.1) ** 2
    p0[ITH] = 1e-4
    p0[IEC] = tu.initial_clutch_torque_std ** 2
    p0[IDE] = tu.engine_error_std ** 2
    p0[ITL] = tu.road_load_std ** 2
    p0[ITC] = 1.0
    periods = {k: update_period(masks[k][sl]) for k in MEASUREMENTS}
    return ModelData(modes, idx, u, y, x0, np.diag(p0), ci,
                     dict(noise), dt, {"runs": edges, "periods": periods,
                                       "engine_shift": (se, st)}, mask)


def shifted(x: np.ndarray, sl: slice, shift: int) -> np.ndarray:
    """``x[sl]`` read ``shift`` samples later (``x[i + shift]``; the segment's last
    sample repeated past its end): a signal ``shift`` samples late, aligned."""
    if not shift:
        return x[sl]
    a, b, _ = sl.indices(x.shape[0])
    idx = np.minimum(np.arange(a, b) + shift, b - 1)
    return x[idx]


def is_held(x: np.ndarray, new: np.ndarray) -> bool:
    """Whether a signal is sampled and held between its measurements ``new`` (most of
    its other finite samples repeat the sample before), not interpolated."""
    idx = np.flatnonzero(~np.asarray(new, dtype=bool)[1:]) + 1
    if idx.size == 0:
        return True
    a, b = x[idx], x[idx - 1]
    ok = np.isfinite(a) & np.isfinite(b)
    return bool(ok.any() and np.mean(a[ok] == b[ok]) > 0.9)


def signal_shifts(log: Log, params: Params, tuning: Kalman,
                  signals: tuple[np.ndarray, np.ndarray], dt: float,
                  sl: slice = slice(None)) -> tuple[int, int]:
    """``(engine_speed, engine_torque)`` delays [samples] the model aligns away
    over the segment ``sl`` (issue 19 item 3; both 0 unless ``[kalman]
    engine_delay_align`` is 1).

    The engine speed's delay behind the motor speed is the log's own
    (:func:`~clutchcal.estimators.kalman.modes.speed_lag` over its locked samples;
    a negative lag, the motor later, is not aligned: the motor speed is the
    reference every delay is counted from, as the wheel speed's latency is). The
    engine torque report's is ``[kalman] engine_torque_delay`` (no log shows it: its
    timing against the engine's acceleration is the ECU's torque model, see the key)."""
    if tuning.engine_delay_align <= 0 or dt <= 0:
        return 0, 0
    from clutchcal.estimators.kalman.modes import speed_lag

    lag = speed_lag(log.time[sl], log["engine_speed"][sl], log["motor_speed"][sl],
                    signals[0][sl] == CLUTCH_LOCKED)
    return max(int(round(lag / dt)), 0), max(int(round(tuning.engine_torque_delay / dt)), 0)


def measurement_masks(log: Log) -> dict[str, np.ndarray]:
    """The measurement samples (:func:`.sensors.measurement_samples`) of each measured
    speed."""
    return {k: measurement_samples(log, k) for k in MEASUREMENTS}


def noise_levels(log: Log, tuning: Kalman, masks: dict | None = None) -> dict[str, float]:
    """σ of one measurement [rad/s] per measured speed: the tuning's where given
    (nonzero), else from the log's new samples (``masks``)."""
    given = {"engine_speed": tuning.engine_speed_std, "motor_speed": tuning.motor_speed_std,
             "wheel_speed": tuning.wheel_speed_std}
    out = {}
    for k, v in given.items():
        if v:
            out[k] = float(v)
        else:
            x = log[k] if masks is None else log[k][masks[k]]
            s = measurement_noise(x)
            out[k] = s * tuning.wheel_noise_factor if k == "wheel_speed" else s
    return out
