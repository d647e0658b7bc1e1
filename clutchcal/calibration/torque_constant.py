"""Engine torque constant C_i (paper §3.3): batch fit and the online law replayed.

In idle charging (transmission in neutral, engine clutch locked, the motor working as
a generator) nothing passes the DCT clutches, and eq. (25) gives the clutch torque
from the motor side:

    T_ec,m = −T_m + J_m ω̇_m                                    (25)

while the engine side, eq. (14) with the scaled torque of eq. (26), gives

    T_ec = C_i T'_e,n − J_d ω̇_e                                (14), (26)

So over the idle-charging windows ``T_ec,m + J_d ω̇_e = C_i T'_e,n`` and C_i is the
slope (through the origin) of a linear least-squares fit; its standard error is
autocorrelation-consistent (:mod:`clutchcal.calibration.lsq`), since the residuals of
a steady idle are anything but white. Accelerations are zero-phase derivatives; both
sides go through the same low-pass.

The online law of eq. (27) is replayed over the same windows with the configured γ_s,
to show how fast it would converge. As printed, eq. (27) drives C_i with
T_ec,m − T̂_ec,r, but in neutral both are the same motor-side quantity and neither
depends on C_i (DESIGN.md, "Paper notes"). The law replayed here compares T_ec,m with
the forward (engine-side) torque, which does depend on C_i:

    Ċ_i = γ_s (T_ec,m − (C_i T'_e,n − J_d ω̇_e))

(the forward observer's steady state, eq. 14, stands in for T̂_ec,f).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from clutchcal.calibration.derivative import CUTOFF_HZ, derivative, lowpass
from clutchcal.calibration.lsq import linear_fit
from clutchcal.calibration.result import FitResult, Window, _f
from clutchcal.calibration.windows import idle_charging_windows
from clutchcal.errors import CalibrationError
from clutchcal.params import Params
from clutchcal.signals import Log

#: Physical bounds of C_i [-]: an ECU torque model off by more than a factor 2 is broken.
BOUNDS = (0.5, 2.0)
#: Default C_i when none is calibrated [-].
DEFAULT = 1.0
NEEDS = ("engine_torque_nominal", "motor_torque", "motor_speed", "engine_speed")


@dataclass(frozen=True)
class _Span:
    source: str
    t: np.ndarray       # time [s]
    x: np.ndarray       # T'_e,n, low-passed [N m]
    y: np.ndarray       # T_ec,m + J_d ω̇_e, low-passed [N m]


def log_idle_spans(lg: Log, params: Params, *, cutoff_hz: float = CUTOFF_HZ,
                   start_guard: float = 0.5, end_guard: float = 0.1,
                   min_duration: float = 0.5, min_torque: float = 5.0
                   ) -> tuple[list[_Span], str] | None:
    """One log's idle-charging windows and where they came from (see
    :func:`idle_spans`), or None when the log lacks a signal of :data:`NEEDS`: the
    per-log part of the C_i fit, so a fleet can compute it where each log is read."""
    if not all(n in lg for n in NEEDS):
        return None
    jd, jm = params.driveline.engine_inertia, params.driveline.motor_inertia
    spans, origin = idle_charging_windows(lg, start_guard=start_guard,
                                          end_guard=end_guard, min_duration=min_duration)
    fs = 1.0 / lg.dt
    out = []
    for i0, i1 in spans:
        t = lg.time[i0:i1]
        x = lowpass(lg["engine_torque_nominal"][i0:i1], fs, cutoff_hz=cutoff_hz)
        if float(np.mean(x)) < min_torque:
            continue  # the engine is not driving the generator
        jd_alpha = jd * derivative(t, lg["engine_speed"][i0:i1], cutoff_hz=cutoff_hz)
        t_ecm = (-lowpass(lg["motor_torque"][i0:i1], fs, cutoff_hz=cutoff_hz)
                 + jm * derivative(t, lg["motor_speed"][i0:i1], cutoff_hz=cutoff_hz))
        # contiguous (see calibration.sensor): the same sums wherever the log was read
        out.append(_Span(lg.source, np.ascontiguousarray(t), np.ascontiguousarray(x),
                         np.ascontiguousarray(t_ecm + jd_alpha)))
    return out, origin


def idle_spans(logs: Sequence[Log], params: Params, *, cutoff_hz: float = CUTOFF_HZ,
               start_guard: float = 0.5, end_guard: float = 0.1, min_duration: float = 0.5,
               min_torque: float = 5.0,
               per_log: Sequence[tuple[list[_Span], str] | None] | None = None,
               missing: Sequence[str] = ()) -> tuple[list[_Span], list[str]]:
    """The idle-charging windows of ``logs`` with their filtered ``x``, ``y`` (the data of
    :func:`fit_torque_constant` and :func:`replay_scaling_law`, which take it as
    ``spans=`` so that it is computed once), and where each log's windows came from.

    ``per_log`` gives the logs' :func:`log_idle_spans` computed elsewhere (with the
    same keywords; ``logs`` is then not read), and ``missing`` the signals of
    :data:`NEEDS` some of them lack, for the error when none is usable.
    """
    if per_log is None:
        per_log = [log_idle_spans(lg, params, cutoff_hz=cutoff_hz, start_guard=start_guard,
                                  end_guard=end_guard, min_duration=min_duration,
                                  min_torque=min_torque) for lg in logs]
        missing = [n for n in NEEDS if any(n not in lg for lg in logs)]
    usable = [x for x in per_log if x is not None]
    if not usable:
        raise CalibrationError(
            f"no log has {', '.join(missing)}: C_i not calibrated, kept {DEFAULT:.2f}",
            hint="the §3.3 fit needs engine torque, motor torque and both speeds")
    return [s for spans, _ in usable for s in spans], [origin for _, origin in usable]


def fit_torque_constant(logs: Sequence[Log], params: Params, *,
                        cutoff_hz: float = CUTOFF_HZ, start_guard: float = 0.5,
                        end_guard: float = 0.1, min_duration: float = 0.5,
                        min_torque: float = 5.0, hac_lag_s: float = 1.0,
                        spans: tuple[list[_Span], list[str]] | None = None) -> FitResult:
    """Fit C_i of eq. (26) by linear least squares of eq. (25) against eq. (14).

    Parameters
    ----------
    logs
        Logs with ``engine_torque_nominal``, ``motor_torque``, ``motor_speed``,
        ``engine_speed`` and the neutral and clutch-state signals
        (:func:`~clutchcal.calibration.windows.idle_charging_windows`).
    params
        J_d (``[driveline] engine_inertia``) and J_m (``motor_inertia``).
    cutoff_hz
        Zero-phase low-pass cutoff for both sides and the derivatives [Hz].
    start_guard, end_guard
        Time dropped after the clutch locks and before idle charging ends [s].
    min_duration
        Shortest window used [s].
    min_torque
        A window is used only if the mean raw engine torque is above this [N m].
    hac_lag_s
        Bandwidth of the autocorrelation-consistent standard error [s].

    Returns
    -------
    FitResult
        ``value`` C_i [-].

    Raises
    ------
    CalibrationError
        If no log has an idle-charging window.
    """
    spans, origins = spans or idle_spans(
        logs, params, cutoff_hz=cutoff_hz, start_guard=start_guard, end_guard=end_guard,
        min_duration=min_duration, min_torque=min_torque)
    if not spans:
        raise CalibrationError(
            f"no idle-charging window: C_i not calibrated, kept {DEFAULT:.2f}",
            hint="§3.3 needs the engine charging the battery at a stop, in neutral "
            f"with the engine clutch locked, for at least {start_guard + min_duration:g} s")
    blocks = [(s.x[:, None], s.y) for s in spans]
    lags = [max(1, int(round(hac_lag_s / float(np.median(np.diff(s.t)))))) for s in spans]
    fit = linear_fit(blocks, hac_lags=lags)
    value, stderr = float(fit.coef[0]), float(fit.stderr[0])
    ok = bool(math.isfinite(value) and BOUNDS[0] <= value <= BOUNDS[1])
    windows = tuple(Window(s.source, float(s.t[0]), float(s.t[-1]), int(s.t.size))
                    for s in spans)
    seconds = sum(float(s.t[-1] - s.t[0]) for s in spans)
    msg = (f"C_i = {value:.4f} ± {stderr:.2g} from {len(spans)} idle-charging window(s), "
           f"{seconds:.1f} s")
    if not ok:
        msg = (f"C_i = {value:.4g} is outside {BOUNDS}: not physical, kept {DEFAULT:.2f}")
    x_all = np.concatenate([s.x for s in spans])
    return FitResult(
        name="torque_constant", value=value, stderr=stderr, unit="-", bounds=BOUNDS,
        success=ok, message=msg, nfev=1, residual_rms=fit.residual_rms,
        r_squared=fit.r_squared, n_samples=fit.n, n_effective=float(fit.n_effective[0]),
        windows=windows,
        computed_from=(*NEEDS, "[driveline] engine_inertia", "[driveline] motor_inertia",
                       *sorted(set(origins))),
        extra={"seconds": seconds, "mean_engine_torque_raw": float(np.mean(x_all))})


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
                       tolerance: float = 0.02, cutoff_hz: float = CUTOFF_HZ,
                       start_guard: float = 0.5, end_guard: float = 0.1,
                       min_duration: float = 0.5, min_torque: float = 5.0,
                       spans: tuple[list[_Span], list[str]] | None = None) -> ScalingReplay:
    """Replay Ċ_i = γ_s (T_ec,m − C_i T'_e,n + J_d ω̇_e) (eq. 27, see module docstring).

    Integrated sample by sample (explicit Euler, as an ECU would) over the
    idle-charging windows of ``logs`` in order, C_i carried from window to window.

    Parameters
    ----------
    target
        The batch estimate to measure convergence against.
    gamma
        γ_s [1/(N m s)]; default ``params.observer.scaling_gain``.
    initial
        C_i before the first window.
    tolerance
        Relative band for the settling time.
    """
    g = float(params.observer.scaling_gain if gamma is None else gamma)
    spans, _ = spans or idle_spans(
        logs, params, cutoff_hz=cutoff_hz, start_guard=start_guard, end_guard=end_guard,
        min_duration=min_duration, min_torque=min_torque)
    if not spans:
        raise CalibrationError(f"no idle-charging window: C_i not calibrated, kept "
                               f"{DEFAULT:.2f}")
    c = float(initial)
    times, values = [0.0], [c]
    clock = 0.0
    for s in spans:
        dt = np.diff(s.t)
        for k in range(dt.size):
            c += g * dt[k] * (s.y[k] - c * s.x[k])
            clock += dt[k]
            times.append(clock)
            values.append(c)
    tt, cc = np.asarray(times), np.asarray(values)
    outside = np.abs(cc - target) > tolerance * abs(target)
    if outside[-1]:
        settle = math.nan
    else:
        last_out = np.flatnonzero(outside)
        settle = float(tt[last_out[-1] + 1]) if last_out.size else 0.0
    x_mean = float(np.mean(np.concatenate([s.x for s in spans])))
    integral_x = float(sum(np.sum(s.x[:-1] * np.diff(s.t)) for s in spans))
    e0 = abs(initial - target)
    need = math.log(e0 / (tolerance * abs(target))) if e0 > tolerance * abs(target) else 0.0
    return ScalingReplay(
        gamma=g, initial=float(initial), final=c, target=float(target), seconds=clock,
        time_constant_s=1.0 / (g * x_mean) if g > 0 and x_mean > 0 else math.inf,
        settle_time_s=settle, gamma_to_settle=need / integral_x if integral_x > 0 else math.nan,
        tolerance=tolerance, time=tt, value=cc)
