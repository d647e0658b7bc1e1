"""Engine torque scaling (§3.3): the torque constant C_i of eq. (26)–(27).

``T_e,n = C_i T'_e,n`` (26) scales the raw nominal engine torque. C_i is learnt only in
idle-charging windows (neutral, engine clutch locked, engine running;
:func:`~clutchcal.estimators.modes.idle_charging`), where no torque passes the
transmission and eq. (25) gives the clutch torque from the motor alone.

The update law — and the misprint of eq. (27)
---------------------------------------------
Eq. (27) as printed, ``dC_i/dt = γ_s (T_ec,m - T̂_ec,r)``, compares two quantities that
in neutral are the same (eq. 25 *is* the reverse estimate there) and neither depends on
C_i, so it cannot calibrate anything. clutchcal drives C_i with the difference between
the motor-side clutch torque of eq. (25) and the forward-direction (C_i-dependent)
estimate, in the inverse-model form of eq. (14)::

    e       = T_ec,m - T̂_ec,f(C_i)
    T_ec,m  = -T_m + J_m ω̇_m                         (25)
    T̂_ec,f  = C_i T'_e,n - J_d ω̇_e                   (14) with (26)
    dC_i/dt = γ_s e                                   (27), corrected

Both sides go through the same causal filter pair (accelerations through ``D``,
torques through the matching ``P``; :mod:`~clutchcal.estimators.derivative`), so they
are compared in phase. Written ``e = r - C_i p`` with ``r = D[J_m ω_m + J_d ω_e] +
P[-T_m]`` and ``p = P[T'_e,n]``, the law is linear in C_i and is discretized exactly
for ``r, p`` held over a sample::

    C_i[k+1] = a_k C_i[k] + (1 - a_k) r_k / p_k,   a_k = exp(-γ_s p_k dt)

(``a_k = 1`` outside the windows: C_i holds). The closed-loop time constant is
``1 / (γ_s T'_e,n)``. The filters restart at the start of each window; C_i itself is
carried through the whole log, gaps included (it describes the engine, not a segment).

Using the observer output ``T̂_ec,f`` of eq. (15)–(16) itself would make the law
bilinear (C_i times a filtered input inside a loop through the observer) for no gain in
information: in the steady state of a charging window the two are equal.

The correction every estimator applies (one definition)
-------------------------------------------------------
clutchcal's convention, stated in the calibration file (docs/reference/calibration.md)::

    T_e = C_i T'_e,n + b    while the engine fires (T'_e,n ≠ 0)            (26) + offset

with ``b`` the calibration file's ``[engine] torque_offset`` [N m] (default 0: the
paper's eq. 26 exactly). :func:`corrected_engine_torque` is the only place it is
evaluated: ``nominal_scaled``, the forward observer's input (eq. 15–16, with the C_i
trajectory of the law), its feedforward form and the Kalman filter's engine torque
input all call it. The offset is applied only while the ECU reports a torque
(``T'_e,n ≠ 0``): an ECU reports exactly 0 with the engine off or not firing, and an
offset of its torque model is not a torque then. With an offset, the law above learns
``C_i`` from ``r − b`` (:func:`offset_inputs`): in a charging window the engine fires
throughout and ``P[b] = b`` once the filter has settled (the settle time is left out).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from clutchcal.estimators import _kernels
from clutchcal.estimators._kernels import EMPTY, f64
from clutchcal.estimators.derivative import (
    derivative_plus_lowpass_reference,
    lowpass_reference,
)
from clutchcal.params import Params
from clutchcal.signals import log_dt, runs

#: Signals the C_i law of eq. (26)-(27) needs (eq. 25 in the idle-charging windows).
SCALING_SIGNALS = ("engine_torque_nominal", "engine_speed", "motor_torque", "motor_speed",
                   "gear", "clutch1_engaged", "clutch2_engaged")

#: Bounds of a physical C_i [-]: an ECU torque model off by more than a factor 2 is
#: broken, not miscalibrated.
BOUNDS = (0.5, 2.0)
#: Raw nominal torque [N m] (filtered, ``p``) below which a sample carries too little
#: information on C_i to enter the fit.
FIT_MIN_TORQUE = 1.0


def corrected_engine_torque(engine_torque_raw: np.ndarray,
                            torque_constant: float | np.ndarray = 1.0,
                            offset: float = 0.0, *, out: np.ndarray | None = None
                            ) -> np.ndarray:
    """The engine torque ``C_i T'_e,n + b`` [N m] (module docstring: eq. 26 with the
    calibration file's offset ``b``, applied where ``T'_e,n ≠ 0``), into ``out`` if
    given.

    The one definition of the engine-torque correction: every estimator that scales
    the ECU's torque calls this.

    Parameters
    ----------
    engine_torque_raw : (n,) T'_e,n, the ECU's nominal torque [N m]
    torque_constant : C_i [-], a scalar or (n,) (the law's trajectory)
    offset : b [N m] (``[engine] torque_offset``; 0: the paper's eq. 26)
    out : (n,) float64 array to write into, or None for a new one
    """
    y = np.multiply(engine_torque_raw, torque_constant, out=out)
    if offset:
        y += np.where(np.asarray(engine_torque_raw) != 0.0, float(offset), 0.0)
    return y


def calibrated_offset(calibration) -> float:
    """``b`` of a calibration (its ``torque_offset``; 0 when it has none or is None)."""
    b = getattr(calibration, "torque_offset", None) if calibration is not None else None
    return float(b) if b is not None and np.isfinite(b) else 0.0


@dataclass(frozen=True)
class ScalingInputs:
    """``r`` and ``p`` of the module docstring at the window samples ``index``."""

    index: np.ndarray
    r: np.ndarray
    p: np.ndarray


def scaling_inputs(mask: np.ndarray, segments, engine_torque_raw: np.ndarray,
                   engine_speed: np.ndarray, motor_torque: np.ndarray,
                   motor_speed: np.ndarray, dt: float, params: Params, *,
                   time: np.ndarray | None = None,
                   reference: bool = False) -> ScalingInputs:
    """``r``, ``p`` over the idle-charging windows.

    The filters restart at each window's start; samples of the first
    ``[modes] idle_settle_time`` of a window are left out (``time`` gives the time
    base; by default ``dt`` apart). The fast path is one compiled pass
    (:func:`._kernels.scaling_inputs`); ``reference`` runs the per-sample reference
    filters of :mod:`.derivative` window by window.
    """
    tau = params.observer.derivative_time_constant
    settle = params.modes.idle_settle_time
    jd, jm = params.driveline.engine_inertia, params.driveline.motor_inertia
    spans = runs(mask, segments)
    if not reference:     # one compiled pass over the windows
        starts = np.array([s for s, _ in spans], dtype=np.int64)
        stops = np.array([e for _, e in spans], dtype=np.int64)
        total = int((stops - starts).sum())
        index, r, p = np.empty(total, dtype=np.int64), np.empty(total), np.empty(total)
        m = _kernels.scaling_inputs(
            starts, stops, EMPTY if time is None else f64(time),
            float(dt), f64(engine_torque_raw),
            f64(engine_speed), f64(motor_torque),
            f64(motor_speed), float(jm), float(jd), float(tau),
            float(settle), index, r, p)
        return ScalingInputs(index[:m], r[:m], p[:m])
    idx, rs, ps = [], [], []
    for s, e in spans:
        q = jm * motor_speed[s:e] + jd * engine_speed[s:e]
        rs.append(derivative_plus_lowpass_reference(q, -motor_torque[s:e], dt, tau))
        ps.append(lowpass_reference(engine_torque_raw[s:e], dt, tau))
        idx.append(np.arange(s, e))
        tt = time[s:e] if time is not None else np.arange(e - s) * dt
        keep = tt >= tt[0] + settle - 1e-9
        rs[-1], ps[-1], idx[-1] = rs[-1][keep], ps[-1][keep], idx[-1][keep]
    if not idx:
        z = np.empty(0)
        return ScalingInputs(np.empty(0, dtype=np.int64), z, z)
    return ScalingInputs(np.concatenate(idx), np.concatenate(rs), np.concatenate(ps))


def offset_inputs(inputs: ScalingInputs, offset: float) -> ScalingInputs:
    """``inputs`` with ``r − b``: what C_i explains once the offset ``b`` [N m] is
    known (module docstring; the windows' engine fires throughout)."""
    if not offset:
        return inputs
    return ScalingInputs(inputs.index, inputs.r - float(offset), inputs.p)


def idle_charging_inputs(log, params: Params, *, reference: bool = False
                         ) -> ScalingInputs | None:
    """:func:`scaling_inputs` of a whole :class:`~clutchcal.signals.Log`: its
    idle-charging windows (:func:`~clutchcal.estimators.modes.idle_charging`, the
    engine clutch state of :func:`~clutchcal.estimators.modes.log_clutch_state`), or
    None when the log lacks a signal of eq. (25)."""
    from clutchcal.estimators import modes

    if any(s not in log for s in SCALING_SIGNALS):
        return None
    state = modes.log_clutch_state(log, params.modes)
    if state is None:
        return None
    mask = modes.idle_charging(log["gear"], log["clutch1_engaged"], log["clutch2_engaged"],
                               state, log["engine_speed"], log["engine_torque_nominal"],
                               thresholds=params.modes)
    return scaling_inputs(mask, log.segments, log["engine_torque_nominal"],
                          log["engine_speed"], log["motor_torque"], log["motor_speed"],
                          log_dt(log), params, time=log.time, reference=reference)


@dataclass(frozen=True)
class TorqueConstantFit:
    """The batch least-squares C_i of :func:`torque_constant_fit`.

    Attributes
    ----------
    value, stderr : C_i [-] and its autocorrelation-consistent standard error
    samples : samples used; windows : contiguous runs of them
    n_effective : effective samples of the HAC error
    residual_rms : [N m]; r_squared : about 0 (no intercept)
    physical : within :data:`BOUNDS`
    """

    value: float
    stderr: float
    samples: int
    windows: int
    n_effective: float
    residual_rms: float
    r_squared: float
    physical: bool


def window_blocks(inputs: ScalingInputs, min_torque: float = FIT_MIN_TORQUE
                  ) -> list[np.ndarray]:
    """Positions into ``inputs`` of each window's usable samples (``p > min_torque``),
    one array per run of consecutive sample indices."""
    idx = inputs.index
    if idx.size == 0:
        return []
    cut = np.flatnonzero(np.diff(idx) != 1) + 1
    out = []
    for pos in np.split(np.arange(idx.size), cut):
        pos = pos[inputs.p[pos] > min_torque]
        if pos.size:
            out.append(pos)
    return out


def torque_constant_fit(inputs: ScalingInputs, *, hac_lag_samples: int | None = None,
                        min_samples: int = 10, min_torque: float = FIT_MIN_TORQUE,
                        hac: bool = True) -> TorqueConstantFit | None:
    """C_i by least squares over the idle-charging windows: ``argmin Σ (r - C p)²``.

    The one batch fit of C_i in clutchcal: the estimators' start value ("calibrated
    beforehand", §4.2, Table 4, when no calibration file is given), ``calibrate``'s
    ``[engine] torque_constant`` and the Kalman model's use it, on the causal filter
    pair of :func:`scaling_inputs` (both sides through the same filters). The standard
    error is autocorrelation-consistent (:func:`clutchcal.least_squares.linear_fit`,
    Bartlett bandwidth ``hac_lag_samples``, default 100), or with ``hac=False`` the
    white-residual one (the same value; what the estimate chain labels its start value
    with, without the FFTs). Returns None with fewer than ``min_samples`` samples above
    ``min_torque`` [N m].
    """
    blocks = window_blocks(inputs, min_torque)
    n = int(sum(b.size for b in blocks))
    if n < min_samples:
        return None
    if not hac:    # einsum, not BLAS dot: no thread start-up for a few 1e5 samples
        p = np.concatenate([inputs.p[b] for b in blocks])
        r = np.concatenate([inputs.r[b] for b in blocks])
        pp, pr, rr = (float(np.einsum("i,i->", a, b)) for a, b in ((p, p), (p, r), (r, r)))
        c = pr / pp
        ss = max(rr - 2 * c * pr + c * c * pp, 0.0)
        se = float(np.sqrt(ss / max(n - 1, 1) / pp))
        return TorqueConstantFit(c, se, n, len(blocks), float(n), float(np.sqrt(ss / n)),
                                 1.0 - ss / rr if rr > 0 else float("nan"),
                                 bool(np.isfinite(c) and BOUNDS[0] <= c <= BOUNDS[1]))
    from clutchcal.least_squares import linear_fit

    lag = 100 if hac_lag_samples is None else max(1, int(hac_lag_samples))
    fit = linear_fit([(inputs.p[b][:, None], inputs.r[b]) for b in blocks], hac_lags=lag)
    c, se = float(fit.coef[0]), float(fit.stderr[0])
    return TorqueConstantFit(c, se, n, len(blocks), float(fit.n_effective[0]),
                             fit.residual_rms, fit.r_squared,
                             bool(np.isfinite(c) and BOUNDS[0] <= c <= BOUNDS[1]))


def batch_torque_constant(inputs: ScalingInputs) -> tuple[float, float, int] | None:
    """``(C_i, stderr, samples)`` of :func:`torque_constant_fit` (white-residual error),
    or None without usable samples or with a C_i outside :data:`BOUNDS` (not physical:
    not used)."""
    fit = torque_constant_fit(inputs, hac=False)
    if fit is None or not fit.physical:
        return None
    return fit.value, fit.stderr, fit.samples


def torque_constant_trajectory(inputs: ScalingInputs, n: int, dt: float, gain: float,
                               c0: float, *, reference: bool = False,
                               out: np.ndarray | None = None) -> np.ndarray:
    """C_i[k] for every sample (value used at sample k, updated causally) [-].

    Parameters
    ----------
    inputs : :func:`scaling_inputs`
    n : number of samples of the log
    dt : sample interval [s]
    gain : γ_s [1/(N m s)] (``scaling_gain``)
    c0 : C_i before the first window
    reference : the per-sample reference loop instead of the compiled pass
        (:func:`._kernels.torque_constant_law`)
    out : (n,) array to write into, or None for a new one
    """
    out = np.empty(n) if out is None else out
    if reference:
        return _trajectory_reference(inputs, out, dt, gain, c0)
    _kernels.torque_constant_law(np.ascontiguousarray(inputs.index, dtype=np.int64),
                                 f64(inputs.r),
                                 f64(inputs.p),
                                 float(gain), float(dt), float(c0), out)
    return out


def _trajectory_reference(inputs: ScalingInputs, out: np.ndarray, dt: float, gain: float,
                          c0: float) -> np.ndarray:
    """Reference path of :func:`torque_constant_trajectory`: a plain per-sample loop
    over the log, C_i updated at the window samples and held elsewhere."""
    n = out.shape[0]
    update = dict(zip(inputs.index.tolist(), zip(inputs.r.tolist(), inputs.p.tolist())))
    c = float(c0)
    for k in range(n):
        out[k] = c
        if k in update:
            r, p = update[k]
            x = gain * max(p, 0.0) * dt
            a = np.exp(-x)
            c = a * c + (gain * dt * (-np.expm1(-x) / x if x > 1e-12 else 1.0)) * r
    return out
