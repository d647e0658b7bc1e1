"""Measurement noise of the speed signals, from the new samples of a log.

Only a sensor's new values are measurements (a held sample repeats one), so the noise
is estimated on the new samples (:func:`~clutchcal.estimators.kalman.sensors.
new_samples`) with the one definition of the σ of one measurement,
:func:`~clutchcal.estimators.kalman.sensors.measurement_noise` (quantization step and
white noise), which the Kalman filter uses on a log when no σ is given. ``calibrate``
writes the σ to the calibration file's ``[kalman]`` table (``engine_speed_std``,
``motor_speed_std``, ``wheel_speed_std``), and applying the calibration applies it
(:meth:`~clutchcal.calibration.file.Calibration.apply`). The continuous-time intensity
that a filter on a raster of any rate should use is ``σ² P`` [(rad/s)² s], with ``P``
the update period (an upsampled log repeats values; it does not add measurements).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np

from clutchcal.calibration.result import FitResult, Window
from clutchcal.calibration.sensor_timing import update_grid
from clutchcal.errors import CalibrationError
from clutchcal.estimators.kalman.model import MEASUREMENTS
from clutchcal.estimators.kalman.sensors import measurement_noise, measurement_samples
from clutchcal.signals import Log, quantization_step

#: The speed signals whose noise is estimated.
SPEEDS = ("engine_speed", "motor_speed", "wheel_speed", "input_shaft1_speed",
          "input_shaft2_speed")
#: The calibration file's ``[kalman]`` key of each speed whose σ the Kalman filter uses.
KALMAN_KEYS = {"engine_speed": "engine_speed_std", "motor_speed": "motor_speed_std",
               "wheel_speed": "wheel_speed_std"}


def speed_noise(logs: Sequence[Log], names: Sequence[str] = SPEEDS) -> dict[str, FitResult]:
    """Noise standard deviation per update of each speed signal in ``names``.

    Returns
    -------
    dict name -> FitResult
        ``value`` σ [rad/s] (per bus update); ``extra``: ``period`` P [s],
        ``resolution`` q, ``intensity`` σ² P [(rad/s)² s], ``quantization_limited``.

    Raises
    ------
    CalibrationError
        If no log has any of the signals.
    """
    out = {}
    for name in names:
        values, windows, periods = [], [], []
        for lg in logs:
            if name not in lg or len(lg) < 20:
                continue
            x = lg[name]
            k, _, _ = update_grid(lg, name)
            measured = measurement_samples(lg, name)
            for a, b in lg.segments or ((0, len(lg)),):
                xs = x[a:b]
                new = measured[a:b]
                if new.sum() < 8:
                    continue
                values.append(xs[new])
                windows.append(Window(lg.source, float(lg.time[a]), float(lg.time[b - 1]),
                                      int(new.sum())))
            periods.append(k * lg.dt)
        if not values:
            continue
        xu = np.concatenate(values)
        sigma = measurement_noise(xu)
        q = quantization_step(np.diff(xu))
        period = float(np.median(periods))
        n = xu.size
        quantized = q > 0 and sigma <= 1.05 * q / np.sqrt(12.0)
        out[name] = FitResult(
            name=f"{name}_noise", value=sigma, stderr=sigma / np.sqrt(2.0 * max(n, 1)),
            unit="rad/s", bounds=(0.0, float("inf")), success=bool(np.isfinite(sigma)),
            message=(f"σ = {sigma:.3g} rad/s per update every {period * 1e3:.3g} ms"
                     + (" (quantization-limited)" if quantized else "")),
            nfev=1, residual_rms=sigma, r_squared=float("nan"), n_samples=int(n),
            n_effective=float(n), windows=tuple(windows), computed_from=(name,),
            extra={"period": period, "resolution": q, "intensity": sigma ** 2 * period,
                   "quantization_limited": int(quantized)})
    if not out:
        raise CalibrationError("no speed signal in the logs: measurement noise not "
                               "estimated")
    return out


# -- the Kalman filter's noise intensities by autocovariance least squares --------

#: The ``[kalman]`` process-noise keys ALS identifies, as terms of Q (each key's
#: square is linear in Q). While the engine clutch is locked the engine and motor are
#: one body and only the sum of their torque noises' squares is seen: one term, split
#: in the prior's ratio.
PROCESS_TERMS: tuple[tuple[str, ...], ...] = (
    ("engine_torque_noise", "motor_torque_noise"), ("wheel_torque_noise",),
    ("engine_error_std",), ("road_load_std",))
#: The measurement-noise keys (σ of one measurement of each measured speed).
MEASUREMENT_TERMS = ("engine_speed_std", "motor_speed_std", "wheel_speed_std")
#: The measured speeds, in the Kalman model's order.
MEASURED = MEASUREMENTS
#: ``[kalman]`` noise keys ALS does not identify, and why (their prior is kept).
NOT_IDENTIFIED = {
    "clutch_torque_rate": "acts only while the engine clutch slips: spans too short "
                          "for a stationary filter",
    "shift_torque_rate": "acts only in a DCT shift: spans too short",
    "shift_start_std": "acts only at the start of a shift",
    "damper_speed_noise": "a white deviation of the engine speed from the motor speed "
                          "while locked: confounded with engine_speed_std (identified "
                          "with this prior held)",
    "locked_clutch_noise": "on the algebraic clutch torque: no measurement sees it",
}
#: Seconds at the start of each span left out (the filter's transient).
BURN_IN = 0.3
#: Shortest span of one mode used [s] (after the burn-in); a longer span is cut into
#: innovation blocks about this long (the jackknife's).
MIN_SPAN = 1.0
#: Autocovariance lags [s] (the number of lags is this over the grid step, 6–40).
LAG_TIME = 0.4
#: Measurement σ that ALS identifies and reports but ``calibrate`` does not write,
#: and why (the speed-noise σ of :func:`speed_noise` times ``[kalman]
#: wheel_noise_factor`` stays). Measured on development fleet seed 1100 (6 vehicles,
#: calibrate drive 1, estimate drive 2), with the process noise ALS identifies: the
#: wheel σ was identified on 4 vehicles (0.043–0.072 rad/s against 0.13–0.28 with
#: the factor); applied, the wheel NIS comes to 1.02 / 0.73 / 0.97 / 0.37 (from 0.29 /
#: 0.22 / 0.18 / 0.16) but the Kalman RMS grows on three of them (v003 24.37 -> 24.70,
#: v004 8.47 -> 8.90, v005 18.32 -> 19.74 N m; the smoother's on v005 14.20 -> 15.61),
#: because the wheel-speed error is not white (tone ring, pulse count: ``whiteness``
#: 0.3–0.45) and a white σ that small trusts it as if it were.
#: The process-noise terms are identified and reported too, but not applied: measured
#: on the same fleet written as MF4 with its bus instants (all 8 vehicles, integration
#: of 2026-12-25), applying them made the Kalman filter worse where it was already
#: behind forward (v006 24.4 -> 30.8 N m, its smoother 20.0 -> 25.1; v005's smoother
#: 10.5 -> 11.5) and changed the others by under 2 %: the innovations the fit explains
#: are dominated by the mode switches the model does not follow (its whiteness), so
#: the best white description of them is not the plant's noise.
_PROCESS_NOT_APPLIED = ("identified, not applied: the innovations are dominated by mode "
                        "switches the model does not follow (see the fit's whiteness), "
                        "and applied it made the Kalman estimate worse on the development "
                        "fleet (docs: noise identification)")
NOT_APPLIED = {
    "wheel_speed_std": "identified as white noise, not applied: the wheel speed's "
                       "error is not white (see the fit's whiteness), and its white σ "
                       "makes the Kalman estimate worse (docs: noise identification)",
    **{k: _PROCESS_NOT_APPLIED for k in ("engine_torque_noise", "motor_torque_noise",
                                          "wheel_torque_noise", "engine_error_std",
                                          "road_load_std")},
}
#: A term ALS finds at its positivity bound (θ = 0) is set to its upper bound
#: ``√(θ + 2σ_θ)``, but not below this fraction of the prior: a noise term of exactly
#: zero would let the filter lock a state the data never move.
ZERO_FLOOR = 1e-3
#: Shortest grid step [s]: where the slowest measured speed is new at every sample
#: (a 1 kHz log), the stationary filter takes every k-th sample (the model lifted to
#: k samples), so that the lags span ``LAG_TIME`` and the loop stays short.
MIN_STEP = 0.01
#: Innovations taken from one log at most (spans in log order; ~100 s at a 20 ms
#: grid): the jackknife's standard errors are a few % by then, and a long 1 kHz log
#: would otherwise cost minutes of stationary filtering.
MAX_INNOVATIONS = 5000 * 3
#: Below this engine speed [rad/s] anywhere in a span with the engine clutch open, the
#: engine is off or stopping: its speed is left out of that span's innovations.
ENGINE_RUNNING = 50.0


def _lift(F: np.ndarray, G: np.ndarray, Q: np.ndarray, P: int):
    """F^P, Σ_{j<P} F^j Q F^jᵀ and the input weights ``F^(P−1−j) G`` (P, 9, 3)."""
    n = F.shape[0]
    A, Qg = np.eye(n), np.zeros_like(Q)
    W = np.empty((P, n, G.shape[1]))
    for j in range(P):
        Qg = F @ Qg @ F.T + Q
        W[P - 1 - j] = A @ G
        A = F @ A
    return A, Qg, W


def _system(key, params, tu, dt, sigma, P, chans, zero, weights):
    """The ALS system of one mode key lifted to ``P`` samples, measuring ``chans``:
    (AlsSystem, input weights, A L, the states kept)."""
    from dataclasses import replace

    from clutchcal.calibration.noise_als import AlsSystem, steady_gain
    from clutchcal.estimators.kalman.model import build_mode

    mo = build_mode(key, params, replace(tu, **zero), dt, sigma)
    # the states the measured ones depend on (others, e.g. a stopped engine's with the
    # clutch open, leave the innovations alone and would make the filter undetectable)
    keep = set(np.flatnonzero(np.any(mo.H[list(chans)] != 0, axis=0)).tolist())
    while True:
        more = keep | set(np.flatnonzero(np.any(mo.F[sorted(keep)] != 0, axis=0)).tolist())
        if more == keep:
            break
        keep = more
    ix = np.array(sorted(keep))
    sub = np.ix_(ix, ix)
    F, G = mo.F[sub], mo.G[ix]
    H = mo.H[list(chans)][:, ix]
    A, Q0, W = _lift(F, G, mo.Q[sub], P)
    Qs = []
    for wgt in weights:
        t = build_mode(key, params, replace(tu, **{**zero, **{
            k: np.sqrt(v) for k, v in wgt.items()}}), dt, sigma)
        Qs.append(_lift(F, G, t.Q[sub], P)[1] - Q0)
    p = len(chans)
    Qs += [np.zeros_like(Q0)] * 3
    Rs = [np.zeros((p, p))] * len(weights) + [
        np.diag([1.0 if c == j else 0.0 for c in chans]) for j in range(3)]
    Qp = _lift(F, G, build_mode(key, params, tu, dt, sigma).Q[sub], P)[1]
    L = steady_gain(A, H, Qp, np.diag(sigma[list(chans)] ** 2))
    return (AlsSystem(A, H, L, Q0, np.zeros((p, p)), np.array(Qs), np.array(Rs),
                      tuple(chans)), W, A @ L, ix)


def kalman_innovation_spans(log: Log, params, *, torque_constant: float | None = None,
                            tuning=None):
    """The spans of ``log`` in one gear, coupled, as ALS systems and blocks.

    On each span of one mode key (engine clutch locked or open, not slipping; one gear
    coupled; no brake, ABS, TCS or wheel slip) at least ``BURN_IN + MIN_SPAN`` long
    (with the clutch open and the engine below ``ENGINE_RUNNING``, without the engine
    speed), the model of
    :func:`clutchcal.estimators.kalman.model.build_mode` is lifted to the update
    period ``P`` of the slowest measured speed (the grid: its new samples, split where
    they are not ``P`` apart), and a stationary Kalman filter with the prior noise
    (``tuning``, default ``params.kalman``; the σ of one measurement as the filter
    estimates it, :func:`~clutchcal.estimators.kalman.model.noise_levels`) runs over
    the grid from the driveline filter's own state at the span's start; its
    innovations after ``BURN_IN`` are the blocks.

    Returns
    -------
    systems : list of :class:`~clutchcal.calibration.noise_als.AlsSystem` (one per
        mode key), blocks : list of ``InnovationBlock``, meta : dict (``step`` [s] of
        the grid, ``prior`` noise values, ``windows``)
    """
    from clutchcal.calibration.noise_als import InnovationBlock
    from clutchcal.estimators.kalman.filtering import kalman_estimate
    from clutchcal.estimators.kalman.model import (
        COUPLED,
        MEASUREMENTS,
        measurement_masks,
        noise_levels,
        prepare,
    )
    from clutchcal.signals import CLUTCH_LOCKED, CLUTCH_SLIPPING

    tu = tuning or params.kalman
    masks = measurement_masks(log)
    noise = noise_levels(log, tu, masks)
    sigma = np.array([noise[k] for k in MEASUREMENTS])
    kr = kalman_estimate(log, params, torque_constant=torque_constant, tuning=tu,
                         smooth=False, keep_states=True)
    X = kr.states
    zero = {k: 0.0 for grp in PROCESS_TERMS for k in grp}
    weights = []          # per process term: {key: share of the prior's square}
    for grp in PROCESS_TERMS:
        tot = sum(getattr(tu, k) ** 2 for k in grp)
        weights.append({k: (getattr(tu, k) ** 2 / tot if tot > 0 else 1.0 / len(grp))
                        for k in grp})
    systems, blocks, index, windows = [], [], {}, []
    steps = []
    used = 0
    for a, b in log.segments:
        if b - a < 10:
            continue
        md = prepare(log, params, torque_constant=kr.torque_constant, tuning=tu,
                     segment=(a, b), noise=noise, masks=masks)
        periods = md.meta["periods"]
        ch = int(np.argmax([periods[k] for k in MEASUREMENTS]))
        P = int(periods[MEASUREMENTS[ch]])
        dt = md.dt
        thin = 1
        if P == 1:     # every sample new (a fast bus, or no bus times): a coarser grid
            thin = P = max(1, round(MIN_STEP / dt))
        burn = int(np.ceil(BURN_IN / (P * dt)))
        need = burn + int(np.ceil(MIN_SPAN / (P * dt)))
        grid_new = (md.mask >> ch) & 1
        edges = md.meta["runs"]
        for r0, r1 in itertools.pairwise(edges):
            mi = int(md.mode[r0])
            key = md.modes[mi].key
            ec, _, kind, deg = key
            if ec == CLUTCH_SLIPPING or kind != COUPLED or deg or (r1 - r0) * dt < (
                    BURN_IN + MIN_SPAN):
                continue
            chans = (0, 1, 2) if ec == CLUTCH_LOCKED or np.min(
                md.y[r0:r1, 0]) > ENGINE_RUNNING else (1, 2)
            idx = r0 + np.flatnonzero(grid_new[r0:r1])[::thin]
            idx = idx[idx + P < r1]
            if idx.size < need:
                continue
            cut = np.flatnonzero(np.diff(idx) != P) + 1
            for piece in np.split(idx, cut):
                if piece.size < need or used >= MAX_INNOVATIONS:
                    continue
                sk = (key, P, chans)
                if sk not in index:
                    try:
                        built = _system(key, params, tu, dt, sigma, P, chans, zero,
                                        weights)
                    except (np.linalg.LinAlgError, ValueError):
                        built = None      # no stationary filter of this mode: unused
                    index[sk] = len(systems) if built is not None else -1
                    if built is not None:
                        systems.append(built)
                s = index[sk]
                if s < 0:
                    continue
                used += piece.size - burn
                sys_, W, AL, ix = systems[s]
                y = md.y[piece][:, chans]
                # inputs over each grid step: Σ_j F^(P−1−j) G u_(s+j)
                uu = md.u[piece[:, None] + np.arange(P)[None, :]]      # (m, P, 3)
                gam = np.einsum("pij,mpj->mi", W, uu)
                x = X[a + piece[0], ix].copy()
                e = np.empty((piece.size, len(chans)))
                Ab, H = sys_.A, sys_.C
                for i in range(piece.size):
                    e[i] = y[i] - H @ x
                    x = Ab @ x + AL @ e[i] + gam[i]
                m = int(np.ceil(MIN_SPAN / (P * dt)))
                for c0 in range(burn, piece.size - m + 1, m):
                    c1 = piece.size if c0 + 2 * m > piece.size else c0 + m
                    blocks.append(InnovationBlock(s, e[c0:c1]))
                    windows.append(Window(log.source, float(log.time[a + piece[c0]]),
                                          float(log.time[a + piece[c1 - 1]]), c1 - c0))
                steps.append(P * dt)
    return ([s[0] for s in systems], blocks,
            {"step": float(np.median(steps)) if steps else float("nan"),
             "prior": {**{k: float(getattr(tu, k)) for g in PROCESS_TERMS for k in g},
                       **{MEASUREMENT_TERMS[j]: float(sigma[j]) for j in range(3)}},
             "weights": weights, "windows": windows})


def kalman_noise(logs: Sequence[Log], params, *, torque_constant: float | None = None,
                 tuning=None) -> dict[str, FitResult]:
    """The Kalman filter's process and measurement noise keys identified by ALS.

    The innovations of :func:`kalman_innovation_spans` of every log, their
    autocovariance over ``LAG_TIME`` solved for the terms of :data:`PROCESS_TERMS` and
    :data:`MEASUREMENT_TERMS` (:func:`clutchcal.calibration.noise_als.als_solve`).
    ``params`` should be the vehicle as calibrated (the identified shaft, J_v, road
    load and wheel-speed timing applied): the noise is what the model leaves.

    Returns
    -------
    dict ``[kalman]`` key -> FitResult
        ``value`` the key [its unit], ``stderr`` the jackknife's (delta method from
        the squared term θ). A term whose relative standard error exceeds
        :data:`~clutchcal.calibration.result.MAX_RELATIVE_STDERR` is not
        identifiable (:attr:`FitResult.identifiable`): its prior stays (moving it to
        the nearer end of θ ± 2σ_θ instead was measured: v005 of fleet seed 1100,
        its engine and motor torque noise 4 -> 0.135, the Kalman RMS on drive 2
        18.3 -> 31.3 N m). A process term at its positivity bound (θ = 0: the logs
        show none of it beyond the others) is its 2σ upper bound ``√(2 σ_θ)``
        (``extra`` ``upper_bound`` 1, ``stderr`` nan; floored at ``ZERO_FLOOR`` times
        the prior, never above the prior); a speed's σ at its bound is not
        identified (the log's own σ stays). ``success`` False with fewer than 3
        blocks (no standard error: prior kept). ``extra``: ``theta`` (the
        squared term), ``theta_stderr``, ``prior``, ``upper_bound``, ``lags``, ``step`` [s], ``blocks``,
        ``condition``, ``residual``, ``whiteness_<speed>``
        (:attr:`~clutchcal.calibration.noise_als.AlsResult.whiteness`).

    Logs without the Kalman filter's signals are left out.

    Raises
    ------
    CalibrationError
        If no log has a coupled span long enough.
    """
    from clutchcal.calibration.noise_als import als_solve

    systems, blocks, windows = [], [], []
    meta = None
    from clutchcal.estimators.kalman.model import REQUIRED_SIGNALS

    for lg in logs:
        if any(n not in lg for n in REQUIRED_SIGNALS) or len(lg) < 20:
            continue
        s, b, m = kalman_innovation_spans(lg, params, torque_constant=torque_constant,
                                          tuning=tuning)
        off = len(systems)
        systems += s
        blocks += [type(x)(x.system + off, x.e) for x in b]
        windows += m["windows"]
        if b and (meta is None or not np.isfinite(meta["step"])):
            meta = m
    if not blocks:
        raise CalibrationError(
            f"no span of {BURN_IN + MIN_SPAN:g} s in one gear, coupled, with the engine "
            "clutch locked or open (no brake, ABS, TCS), in a log with the Kalman "
            "filter's signals: Kalman noise not identified")
    lags = int(np.clip(round(LAG_TIME / meta["step"]), 6, 40))
    try:
        res = als_solve(systems, blocks, lags)
    except (ValueError, np.linalg.LinAlgError) as e:
        raise CalibrationError(f"Kalman noise not identified: {e}") from None
    units = {"engine_torque_noise": "N m s^0.5", "motor_torque_noise": "N m s^0.5",
             "wheel_torque_noise": "N m s^0.5", "engine_error_std": "N m",
             "road_load_std": "N m"}
    out: dict[str, FitResult] = {}
    terms = [(grp, meta["weights"][i]) for i, grp in enumerate(PROCESS_TERMS)] + [
        ((k,), {k: 1.0}) for k in MEASUREMENT_TERMS]
    n = res.n_innovations
    for i, (grp, wgt) in enumerate(terms):
        th, se_th = float(res.theta[i]), float(res.stderr[i])
        for k in grp:
            prior = meta["prior"][k]
            shared = f" (with {', '.join(g for g in grp if g != k)}: their squares' " \
                     "sum, split in the prior's ratio)" if len(grp) > 1 else ""
            bound = th <= 0 and np.isfinite(se_th)
            if bound and k in MEASUREMENT_TERMS:
                v, se, ok = float("nan"), float("nan"), False
                msg = ("ALS: at its positivity bound (the innovations need no white "
                       "noise of this speed beyond the process noise): the log's own σ "
                       f"(quantization and white noise of its new samples) kept, "
                       f"{prior:.4g}")
            elif bound:    # ≈ 0: its 2σ upper bound, unless the prior is below it
                ub = float(np.sqrt(2.0 * se_th * wgt[k]))
                v, se = min(prior, max(ub, ZERO_FLOOR * prior)), float("nan")
                ok = True
                msg = (f"ALS: at its positivity bound, ≤ {ub:.3g} (θ + 2σ){shared}: "
                       + (f"set to {v:.3g}" if v < prior else "the prior "
                          f"{prior:.4g} is below that bound: kept") + f"; prior {prior:.4g}")
            else:
                v = float(np.sqrt(th * wgt[k]))
                se = 0.5 * se_th * np.sqrt(wgt[k]) / max(np.sqrt(th), 1e-300)
                ok = bool(np.isfinite(v) and np.isfinite(se))
                msg = (f"ALS: {v:.4g} ± {se:.2g}{shared}; prior {prior:.4g}" if ok else
                       f"ALS: {v:.4g} from {res.blocks} innovation block(s), too few "
                       "for a standard error (3 needed): prior kept")
            out[k] = FitResult(
                name=k, value=v if ok else float("nan"), stderr=se, unit=units.get(
                    k, "rad/s"), bounds=(0.0, float("inf")), success=ok, message=msg,
                nfev=1, residual_rms=res.residual, r_squared=float("nan"), n_samples=n,
                n_effective=float(n), windows=tuple(windows),
                computed_from=("engine_speed", "motor_speed", "wheel_speed",
                               "engine_torque_nominal", "motor_torque", "[kalman]"),
                extra={"theta": th, "theta_stderr": se_th, "prior": prior,
                       "upper_bound": int(bound and ok),
                       "lags": lags, "step": meta["step"], "blocks": res.blocks,
                       "condition": res.condition, "residual": res.residual,
                       **{f"whiteness_{MEASURED[c]}": w
                          for c, w in (res.whiteness or {}).items()}})
    return out
