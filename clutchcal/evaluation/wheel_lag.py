"""The wheel speed's lag behind the motor speed in locked gear, from the log alone
(a figure of the health verdict, :mod:`clutchcal.evaluation.health`): where a gear is
engaged the wheels turn at the motor speed over the gear's ``i_t i_f``, so a wheel
speed that comes late shows as a lag between the two, which is set against the
``[observer] wheel_speed_latency`` the estimators are told. No truth, and no import of
:mod:`clutchcal.calibration` (which comes after evaluation; its latency fit,
:func:`clutchcal.calibration.sensor_timing.fit_wheel_speed_latency`, fits the same
model with more terms and agrees within 3 ms on the built-in drives)."""

from __future__ import annotations

import numpy as np

from clutchcal.least_squares import parabola_vertex
from clutchcal.signals import Log, log_dt, runs


def slow_part(x: np.ndarray, where: np.ndarray, dt: float, tau: float) -> np.ndarray:
    """``x`` low-passed (first order, ``tau``, forward and backward) over ``where``
    (0 elsewhere), divided by the same filter of the indicator: a local mean."""
    from clutchcal.estimators.kalman.guard import zero_phase_lowpass

    al = float(np.exp(-dt / tau))
    ind = where.astype(np.float64)
    num = zero_phase_lowpass(np.where(where, x, 0.0), al)
    den = zero_phase_lowpass(ind, al)
    with np.errstate(invalid="ignore", divide="ignore"):
        return num / den


#: Search range [s] and grid [s] of the wheel speed's lag behind the motor speed, the
#: shortest locked-gear span used and the least of them in all [s], the speeds'
#: low-pass time constant [s] (zero phase; ~1.6 Hz, below the drive shafts' modes).
LAG_RANGE, LAG_STEP, LAG_MIN_SPAN, LAG_MIN_TOTAL, LAG_TAU = (-0.1, 0.3), 0.005, 2.0, 5.0, 0.1


def _held_free(log: Log, name: str) -> np.ndarray | None:
    """``log[name]`` linear between its measurement samples (a held sample repeats an
    old value: the hold is not a delay of the sensor's)."""
    from clutchcal.estimators.kalman.sensors import measurement_samples

    idx = np.flatnonzero(measurement_samples(log, name))
    if idx.size < 10:
        return None
    return np.interp(log.time, log.time[idx], log[name][idx])


def wheel_lag(log: Log, params, calibration=None) -> dict:
    """The wheel speed's lag behind the motor speed in locked gear, against the
    latency the estimators are told, as figures in ms (empty where the log does not
    show it).

    Where a gear is engaged and the wheel speed times the gear's ``i_t i_f`` is within
    10 % of the motor speed (no slip, no shift, no ABS/TCS), both speeds held-free and
    low-passed alike (zero phase, :data:`LAG_TAU`), ``ω_w(t) = s ω_m(t − L)/(i_t i_f)
    + e ω̈_m(t)/(i_t i_f)`` is fitted by least squares for each ``L`` on a
    :data:`LAG_STEP` grid over :data:`LAG_RANGE` (the ``e`` term is the drive shafts'
    quasi-static twist, eq. 12, which otherwise reads as a lag), the best refined by
    a parabola. A best ``L`` at the range's edge, or less than :data:`LAG_MIN_TOTAL`
    of spans of :data:`LAG_MIN_SPAN`, say nothing. The latency told is the
    calibration's ``[observer] wheel_speed_latency``, else the parameter file's (the
    motor speed's own delay, which no log shows, counts as 0, as in ``calibrate``).
    """
    if not all(s in log for s in ("wheel_speed", "motor_speed", "gear")) or len(log) < 10:
        return {}
    w, m = _held_free(log, "wheel_speed"), _held_free(log, "motor_speed")
    if w is None or m is None:
        return {}
    dt = log_dt(log)
    ratios = np.array([params.driveline.total_ratio(g + 1)
                       for g in range(len(params.driveline.gear_ratios))])
    g = np.nan_to_num(log["gear"], nan=0.0).round().astype(np.int64)
    ok = (g >= 1) & (g <= ratios.size)
    x = np.where(ok, m / ratios[np.clip(g, 1, ratios.size) - 1], np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        ok &= (w > 1.0) & (np.abs(x / w - 1.0) < 0.1)
    for flag in ("abs_active", "tcs_active"):
        if flag in log:
            ok &= log[flag] < 0.5
    q = max(1, round(0.01 / dt))              # fit on a ~10 ms grid
    edge = int(np.ceil(max(6 * LAG_TAU, LAG_RANGE[1] - LAG_RANGE[0]) / dt))
    spans = []
    for a, b in runs(ok, log.segments):
        if (b - a) * dt < LAG_MIN_SPAN + 2 * edge * dt:
            continue
        one, tt = np.ones(b - a, dtype=bool), log.time[a:b]
        xs = slow_part(x[a:b], one, dt, LAG_TAU)
        ws = slow_part(w[a:b], one, dt, LAG_TAU)
        xdd = np.gradient(np.gradient(xs, tt), tt)
        spans.append((tt[::q], xs[::q], xdd[::q], ws[::q], max(1, edge // q)))
    if sum((t.size - 2 * k) * q * dt for t, _, _, _, k in spans) < LAG_MIN_TOTAL:
        return {}

    def sse(lag: float) -> float:
        xtx, xty, yty = np.zeros((2, 2)), np.zeros(2), 0.0
        for tt, xs, xdd, ws, k in spans:
            sl = slice(k, tt.size - k)
            X = np.column_stack([np.interp(tt - lag, tt, xs)[sl], xdd[sl]])
            xtx += X.T @ X
            xty += X.T @ ws[sl]
            yty += float(ws[sl] @ ws[sl])
        return yty - float(np.linalg.lstsq(xtx, xty, rcond=None)[0] @ xty)

    grid = np.arange(LAG_RANGE[0], LAG_RANGE[1] + 1e-9, LAG_STEP)
    cost = np.array([sse(d) for d in grid])
    j = int(np.argmin(cost))
    if j in (0, grid.size - 1):
        return {}
    lag = grid[j] + parabola_vertex(cost[j - 1], cost[j], cost[j + 1]) * LAG_STEP
    told = (getattr(calibration, "observer", None) or {}).get(
        "wheel_speed_latency", params.observer.wheel_speed_latency)
    return {"wheel_lag_ms": 1e3 * float(lag), "wheel_latency_told_ms": 1e3 * told,
            "wheel_lag_off_ms": 1e3 * abs(float(lag) - told)}
