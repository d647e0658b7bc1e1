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
from clutchcal.signals import runs

#: Seconds after a window opens before C_i is updated: the engine clutch has just
#: locked (or the transmission just opened) and the filters have just restarted.
SETTLE_TIME = 0.5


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
    :data:`SETTLE_TIME` of a window are left out (``time`` gives the time base; by
    default ``dt`` apart). The fast path is one compiled pass
    (:func:`._kernels.scaling_inputs`); ``reference`` runs the per-sample reference
    filters of :mod:`.derivative` window by window.
    """
    tau = params.observer.derivative_time_constant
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
            SETTLE_TIME, index, r, p)
        return ScalingInputs(index[:m], r[:m], p[:m])
    idx, rs, ps = [], [], []
    for s, e in spans:
        q = jm * motor_speed[s:e] + jd * engine_speed[s:e]
        rs.append(derivative_plus_lowpass_reference(q, -motor_torque[s:e], dt, tau))
        ps.append(lowpass_reference(engine_torque_raw[s:e], dt, tau))
        idx.append(np.arange(s, e))
        tt = time[s:e] if time is not None else np.arange(e - s) * dt
        keep = tt >= tt[0] + SETTLE_TIME - 1e-9
        rs[-1], ps[-1], idx[-1] = rs[-1][keep], ps[-1][keep], idx[-1][keep]
    if not idx:
        z = np.empty(0)
        return ScalingInputs(np.empty(0, dtype=np.int64), z, z)
    return ScalingInputs(np.concatenate(idx), np.concatenate(rs), np.concatenate(ps))


def batch_torque_constant(inputs: ScalingInputs) -> tuple[float, float, int] | None:
    """Least-squares C_i over the windows: ``argmin sum (r - C p)^2``.

    Returns ``(C_i, stderr, samples)``, or None without usable samples. This is what
    "calibrated beforehand" (§4.2, Table 4) means when no calibration file is given.
    """
    p, r = inputs.p, inputs.r
    ok = p > 1.0
    n = int(np.count_nonzero(ok))
    if n < 10:
        return None
    p, r = p[ok], r[ok]
    c = float(np.dot(p, r) / np.dot(p, p))
    res = r - c * p
    stderr = float(np.sqrt(np.dot(res, res) / (n - 1) / np.dot(p, p)))
    return c, stderr, n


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
