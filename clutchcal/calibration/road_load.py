"""Vehicle equivalent inertia J_v and road load (eq. 6, 13), grade as a nuisance.

With the engine clutch open and one gear locked (ratio ``R = i_t i_f``), the motor
drives transmission and vehicle together; summing eq. (10)–(13) over both sides of the
drive shafts, their torque cancels:

    R T_m = J_t ω̇_t + J_v ω̇_w + r_w (K_rr m g cos γ + m g sin γ + ½ ρ C_dA v²)

With both sides through one zero-phase low-pass (:data:`CUTOFF_HZ`, which also
averages the wheel speed's quantization away), the transmission side's acceleration
from the motor speed and the vehicle's from the wheel speed (held-free, shifted back
by its latency; not ω̇_t, which leads it by the twist's θ̈ in every tip-in):

    R T_m − J_t ω̇_t = J_v ω̇_w + C_dA (½ ρ r_w³ ω_w²) + c_w                (fit)

``J_t = (J_m + J_e,k) R²`` is the parameter file's transmission side (gear on shaft
k), so the ``J_v`` found is the one that closes the estimator's own balance. The grade
γ and the wind are unknown: each window ``w`` gets its own constant
``c_w = r_w m g (K_rr + sin γ_w)`` (windows at most ``max_window`` long, so a grade
that varies slowly is constant within one), and, in the J_v fit, its own linear drift
(a slowly varying offset: the road's grade and the wind changing within the window). J_v is then identified from the torque
changing *within* windows (tip-ins, tip-outs, regenerative coasting steps), in a first
fit with the parameter file's C_dA (drag changes little within a window; a free C_dA
there picks up any wind gust and passes it to J_v); then C_dA from the speed changing
within the windows, J_v given, and K_rr from the constants, assuming the road is
level on most of the windows: ``K_rr`` is the duration-weighted median of
``c_w / (r_w m g)``. A headwind gust during a tip-in is a load the model cannot tell
from inertia; windows whose own J_v disagree beyond their errors inflate the standard
error (Birge ratio, :func:`_birge`); with three or more such windows the most deviant
is set aside while they disagree (:data:`MAX_BIRGE`), with two the J_v is then not
identifiable rather than wrong. Samples with a brake, ABS or TCS active are left out (friction
brake torque and wheel spin are not in the balance).

What the logs do not determine (relative standard error above the limits, or outside
the physical bounds) is reported as not identifiable, with no value.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from clutchcal.calibration.derivative import lowpass
from clutchcal.calibration.in_gear import decimation, gear_spans
from clutchcal.calibration.lsq import linear_fit
from clutchcal.calibration.result import FitResult, Window
from clutchcal.calibration.sensor_timing import held_free, update_grid
from clutchcal.calibration.windows import clutch_state
from clutchcal.errors import CalibrationError
from clutchcal.params import G, Params
from clutchcal.signals import CLUTCH_OPEN, Log

#: Low-pass cutoff of the balance [Hz], below drive-shaft modes.
CUTOFF_HZ = 1.0
#: Physical bounds.
INERTIA_BOUNDS = (10.0, 2000.0)
ROLLING_BOUNDS = (0.0, 0.05)
DRAG_BOUNDS = (0.0, 3.0)
#: Largest relative standard errors for J_v and C_dA to count as identified [-].
MAX_INERTIA_RSE = 0.05
MAX_DRAG_RSE = 0.3
#: Birge ratio above which the most deviant of three or more windows is set aside [-].
MAX_BIRGE = 2.0
#: Fewest windows for K_rr (the median of per-window constants) and C_d·A [-].
MIN_ROLLING_WINDOWS = 3

NEEDS = ("motor_speed", "wheel_speed", "motor_torque", "gear")
_EXCLUDE_FLAGS = ("brake_active", "abs_active", "tcs_active")


def _shaft_inertia(params: Params, gear: int) -> float:
    """J_t = (J_m + J_e,k) R² of the parameter file, at the transmission output."""
    d = params.driveline
    je = d.input_inertia[0] if gear % 2 == 1 else d.input_inertia[1]
    return (d.motor_inertia + je) * d.total_ratio(gear) ** 2


def _windows(lg: Log, params: Params, *, cutoff_hz: float, min_span: float,
             max_window: float, edge_s: float, latency: float = 0.0):
    """Per window of ``lg``: time, ω̇_w, ½ρ r_w³ ω_w², R T_m − J_t ω̇_t (low-passed,
    the filter's edges cut; the wheel speed held-free and shifted back by its
    ``latency`` behind the motor speed)."""
    if not all(n in lg for n in NEEDS):
        return
    veh = params.vehicle
    r, rho = veh.wheel_radius, veh.air_density
    fs = 1.0 / lg.dt
    k = int(np.ceil(edge_s * fs))
    state, _ = clutch_state(lg)
    ok = state == CLUTCH_OPEN
    for flag in _EXCLUDE_FLAGS:
        if flag in lg:
            ok &= lg[flag] < 0.5
    gm = update_grid(lg, "motor_speed")[:2]
    gw = update_grid(lg, "wheel_speed")[:2]
    t = lg.time
    for sp in gear_spans(lg, params, mask=ok, min_duration=min_span + 2 * edge_s):
        n_split = max(1, int(np.ceil((t[sp.i1 - 1] - t[sp.i0]) / max_window)))
        bounds = np.linspace(sp.i0, sp.i1, n_split + 1).astype(int)
        for i0, i1 in zip(bounds[:-1], bounds[1:]):
            if i1 - i0 < 2 * k + 10:
                continue
            tt = t[i0:i1]
            wt = lowpass(held_free(t, lg["motor_speed"], i0, i1, gm) / sp.ratio, fs,
                         cutoff_hz=cutoff_hz)
            ww = held_free(t, lg["wheel_speed"], i0, i1, gw)
            ww = lowpass(np.interp(tt + latency, tt, ww), fs, cutoff_hz=cutoff_hz)
            acc_w = np.gradient(ww, tt)
            y = lowpass(sp.ratio * lg["motor_torque"][i0:i1], fs, cutoff_hz=cutoff_hz)
            y = y - _shaft_inertia(params, sp.gear) * np.gradient(wt, tt)
            drag = 0.5 * rho * r ** 3 * ww * np.abs(ww)
            sl = slice(k, tt.size - k, decimation(fs, 5.0 * cutoff_hz))   # low-passed
            yield tt[sl], acc_w[sl], drag[sl], y[sl]


def road_load_trace(log: Log, params: Params, inertia: FitResult, drag: FitResult, *,
                    cutoff_hz: float = CUTOFF_HZ, min_span: float = 2.0,
                    max_window: float = 15.0, edge_s: float = 0.8, latency: float = 0.0
                    ) -> dict[str, np.ndarray] | None:
    """The window of ``log`` where the drive torque varies most, measured
    ``R T_m − J_t ω̇_t`` against the fitted ``J_v ω̇ + C_dA ½ρ r³ ω² + c`` [N m] (its
    constant ``c`` the window's mean residual); None without a window."""
    if not inertia.success:
        return None
    best = None
    for tt, acc, dr, y in _windows(log, params, cutoff_hz=cutoff_hz, min_span=min_span,
                                   max_window=max_window, edge_s=edge_s, latency=latency):
        spread = float(np.ptp(y))
        if best is None or spread > best[0]:
            best = (spread, tt, acc, dr, y)
    if best is None:
        return None
    _, tt, acc, dr, y = best
    model = inertia.value * acc + (drag.value if drag.success else 0.0) * dr
    return {"time": tt, "measured": y, "model": model + float(np.mean(y - model))}


def _window_estimates(blocks, lags, jv: float, cda: float, *, max_rse: float = 0.2
                      ) -> list[tuple[int, float, float]]:
    """``(window, J_v, stderr)`` of each window that determines J_v on its own to
    ``max_rse`` and where the drive torque swings by at least a quarter of the largest
    swing (10 N m at least); elsewhere a window's J_v is its unmodelled load's."""
    est = []
    swing = [float(np.ptp(y)) for _, _, y in blocks]
    for j, ((acc, drag, y), L, sw) in enumerate(zip(blocks, lags, swing)):
        if sw < max(0.25 * max(swing), 10.0):
            continue
        X = np.column_stack([acc, np.ones_like(acc), np.linspace(-1.0, 1.0, acc.size)])
        try:
            f = linear_fit([(X, y - cda * drag)], hac_lags=int(L), intercept_column=1)
        except np.linalg.LinAlgError:
            continue
        v, se = float(f.coef[0]), float(f.stderr[0])
        if np.isfinite(se) and se > 0 and abs(se / jv) <= max_rse:
            est.append((j, v, se))
    return est


def _birge(est: list[tuple[int, float, float]], jv: float) -> tuple[float, float]:
    """Birge ratio ``sqrt(χ²/dof)`` of the window estimates about ``jv`` and the
    standard error they give the mean (the weighted mean's, at least the scatter/√n),
    times that ratio; (1, 0) for fewer than two windows."""
    if len(est) < 2:
        return 1.0, 0.0
    _, v, se = (np.array(c) for c in zip(*est))
    birge = float(np.sqrt(np.sum(((v - jv) / se) ** 2) / (len(est) - 1)))
    mean_se = max(float(1.0 / np.sqrt(np.sum(se ** -2.0))),
                  float(np.std(v, ddof=1)) / np.sqrt(v.size) / birge)
    return birge, birge * mean_se


def _inertia_fit(blocks, lags, cda: float, exclude: set[int]):
    """J_v over the windows not in ``exclude``, each with its own constant and linear
    drift; drag from ``cda``. (Excluded windows are left out whole: their unexplained
    residual would otherwise enter the white-noise floor of J_v's standard error.)"""
    keep = [j for j in range(len(blocks)) if j not in exclude] or list(range(len(blocks)))
    nw = len(keep)
    mats = []
    for i, j in enumerate(keep):
        acc, drag, y = blocks[j]
        X = np.zeros((y.size, 1 + 2 * nw))
        X[:, 0], X[:, 1 + i] = acc, 1.0
        X[:, 1 + nw + i] = np.linspace(-1.0, 1.0, y.size)   # the load's slow drift
        mats.append((X, y - cda * drag))
    return linear_fit(mats, hac_lags=[lags[j] for j in keep], intercept_column=1)


def fit_road_load(logs: Sequence[Log], params: Params, *, latency: float = 0.0,
                  cutoff_hz: float = CUTOFF_HZ, min_span: float = 2.0,
                  max_window: float = 15.0, edge_s: float = 0.8, hac_lag_s: float = 1.0
                  ) -> tuple[FitResult, FitResult, FitResult]:
    """Fit J_v, K_rr and C_dA over the in-gear, engine-clutch-open spans.

    Parameters
    ----------
    logs
        Logs with ``motor_speed``, ``wheel_speed``, ``motor_torque`` and ``gear`` (the
        clutch states and brake/ABS/TCS flags where logged).
    params
        Gear ratios, J_m, J_e (the transmission side), m, r_w, ρ.
    latency
        Wheel speed's latency behind the motor speed [s].
    cutoff_hz
        Zero-phase low-pass of both sides [Hz].
    min_span
        Shortest window used [s] (before the edges are cut).
    max_window
        Longest window with one grade constant [s]; longer spans are split.
    edge_s
        Time cut at both ends of a window after filtering [s].
    hac_lag_s
        Bandwidth of the autocorrelation-consistent standard errors [s].

    Returns
    -------
    (equivalent_inertia, rolling_resistance, drag_area) : three FitResult
        Each ``success`` False with a "not identifiable" message and a NaN value when
        the logs do not determine it.

    Raises
    ------
    CalibrationError
        If no log has the signals or a usable window.
    """
    veh = params.vehicle
    r, m = veh.wheel_radius, veh.mass
    blocks, lags, windows, weights = [], [], [], []
    for lg in logs:
        for tt, acc, drag, y in _windows(lg, params, cutoff_hz=cutoff_hz, min_span=min_span,
                                         max_window=max_window, edge_s=edge_s,
                                         latency=latency):
            blocks.append((acc, drag, y))
            lags.append(max(1, int(round(hac_lag_s / float(np.median(np.diff(tt)))))))
            windows.append(Window(lg.source, float(tt[0]), float(tt[-1]), int(tt.size)))
            weights.append(float(tt[-1] - tt[0]))
    if not blocks:
        raise CalibrationError(
            "no window with the engine clutch open, a gear locked and no brake: vehicle "
            "inertia and road load not identifiable",
            hint="needs motor-only driving with the torque changing (motor_torque, "
            "motor_speed, wheel_speed, gear)")
    nw = len(blocks)
    cda0 = veh.drag_area          # stage 1: J_v, with the parameter file's drag
    fit1 = _inertia_fit(blocks, lags, cda0, set())
    jv = float(fit1.coef[0])
    est = _window_estimates(blocks, lags, jv, cda0)
    n_inf, dropped = len(est), []
    # only windows where the drive torque swings inform J_v (elsewhere the acceleration
    # follows the loads the model lacks); the others keep their constants for K_rr
    quiet = set(range(len(blocks))) - {e[0] for e in est} if est else set()
    if quiet:
        fit1 = _inertia_fit(blocks, lags, cda0, quiet)
        jv = float(fit1.coef[0])
    # a window that disagrees with the others beyond their errors (a headwind gust in
    # its tip-in) is set aside while three or more remain and they still disagree
    while len(est) >= 3 and _birge(est, jv)[0] > MAX_BIRGE:
        v = np.array([e[1] for e in est])
        worst = int(np.argmax(np.abs(v - np.median(v)) / np.array([e[2] for e in est])))
        dropped.append(est.pop(worst)[0])
        fit1 = _inertia_fit(blocks, lags, cda0, quiet | set(dropped))
        jv = float(fit1.coef[0])
    birge, spread_se = _birge(est, jv)
    jv_se = max(float(fit1.stderr[0]), spread_se)
    mats = []                     # stage 2: drag and the windows' constants, J_v given
    for j, (acc, drag, y) in enumerate(blocks):
        X = np.zeros((y.size, 1 + nw))
        X[:, 0], X[:, 1 + j] = drag, 1.0
        mats.append((X, y - jv * acc))
    fit = linear_fit(mats, hac_lags=lags, intercept_column=1)
    cda, cda_se = float(fit.coef[0]), float(fit.stderr[0])
    krr_w = fit.coef[1:] / (r * m * G)
    krr_se_w = fit.stderr[1:] / (r * m * G)
    w = np.asarray(weights)
    order = np.argsort(krr_w)
    cum = np.cumsum(w[order]) / w.sum()
    krr = float(krr_w[order][np.searchsorted(cum, 0.5)])
    # the median's spread: the windows' scatter (grade) and their own errors
    mad = float(np.median(np.abs(krr_w - krr))) * 1.4826
    krr_se = float(np.sqrt((1.2533 * mad) ** 2 / nw + np.median(krr_se_w) ** 2 / nw))
    common = dict(nfev=1, residual_rms=fit.residual_rms, r_squared=fit.r_squared,
                  n_samples=fit.n, windows=tuple(windows))
    src = (*NEEDS, "engine clutch state", "brake/ABS/TCS flags",
           "params: gear ratios, J_m, J_e, r_w, rho")

    def result(name, value, se, unit, bounds, rse_max, label, n_eff, extra=None,
               ok_extra=True, why=""):
        reasons = []
        if not ok_extra:
            reasons.append(why)
        elif not (np.isfinite(value) and value != 0 and abs(se / value) <= rse_max):
            reasons.append(f"{label} = {value:.4g} ± {se:.2g} is not determined to "
                           f"{rse_max:.0%}")
        elif not bounds[0] <= value <= bounds[1]:
            reasons.append(f"{label} = {value:.4g} is outside {bounds}")
        ok = not reasons
        msg = (f"{label} = {value:.5g} ± {se:.2g} {unit} from {nw} window(s)" if ok
               else "not identifiable: " + "; ".join(reasons))
        return FitResult(name=name, value=value if ok else float("nan"), stderr=se,
                         unit=unit, bounds=bounds, success=ok, message=msg,
                         n_effective=float(n_eff), computed_from=src,
                         extra=extra or {}, **common)

    inertia = result("equivalent_inertia", jv, jv_se, "kg m^2", INERTIA_BOUNDS,
                     MAX_INERTIA_RSE, "J_v", fit1.n_effective[0],
                     extra={"cutoff_hz": float(cutoff_hz), "windows_used": nw,
                            "informative_windows": n_inf, "set_aside_windows": len(dropped),
                            "birge_ratio": birge})
    drag = result("drag_area", cda, cda_se, "m^2", DRAG_BOUNDS, MAX_DRAG_RSE, "C_d·A",
                  fit.n_effective[0], ok_extra=nw >= MIN_ROLLING_WINDOWS,
                  why=f"{nw} window(s), fewer than {MIN_ROLLING_WINDOWS}: within one "
                  "window a grade or wind change looks like drag")
    rolling = result("rolling_resistance", krr, krr_se, "-", ROLLING_BOUNDS, 0.5, "K_rr",
                     nw, extra={"window_spread": mad, "assumes": "level road on most "
                                "windows (median of per-window constants)"},
                     ok_extra=nw >= MIN_ROLLING_WINDOWS,
                     why=f"{nw} window(s), fewer than {MIN_ROLLING_WINDOWS}: the grade "
                     "cannot be told from rolling resistance")
    return inertia, rolling, drag
