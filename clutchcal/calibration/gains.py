"""Observer gains by nonlinear least squares against a reference torque.

The gains of the forward observer (ω_o, ζ of eq. 15–16), of the combination (L_fb and
its degraded value, eq. 28) and of the scaling law (γ_s, eq. 27) are tuned with
:func:`scipy.optimize.least_squares` (trust-region reflective, within physical bounds)
to minimise the error of the combined estimate against a reference torque over each
log's evaluation window (:func:`clutchcal.evaluation.metrics.default_window`, the window the RMS
tables use). Several logs are fitted at once (residuals pooled, so the objective is the
pooled RMS); with ``holdout`` the last logs are left out of the fit and their RMS is
reported before and after, so over-fitting shows.

Gains are positive and act on a log scale, so the search runs in u = ln(gain): steps
are relative, ``x_scale`` is 1 for every gain, and bounds are bounds on the logarithm.
The Jacobian is a forward difference in u (step :data:`DIFF_STEP`), computed here so
that the columns of the combination gains reuse the forward observer's output (the
forward observer does not depend on L_fb): each Jacobian costs three forward-observer
runs, not five.

References (``reference=``):

``"auto"`` (the default)
    A reference a real log has, never the simulator's truth (:func:`auto_reference`):
    the calibrated flywheel sensor where the log has one and J_s is calibrated, else
    the RTS smoother where it is healthy, else an error that says what to log.
``"clutch_torque_true"``
    The simulator's ground truth, only when asked for by name: the result, the
    calibration file, ``--metrics``, the report and stderr then say
    :data:`TRUTH_NOTE`.
``"flywheel"``
    ``flywheel_torque_raw − J_s ω̇_e`` with the calibrated J_s (§5.2), as
    :func:`clutchcal.estimators.reference.reference_torque` computes it.
``"smoother"``
    The RTS smoother of :mod:`clutchcal.estimators.kalman.filtering` (``rts_smoother``), when
    that module provides it: a non-causal estimate from all signals, for logs with no
    torque sensor.

Standard errors come from the Jacobian at the solution, ``s² (JᵀJ)⁻¹`` in u, inflated
by the residuals' integrated autocorrelation time (the residuals of a time series are
not independent) and mapped to the gains by the delta method.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from types import MappingProxyType
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from clutchcal.calibration.file import Calibration
from clutchcal.calibration.result import GainFit, LogRms  # noqa: F401 (public here)
from clutchcal.errors import CalibrationError
from clutchcal.estimators.engagement import log_slip_bounds, project
from clutchcal.params import Params
from clutchcal.signals import Log, log_dt, segment_dt

#: The tuned gains, in ``[observer]`` key names, with their physical bounds.
BOUNDS: Mapping[str, tuple[float, float]] = MappingProxyType({
    "forward_bandwidth": (1.0, 60.0),        # ω_o [rad/s]: slower than 1 rad/s is no observer
    "forward_damping": (0.3, 3.0),           # ζ [-]
    "feedback_gain": (0.2, 60.0),            # L_fb [1/s]
    "feedback_gain_degraded": (0.2, 100.0),  # L_fb while braking / ABS / TCS [1/s]
    "scaling_gain": (1e-5, 0.2),             # γ_s [1/(N m s)]; γ_s T dt < 1 stays stable
})
KEYS = tuple(BOUNDS)
#: Keys that change the forward observer's output (the others only the combination).
FORWARD_KEYS = ("forward_bandwidth", "forward_damping", "scaling_gain")
#: Forward-difference step in ln(gain).
DIFF_STEP = 0.02
#: Stop when the gains change by less than 1 % (in ln) or the cost by less than 0.1 %:
#: finer than their standard errors, and every iteration costs a Jacobian.
XTOL, FTOL = 1e-2, 1e-3
#: Above this many samples in all, the search first runs on evenly spaced chunks of
#: about this many samples in all (coarse), then polishes on everything (fine).
COARSE_SAMPLES = 500_000
#: Iterations of the fine stage after a coarse one.
FINE_ITERATIONS = 3
REFERENCES = ("auto", "clutch_torque_true", "flywheel", "smoother")
#: What a calibration whose gains were fitted to ``clutch_torque_true`` says wherever
#: it is used.
TRUTH_NOTE = "tuned on ground truth (simulation only)"
#: The smoother is a healthy reference when it is finite on at least this share of the
#: evaluation window. TODO(issue 20): use the smoother's health verdict instead.
SMOOTHER_MIN_FINITE = 0.99
#: The signals the smoother needs to stand in as a reference.
SMOOTHER_NEEDS = ("engine_speed", "motor_speed", "wheel_speed", "motor_torque",
                  "engine_torque_nominal", "gear")


def auto_reference(log: Log, params: Params, calibration: Calibration | None
                   ) -> tuple[str, np.ndarray]:
    """The ``"auto"`` reference of one log: ``(name, array)``; never ``clutch_torque_true``.

    1. ``flywheel``: the log has ``flywheel_torque_raw`` and J_s is calibrated;
    2. ``smoother``: the log has :data:`SMOOTHER_NEEDS` and the smoother is healthy,
       i.e. finite on at least :data:`SMOOTHER_MIN_FINITE` of the evaluation window
       (a stand-in until the smoother carries a health verdict, issue 20);
    3. else a :class:`CalibrationError` saying what to log.
    """
    from clutchcal.evaluation.metrics import default_window

    if "flywheel_torque_raw" in log and calibration is not None \
            and calibration.sensor_inertia is not None:
        return reference_for(log, params, calibration, "flywheel")
    missing = [s for s in SMOOTHER_NEEDS if s not in log]
    why = f"it lacks {', '.join(missing)}" if missing else ""
    if not missing:
        name, y = reference_for(log, params, calibration, "smoother")
        window, _ = default_window(log, params.modes)
        share = float(np.mean(np.isfinite(y[window]))) if window.any() else 0.0
        if share >= SMOOTHER_MIN_FINITE:
            return name, y
        why = (f"the smoother is finite on only {100 * share:.0f} % of the evaluation "
               "window")
    sensor = ("J_s was not calibrated" if "flywheel_torque_raw" in log
              else "it has no flywheel_torque_raw")
    raise CalibrationError(
        f"no reference for gain tuning: {sensor}, and the smoother cannot stand in "
        f"({why})", path=log.source,
        hint="log a flywheel torque sensor (flywheel_torque_raw) with clutch-open "
        "windows so J_s can be calibrated, or the speeds and torques the smoother needs "
        f"({', '.join(SMOOTHER_NEEDS)}); on a simulated log --reference "
        f"clutch_torque_true fits to the truth ({TRUTH_NOTE})")


# -- the reference -------------------------------------------------------------------

def reference_for(log: Log, params: Params, calibration: Calibration | None,
                  reference: str = "auto") -> tuple[str, np.ndarray]:
    """The reference torque of one log: ``(name, array)``.

    Raises
    ------
    CalibrationError
        If the log cannot give the reference asked for.
    """
    from clutchcal.estimators.reference import reference_torque

    if reference not in REFERENCES:
        raise CalibrationError(f"unknown reference {reference!r}",
                               hint=f"one of {', '.join(REFERENCES)}")
    if reference == "auto":
        return auto_reference(log, params, calibration)
    if reference == "smoother":
        from clutchcal.estimators.kalman.filtering import rts_smoother

        c_i = calibration.torque_constant if calibration is not None else None
        y = np.asarray(rts_smoother(log, params, torque_constant=c_i), dtype=np.float64)
        return "smoother", y
    if reference == "clutch_torque_true":
        if "clutch_torque_true" not in log:
            raise CalibrationError("no clutch_torque_true in the log (simulated logs only)",
                                   path=log.source, hint="use --reference flywheel or auto")
        return "clutch_torque_true", log["clutch_torque_true"]
    # "flywheel": the sensor, never the truth beside it
    if "flywheel_torque_raw" not in log:
        raise CalibrationError("no flywheel_torque_raw in the log", path=log.source,
                               hint="use --reference smoother")
    view = Log(log.time, {k: v for k, v in log.signals.items()
                          if k != "clutch_torque_true"}, dict(log.units), log.source,
               log.segments, log.meta)
    if calibration is None or calibration.sensor_inertia is None:
        raise CalibrationError("the flywheel reference needs the sensor inertia J_s, which "
                               "was not calibrated", path=log.source,
                               hint="calibrate J_s from clutch-open windows, or use "
                               "--reference smoother")
    name, y = reference_torque(view, calibration, warn=False)
    if name is None:
        raise CalibrationError("no reference torque in the log", path=log.source,
                               hint="needs clutch_torque_true, flywheel_torque_raw, or "
                               "--reference smoother")
    return name, np.asarray(y, dtype=np.float64)


# -- evaluating the combined estimate --------------------------------------------------

class _Problem:
    """One log prepared for repeated evaluation of the combined estimate.

    The *fast* evaluator caches what the tuned gains do not change (clutch states,
    the reverse-direction estimate, the scaling law's inputs, the degraded flags) and
    recomputes only C_i(t), the forward observer and the combination. It is checked
    against :func:`clutchcal.estimators.run.run_estimators` at the initial gains; if they
    disagree, this log falls back to calling ``run_estimators`` every time.
    """

    def __init__(self, log: Log, params: Params, calibration: Calibration | None,
                 reference: str, fast: bool = True):
        from clutchcal.evaluation.metrics import default_window

        self.log, self.params, self.calibration = log, params, calibration
        self.ref_name, ref = reference_for(log, params, calibration, reference)
        window, _ = default_window(log, params.modes)
        window &= np.isfinite(ref)
        if not window.any():
            raise CalibrationError("empty evaluation window (engine running, clutch "
                                   "closed)", path=log.source)
        self.window, self.ref_w = window, ref[window]
        self._forward_cache: dict[tuple, np.ndarray] = {}
        self.mode = "run_estimators"
        self.note: str | None = None
        if fast:
            self._prepare()
            check = self._slow(params.observer)
            mine = self._fast(params.observer)
            scale = max(1.0, float(np.nanmax(np.abs(check))))
            dev = float(np.nanmax(np.abs(mine - check))) if mine.size else 0.0
            if np.allclose(mine, check, rtol=0, atol=1e-6 * scale, equal_nan=True):
                self.mode = "fast"
            else:   # stay correct, be slower; said in the result's notes
                self.note = (f"gain tuning: {log.source}: the fast evaluator differs from "
                             f"run_estimators by up to {dev:.3g} N m at the initial gains; "
                             "this log is evaluated by run_estimators (slower)")
        self._forward_cache.clear()

    # the public path
    def _slow(self, obs) -> np.ndarray:
        from clutchcal.estimators.run import run_estimators

        est = run_estimators(self.log, replace(self.params, observer=obs),
                             calibration=self._cal_without_gains(), only=["combined"])
        return np.asarray(est.columns["combined"])

    def _cal_without_gains(self):
        c = self.calibration
        return None if c is None else replace(c, observer={}, observer_stderr={})

    # the cached path: the steps of run_estimators for the combined column
    def _prepare(self) -> None:
        from clutchcal.estimators.paper import chain

        log, params = self.log, self.params
        want = {"combined"}
        inputs = chain.prepare_inputs(log, params, want, self._cal_without_gains(), False)
        self.inputs, self.c0 = inputs.scaling, inputs.torque_constant
        self.b = inputs.torque_offset
        self.dt_log = log_dt(log)
        # the reverse estimate, the degraded mask it completes and the wheel side of
        # clutchcal's combination (delay, filter lag, noise): none depends on the gains
        wheel = chain.wheel_estimate(log, params, want, inputs)
        self.rev, self.degraded = wheel.reverse, wheel.unused
        self.segments = [(s, e, segment_dt(log.time[s:e])) for s, e in log.segments
                         if e - s >= 2]
        self.sides = list(wheel.sides)
        self.bounds = log_slip_bounds(log, params, inputs.clutch_state)

    def _forward(self, obs) -> np.ndarray:
        from clutchcal.estimators.paper.forward import forward_observer
        from clutchcal.estimators.paper.scaling import (corrected_engine_torque,
                                                        offset_inputs,
                                                        torque_constant_trajectory)

        key = (obs.forward_bandwidth, obs.forward_damping, obs.scaling_gain)
        hit = self._forward_cache.get(key)
        if hit is not None:
            return hit
        n = len(self.log)
        if self.inputs is not None:
            ci = torque_constant_trajectory(offset_inputs(self.inputs, self.b), n,
                                            self.dt_log, obs.scaling_gain, self.c0)
        else:
            ci = np.full(n, self.c0)
        ten, we = self.log["engine_torque_nominal"], self.log["engine_speed"]
        fwd = np.full(n, np.nan)
        jd = self.params.driveline.engine_inertia
        for s, e, dt in self.segments:
            forward_observer(corrected_engine_torque(ten[s:e], ci[s:e], self.b), we[s:e],
                             dt, out=fwd[s:e],
                             engine_inertia=jd, bandwidth=obs.forward_bandwidth,
                             damping=obs.forward_damping)
        if len(self._forward_cache) >= 2:
            self._forward_cache.pop(next(iter(self._forward_cache)))
        self._forward_cache[key] = fwd
        return fwd

    def _fast(self, obs) -> np.ndarray:
        from clutchcal.estimators.paper import chain

        fwd = self._forward(obs)
        out = np.full(len(self.log), np.nan)
        params = replace(self.params, observer=obs)
        for (s, e, dt), side in zip(self.segments, self.sides):
            chain.combine(fwd[s:e], self.rev[s:e], self.degraded[s:e], side, params, dt,
                          out=out[s:e])
        return project(out, self.bounds)

    def combined(self, obs) -> np.ndarray:
        """The combined estimate with observer gains ``obs``."""
        return self._fast(obs) if self.mode == "fast" else self._slow(obs)

    def error(self, obs) -> np.ndarray:
        """Combined minus reference over the evaluation window [N m]."""
        e = self.combined(obs)[self.window] - self.ref_w
        return np.where(np.isfinite(e), e, 1e4)


def _coarse_logs(logs: Sequence[Log], budget: int, *, chunk: int = 60_000
                 ) -> list[Log] | None:
    """Evenly spaced chunks of ``logs``, about ``budget`` samples in all; None if the
    logs are small enough to fit whole."""
    total = sum(len(lg) for lg in logs)
    if total <= 2 * budget:
        return None
    out = []
    for lg in logs:
        share = int(budget * len(lg) / total)
        if share < 1_000:
            continue
        k = max(1, share // chunk)
        length = share // k
        for s in np.linspace(0, len(lg) - length, k).astype(int):
            out.append(lg.slice(int(s), int(s) + length))
    return out or None


def _rms(errors: Sequence[np.ndarray]) -> float:
    n = sum(e.size for e in errors)
    return float(np.sqrt(sum(float(e @ e) for e in errors) / n)) if n else math.nan


def _autocorr_time(e: np.ndarray, max_lag: int = 2000) -> float:
    """Integrated autocorrelation time of ``e`` (Sokal's window), in samples (≥ 1)."""
    e = e - e.mean()
    n = e.size
    if n < 4 or not np.any(e):
        return 1.0
    nfft = 1 << int(np.ceil(np.log2(2 * n)))
    f = np.fft.rfft(e, nfft)
    acf = np.fft.irfft(f * np.conj(f), nfft)[:min(n, max_lag)]
    acf /= acf[0]
    tau = 1.0
    for m in range(1, acf.size):
        tau += 2.0 * acf[m]
        if m >= 5 * tau:
            break
    return max(1.0, tau)


def tune_gains(logs: Sequence[Log], params: Params, *, calibration: Calibration | None = None,
               holdout: int = 0, reference: str = "auto", keys: Sequence[str] = KEYS,
               bounds: Mapping[str, tuple[float, float]] | None = None,
               max_nfev: int = 12, fast: bool = True,
               progress: Callable[[int], None] | None = None) -> GainFit:
    """Tune observer gains so that the combined estimate (eq. 28) fits ``reference``.

    Parameters
    ----------
    logs
        Logs to fit (and to hold out).
    params
        Vehicle model; its ``[observer]`` gains are the starting point.
    calibration
        J_s and C_i to use (the estimators start C_i there; the flywheel reference
        uses J_s).
    holdout
        Leave the last ``holdout`` logs out of the fit; report their RMS.
    reference
        ``"auto"``, ``"clutch_torque_true"``, ``"flywheel"`` or ``"smoother"`` (see the
        module docstring).
    keys
        Which ``[observer]`` gains to tune (default: all of :data:`KEYS`).
    bounds
        Bounds per key (default :data:`BOUNDS`).
    max_nfev
        Iterations of the trust-region solver (each costs one evaluation plus a
        Jacobian; :attr:`GainFit.nfev` counts every evaluation).
    fast
        Use the cached evaluator (checked against ``run_estimators`` on each log; a
        log where they disagree is evaluated by ``run_estimators``, said in
        :attr:`GainFit.notes`).
    progress
        Called with the number of evaluations so far, at each evaluation.

    Returns
    -------
    GainFit

    Raises
    ------
    CalibrationError
        Without logs to fit, with an unknown key, or when a log cannot give the
        reference.
    """
    import time as _time

    t_start = _time.perf_counter()
    keys = tuple(keys)
    bad = [k for k in keys if k not in BOUNDS]
    if bad:
        raise CalibrationError(f"cannot tune [observer] {bad[0]}",
                               hint=f"tunable: {', '.join(KEYS)}")
    bnds = {k: tuple(map(float, (bounds or BOUNDS).get(k, BOUNDS[k]))) for k in keys}
    if holdout < 0 or holdout >= len(logs):
        raise CalibrationError(
            f"--holdout {holdout} leaves no log to fit ({len(logs)} log(s) given)",
            hint="give more logs than held out")
    fit_logs = list(logs[:len(logs) - holdout])
    held = list(logs[len(logs) - holdout:]) if holdout else []
    problems = [_Problem(lg, params, calibration, reference, fast) for lg in fit_logs]
    held_problems = [_Problem(lg, params, calibration, reference, fast) for lg in held]
    ref_names = sorted({p.ref_name for p in problems + held_problems})
    obs0 = params.observer
    x0 = {k: float(getattr(obs0, k)) for k in keys}
    lo = np.log([bnds[k][0] for k in keys])
    hi = np.log([bnds[k][1] for k in keys])
    u0 = np.clip(np.log([max(x0[k], 1e-300) for k in keys]), lo, hi)
    nfev = [0]
    order = sorted(range(len(keys)), key=lambda i: keys[i] in FORWARD_KEYS)

    def observer_at(u: np.ndarray):
        return replace(obs0, **{k: float(np.exp(v)) for k, v in zip(keys, u)})

    def solve(probs: list[_Problem], u_start: np.ndarray, iterations: int):
        norm = 1.0 / math.sqrt(sum(int(p.window.sum()) for p in probs))
        last: dict[str, Any] = {}

        def residuals(u: np.ndarray) -> np.ndarray:
            nfev[0] += 1
            if progress is not None:
                progress(nfev[0])
            obs = observer_at(u)
            return np.concatenate([p.error(obs) for p in probs]) * norm

        def fun(u):
            r = residuals(u)
            last["u"], last["r"] = u.copy(), r
            return r

        def jac(u, *args):
            r0 = last["r"] if "u" in last and np.array_equal(last["u"], u) else residuals(u)
            J = np.empty((r0.size, u.size))
            for i in order:  # combination gains first: they reuse the cached forward run
                h = DIFF_STEP if u[i] + DIFF_STEP <= hi[i] else -DIFF_STEP
                up = u.copy()
                up[i] += h
                J[:, i] = (residuals(up) - r0) / h
            return J

        sol = least_squares(fun, u_start, jac=jac, bounds=(lo, hi), method="trf",
                            x_scale=1.0, max_nfev=iterations, xtol=XTOL, ftol=FTOL,
                            gtol=1e-8)
        return sol, norm

    e_before = [p.error(obs0) for p in problems]
    h_before = [p.error(obs0) for p in held_problems]
    nfev[0] = 0
    stages = []
    coarse = _coarse_logs(fit_logs, COARSE_SAMPLES) if fast else None
    u_start = u0
    if coarse is not None:
        coarse_problems = []
        for lg in coarse:
            try:
                coarse_problems.append(_Problem(lg, params, calibration, reference, fast))
            except CalibrationError:  # a chunk with the engine off: nothing to fit
                continue
        if not coarse_problems:
            coarse = None
    if coarse is not None:
        sol_c, _ = solve(coarse_problems, u0, max_nfev)
        u_start = np.clip(sol_c.x, lo, hi)
        stages.append(f"coarse on {len(coarse_problems)} chunks: {sol_c.nfev} iterations")
        del coarse_problems
        sol, norm = solve(problems, u_start, FINE_ITERATIONS)
        stages.append(f"fine: {sol.nfev} iterations")
    else:
        sol, norm = solve(problems, u0, max_nfev)
    obs_best = observer_at(sol.x)
    e_after = [p.error(obs_best) for p in problems]
    rms_before, rms_after = _rms(e_before), _rms(e_after)
    # never return worse gains than those we started from
    improved = rms_after <= rms_before
    if not improved:
        obs_best, e_after, rms_after = obs0, e_before, rms_before
    values = {k: float(getattr(obs_best, k)) for k in keys}
    # standard errors: s² (JᵀJ)⁻¹ in u, inflated by the autocorrelation time
    J = sol.jac
    col = np.linalg.norm(J, axis=0)
    no_effect = tuple(k for k, c in zip(keys, col) if c == 0.0)
    resid = np.concatenate(e_after)
    dof = max(resid.size - len(keys), 1)
    s2 = float(resid @ resid) / dof * _autocorr_time(resid)
    stderr = {}
    try:
        cov_u = np.linalg.pinv((J / norm).T @ (J / norm)) * s2
        for i, k in enumerate(keys):
            se_u = math.sqrt(max(cov_u[i, i], 0.0))
            stderr[k] = values[k] * se_u if k not in no_effect else math.nan
    except np.linalg.LinAlgError:
        stderr = {k: math.nan for k in keys}
    h_after = [p.error(obs_best) for p in held_problems]
    per_log = tuple(
        LogRms(p.log.source, role, int(p.window.sum()), _rms([b]), _rms([a]))
        for role, ps, bs, as_ in (("fit", problems, e_before, e_after),
                                  ("holdout", held_problems, h_before, h_after))
        for p, b, a in zip(ps, bs, as_))
    # the gains returned (sol.x, or the initial ones when the fit did not improve)
    at_bound = [k for k in keys if k not in no_effect
                and (values[k] <= bnds[k][0] * 1.001 or values[k] >= bnds[k][1] / 1.001)]
    if not improved:   # the Jacobian describes sol.x, not the kept gains
        stderr = {k: math.nan for k in keys}
    for k in at_bound:
        stderr[k] = math.nan  # a bound, not a minimum: no curvature to speak of
    msg = sol.message.rstrip(".")
    if stages:
        msg += f" ({'; '.join(stages)})"
    msg += f"; RMS {rms_before:.2f} -> {rms_after:.2f} N m on {len(problems)} log(s)"
    if held_problems:
        msg += f", held out {_rms(h_before):.2f} -> {_rms(h_after):.2f} N m"
    if not improved:
        msg += "; no improvement, initial gains kept"
    if at_bound:
        msg += f"; at a bound: {', '.join(at_bound)}"
    modes_used = sorted({p.mode for p in problems + held_problems})
    notes = tuple(dict.fromkeys(p.note for p in problems + held_problems if p.note))
    if "clutch_torque_true" in ref_names:
        notes = (f"gain tuning: {TRUTH_NOTE}", *notes)
    return GainFit(
        values=MappingProxyType(values), stderr=MappingProxyType(stderr),
        initial=MappingProxyType(x0), bounds=MappingProxyType(bnds),
        success=bool(sol.status >= 0 and math.isfinite(rms_after)), message=msg,
        nfev=int(nfev[0]), rms_before=rms_before, rms_after=rms_after,
        holdout_rms_before=_rms(h_before) if held_problems else math.nan,
        holdout_rms_after=_rms(h_after) if held_problems else math.nan,
        per_log=per_log, reference=", ".join(ref_names), evaluator=", ".join(modes_used),
        no_effect=no_effect, at_bound=tuple(at_bound), notes=notes,
        seconds=_time.perf_counter() - t_start)
