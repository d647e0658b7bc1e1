"""Engine torque constant C_i (paper §3.3): batch fit and the online law replayed.

In idle charging (transmission in neutral, engine clutch locked, the motor working as
a generator) nothing passes the DCT clutches, and eq. (25) gives the clutch torque
from the motor side:

    T_ec,m = −T_m + J_m ω̇_m                                    (25)

while the engine side, eq. (14) with the scaled torque of eq. (26), gives

    T_ec = C_i T'_e,n − J_d ω̇_e                                (14), (26)

So over the idle-charging windows ``r = T_ec,m + J_d ω̇_e = C_i p`` (``p = T'_e,n``)
and C_i is the slope (through the origin) of a linear least-squares fit; its standard
error is autocorrelation-consistent (:mod:`clutchcal.least_squares`), since the
residuals of a steady idle are anything but white.

Nothing here is a second definition: the windows are
:func:`clutchcal.estimators.modes.idle_charging` (thresholds of ``[modes]``), ``r``
and ``p`` are the estimators' own causal filter pair
(:func:`clutchcal.estimators.paper.scaling.idle_charging_inputs`: both sides through the
same filters, so they are compared in phase), the fit is
:func:`clutchcal.estimators.paper.scaling.torque_constant_fit`, and the online law of eq.
(27) is replayed through the estimate chain's own
:func:`~clutchcal.estimators.paper.scaling.torque_constant_trajectory`, with the configured
γ_s, to show how fast it would converge. As printed, eq. (27) drives C_i with
T_ec,m − T̂_ec,r, but in neutral both are the same motor-side quantity and neither
depends on C_i (docs/reference/conventions.md, "Notes on the paper"); the law compares T_ec,m with the
engine-side torque, which does (:mod:`clutchcal.estimators.paper.scaling`).

Scale and offset
----------------
clutchcal's convention is ``T_e = C_i T'_e,n + b`` while the engine fires
(:func:`clutchcal.estimators.paper.scaling.corrected_engine_torque`; ``b`` is the
calibration file's ``[engine] torque_offset``, 0 by default: eq. 26). An ECU's map
offset through the origin is absorbed into C_i (``r = C_i p + b`` fitted as ``r = C p``
gives ``C ≈ C_i + b / p̄``), so :func:`fit_torque_constant` fits ``(C_i, b)`` jointly,
``r = C_i p + b``, HAC standard errors and their correlation ρ from
:func:`clutchcal.least_squares.linear_fit`, over two kinds of windows:

- the idle-charging windows above (``r`` from the motor side, eq. 25);
- on a log with the flywheel torque sensor, every quasi-steady firing span
  (``|dp/dt| <`` :data:`SENSOR_MAX_TORQUE_RATE`, at least ``[identify]
  torque_constant_min_window`` long, idle charging excluded as counted above), with
  the engine torque from the sensor, ``r = T_raw + (J_d − J_s) ω̇_e`` (T_raw − J_s ω̇_e
  is the clutch torque, §5.2; eq. 14 adds J_d ω̇_e), all through one zero-phase
  low-pass (``[identify] sensor_cutoff``): those span the engine's load range.

The offset is identified when the windows separate it from the scale: the joint C_i
passes :func:`clutchcal.calibration.result.identifiable` (relative standard error at
most :data:`~clutchcal.calibration.result.MAX_RELATIVE_STDERR`) and ``|ρ| ≤``
:data:`MAX_SCALE_OFFSET_CORRELATION`; it is used when it is also not consistent with 0
(``|b| ≥`` :data:`MIN_OFFSET_T` standard errors; else the fit through the origin over
the same windows is kept, the paper's model being the simpler one). Idle charging at one load cannot (``p`` nearly
constant: the design ``[p, 1]`` is rank-deficient, ρ → −1): the offset is then "not
identifiable", the C_i reported is the fit through the origin (eq. 26 as the paper has
it), and the report says so. Engine-only driving (clutch locked, motor at ~0 torque) is
not used: there the balance ``J ω̇ = T_e − losses − load`` has the road load and the
unknown grade in it, and a constant offset is indistinguishable from rolling
resistance plus grade.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from clutchcal.calibration.result import FitResult, Window, _f, identifiable
from clutchcal.calibration.torque_constant_windows import (  # noqa: F401 (re-exported)
    DEFAULT,
    IDLE,
    KINDS,
    NEEDS,
    OPEN,
    SENSOR,
    SENSOR_MAX_TORQUE_RATE,
    _Span,
    idle_spans,
    log_idle_spans,
    open_spans,
    sensor_spans,
)
from clutchcal.errors import CalibrationError
from clutchcal.estimators.paper.scaling import (
    BOUNDS,
    FIT_MIN_TORQUE,
    ScalingInputs,
    offset_inputs,
    torque_constant_fit,
    torque_constant_trajectory,
)
from clutchcal.params import Params
from clutchcal.signals import Log

#: |corr(Ĉ_i, b̂)| above which the windows do not separate scale from offset (the
#: joint fit's C_i standard error is then inflated more than 7-fold over the fit
#: through the origin, 1/sqrt(1 − ρ²)): the offset is "not identifiable".
MAX_SCALE_OFFSET_CORRELATION = 0.99
#: Bounds of a physical offset [N m] (a 10 % ECU spec of a 400 N m engine).
OFFSET_BOUNDS = (-40.0, 40.0)
#: An identified offset smaller than this many of its standard errors is consistent
#: with 0: the fit through the origin (eq. 26 as the paper has it) is kept.
MIN_OFFSET_T = 2.0


def _inputs(spans: Sequence[_Span]) -> ScalingInputs:
    """All spans as one :class:`ScalingInputs`, indices offset so that no two windows
    (of one log or of two) run together (the idle-charging ones: the law's)."""
    spans = [s for s in spans if s.kind == IDLE]
    idx, off, last, prev_n = [], 0, None, 0
    for i, s in enumerate(spans):
        if last is not None and s.log != last:
            off += prev_n
        idx.append(s.index + off + 2 * i)
        last, prev_n = s.log, s.n_log
    return ScalingInputs(np.concatenate(idx), np.concatenate([s.y for s in spans]),
                         np.concatenate([s.x for s in spans]))


def _fit_blocks(spans: Sequence[_Span], params: Params, sensor_inertia: float | None
                ) -> list[tuple[np.ndarray, np.ndarray]]:
    """``(p, r)`` per window: the idle-charging ones as they are, the torque-sensor
    ones with ``r = T_raw + (J_d − J_s) ω̇_e`` (J_s 0 when not calibrated); samples
    with ``p`` above :data:`~clutchcal.estimators.paper.scaling.FIT_MIN_TORQUE`."""
    jd, js = params.driveline.engine_inertia, float(sensor_inertia or 0.0)
    out = []
    for s in spans:
        y = s.y + (jd - js) * s.alpha if s.kind == SENSOR else s.y
        keep = s.x > FIT_MIN_TORQUE
        if np.count_nonzero(keep) >= 2:
            out.append((s.x[keep], y[keep]))
    return out


def _usable(s: _Span) -> bool:
    """Whether a span enters :func:`_fit_blocks` (the same test, for the HAC lags)."""
    return np.count_nonzero(s.x > FIT_MIN_TORQUE) >= 2



@dataclass(frozen=True)
class ScaleOffsetFit:
    """The joint fit ``r = C_i p + b`` of :func:`scale_offset_fit`.

    Attributes
    ----------
    scale, scale_stderr : C_i [-] and its HAC standard error
    offset, offset_stderr : b [N m] and its HAC standard error
    correlation : of the two estimates (HAC covariance) [-]
    identifiable : whether the windows separate b from C_i and b is not consistent
        with 0 (module docstring): whether b is used
    why : why not ("" when identifiable)
    residual_rms : [N m]; r_squared : about the mean
    samples : samples used; n_effective : effective samples of C_i
    """

    scale: float
    scale_stderr: float
    offset: float
    offset_stderr: float
    correlation: float
    identifiable: bool
    why: str
    residual_rms: float
    r_squared: float
    samples: int
    n_effective: float


def scale_offset_fit(blocks: Sequence[tuple[np.ndarray, np.ndarray]], lags: Sequence[int]
                     ) -> ScaleOffsetFit | None:
    """``(C_i, b)`` by least squares of ``r = C_i p + b`` over independent windows
    ``blocks`` of ``(p, r)``, with HAC errors (Bartlett bandwidth ``lags`` samples per
    window) and the identifiability check of the module docstring; None with fewer
    than 10 samples."""
    from clutchcal.least_squares import linear_fit

    n = sum(p.size for p, _ in blocks)
    if n < 10:
        return None
    fit = linear_fit([(np.column_stack([p, np.ones_like(p)]), r) for p, r in blocks],
                     hac_lags=[int(x) for x in lags], intercept_column=1)
    c, b = float(fit.coef[0]), float(fit.coef[1])
    sc, sb = float(fit.stderr[0]), float(fit.stderr[1])
    v0, v1 = float(fit.cov[0, 0]), float(fit.cov[1, 1])
    rho = float(fit.cov[0, 1] / np.sqrt(v0 * v1)) if v0 > 0 and v1 > 0 else float("nan")
    ok, why = identifiable("torque_constant", c, sc)
    if ok and not (BOUNDS[0] <= c <= BOUNDS[1] and OFFSET_BOUNDS[0] <= b <= OFFSET_BOUNDS[1]):
        ok, why = False, (f"C_i = {c:.4g}, b = {b:.3g} N m outside {BOUNDS} × "
                          f"{OFFSET_BOUNDS} N m")
    if ok and not abs(rho) <= MAX_SCALE_OFFSET_CORRELATION:
        ok, why = False, (f"|corr(C_i, b)| = {abs(rho):.4f} > "
                          f"{MAX_SCALE_OFFSET_CORRELATION}: the windows do not separate "
                          "scale from offset")
    elif not ok:
        why = f"joint C_i {why}"
    if ok and not abs(b) >= MIN_OFFSET_T * sb:
        ok, why = False, (f"b = {b:+.2f} ± {sb:.2g} N m is consistent with 0 "
                          f"(< {MIN_OFFSET_T:g} standard errors)")
    return ScaleOffsetFit(c, sc, b, sb, rho, ok, why, fit.residual_rms, fit.r_squared,
                          int(n), float(fit.n_effective[0]))


def fit_torque_constant(logs: Sequence[Log], params: Params, *, min_duration: float | None = None,
                        hac_lag_s: float = 1.0,
                        spans: tuple[list[_Span], list[str]] | None = None,
                        sensor_inertia: float | None = None) -> FitResult:
    """Fit C_i of eq. (26) and the offset b of ``T_e = C_i T'_e,n + b`` (module
    docstring): by linear least squares of eq. (25) against eq. (14) on the
    idle-charging windows (:func:`clutchcal.estimators.paper.scaling.torque_constant_fit`
    when the offset is not identifiable) and of the flywheel torque sensor's engine
    torque on the quasi-steady firing spans of the logs that have one.

    Parameters
    ----------
    logs
        Logs with ``engine_torque_nominal``, ``motor_torque``, ``motor_speed``,
        ``engine_speed``, ``gear``, the clutch flags and the clutch state (logged or
        derived); ``flywheel_torque_raw`` where there is a sensor.
    params
        J_d (``[driveline] engine_inertia``), J_m (``motor_inertia``), the filter
        ``[observer] derivative_time_constant``, the ``[modes]`` thresholds and
        ``[identify] sensor_cutoff``.
    min_duration
        Shortest window used [s].
    hac_lag_s
        Bandwidth of the autocorrelation-consistent standard error [s].
    spans
        :func:`idle_spans` computed elsewhere.
    sensor_inertia
        J_s [kg m²] of the torque sensor (the J_s fit's), for the sensor windows; None: 0.

    Returns
    -------
    FitResult
        ``value`` C_i [-]; ``extra``: ``offset`` and ``offset_stderr`` [N m] (0 and NaN
        when not identifiable), ``offset_identifiable`` (1 or 0), ``scale_offset_correlation``,
        the joint fit's ``joint_scale``, ``joint_offset``, ``joint_offset_stderr``, and
        the seconds of each kind of window.

    Raises
    ------
    CalibrationError
        If no log has an idle-charging window or a torque-sensor span.
    """
    spans, origins = spans or idle_spans(logs, params, min_duration=min_duration)
    settle = params.modes.idle_settle_time
    if not spans:
        raise CalibrationError(
            f"no idle-charging window: C_i not calibrated, kept {DEFAULT:.2f}",
            hint="§3.3 needs the engine charging the battery at a stop, in neutral "
            f"with the engine clutch locked, for at least "
            f"{settle + (params.identify.torque_constant_min_window if min_duration is None else min_duration):g} s"
            " (or a flywheel torque sensor)")
    dt = float(np.median([s.dt for s in spans]))
    blocks = _fit_blocks(spans, params, sensor_inertia)
    lags = [max(1, int(round(hac_lag_s / s.dt))) for s in spans if _usable(s)]
    joint = scale_offset_fit(blocks, lags)
    idle = [s for s in spans if s.kind == IDLE]
    seconds = {k: sum(float(s.t[-1] - s.t[0]) for s in spans if s.kind == k)
               for k in KINDS}
    windows = tuple(Window(s.source, float(s.t[0]), float(s.t[-1]), int(s.t.size))
                    for s in spans)
    kinds = " + ".join(f"{sum(s.kind == k for s in spans)} {k} window(s), {seconds[k]:.1f} s"
                       for k in KINDS if any(s.kind == k for s in spans))
    if joint is not None and joint.identifiable:
        value, stderr, ok = joint.scale, joint.scale_stderr, True
        offset, offset_se = joint.offset, joint.offset_stderr
        rms, r2, n, n_eff = joint.residual_rms, joint.r_squared, joint.samples, joint.n_effective
        msg = (f"C_i = {value:.4f} ± {stderr:.2g}, offset {offset:+.2f} ± {offset_se:.2g} N m "
               f"(corr {joint.correlation:+.3f}) from {kinds}")
    else:
        if idle and all(s.kind == IDLE for s in spans):
            fit = torque_constant_fit(_inputs(idle), hac_lag_samples=int(round(hac_lag_s / dt)))
            if fit is None:
                raise CalibrationError(f"no usable idle-charging sample: C_i not calibrated, "
                                       f"kept {DEFAULT:.2f}")
            value, stderr, ok = fit.value, fit.stderr, fit.physical
            rms, r2, n, n_eff = fit.residual_rms, fit.r_squared, fit.samples, fit.n_effective
        else:               # through the origin over every window
            from clutchcal.least_squares import linear_fit

            if sum(p.size for p, _ in blocks) < 10:
                raise CalibrationError(f"no usable C_i sample: C_i not calibrated, kept "
                                       f"{DEFAULT:.2f}")
            f0 = linear_fit([(p[:, None], r) for p, r in blocks], hac_lags=lags)
            value, stderr = float(f0.coef[0]), float(f0.stderr[0])
            ok = bool(np.isfinite(value) and BOUNDS[0] <= value <= BOUNDS[1])
            rms, r2, n, n_eff = f0.residual_rms, f0.r_squared, f0.n, float(f0.n_effective[0])
        offset, offset_se = 0.0, float("nan")
        why = joint.why if joint is not None else "too few samples"
        p_mean = float(np.mean(np.concatenate([p for p, _ in blocks]))) if blocks \
            else math.nan
        # an offset the windows cannot see moves this C_i by b / p_mean: its prior
        # σ enters C_i's standard error, so what propagates it stays honest
        fit_se = stderr
        prior = params.identify.torque_offset_prior_std
        if np.isfinite(p_mean) and p_mean > 0 and prior > 0:
            stderr = float(math.hypot(stderr, prior / p_mean))
        msg = (f"C_i = {value:.4f} ± {stderr:.2g} through the origin (eq. 26) from {kinds}; "
               f"offset not identifiable ({why}), not written (0): an offset of b N m "
               f"the windows cannot see moves this C_i by b / {p_mean:.1f} "
               f"({100 / (value * p_mean):.2g} % per N m); the ± includes "
               f"[identify] torque_offset_prior_std = {prior:g} N m (the fit's own "
               f"{fit_se:.2g})")
    if not ok:
        msg = (f"C_i = {value:.4g} is outside {BOUNDS}: not physical, kept {DEFAULT:.2f}")
    x_all = np.concatenate([s.x for s in idle]) if idle else np.concatenate([s.x for s in spans])
    nan = float("nan")
    p_all = np.concatenate([p for p, _ in blocks]) if blocks else np.zeros(0)
    extra = {"seconds": sum(seconds.values()),
             # the fit through the origin moves by b / mean_fit_torque per N m of offset
             "mean_fit_torque": float(np.mean(p_all)) if p_all.size else nan,
             "idle_seconds": seconds[IDLE], "open_seconds": seconds[OPEN],
             "sensor_seconds": seconds[SENSOR],
             "mean_engine_torque_raw": float(np.mean(x_all)),
             "offset": float(offset), "offset_stderr": float(offset_se),
             "offset_identifiable": 1.0 if joint is not None and joint.identifiable else 0.0,
             "scale_offset_correlation": joint.correlation if joint is not None else nan,
             "joint_scale": joint.scale if joint is not None else nan,
             "joint_scale_stderr": joint.scale_stderr if joint is not None else nan,
             "joint_offset": joint.offset if joint is not None else nan,
             "joint_offset_stderr": joint.offset_stderr if joint is not None else nan}
    sensor_from = ("flywheel_torque_raw", "[identify] sensor_cutoff") \
        if seconds[SENSOR] > 0 else ()
    return FitResult(
        name="torque_constant", value=value, stderr=stderr, unit="-", bounds=BOUNDS,
        success=ok, message=msg, nfev=1, residual_rms=rms, r_squared=r2, n_samples=int(n),
        n_effective=float(n_eff), windows=windows,
        computed_from=(*NEEDS, *sensor_from, "[driveline] engine_inertia",
                       "[driveline] motor_inertia",
                       "[observer] derivative_time_constant", *sorted(set(origins))),
        extra=extra)


def offset_of(fit: FitResult | None) -> tuple[float | None, float | None]:
    """``(b, stderr)`` [N m] of a :func:`fit_torque_constant` result for the calibration
    file, ``(None, None)`` when the offset was not identified (the file then has no
    ``[engine] torque_offset``: 0)."""
    if fit is None or not fit.success or not fit.extra.get("offset_identifiable"):
        return None, None
    return float(fit.extra["offset"]), float(fit.extra["offset_stderr"])


@dataclass(frozen=True)
class ScalingReplay:
    """The online law of eq. (27) replayed over the idle-charging windows.

    Attributes
    ----------
    gamma : γ_s used [1/(N m s)]
    initial, final : C_i at the start of the first and the end of the last window [-]
    target : the batch estimate it is compared with [-]
    seconds : time spent in the windows [s] (the law is frozen outside them)
    time_constant_s : 1/(γ_s · mean T'_e,n), the law's time constant in idle [s]
    settle_time_s : window time after which C_i stays within ``tolerance`` of
        ``target`` [s]; NaN if it never does
    gamma_to_settle : γ_s that would settle within ``tolerance`` in the window time
        available [1/(N m s)]
    tolerance : relative band for settling [-]
    time, value : the trajectory (window time [s], C_i)
    """

    gamma: float
    initial: float
    final: float
    target: float
    seconds: float
    time_constant_s: float
    settle_time_s: float
    gamma_to_settle: float
    tolerance: float
    time: np.ndarray
    value: np.ndarray

    @property
    def converged_fraction(self) -> float:
        """How much of the initial error was removed, 1 − |final−target|/|initial−target|."""
        e0 = abs(self.initial - self.target)
        return 1.0 - abs(self.final - self.target) / e0 if e0 > 0 else 1.0

    def report(self) -> dict:
        """TOML-ready summary (no trajectory)."""
        return {"gamma": _f(self.gamma), "initial": _f(self.initial), "final": _f(self.final),
                "target": _f(self.target), "seconds": _f(self.seconds),
                "time_constant_s": _f(self.time_constant_s),
                "settle_time_s": _f(self.settle_time_s), "tolerance": _f(self.tolerance),
                "converged_fraction": _f(self.converged_fraction),
                "gamma_to_settle": _f(self.gamma_to_settle)}


def replay_scaling_law(logs: Sequence[Log], params: Params, *, target: float,
                       gamma: float | None = None, initial: float = DEFAULT,
                       tolerance: float = 0.02, min_duration: float | None = None,
                       spans: tuple[list[_Span], list[str]] | None = None,
                       offset: float = 0.0) -> ScalingReplay:
    """Replay the law of eq. (27) (module docstring) through the estimate chain's own
    :func:`~clutchcal.estimators.paper.scaling.torque_constant_trajectory`, over the
    idle-charging windows of ``logs`` in order, C_i carried from log to log: exactly
    the trajectory ``estimate`` would run from ``initial``.

    Parameters
    ----------
    target
        The batch estimate to measure convergence against (a failed fit is not
        replayed: pass a physical value).
    gamma
        γ_s [1/(N m s)]; default ``params.observer.scaling_gain``.
    initial
        C_i before the first window.
    tolerance
        Relative band for the settling time.
    offset
        The calibrated offset b [N m]: the law learns C_i from ``r − b``
        (:func:`clutchcal.estimators.paper.scaling.offset_inputs`), as ``estimate`` runs it.
    """
    g = float(params.observer.scaling_gain if gamma is None else gamma)
    if not (math.isfinite(target) and BOUNDS[0] <= target <= BOUNDS[1]):
        raise CalibrationError(f"C_i = {target:.4g} is not physical: the law of eq. (27) "
                               "is not replayed against it")
    spans, _ = spans or idle_spans(logs, params, min_duration=min_duration)
    spans = [s for s in spans if s.kind == IDLE]
    if not spans:
        raise CalibrationError("no idle-charging window: eq. (27) not replayed")
    c = float(initial)
    times, values = [0.0], [c]
    clock = 0.0
    for j in sorted({s.log for s in spans}):
        mine = [s for s in spans if s.log == j]
        inputs = offset_inputs(ScalingInputs(np.concatenate([s.index for s in mine]),
                                             np.concatenate([s.y for s in mine]),
                                             np.concatenate([s.x for s in mine])), offset)
        n, dt = mine[0].n_log, mine[0].dt
        traj = torque_constant_trajectory(inputs, n, dt, g, c)
        # the value after each window sample's update: the one used at the next sample
        after = traj[np.minimum(inputs.index + 1, n - 1)]
        times.extend((clock + dt * np.arange(1, after.size + 1)).tolist())
        values.extend(after.tolist())
        clock += dt * after.size
        c = float(traj[-1])
    tt, cc = np.asarray(times), np.asarray(values)
    outside = np.abs(cc - target) > tolerance * abs(target)
    if outside[-1]:
        settle = math.nan
    else:
        last_out = np.flatnonzero(outside)
        settle = float(tt[last_out[-1] + 1]) if last_out.size else 0.0
    x_all = np.concatenate([s.x for s in spans])
    dts = np.concatenate([np.full(s.x.size, s.dt) for s in spans])
    x_mean = float(np.mean(x_all))
    integral_x = float(np.sum(np.maximum(x_all, 0.0) * dts))
    e0 = abs(initial - target)
    need = math.log(e0 / (tolerance * abs(target))) if e0 > tolerance * abs(target) else 0.0
    return ScalingReplay(
        gamma=g, initial=float(initial), final=c, target=float(target), seconds=clock,
        time_constant_s=1.0 / (g * x_mean) if g > 0 and x_mean > 0 else math.inf,
        settle_time_s=settle, gamma_to_settle=need / integral_x if integral_x > 0 else math.nan,
        tolerance=tolerance, time=tt, value=cc)
