"""The ±2σ bands of the Kalman rows: the variance of each estimate's clutch torque.

The model's own covariance (:func:`.filtering._output_variance`) is what the filter
claims; where the output is not the model's own — the forward observer's slow part
while locked, a fallback, the engine torque report's spec and lag, the engine clutch's
mode switches, the calibration's standard errors of C_i and the inertias — the band
carries that error too (:func:`clutch_torque_variance`). One variance per sample and
estimate, never a covariance matrix.
"""

from __future__ import annotations

import numpy as np

from clutchcal.params import Params
from clutchcal.signals import CLUTCH_OPEN, Log

__all__ = ["clutch_torque_variance", "lag_variance", "switch_variance", "inertia_variance"]


def clutch_torque_variance(model_var: np.ndarray, engine_torque: np.ndarray,
                           closed: np.ndarray, blend: np.ndarray, fallback: np.ndarray, *,
                           engine_error_std: float, torque_constant_stderr: float,
                           engine_error_fraction: float = 0.0, torque_constant: float = 1.0,
                           inertia_var: np.ndarray | None = None) -> np.ndarray:
    """The variance [N² m²] of a Kalman estimate's clutch torque, per sample.

    The model's own ``h P hᵀ`` (``model_var``) covers the model's states; where the
    published estimate is not the model's, the band covers what stands in:

    - the locked slow part from the forward observer (:func:`.guard.engine_side_slow`,
      weight ``blend`` ∈ [0, 1], its low pass of the locked-coupled indicator): the
      forward estimate knows nothing of the engine torque error ΔT_e, so its slow part
      carries the prior ``engine_error_std²`` (``[kalman]``), added with that weight;
    - the forward fallback (``fallback``): ``engine_error_std²`` alone (the model's
      variance says nothing of a diverged estimate);
    - with the clutch not open (``closed``), C_i's error: ``(σ_Ci T'_e,n)²``, the
      variance of the engine-torque term (eq. 26) that the model takes as known, and
      the report's own error beyond C_i, ``(engine_error_fraction C_i T'_e,n)²``
      (``[kalman] engine_torque_error_fraction``: its operating-point and transient
      error, which the stationary ΔT_e state does not reach);
    - ``inertia_var`` (n,), where given: the calibrated inertias' errors
      (:func:`inertia_variance`), and any other variance the caller knows of (the
      mode switches', :func:`switch_variance`; the capacity bound's where the forward
      estimate stands in for one beyond it), added as they are.

    One variance per sample; no covariance between samples is kept.
    """
    te = np.nan_to_num(np.asarray(engine_torque, dtype=np.float64))
    v = np.where(fallback, 0.0, model_var) + (np.clip(blend, 0.0, 1.0) + fallback) \
        * engine_error_std ** 2
    rel2 = torque_constant_stderr ** 2 + (engine_error_fraction * torque_constant) ** 2
    v += np.where(closed, rel2 * te * te, 0.0)
    if inertia_var is not None:
        v += inertia_var
    return v


def lag_variance(log: Log, engine_torque: np.ndarray, closed: np.ndarray,
                 lag_std: float) -> np.ndarray:
    """(n,) [N² m²] the band's share of a time shift ``lag_std`` [s] (``[kalman]
    engine_torque_lag_std``) between the engine torque report ``engine_torque`` (C_i
    T'_e,n) and the real torque, where the clutch is ``closed``: the square of half
    the report's change over ±``lag_std`` (its central slope times the shift), per
    log segment; 0 in steady state, large in a ramp.
    """
    out = np.zeros(engine_torque.shape[0])
    if lag_std <= 0:
        return out
    te = np.nan_to_num(np.asarray(engine_torque, dtype=np.float64))
    for a, b in log.segments:
        if b - a < 2:
            continue
        t = log.time[a:b]
        x = te[a:b]
        d = 0.5 * (np.interp(t + lag_std, t, x) - np.interp(t - lag_std, t, x))
        out[a:b] = np.where(closed[a:b], d * d, 0.0)
    return out


def switch_variance(log: Log, est: np.ndarray, clutch_state: np.ndarray,
                    settle_time: float) -> np.ndarray:
    """(n,) [N² m²] the band's share of an engine-clutch mode switch (slipping ↔
    locked) that the model places at the flag's sample: the logged flag is late and a
    lock found from the speeds is resolved to ``[modes] min_lock_time``
    (``settle_time``), and the two modes' clutch torques differ (a slipping clutch
    carries its friction torque, a locked one the engine side's algebraic value; the
    lock's shock is in neither). For ``settle_time`` after a switch the estimate
    before it is as likely as the one after: ``((T_before − T_k) / 2)²``, so that the
    ±2σ band spans both.
    """
    out = np.zeros(est.shape[0])
    if settle_time <= 0:
        return out
    closed = clutch_state != CLUTCH_OPEN
    for a, b in log.segments:
        if b - a < 2:
            continue
        st = clutch_state[a:b]
        sw = np.flatnonzero((st[1:] != st[:-1]) & closed[a + 1:b] & closed[a:b - 1]) + 1
        t = log.time[a:b]
        for i in sw.tolist():
            j = int(np.searchsorted(t, t[i] + settle_time, "right"))
            before = est[a + i - 1]
            seg = est[a + i:a + j]
            out[a + i:a + j] = np.maximum(out[a + i:a + j], (0.5 * (before - seg)) ** 2)
    return out


def inertia_variance(log: Log, params: Params, inertia_stderr: dict | None,
                     wheel_side: np.ndarray, closed: np.ndarray, lag: float) -> np.ndarray | None:
    """(n,) [N² m²] what the calibration's inertia errors add to a clutch torque band,
    or None without any.

    ``inertia_stderr``: σ by parameter key, of those the model uses, from the
    calibration file: ``equivalent_inertia`` (J_v [kg m²], ``[vehicle_stderr]``),
    ``engine_inertia`` (J_d), ``motor_inertia`` (J_M) [kg m²]. A J_v error δJ_v
    reaches the clutch torque through the wheel side's balance (eq. 6, 24), at the
    motor ``δJ_v ω̇_w / (i_t i_f)``, where the wheel side informs the estimate
    (``wheel_side``: in gear, coupled, not engine-only) and the clutch is closed; a J_d
    error ``δJ_d ω̇_e`` (the engine side, eq. 14) and a J_M error ``δJ_M ω̇_m`` (the
    motor side) where it is closed. The accelerations are the measured speeds'
    differences, low-passed over the wheel-speed sensor's lag ``lag`` [s] (first
    order, zero phase: a band, not an estimate). J_s (the flywheel torque sensor's) is
    not in the model: it moves the reference, not this estimate.
    """
    se = {k: float(v) for k, v in (inertia_stderr or {}).items()
          if v is not None and np.isfinite(v) and v > 0}
    if not se:
        return None
    from clutchcal.estimators.kalman.guard import zero_phase_lowpass

    n = len(log)
    out = np.zeros(n)
    gear = np.rint(np.nan_to_num(log.get("gear", 0.0))).astype(np.int64)
    dl = params.driveline
    ratios = np.array((np.inf,) + tuple(dl.total_ratio(g) for g in range(1, len(dl.gear_ratios) + 1)))
    r = ratios[np.clip(gear, 0, ratios.size - 1)]
    for a, b in log.segments:
        if b - a < 3:
            continue
        t = log.time[a:b]
        al = float(np.exp(-float(np.median(np.diff(t))) / max(lag, 1e-3)))

        def accel(name):
            d = np.gradient(np.nan_to_num(log[name][a:b]), t)
            return zero_phase_lowpass(d, al)
        if "equivalent_inertia" in se:
            out[a:b] += np.where(wheel_side[a:b] & closed[a:b],
                                 (se["equivalent_inertia"] * accel("wheel_speed") / r[a:b]) ** 2, 0.0)
        for key_, sig in (("engine_inertia", "engine_speed"), ("motor_inertia", "motor_speed")):
            if key_ in se:
                out[a:b] += np.where(closed[a:b], (se[key_] * accel(sig)) ** 2, 0.0)
    return out
