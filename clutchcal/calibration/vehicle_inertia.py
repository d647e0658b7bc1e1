"""Vehicle equivalent inertia J_v and road load (eq. 6, 13), grade as a nuisance.

With one gear locked (ratio ``R = i_t i_f``), the gearbox's input torque ``T_in``
drives transmission and vehicle together; summing eq. (10)–(13) over both sides of the
drive shafts, their torque cancels:

    R T_in = J_t ω̇_t + J_v ω̇_w + r_w (K_rr m g cos γ + m g sin γ + ½ ρ C_dA v²)

``T_in`` is the motor's torque with the engine clutch open; where the log has the
flywheel torque sensor (a calibration vehicle's, the one J_s is calibrated with) it is
``T_m + T_ec``, the engine clutch's torque measured (:func:`drive_torque`), and every
in-gear span enters whatever the engine clutch does: the accelerations in gear with
the engine on, not only the motor-only ones. Every term through one zero-phase
low-pass (``[identify] road_load_cutoff``, which also averages the wheel speed's quantization
away), each derivative taken before the filter so that the relation holds to the
span's edges; the transmission side's acceleration from the motor speed and the
vehicle's from the vehicle (body) speed ``vehicle_speed`` over r_w where it is
logged, else from the wheel speed (held-free between their bus deliveries, shifted
back by the wheel speed's latency; not ω̇_t, which leads it by the twist's θ̈ in every
tip-in). The body's speed is the undriven wheels' (the ESC's vehicle speed): a driven
tyre slips in proportion to its force (κ ≈ F / C_κ, transient over its relaxation
length), so in a tip-in the driven wheel accelerates ahead of the body and ω̇_w
over-reads the acceleration that J_v takes. On the development fleet (seed 1100, 8
vehicles) the J_v of the wheel speed came out 20–36 % low and was refused on every
one; the body's speed gives J_v within −2.0 … +1.3 % on the 5 it identifies. The
body's speed is taken with the wheel speed's latency (an ESC sends both; on the
simulator they share one message): its own latency, fitted as the wheel speed's is,
reads the tyre's slip transient as delay (+15 … +50 ms on 5 fleet vehicles whose
wheel-speed latency is within 0.5 ms):

    R T_in − J_t ω̇_t = J_v ω̇_w + C_dA (½ ρ r_w³ ω_w²) + c(x)               (fit)

``J_t = (J_m + J_e,k) R²`` is the parameter file's transmission side (gear on shaft
k), so the ``J_v`` found is the one that closes the estimator's own balance. The grade
γ and the wind are unknown: ``c(x) = r_w m g (K_rr cos γ + sin γ)`` is a function of
the position ``x`` (:mod:`clutchcal.calibration.grade`: piecewise linear over the
distance travelled, shared by all windows that pass a place), fitted with J_v and
the parameter file's C_dA (a free C_dA picks up the wind's gusts and passes them to
J_v). J_v is thus determined by the acceleration changing at one place — tip-ins,
tip-outs, shifts — over the windows where the drive torque swings
(:data:`MIN_SWING_SHARE`); its standard error is the autocorrelation-consistent one,
the jackknife over windows is reported beside it. Then C_dA from the speed changing
within the windows (at most ``max_window`` long), J_v given, each window with its own
constant ``c_w``, and K_rr from the constants, assuming the road is level on most of
the windows: ``K_rr`` is the duration-weighted median of ``c_w / (r_w m g)``. Samples
with a brake, ABS or TCS active are left out (friction brake torque and wheel spin are
not in the balance).

What the logs do not determine (relative standard error above the limits, or outside
the physical bounds) is reported as not identifiable, with no value.

Without the flywheel torque sensor, every torque in the balance is the inverter's
reported motor torque: a scale error ``s`` of it (±5 % on the fleet) scales the J_v
found by the same ``s``, and no speed can tell them apart (the speeds see only torque
over inertia). The J_v identified is then the one that closes the estimators' balance
with that motor torque; the fit's ``extra`` says which torque it is in
(``torque_reference``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from clutchcal.calibration.zero_phase import lowpass
from clutchcal.calibration.grade import KNOT_SPACING, hat_basis, inertia_fit
from clutchcal.calibration.in_gear import decimation, gear_spans
from clutchcal.least_squares import linear_fit
from clutchcal.calibration.result import FitResult, Window
from clutchcal.calibration.sensor_timing import delivery_grid, held_free
from clutchcal.calibration.windows import clutch_state_origin
from clutchcal.errors import CalibrationError
from clutchcal.params import G, Params
from clutchcal.signals import CLUTCH_OPEN, Log

#: Physical bounds.
INERTIA_BOUNDS = (10.0, 2000.0)
ROLLING_BOUNDS = (0.0, 0.05)
DRAG_BOUNDS = (0.0, 3.0)
#: Largest relative standard error for J_v to count as identified [-]: the 3 % the
#: reverse path needs of J_v (issue 12) at 1.5 standard errors.
MAX_INERTIA_RSE = 0.02
#: Windows whose drive torque swings by less than this share of the largest swing
#: carry no information on J_v, only the grade's, and are left out of its fit [-].
MIN_SWING_SHARE = 0.25
#: Largest relative standard error for C_dA to count as identified [-].
MAX_DRAG_RSE = 0.3
#: Fewest windows for K_rr (the median of per-window constants) and C_d·A [-].
MIN_ROLLING_WINDOWS = 3

NEEDS = ("motor_speed", "wheel_speed", "motor_torque", "gear")
#: The vehicle's (body's) speed [m/s], where logged: the undriven wheels' speed, which
#: the driven tyres' slip does not reach.
BODY_SPEED = "vehicle_speed"
#: The flywheel torque sensor: with it, the engine clutch's torque is measured.
TORQUE_SENSOR = ("flywheel_torque_raw", "engine_speed")
_EXCLUDE_FLAGS = ("brake_active", "abs_active", "tcs_active")


def _shaft_inertia(params: Params, gear: int) -> float:
    """J_t = (J_m + J_e,k) R² of the parameter file, at the transmission output."""
    d = params.driveline
    je = d.input_inertia[0] if gear % 2 == 1 else d.input_inertia[1]
    return (d.motor_inertia + je) * d.total_ratio(gear) ** 2


def uses_torque_sensor(lg: Log) -> bool:
    """Whether the balance of ``lg`` adds the engine clutch's torque from the flywheel
    torque sensor (``flywheel_torque_raw`` and ``engine_speed`` logged): then every
    in-gear span enters, whatever the engine clutch does."""
    return all(n in lg for n in TORQUE_SENSOR)


def drive_torque(lg: Log, i0: int, i1: int, sensor_inertia: float | None, *,
                 held: bool = False) -> np.ndarray:
    """Torque into the gearbox's input over ``[i0, i1)`` [N m]: ``T_m``, plus the
    engine clutch's ``T_ec = T_raw − J_s ω̇_e`` (eq. 14's sensor, its inertia J_s
    compensated; ``sensor_inertia`` None counts it 0) where the torque sensor is logged
    (:func:`uses_torque_sensor`). With ``held``, the motor torque is taken held-free
    between its deliveries (:func:`~.sensor_timing.held_free`): a torque held for
    its 10–20 ms bus period is a staircase that lags its own instants by half a
    period, which at the shaft mode's 3–8 Hz is a phase the fit would read as
    stiffness and damping."""
    if held:
        tm = held_free(lg.time, lg["motor_torque"], i0, i1,
                       delivery_grid(lg, "motor_torque"))
    else:
        tm = np.asarray(lg["motor_torque"][i0:i1], dtype=np.float64)
    if not uses_torque_sensor(lg):
        return tm
    tec = np.asarray(lg["flywheel_torque_raw"][i0:i1], dtype=np.float64)
    if sensor_inertia:
        tec = tec - sensor_inertia * np.gradient(
            np.asarray(lg["engine_speed"][i0:i1], dtype=np.float64), lg.time[i0:i1])
    return tm + tec


def distance(lg: Log, wheel_radius: float, grid: tuple[int, int] | None = None
             ) -> np.ndarray:
    """Distance travelled [m] from the log's start: ``r_w ∫ ω_w dt`` of the held-free
    wheel speed (restarting at 0 in each segment of a log with gaps, where the position
    is lost)."""
    if grid is None:
        grid = delivery_grid(lg, "wheel_speed")
    t = lg.time
    out = np.zeros(t.size)
    for a, b in lg.segments or ((0, t.size),):
        w = held_free(t, lg["wheel_speed"], a, b, grid)
        step = 0.5 * (w[1:] + w[:-1]) * np.diff(t[a:b])
        out[a:b] = wheel_radius * np.concatenate([[0.0], np.cumsum(step)])
    return out


def _windows(lg: Log, params: Params, *, cutoff_hz: float, min_span: float,
             max_window: float, edge_s: float, latency: float = 0.0,
             sensor_inertia: float | None = None, knot_spacing: float = KNOT_SPACING):
    """Per window of ``lg``: time, ω̇_w, ½ρ r_w³ ω_w², R T_in − J_t ω̇_t (low-passed,
    the filter's edges cut; the wheel speed held-free and shifted back by its
    ``latency`` behind the motor speed; ``T_in`` of :func:`drive_torque`)."""
    if not all(n in lg for n in NEEDS):
        return
    veh = params.vehicle
    r, rho = veh.wheel_radius, veh.air_density
    fs = 1.0 / lg.dt
    k = int(np.ceil(edge_s * fs))
    if uses_torque_sensor(lg):
        ok = np.ones(lg.time.size, dtype=bool)
    else:
        state, _ = clutch_state_origin(lg, thresholds=params.modes)
        ok = state == CLUTCH_OPEN
    for flag in _EXCLUDE_FLAGS:
        if flag in lg:
            ok &= lg[flag] < 0.5
    gm = delivery_grid(lg, "motor_speed")
    gw = delivery_grid(lg, "wheel_speed")
    body = BODY_SPEED in lg
    gv = delivery_grid(lg, BODY_SPEED) if body else gw
    t = lg.time
    dist = distance(lg, r, gw)
    lg_key = lg.source
    for sp in gear_spans(lg, params, mask=ok, min_duration=min_span + 2 * edge_s):
        # the whole span through one filter, every term of the balance filtered as it
        # is (derivatives before the filter, so that the relation holds to the edges)
        i0, i1 = sp.i0, sp.i1
        tt = t[i0:i1]
        wt = held_free(t, lg["motor_speed"], i0, i1, gm) / sp.ratio
        ww = held_free(t, lg["wheel_speed"], i0, i1, gw)
        ww = np.interp(tt + latency, tt, ww)
        if body:       # the body's speed: no tyre slip in its acceleration
            wv = held_free(t, lg[BODY_SPEED], i0, i1, gv) / r
            ww = np.interp(tt + latency, tt, wv)

        def filt(z):
            return lowpass(z, fs, cutoff_hz=cutoff_hz)

        acc_w = filt(np.gradient(ww, tt))
        y = filt(sp.ratio * drive_torque(lg, i0, i1, sensor_inertia)
                 - _shaft_inertia(params, sp.gear) * np.gradient(wt, tt))
        drag = filt(0.5 * rho * r ** 3 * ww * np.abs(ww))
        B, ids = hat_basis(dist[i0:i1], knot_spacing)
        B = np.column_stack([filt(c) for c in B.T])
        keys = [(lg_key, int(j)) for j in ids]
        n_split = max(1, int(np.ceil((tt[-1] - tt[0] - 2 * edge_s) / max_window)))
        bounds = np.linspace(k, tt.size - k, n_split + 1).astype(int)
        q = decimation(fs, 5.0 * cutoff_hz)                        # low-passed
        for j0, j1 in zip(bounds[:-1], bounds[1:]):
            if j1 - j0 < 10 * q:
                continue
            sl = slice(j0, j1, q)
            Bs = B[sl]
            used = np.flatnonzero(np.abs(Bs).max(axis=0) > 1e-6)
            yield (tt[sl], acc_w[sl], drag[sl], y[sl], Bs[:, used],
                   [keys[u] for u in used])


def road_load_trace(log: Log, params: Params, inertia: FitResult, drag: FitResult, *,
                    cutoff_hz: float | None = None, min_span: float = 2.0,
                    max_window: float = 15.0, edge_s: float = 0.8, latency: float = 0.0,
                    sensor_inertia: float | None = None,
                    knot_spacing: float = KNOT_SPACING) -> dict[str, np.ndarray] | None:
    """The window of ``log`` where the drive torque varies most, measured
    ``R T_in − J_t ω̇_t`` against the fitted ``J_v ω̇ + C_dA ½ρ r³ ω² + c(x)`` [N m]
    (the grade term ``c(x)`` that window's own least-squares profile over position);
    None without a window."""
    if not inertia.success:
        return None
    if cutoff_hz is None:
        cutoff_hz = params.identify.road_load_cutoff
    best = None
    for tt, acc, dr, y, B, _ in _windows(log, params, cutoff_hz=cutoff_hz,
                                         min_span=min_span, max_window=max_window,
                                         edge_s=edge_s, latency=latency,
                                         sensor_inertia=sensor_inertia,
                                         knot_spacing=knot_spacing):
        spread = float(np.ptp(y))
        if best is None or spread > best[0]:
            best = (spread, tt, acc, dr, y, B)
    if best is None:
        return None
    _, tt, acc, dr, y, B = best
    cda = drag.value if drag.success else params.vehicle.drag_area
    model = inertia.value * acc + cda * dr
    coef, *_ = np.linalg.lstsq(B, y - model, rcond=None)
    return {"time": tt, "measured": y, "model": model + B @ coef}


def fit_road_load(logs: Sequence[Log], params: Params, *, latency: float = 0.0,
                  cutoff_hz: float | None = None, min_span: float = 2.0,
                  max_window: float = 15.0, edge_s: float = 0.8, hac_lag_s: float = 1.0,
                  sensor_inertia: float | None = None, knot_spacing: float = KNOT_SPACING,
                  max_inertia_rse: float = MAX_INERTIA_RSE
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
        Zero-phase low-pass of both sides [Hz]; None: ``[identify] road_load_cutoff``.
    min_span
        Shortest window used [s] (before the edges are cut).
    max_window
        Longest window with one grade constant [s]; longer spans are split.
    edge_s
        Time cut at both ends of a window after filtering [s].
    hac_lag_s
        Bandwidth of the autocorrelation-consistent standard errors [s].
    sensor_inertia
        J_s of the flywheel torque sensor [kg m²] (calibrated on the same logs), for
        the engine clutch's torque in logs that have the sensor (:func:`drive_torque`).
    knot_spacing
        Knot spacing of the grade profile over distance [m]
        (:data:`~clutchcal.calibration.grade.KNOT_SPACING`).
    max_inertia_rse
        Largest relative standard error of an identified J_v [-].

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
    if cutoff_hz is None:
        cutoff_hz = params.identify.road_load_cutoff
    r, m = veh.wheel_radius, veh.mass
    blocks, lags, windows, weights, grade_blocks = [], [], [], [], []
    for lg in logs:
        for tt, acc, drag, y, B, keys in _windows(
                lg, params, cutoff_hz=cutoff_hz, min_span=min_span, max_window=max_window,
                edge_s=edge_s, latency=latency, sensor_inertia=sensor_inertia,
                knot_spacing=knot_spacing):
            blocks.append((acc, drag, y))
            grade_blocks.append((acc, y - veh.drag_area * drag, B, keys))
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
    # stage 1: J_v, the grade a function of position, the parameter file's drag (a free
    # C_d·A picks up the wind's gusts and passes them to J_v)
    # (only windows where the drive torque swings: in the others, e.g. a cruise
    # controller holding the speed while the grade changes, the acceleration is the
    # grade's, and what the grade profile misses of it pulls J_v toward zero)
    swing = np.array([float(np.ptp(y)) for _, _, y in blocks])
    informative = [j for j in range(nw) if swing[j] >= MIN_SWING_SHARE * swing.max()]
    f1 = inertia_fit([grade_blocks[j] for j in informative],
                     [lags[j] for j in informative])
    jv, jv_se = f1.value, f1.stderr_hac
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
    src = (*NEEDS, *([BODY_SPEED] if any(BODY_SPEED in lg for lg in logs) else []),
           "engine clutch state", "brake/ABS/TCS flags",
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
                     max_inertia_rse, "J_v", f1.n_effective,
                     extra={"cutoff_hz": float(cutoff_hz), "windows_used": nw,
                            "grade_knots": f1.nuisance,
                            "knot_spacing_m": float(knot_spacing),
                            "informative_windows": len(informative),
                            "stderr_hac": f1.stderr_hac,
                            "stderr_jackknife": f1.stderr_jackknife,
                            "torque_sensor": int(any(uses_torque_sensor(lg) for lg in logs)),
                            "body_speed": int(any(BODY_SPEED in lg for lg in logs)),
                            "torque_reference": "motor_torque and the flywheel torque "
                            "sensor" if any(uses_torque_sensor(lg) for lg in logs) else
                            "motor_torque as reported (its scale error is in J_v)"})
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
