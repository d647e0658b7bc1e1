"""Wheel-speed update period, resolution and latency, from the log itself.

A bus signal is sampled and held: the logger records the last value on the bus, so a
signal that updates every ``P`` seconds shows runs of repeated values in a log written
faster, and a new value (a *fresh* sample) only every ``P``. A fresh sample is a
measurement; a held one is not (issue 12, item 3). Fresh samples are the one
definition of :func:`clutchcal.estimators.kalman.sensors.new_samples` (the Kalman
filter's measurement instants; an interpolated log's bus values count too), per
segment (:func:`fresh`).

- **Update period** ``P``: the intervals between fresh samples are whole multiples of
  ``P`` (several updates give the same quantized value while the speed hardly changes).
  ``P`` is the longest multiple of the log's sample interval that divides at least
  :data:`PERIOD_SHARE` of the short intervals, refined to the mean interval per update
  (so a clock a little off the log's raster still gives the right period). A log
  written no faster than the bus shows no holds: then every sample is fresh and the
  period is at most the sample interval (reported so).
- **Resolution** ``q``: the changes between fresh samples are whole multiples of the
  quantization step; ``q`` is the smallest change that divides nearly all of them (0
  when they do not look quantized).
- **Latency** ``L``: the wheel speed at a fresh sample logged at ``t`` is the physical
  speed at ``t − L``. With a gear locked, the transmission output turns at
  ``ω_t = ω_m / (i_t i_f)`` and the driven wheels at ``ω_w = ω_t − θ̇`` (eq. 12: the
  drive shafts twist by θ between them). Below the drive shafts' first mode the twist
  follows the torque quasi-statically, ``θ ≈ T_o / k_o`` with ``T_o ≈ J_v ω̇``, so
  ``θ̇ ≈ (J_v/k_o) ω̈``. Over the in-gear spans, both speeds held-free (linear between
  fresh samples) and through the same zero-phase low-pass (below the shaft mode),

      ω_w(t) = s ω_t(t − L) + e ω̈_t(t)

  is fitted by least squares: ``L`` by a bounded 1-D search (a 5 ms grid, then refined
between the grid points beside the best),
  the scale ``s`` (a wheel-radius or ratio error) and the twist term ``e`` linearly
  inside. The standard error of ``L`` is the autocorrelation-consistent one of the
  fit linearized at the optimum (:mod:`clutchcal.least_squares`).

  The latency found is the wheel speed's delay *behind the motor speed* (whose own
  delay no log can show): what the reverse path needs to line its inputs up
  (``[observer] wheel_speed_latency``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.optimize import minimize_scalar

from clutchcal.calibration.zero_phase import lowpass
from clutchcal.estimators.kalman.sensors import (PERIOD_SHARE, measurement_samples,
                                                 samples_per_update)
from clutchcal.calibration.in_gear import decimation, gear_spans
from clutchcal.least_squares import linear_fit
from clutchcal.calibration.result import FitResult, Window
from clutchcal.errors import CalibrationError
from clutchcal.params import Params
from clutchcal.calibration.windows import clutch_state_origin
from clutchcal.signals import CLUTCH_LOCKED, TIME_TOLERANCE, Log, quantization_step

#: Physical bounds of a wheel-speed update period [s] and latency [s].
PERIOD_BOUNDS = (0.0, 0.2)
LATENCY_BOUNDS = (-0.05, 0.25)


def _max_run(dt: float) -> int:
    """Samples per update at the longest period (:data:`PERIOD_BOUNDS`)."""
    return max(2, int(round(PERIOD_BOUNDS[1] / dt)))


def update_grid(log: Log, name: str, *, share: float = PERIOD_SHARE
                ) -> tuple[int, int, float]:
    """Samples per bus update ``k``, the update phase and the share of fresh-sample
    intervals that are multiples of ``k``.

    The update instants are the samples ``i`` with ``i % k == phase`` (the most common
    residue of the fresh samples): also those where the new value equals the old one,
    so that a slowly changing, quantized signal is not read only where it steps (which
    would put it ahead of itself by half a step over its rate of change).
    """
    segments = log.segments
    fresh = measurement_samples(log, name)
    gaps, idx_all = [], []
    kmax = _max_run(log.dt)
    bus = log.update_period(name)
    for a, b in segments:
        f = fresh[a:b].copy()
        f[0] = False
        idx = np.flatnonzero(f) + a
        if idx.size >= 2:
            g = np.diff(idx)
            gaps.append(g[g <= 2 * kmax])
            idx_all.append(idx)
    if not gaps or sum(g.size for g in gaps) < 10:
        return 1, 0, float("nan")
    if bus is not None:   # the bus's own period, not the raster's pattern
        k_best = max(1, int(round(bus / log.dt)))
        g = np.concatenate(gaps)
        frac_best = float(np.mean(g % k_best == 0))
    else:
        k_best, frac_best = samples_per_update(np.concatenate(gaps), kmax, share)
    phase = int(np.bincount(np.concatenate(idx_all) % k_best).argmax()) if k_best > 1 else 0
    return k_best, phase, frac_best


def delivery_grid(log: Log, name: str) -> tuple:
    """What :func:`held_free` needs of signal ``name``: its update grid ``(k, phase)``
    of :func:`update_grid`, and the log's delivery instants of it (None where the log
    has none)."""
    k, phase, _ = update_grid(log, name)
    u = log.updates.get(name)
    return (k, phase, None if u is None or u.shape[0] < 2 else np.asarray(u, dtype=np.float64))


def held_free(t: np.ndarray, x: np.ndarray, i0: int, i1: int, grid: tuple
              ) -> np.ndarray:
    """``x[i0:i1]`` with held samples replaced by linear interpolation between the
    signal's measurements (a held sample repeats an old measurement; it is not one).

    ``grid`` is ``(k, phase)`` of :func:`update_grid` (the update instants are every
    k-th sample of the raster), or :func:`delivery_grid`'s ``(k, phase, updates)``:
    with the log's delivery instants, each measurement is placed at the instant it
    was delivered (the first sample at or after it shows its value), not at the
    raster sample that first shows it — up to one sample interval later (5 ms on
    average at 100 Hz), which a latency fit would otherwise read as latency.
    """
    k, phase = grid[0], grid[1]
    updates = grid[2] if len(grid) > 2 else None
    tt = t[i0:i1]
    if updates is not None and tt.size >= 2:
        dt = float(tt[1] - tt[0])
        lo = int(np.searchsorted(updates, tt[0] - 2 * dt - max(k, 1) * dt, side="left"))
        hi = int(np.searchsorted(updates, tt[-1] + TIME_TOLERANCE, side="right"))
        u = updates[lo:hi]
        idx = np.searchsorted(t, u - TIME_TOLERANCE, side="left")
        ok = idx < t.size
        u, idx = u[ok], idx[ok]
        if u.size >= 2:
            # two deliveries before one sample: the sample shows the later one only
            last = np.r_[idx[1:] != idx[:-1], True]
            u, idx = u[last], idx[last]
        if u.size >= 2:
            return np.interp(tt, u, np.asarray(x, dtype=np.float64)[idx])
    if k <= 1:
        return np.asarray(x[i0:i1], dtype=np.float64).copy()
    idx = np.arange(i0, i1)
    knots = idx[(idx - phase) % k == 0]
    if knots.size < 2:
        return np.asarray(x[i0:i1], dtype=np.float64).copy()
    return np.interp(t[i0:i1], t[knots], x[knots])


def update_period(logs: Sequence[Log], name: str = "wheel_speed", *,
                  share: float = PERIOD_SHARE) -> FitResult:
    """Update period of ``name`` on the bus, from its held-sample pattern.

    Parameters
    ----------
    logs
        Logs with ``name`` (the others are skipped).
    share
        Share of the short intervals between fresh samples that must be whole
        multiples of the period [-].

    Returns
    -------
    FitResult
        ``value`` P [s]; ``extra``: ``samples_per_update`` (P over the log's sample
        interval), ``multiple_share`` (the share of intervals that are multiples of P),
        ``resolution`` (the quantization step, 0 if none is seen) [unit of the signal],
        ``held_share`` (the share of held samples), ``bound`` (1 when the log shows no
        holds and P is only bounded above by its sample interval).

    Raises
    ------
    CalibrationError
        If no log has the signal, or it never changes.
    """
    with_bus = [lg for lg in logs if name in lg and lg.update_period(name) is not None]
    if with_bus and len(with_bus) == sum(name in lg for lg in logs):
        return _bus_period(with_bus, name)
    intervals, deltas, windows = [], [], []
    dts, held, total = [], 0, 0
    for lg in logs:
        if name not in lg or len(lg) < 3:
            continue
        x = lg[name]
        dt = lg.dt
        fresh = measurement_samples(lg, name)
        for a, b in lg.segments or ((0, len(lg)),):
            f = fresh[a:b].copy()
            f[0] = False
            idx = np.flatnonzero(f)
            if idx.size < 3:
                continue
            held += int((~f[1:]).sum())
            total += b - a - 1
            gaps = np.diff(idx)
            intervals.append(gaps[gaps <= 2 * _max_run(dt)])
            deltas.append(np.abs(np.diff(x[a:b][np.r_[idx[0] - 1, idx]])))
            dts.append(dt)
            windows.append(Window(lg.source, float(lg.time[a]), float(lg.time[b - 1]),
                                  int(idx.size)))
    if not windows:
        raise CalibrationError(f"no log has a changing {name}: its update period is not "
                               "identifiable", hint=f"needs {name} logged while it changes")
    gaps = np.concatenate(intervals)
    dt = float(np.median(dts))
    if gaps.size < 10:
        raise CalibrationError(f"{name} changes too rarely ({gaps.size} times) for its "
                               "update period: not identifiable")
    k_best, frac_best = samples_per_update(gaps, _max_run(dt), share)
    # refine: mean interval per update, over the intervals that are multiples of k
    m = gaps % k_best == 0
    updates = gaps[m] // k_best
    period = round(float(gaps[m].sum() / updates.sum()) * dt, 9)
    jitter = gaps[m] / updates - k_best
    stderr = float(np.std(jitter) * dt / np.sqrt(max(m.sum() - 1, 1))) if k_best > 1 \
        else dt / np.sqrt(12.0)
    q = quantization_step(np.concatenate(deltas))
    bound = k_best == 1 and held / max(total, 1) < 0.05
    ok = PERIOD_BOUNDS[0] < period <= PERIOD_BOUNDS[1]
    msg = (f"{name} updates every {period * 1e3:.3g} ms ({k_best} samples), "
           f"{frac_best:.0%} of {gaps.size} intervals are multiples of it")
    if bound:
        msg = (f"{name} shows no held samples: it updates at least every sample "
               f"({period * 1e3:.3g} ms); the period is only bounded")
    return FitResult(
        name=f"{name}_period", value=period, stderr=stderr, unit="s", bounds=PERIOD_BOUNDS,
        success=bool(ok), message=msg, nfev=1, residual_rms=float(np.std(jitter) * dt),
        r_squared=float("nan"), n_samples=int(gaps.size), n_effective=float(gaps.size),
        windows=tuple(windows), computed_from=(name, "time"),
        extra={"samples_per_update": float(k_best), "multiple_share": frac_best,
               "resolution": q, "held_share": held / max(total, 1), "bound": int(bound)})


def _bus_period(logs: Sequence[Log], name: str) -> FitResult:
    """:func:`update_period` from the logs' bus delivery instants
    (:attr:`clutchcal.signals.Log.updates`): the median interval between deliveries,
    whatever the raster and the jitter."""
    d = np.concatenate([np.diff(lg.updates[name]) for lg in logs])
    d = d[d > 0]
    period = round(float(np.median(d)), 9)
    # the median's standard error from the intervals' spread (jitter), robustly
    spread = 1.4826 * float(np.median(np.abs(d - np.median(d))))
    stderr = 1.2533 * spread / np.sqrt(max(d.size, 1))
    q = quantization_step(np.concatenate([np.diff(lg[name][measurement_samples(lg, name)])
                                          for lg in logs]))
    ok = PERIOD_BOUNDS[0] < period <= PERIOD_BOUNDS[1] and d.size >= 10
    windows = tuple(Window(lg.source, float(lg.time[0]), float(lg.time[-1]),
                           int(lg.updates[name].size)) for lg in logs)
    return FitResult(
        name=f"{name}_period", value=period, stderr=stderr, unit="s", bounds=PERIOD_BOUNDS,
        success=bool(ok),
        message=(f"{name} updates every {period * 1e3:.3g} ms on the bus (median of "
                 f"{d.size} intervals between its delivery instants, spread "
                 f"{spread * 1e3:.2g} ms)"),
        nfev=1, residual_rms=spread, r_squared=float("nan"), n_samples=int(d.size),
        n_effective=float(d.size), windows=windows,
        computed_from=(name, "bus delivery instants"),
        extra={"samples_per_update": period / float(np.median([lg.dt for lg in logs])),
               "multiple_share": float("nan"), "resolution": q, "held_share": float("nan"),
               "bound": 0})


def drive_torque(log: Log, params: Params, i0: int, i1: int) -> np.ndarray:
    """The torque driving the transmission input over ``[i0, i1)`` [N m]: the motor's,
    plus the engine's (``C_i`` = 1: only its changes matter here) while the engine
    clutch is locked."""
    tq = np.asarray(log["motor_torque"][i0:i1], dtype=np.float64).copy() \
        if "motor_torque" in log else np.zeros(i1 - i0)
    if "engine_torque_nominal" in log:
        state, _ = clutch_state_origin(log.slice(i0, i1), thresholds=params.modes)
        tq += np.where(state == CLUTCH_LOCKED, log["engine_torque_nominal"][i0:i1], 0.0)
    return tq


def fit_wheel_speed_latency(logs: Sequence[Log], params: Params, *,
                            cutoff_hz: float | None = None,
                            bounds: tuple[float, float] = LATENCY_BOUNDS,
                            min_span: float = 2.0, hac_lag_s: float = 1.0,
                            min_acceleration: float = 0.5) -> FitResult:
    """Latency of ``wheel_speed`` behind ``motor_speed`` (module docstring).

    Parameters
    ----------
    logs
        Logs with ``wheel_speed``, ``motor_speed`` and ``gear`` (the DCT clutch flags
        where logged).
    params
        For the gear ratios.
    cutoff_hz
        Zero-phase low-pass applied to both speeds [Hz], below the shaft mode; None:
        ``[identify] timing_cutoff``.
    bounds
        Search range of the latency [s].
    min_span
        Shortest in-gear span used [s].
    hac_lag_s
        Bandwidth of the autocorrelation-consistent standard error [s].
    min_acceleration
        The spans together must show the speed changing: the RMS low-passed
        acceleration must reach this [rad/s²], else the latency is not identifiable.

    Returns
    -------
    FitResult
        ``value`` L [s]; ``extra``: ``scale`` s, ``twist_term`` e [s²].

    Raises
    ------
    CalibrationError
        If there is no in-gear span, or the speed does not change enough in them.
    """
    if cutoff_hz is None:
        cutoff_hz = params.identify.timing_cutoff
    edge_s = max(0.6 / cutoff_hz, bounds[1] - bounds[0])
    data, windows, lags = [], [], []
    for lg in logs:
        if not all(n in lg for n in ("wheel_speed", "motor_speed", "gear")):
            continue
        fs = 1.0 / lg.dt
        k = int(np.ceil(edge_s * fs))
        gw = delivery_grid(lg, "wheel_speed")
        gm = delivery_grid(lg, "motor_speed")
        calm = np.ones(len(lg), dtype=bool)      # wheel spin or lock: the twist is not
        for flag in ("abs_active", "tcs_active"):    # quasi-static there
            if flag in lg:
                calm &= lg[flag] < 0.5
        for sp in gear_spans(lg, params, min_duration=min_span + 2 * edge_s, mask=calm):
            tt = lg.time[sp.i0:sp.i1]
            ref = lowpass(held_free(lg.time, lg["motor_speed"], sp.i0, sp.i1, gm) / sp.ratio,
                          fs, cutoff_hz=cutoff_hz)
            ww = lowpass(held_free(lg.time, lg["wheel_speed"], sp.i0, sp.i1, gw), fs,
                         cutoff_hz=cutoff_hz)
            acc = np.gradient(ref, tt)
            jerk = np.gradient(acc, tt)
            t_in = sp.ratio * lowpass(drive_torque(lg, params, sp.i0, sp.i1), fs,
                                      cutoff_hz=cutoff_hz)
            q = decimation(fs, 12.5)                 # the shifts need ~100 Hz, not more
            data.append((tt[::q], ref[::q], acc[::q],
                         np.column_stack([jerk, np.gradient(t_in, tt)])[::q], ww[::q],
                         max(1, k // q)))
            lags.append(max(1, int(round(hac_lag_s * fs / q))))
            windows.append(Window(lg.source, float(tt[k]), float(tt[-k - 1]),
                                  int(tt.size - 2 * k)))
    if not data:
        raise CalibrationError("no span with a gear locked and the wheels turning: "
                               "wheel-speed latency not identifiable",
                               hint="needs motor_speed, wheel_speed and gear while driving")
    acc_rms = float(np.sqrt(np.mean(np.concatenate([a[k:-k] for _, _, a, _, _, k in data])
                                    ** 2)))
    if acc_rms < min_acceleration:
        raise CalibrationError(f"the speed hardly changes in the in-gear spans (RMS "
                               f"acceleration {acc_rms:.2g} rad/s²): wheel-speed latency "
                               "not identifiable", hint="needs accelerations or braking")

    def blocks(d: float, linearized: bool = False):
        out = []
        for tt, ref, acc, jerk, ww, k in data:
            sl = slice(k, tt.size - k)
            x = np.interp(tt - d, tt, ref)[sl]
            cols = [x, *jerk[sl].T]
            if linearized:
                cols.append(-np.interp(tt - d, tt, acc)[sl])
            out.append((np.column_stack(cols), ww[sl]))
        return out

    def sse(d: float) -> float:
        xtx = xty = 0.0
        yty = 0.0
        for X, y in blocks(d):
            xtx = xtx + X.T @ X
            xty = xty + X.T @ y
            yty += float(y @ y)
        coef = np.linalg.lstsq(xtx, xty, rcond=None)[0]
        return yty - float(coef @ xty)

    grid = np.arange(bounds[0], bounds[1] + 1e-9, 0.005)
    costs = [sse(d) for d in grid]
    j = int(np.argmin(costs))
    lo, hi = grid[max(j - 1, 0)], grid[min(j + 1, grid.size - 1)]
    res = minimize_scalar(sse, bounds=(lo, hi), method="bounded", options={"xatol": 2e-5})
    lag = float(res.x)
    fit = linear_fit(blocks(lag, linearized=True), hac_lags=lags)
    scale, twist = float(fit.coef[0]), float(fit.coef[1])
    stderr = float(fit.stderr[-1] / abs(scale)) if scale else float("inf")
    at_bound = j in (0, grid.size - 1)
    ok = bool(np.isfinite(lag) and not at_bound and bounds[0] < lag < bounds[1])
    msg = (f"wheel speed {lag * 1e3:.1f} ± {stderr * 1e3:.1f} ms behind the motor speed, "
           f"from {len(windows)} in-gear span(s)")
    if not ok:
        msg = f"wheel-speed latency at the search bound ({lag * 1e3:.1f} ms): not used"
    return FitResult(
        name="wheel_speed_latency", value=lag, stderr=stderr, unit="s", bounds=bounds,
        success=ok, message=msg, nfev=grid.size + int(res.nfev),
        residual_rms=fit.residual_rms, r_squared=fit.r_squared, n_samples=fit.n,
        n_effective=float(fit.n_effective[-1]), windows=tuple(windows),
        computed_from=("wheel_speed", "motor_speed", "gear", "params: gear ratios"),
        extra={"scale": scale, "twist_term": twist,
               "compliance_term": float(fit.coef[2]), "cutoff_hz": float(cutoff_hz),
               "at_bound": int(at_bound), "relative_to": "motor_speed"})
