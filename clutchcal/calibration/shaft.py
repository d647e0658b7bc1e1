"""Drive-shaft stiffness k_o and damping b_o of eq. (12), from the driveline oscillation.

Eq. (12) as printed twists the shaft by ``i_t θ_w`` (a notation slip, docs/reference/conventions.md, "Paper
notes"): the drive shafts twist between the transmission output, turning at
``ω_t = ω_m / (i_t i_f)`` with a gear locked, and the driven wheels ``ω_w``:

    T_o = k_o θ + b_o θ̇,     θ̇ = ω_t − ω_w                              (12)

With the engine clutch open and one gear locked, the transmission side is one body
driven by the motor alone (no engine torque map, no C_i in the way):

    J_t ω̇_t = i_t i_f T_m − T_o                                        (10)–(12)

Where the log has the flywheel torque sensor (a calibration vehicle's), the engine
clutch's torque is measured, ``T_m`` becomes ``T_m + T_ec``
(:func:`~.road_load.drive_torque`) and the spans with the engine clutch closed enter
too: the tip-ins and shifts with the engine on ring as well.

where ``J_t`` is everything on that side seen at the transmission output (motor rotor,
input shafts, gears; ``(J_m + J_e) (i_t i_f)²`` in the parameter file's terms, but
fitted here, since a model's effective inertia is rarely right to the 10 % that would
move k_o by as much). After a tip-in, a tip-out, a shift or a regenerative braking
step that side rings against the vehicle at ``ω_n² ≈ k_o / J_t`` (the vehicle's J_v is
ten times larger), 3–8 Hz, well seen in the motor speed and barely in the wheel speed.
So over the in-gear, clutch-open spans

    i_t i_f T_m = J_t ω̇_t + k_o θ + b_o θ̇                               (fit)

is fitted by linear least squares, everything through one zero-phase band-pass (a
linear relation survives a common linear filter): the high-pass removes θ's unknown
origin and its slow drift of θ = ∫(ω_t − ω_w) (a
wheel-speed scale error, the latency left over), the low-pass the quantization noise of
the held wheel speed. The wheel speed is taken held-free and shifted by its identified
latency behind the motor speed (:mod:`clutchcal.calibration.sensor_timing`), since a
20 ms late wheel speed would add a twist rate of ``L ω̇`` of the size of the true one.
``J_t`` is a separate coefficient per gear (it grows with i_t²); it is a nuisance
here, poorly determined where a gear saw little ringing (reported, not used).

Both speeds and the motor torque are taken between their bus deliveries
(:func:`~.sensor_timing.held_free` on the log's delivery instants): a torque held for
its 10–20 ms period lags by half of it, a phase at the mode. A wheel speed from a tone
ring carries a once-per-revolution error ``ω_w (1 + a sin(Θ + φ))`` (Θ = ∫ω_w dt the
wheel's angle, ``a`` up to 0.5 %): integrated, it puts ``−a cos(Θ + φ)`` into θ —
up to 5 mrad whatever the speed, the size of the ringing itself — and
``a ω_w sin(Θ + φ)`` into θ̇, in the band at every speed from 4 to 90 rad/s. Each span
therefore has four nuisance columns, ``cos Θ, sin Θ, ω_w cos Θ, ω_w sin Θ``
(band-passed like the rest), their coefficients its own (the angle's origin is the
span's; it drifts between spans). On the development fleet (seed 1100, 8 vehicles,
and seed 7's 15, 18, 25, 35) they lift the ringing spans' own R² from 0.56–0.83 to
0.85–0.92 and bring k_o from 6 of 12 vehicles identified to 9.

What the fit identifies is the stiffness between the transmission output and the
wheel hub whose speed the sensor reads: the shaft's ``k_o``. With a compliant tyre the
driveline mode's frequency is the series stiffness's (shaft and carcass, ``C_κ r² /
σ_κ`` at low vehicle speed; at speed the carcass relaxes, |v|/σ_κ, and is more a
damper), which only the vehicle body's speed would show; the ``vehicle_speed`` signal
(the undriven wheels) is too coarse for that at the mode (its twist fit was not
identifiable on 8 of 8 fleet vehicles). On the fleet the value found lies between the
shaft's and the series stiffness (benchmarks/bench_identification.py ``--fleet``).

Only spans that ring after a torque step enter the fit: each span is first fitted on
its own, and kept when that fit explains the band-passed drive torque
(:data:`MIN_SPAN_R2`) and determines k_o (:data:`MAX_SPAN_RSE`); in steady driving a
span carries no information on k_o, only what the model leaves out. Kept spans that
disagree beyond their errors inflate the standard error (Birge ratio). Identifiable
only when the spans ring: the band-passed ``θ`` must carry a minimum of energy and the
fit's relative standard error on k_o must be small; otherwise the result says "not
identifiable" and gives no value.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.signal import butter, sosfiltfilt

from clutchcal.calibration.in_gear import decimation, gear_spans
from clutchcal.least_squares import linear_fit
from clutchcal.calibration.vehicle_inertia import drive_torque, uses_torque_sensor
from clutchcal.calibration.result import FitResult, Window
from clutchcal.calibration.sensor_timing import delivery_grid, held_free
from clutchcal.calibration.windows import clutch_state_origin
from clutchcal.errors import CalibrationError
from clutchcal.params import Modes, Params
from clutchcal.signals import CLUTCH_OPEN, Log

#: Physical bounds of k_o [N m/rad] and b_o [N m s/rad] at the wheel.
STIFFNESS_BOUNDS = (500.0, 200000.0)
DAMPING_BOUNDS = (0.0, 5000.0)
#: Largest relative standard error of an identified k_o [-].
MAX_RELATIVE_STDERR = 0.1
#: Smallest RMS band-passed twist over the spans for k_o to be identifiable [rad].
MIN_TWIST_RMS = 2e-4
#: A span enters the fit when its own fit explains this share of the band-passed drive
#: torque and determines k_o to :data:`MAX_SPAN_RSE` (it rings after a torque step);
#: spans that agree less than their errors allow inflate the standard error (Birge).
MIN_SPAN_R2 = 0.8
MAX_SPAN_RSE = 0.2

NEEDS = ("motor_speed", "wheel_speed", "motor_torque", "gear")


def _bandpass(x: np.ndarray, fs: float, band: tuple[float, float]) -> np.ndarray:
    lo, hi = band
    nyq = 0.5 * fs
    if hi >= 0.95 * nyq:
        sos = butter(2, lo / nyq, btype="highpass", output="sos")
    else:
        sos = butter(2, [lo / nyq, hi / nyq], btype="bandpass", output="sos")
    padlen = min(3 * (2 * sos.shape[0] + 1), x.size - 1)
    return sosfiltfilt(sos, x, padlen=padlen)


def _solo(cols: list[np.ndarray], y: np.ndarray, lag: int) -> tuple[float, float, float]:
    """One span's own fit: (R², k_o, its standard error)."""
    X = np.column_stack(cols)
    try:
        f = linear_fit([(X, y)], hac_lags=int(lag))
    except np.linalg.LinAlgError:
        return float("nan"), float("nan"), float("inf")
    return float(f.r_squared), float(f.coef[1]), float(f.stderr[1])


def _derivative4(x: np.ndarray, dt: float) -> np.ndarray:
    """Fourth-order central difference (second order at the two ends). A second-order
    one (``np.gradient``) reads a 6 Hz mode 2.4 % low at 100 Hz, and k_o with it."""
    d = np.gradient(x, dt)
    if x.size >= 5:
        d[2:-2] = (x[:-4] - 8 * x[1:-3] + 8 * x[3:-1] - x[4:]) / (12 * dt)
    return d


def _integral4(x: np.ndarray, dt: float) -> np.ndarray:
    """Cumulative integral, fourth-order (the end-corrected trapezoid
    ``Δ/24 (−x₋₁ + 13 x₀ + 13 x₁ − x₂)`` per step, trapezoid at the ends); the plain
    trapezoid reads a 6 Hz mode 1.2 % low at 100 Hz."""
    step = 0.5 * dt * (x[1:] + x[:-1])
    if x.size >= 4:
        step[1:-1] = dt / 24.0 * (-x[:-3] + 13 * x[1:-2] + 13 * x[2:-1] - x[3:])
    return np.concatenate([[0.0], np.cumsum(step)])


def _open_calm(log: Log, thresholds: Modes, torque_sensor: bool = False) -> np.ndarray:
    """Engine clutch open (with ``torque_sensor``, any state where the flywheel torque
    sensor gives the engine clutch's torque, :func:`~.road_load.uses_torque_sensor`),
    no ABS or TCS intervention."""
    if torque_sensor and uses_torque_sensor(log):
        calm = np.ones(log.time.size, dtype=bool)
    else:
        state, _ = clutch_state_origin(log, thresholds=thresholds)
        calm = state == CLUTCH_OPEN
    for flag in ("abs_active", "tcs_active"):
        if flag in log:
            calm &= log[flag] < 0.5
    return calm


def shaft_trace(log: Log, params: Params, stiffness: FitResult, damping: FitResult, *,
                latency: float = 0.0, edge_s: float = 0.5, min_span: float = 1.0
                ) -> dict[str, np.ndarray] | None:
    """The span of ``log`` that rings most, measured against the fitted model (for the
    report's figure): ``time``, band-passed ``measured`` R T_m and ``model``
    J_t ω̇_t + k_o θ + b_o θ̇ [N m], ``twist`` θ [rad]; None without a span."""
    if not (stiffness.success and all(n in log for n in NEEDS)):
        return None
    band = (stiffness.extra["band_low_hz"], stiffness.extra["band_high_hz"])
    k = int(np.ceil(edge_s / log.dt))
    best = None
    for sp in gear_spans(log, params, mask=_open_calm(log, params.modes, True),
                         min_duration=min_span + 2 * edge_s):
        f = span_columns(log, sp, latency=latency, band_hz=band)
        energy = float(np.sum(f[1][k:-k] ** 2))
        if best is None or energy > best[0]:
            best = (energy, sp, f)
    if best is None:
        return None
    _, sp, (acc, theta, rate, y, *_) = best
    jt = stiffness.extra.get(f"inertia_gear{sp.gear}", 0.0)
    b = damping.value if damping.success else 0.0
    sl = slice(k, acc.size - k)
    return {"time": log.time[sp.i0:sp.i1][sl], "measured": y[sl],
            "model": (jt * acc + stiffness.value * theta + b * rate)[sl],
            "twist": theta[sl], "gear": np.asarray(sp.gear)}


def span_columns(log: Log, sp, *, latency: float, band_hz: tuple[float, float],
                 grids: tuple | None = None, sensor_inertia: float | None = None
                 ) -> list[np.ndarray]:
    """Band-passed ``[ω̇_t, θ, θ̇, R T_in, cos Θ, sin Θ, ω_w cos Θ, ω_w sin Θ]`` over
    one in-gear span (the columns of the fit, whole span; the caller cuts the filter's
    edges; ``T_in`` the motor's torque, held-free between its deliveries, plus the
    engine clutch's where the torque sensor is logged,
    :func:`~.vehicle_inertia.drive_torque`; ``Θ`` the wheel's angle, for the tone
    ring's error, module docstring)."""
    if grids is None:
        grids = (delivery_grid(log, "motor_speed"),
                 delivery_grid(log, "wheel_speed"))
    gm, gw = grids
    t, i0, i1 = log.time, sp.i0, sp.i1
    tt = t[i0:i1]
    fs = 1.0 / log.dt
    wt = held_free(t, log["motor_speed"], i0, i1, gm) / sp.ratio
    ww = held_free(t, log["wheel_speed"], i0, i1, gw)
    ww = np.interp(tt + latency, tt, ww)          # back to its instant
    dt = log.dt
    acc = _derivative4(wt, dt)
    y = sp.ratio * drive_torque(log, i0, i1, sensor_inertia, held=True)
    rate = wt - ww
    theta = _integral4(rate, dt)
    # the tone ring's once-per-revolution error ε(Θ) = a sin(Θ + φ) of the wheel speed
    # puts −a cos(Θ + φ) into θ and a ω_w sin(Θ + φ) into θ̇ (Θ the wheel's angle):
    # up to 5 mrad, the size of the ringing itself, at 0.7–15 Hz for 4–90 rad/s
    phi = _integral4(ww, dt)
    ring = (np.cos(phi), np.sin(phi), ww * np.cos(phi), ww * np.sin(phi))
    return [_bandpass(c, fs, band_hz) for c in (acc, theta, rate, y, *ring)]


#: Columns per span past ``[ω̇_t, θ, θ̇]``: the tone ring's nuisance (:func:`span_columns`).
RING_COLUMNS = 4


def _design(blocks, members, gears) -> list[np.ndarray]:
    """Joint design matrices of the spans ``members``: ``[J_t per gear, k_o, b_o,
    RING_COLUMNS per span]`` (each span's tone-ring phase and size its own)."""
    ng, nm = len(gears), len(members)
    out = []
    for pos, j in enumerate(members):
        cols, y, g = blocks[j]
        X = np.zeros((y.size, ng + 2 + RING_COLUMNS * nm))
        X[:, gears.index(g)] = cols[0]
        X[:, ng], X[:, ng + 1] = cols[1], cols[2]
        c0 = ng + 2 + RING_COLUMNS * pos
        X[:, c0:c0 + RING_COLUMNS] = np.column_stack(cols[3:])
        out.append(X)
    return out


def fit_shaft(logs: Sequence[Log], params: Params, *, latency: float = 0.0,
              band_hz: tuple[float, float] | None = None, min_span: float = 1.0,
              edge_s: float = 0.5, hac_lag_s: float = 0.3,
              max_relative_stderr: float = MAX_RELATIVE_STDERR,
              sensor_inertia: float | None = None, torque_sensor: bool = True
              ) -> tuple[FitResult, FitResult]:
    """Fit k_o and b_o of eq. (12) over the in-gear spans (engine clutch open, or any
    state where the flywheel torque sensor is logged and ``torque_sensor``).

    Parameters
    ----------
    logs
        Logs with ``motor_speed``, ``wheel_speed``, ``motor_torque``, ``gear`` (and the
        engine clutch state or the speeds to derive it; the DCT clutch flags where
        logged).
    params
        For the gear ratios.
    latency
        Wheel speed's latency behind the motor speed [s]
        (:func:`~clutchcal.calibration.sensor_timing.fit_wheel_speed_latency`).
    band_hz
        Zero-phase band-pass of the fit [Hz]; None: ``[identify] shaft_band_low`` to
        ``shaft_band_high`` (around the shafts' modes in every gear).
    min_span
        Shortest span used [s] (before the edges are cut).
    edge_s
        Time cut at both ends of a span after filtering [s].
    hac_lag_s
        Bandwidth of the autocorrelation-consistent standard errors [s].
    max_relative_stderr
        Largest relative standard error of k_o for it to count as identified.
    sensor_inertia
        J_s of the flywheel torque sensor [kg m²], for the engine clutch's torque in
        logs that have the sensor (:func:`~.road_load.drive_torque`).
    torque_sensor
        Also fit the spans with the engine clutch closed where the flywheel torque
        sensor is logged (the engine clutch's torque added to the motor's).

    Returns
    -------
    (stiffness, damping) : FitResult, FitResult
        ``success`` False with a "not identifiable" message (and NaN value) when the
        logs do not ring enough; ``extra`` of the stiffness result has the fitted
        transmission-side inertia per gear (``inertia_gear<g>`` [kg m²] at the
        transmission output) and the damped natural frequency it implies.

    Raises
    ------
    CalibrationError
        If no log has the signals or a usable span.
    """
    if band_hz is None:
        band_hz = (params.identify.shaft_band_low, params.identify.shaft_band_high)
    blocks, lags, windows, gears_of = [], [], [], []
    twist_energy, nsamp = 0.0, 0
    for lg in logs:
        if not all(n in lg for n in NEEDS):
            continue
        fs = 1.0 / lg.dt
        k = int(np.ceil(edge_s * fs))
        calm = _open_calm(lg, params.modes, torque_sensor)
        gw = delivery_grid(lg, "wheel_speed")
        gm = delivery_grid(lg, "motor_speed")
        t = lg.time
        for sp in gear_spans(lg, params, mask=calm, min_duration=min_span + 2 * edge_s):
            tt = t[sp.i0:sp.i1]
            f = span_columns(lg, sp, latency=latency, band_hz=band_hz, grids=(gm, gw),
                             sensor_inertia=sensor_inertia)
            q = decimation(fs, band_hz[1])            # band-limited: no need for more
            sl = slice(k, tt.size - k, q)
            n_used = len(range(*sl.indices(tt.size)))
            if n_used < 10:
                continue
            blocks.append(([c[sl] for c in (*f[:3], *f[4:])], f[3][sl], sp.gear))
            twist_energy += float(np.sum(f[1][sl] ** 2))
            nsamp += n_used
            lags.append(max(1, int(round(hac_lag_s * fs / q))))
            windows.append(Window(lg.source, float(tt[k]), float(tt[-k - 1]), n_used))
            gears_of.append(sp.gear)
    if not blocks:
        raise CalibrationError(
            "no span with the engine clutch open and a gear locked: drive-shaft "
            "stiffness and damping not identifiable",
            hint="needs motor-only driving (motor_torque, motor_speed, wheel_speed, gear)")
    # spans whose own fit explains the band-passed drive torque: the ringing there is
    # the model's; elsewhere (steady driving, constant torque) it carries no information
    # on k_o and only the unmodelled rest
    solo = [_solo(X3, y, L) for (X3, y, _), L in zip(blocks, lags)]
    keep = [j for j, (r2, kj, sj) in enumerate(solo)
            if r2 >= MIN_SPAN_R2 and kj > 0 and sj <= MAX_SPAN_RSE * kj]
    if not keep:
        keep = list(range(len(blocks)))      # the joint fit then says it is undetermined
    blocks = [blocks[j] for j in keep]
    lags = [lags[j] for j in keep]
    used_windows = [windows[j] for j in keep]
    gears = sorted({g for _, _, g in blocks})
    ik, ib = len(gears), len(gears) + 1
    members = list(range(len(blocks)))
    mats = [(X, y) for X, (_, y, _) in zip(_design(blocks, members, gears), blocks)]
    fit = linear_fit(mats, hac_lags=lags)
    kv, bv = float(fit.coef[ik]), float(fit.coef[ib])
    ks, bs = float(fit.stderr[ik]), float(fit.stderr[ib])
    birge = 1.0
    if len(keep) >= 2:
        kj = np.array([solo[j][1] for j in keep])
        sj = np.array([solo[j][2] for j in keep])
        if np.all(np.isfinite(sj)) and np.all(sj > 0):
            birge = float(np.sqrt(np.sum(((kj - kv) / sj) ** 2) / (len(keep) - 1)))
            # the weighted mean's error, scaled by the spans' disagreement
            ks = max(ks, birge * float(1.0 / np.sqrt(np.sum(sj ** -2.0))),
                     float(np.std(kj, ddof=1) / np.sqrt(kj.size)))
    windows = used_windows
    twist_rms = float(np.sqrt(twist_energy / max(nsamp, 1)))
    inertias = {f"inertia_gear{g}": float(fit.coef[j]) for j, g in enumerate(gears)}
    reasons = []
    if twist_rms < MIN_TWIST_RMS:
        reasons.append(f"the driveline hardly rings (RMS twist {twist_rms:.2g} rad in "
                       f"{band_hz[0]:g}–{band_hz[1]:g} Hz)")
    if not (kv > 0 and ks / kv <= max_relative_stderr):
        reasons.append(f"k_o = {kv:.4g} ± {ks:.2g} N m/rad is not determined to "
                       f"{max_relative_stderr:.0%}")
    k_ok = not reasons and STIFFNESS_BOUNDS[0] <= kv <= STIFFNESS_BOUNDS[1]
    if not reasons and not k_ok:
        reasons.append(f"k_o = {kv:.4g} N m/rad is outside {STIFFNESS_BOUNDS}")
    b_ok = k_ok and DAMPING_BOUNDS[0] <= bv <= DAMPING_BOUNDS[1] and bs < max(abs(bv), 1.0)
    common = dict(nfev=1, residual_rms=fit.residual_rms, r_squared=fit.r_squared,
                  n_samples=fit.n, windows=tuple(windows),
                  computed_from=(*NEEDS, "engine clutch state", "params: gear ratios",
                                 f"wheel-speed latency {latency * 1e3:.1f} ms"))
    extra = {"band_low_hz": float(band_hz[0]), "band_high_hz": float(band_hz[1]),
             "twist_rms": twist_rms, "spans_ringing": len(keep), "spans_seen": len(solo),
             "birge_ratio": birge,
             "at_bound": int(bool(not reasons) and not k_ok), **inertias}
    if k_ok:
        kmsg = (f"k_o = {kv:.5g} ± {ks:.2g} N m/rad from {len(windows)} in-gear "
                "span(s) (engine clutch open, or its torque measured)")
    else:
        kmsg = "not identifiable: " + "; ".join(reasons)
    stiffness = FitResult(
        name="shaft_stiffness", value=kv if k_ok else float("nan"), stderr=ks,
        unit="N m/rad", bounds=STIFFNESS_BOUNDS, success=k_ok, message=kmsg,
        n_effective=float(fit.n_effective[ik]), extra=extra, **common)
    bmsg = (f"b_o = {bv:.4g} ± {bs:.2g} N m s/rad" if b_ok else
            "not identifiable: " + ("; ".join(reasons) if reasons else
                                    f"b_o = {bv:.4g} ± {bs:.2g} N m s/rad is not physical "
                                    "or not determined"))
    damping = FitResult(
        name="shaft_damping", value=bv if b_ok else float("nan"), stderr=bs,
        unit="N m s/rad", bounds=DAMPING_BOUNDS, success=b_ok, message=bmsg,
        n_effective=float(fit.n_effective[ib]),
        extra={"band_low_hz": float(band_hz[0]), "band_high_hz": float(band_hz[1])},
        **common)
    return stiffness, damping
