"""The Kalman model's modes and the torque constant it scales the engine torque with.

Each sample of a log gets a mode key ``(engine_clutch_state, gear, kind, degraded)``
(:func:`sample_modes`; :func:`mode_runs` evaluates it per run of the discrete signals),
kind being neutral, coupled or shift (a DCT clutch slipping, detected from the motor
against the input-shaft speed beyond ``[modes] dct_slip_threshold``).

The engine clutch state and the degraded condition are those of
:mod:`clutchcal.estimators.modes` (:func:`mode_signals`): the reported clutch flag
confirmed by the speeds (:func:`~clutchcal.estimators.modes.confirm_reported`; without
a flag, :func:`~clutchcal.estimators.modes.log_clutch_state` from the speeds); with
``[kalman] lock_check``, also slipping where the flag says locked but no timing of the
two speed reports explains their difference (:func:`speeds_inconsistent`, about the
engine speed's lag behind the motor speed identified from the log, :func:`speed_lag`);
degraded where a :data:`~clutchcal.estimators.modes.DEGRADING_FLAGS` flag is set or the driven wheels slip (:func:`~clutchcal.estimators.modes.wheel_slip`).
A degraded sample in gear is of kind *shift*: the transmission's torque on the motor
is then a free state and the wheel side (braked, spinning) does not drive the
engine-side estimate, which falls back on the engine and motor speeds alone.

*Neutral* is a claim the motor-side balance leans on: with no transmission torque on
the motor (T_c = 0), ``J_M ω̇_m = T_ec + T_m`` fixes the clutch torque, and the engine
torque error ΔT_e takes whatever the engine side disagrees by. A wrong neutral (a log
without the DCT clutch flags, a single-clutch vehicle whose map leaves them 0: a
conventional truck driving in gear) then makes the clutch torque ``J_M ω̇_m − T_m``,
the motor's inertia torque, a tenth of the engine side's (issue 20). So neutral is
only what the log says *and* the speeds allow (:func:`speeds_coupled`): in gear with
the motor turning at the gear's ratio to the wheel, the transmission carries an
unknown torque (kind *shift*, T_c free), whatever the flags; and a log without DCT
clutch flags has, in gear, the gear's own clutch engaged (coupled or, slipping, shift,
by the speeds).
:func:`estimate_torque_constant` is C_i of eq. (26) from the log's idle charging
(eq. 25) when no calibrated value is given (clutchcal's one batch fit). Split from
:mod:`.kalman_model`, which builds the per-mode systems.
"""

from __future__ import annotations

import numpy as np

from clutchcal.estimators import modes as _modes
from clutchcal.estimators.modes import DEGRADING_FLAGS, dct_slip_speed
from clutchcal.params import Params
from clutchcal.signals import CLUTCH_LOCKED, CLUTCH_OPEN, CLUTCH_SLIPPING, Log, runs

NEUTRAL, COUPLED, SHIFT = 0, 1, 2


# -- torque constant ----------------------------------------------------------------

def estimate_torque_constant(log: Log, params: Params) -> float:
    """C_i of eq. (26) from the log's idle charging (eq. 25), when no calibrated value
    is given: the one batch fit of clutchcal
    (:func:`clutchcal.estimators.paper.scaling.torque_constant_fit` over the idle-charging
    windows of :func:`clutchcal.estimators.modes.idle_charging`, as the forward
    observers' start value). 1.0 when the log has no usable window or the fit is not
    physical."""
    from clutchcal.estimators.paper.scaling import batch_torque_constant, idle_charging_inputs

    inputs = idle_charging_inputs(log, params)
    fit = batch_torque_constant(inputs) if inputs is not None else None
    return 1.0 if fit is None else float(fit[0])


# -- modes --------------------------------------------------------------------------

def mode_signals(log: Log, params: Params) -> tuple[np.ndarray, np.ndarray]:
    """``(engine_clutch_state, degraded)`` of every sample, as the Kalman model uses
    them (module docstring): (n,) int64 and (n,) bool."""
    th = params.modes
    n = len(log)
    st = _modes.log_clutch_state(log, th)          # the flag confirmed by the speeds
    if st is None:
        ec = np.full(n, CLUTCH_SLIPPING, dtype=np.int64)
    else:
        ec = np.clip(st.astype(np.int64), CLUTCH_OPEN, CLUTCH_LOCKED)
        if params.kalman.lock_check and "engine_speed" in log and "motor_speed" in log:
            for a, b in log.segments:        # segment by segment, as the filter runs
                if b - a < 2:
                    continue
                part = log if (a, b) == (0, n) else log.slice(a, b)
                e = ec[a:b]
                lag, skew = lock_check_window(part, params, e == CLUTCH_LOCKED)
                apart = speeds_inconsistent(part.time, part["engine_speed"],
                                            part["motor_speed"], skew,
                                            th.lock_speed_tolerance, lag)
                e[(e == CLUTCH_LOCKED) & apart] = CLUTCH_SLIPPING
                ec[a:b] = fill_short_locks(e, part.time, th.min_lock_time)
    deg = np.zeros(n, dtype=bool)
    for f in DEGRADING_FLAGS:
        if f in log:
            deg |= log[f] > 0.5
    slip = _modes.wheel_slip(log, params, th)
    if slip is not None:
        deg |= slip
    return ec, deg


#: [s] the largest engine-speed delay behind the motor speed (either sign) that
#: :func:`speed_lag` searches: the fleet class's bus latencies (engine 4-15 ms, motor
#: 1-8 ms late) and their update periods, with room.
MAX_SPEED_LAG = 0.04


def speed_lag(time: np.ndarray, engine_speed: np.ndarray, motor_speed: np.ndarray,
              locked: np.ndarray) -> float:
    """[s] the engine speed report's delay behind the motor speed's, from the log.

    With the clutch locked both report one speed, ``ω_e(t) = ω_m(t − τ)`` up to noise
    and the holds; τ minimizes the mean of ``(ω_e(t) − ω_m(t − τ))²`` over the
    ``locked`` samples (both finite), searched over whole samples within
    ± :data:`MAX_SPEED_LAG` and refined by a parabola through the best three. 0 where
    the log has too few locked samples or the speeds do not change (no information).
    """
    we = np.asarray(engine_speed, dtype=np.float64)
    wm = np.asarray(motor_speed, dtype=np.float64)
    n = we.shape[0]
    dt = median_step(time) if n > 1 else 0.0
    if dt <= 0:
        return 0.0
    m = int(np.ceil(MAX_SPEED_LAG / dt))
    ok = np.asarray(locked, dtype=bool) & np.isfinite(we) & np.isfinite(wm)
    if n < 4 * m + 8 or np.count_nonzero(ok) < 4 * m + 8:
        return 0.0
    step = max(1, n // 200_000)          # a subsample is enough for one number
    idx = np.flatnonzero(ok[m:n - m:step]) * step + m
    cost = np.empty(2 * m + 1)
    for j in range(-m, m + 1):
        d = we[idx] - wm[idx - j]
        d = d[np.isfinite(d)]
        cost[j + m] = np.mean(d * d) if d.size else np.inf
    if not np.isfinite(cost).all() or np.ptp(cost) <= 0:
        return 0.0
    from clutchcal.least_squares import parabola_vertex

    b = int(np.argmin(cost))
    off = parabola_vertex(*cost[b - 1:b + 2]) if 0 < b < 2 * m else 0.0
    return (b - m + off) * dt


def lock_check_window(log: Log, params: Params, locked: np.ndarray
                      ) -> tuple[float, float]:
    """``(lag, skew)`` [s] of the lock check: the engine speed's delay behind the motor
    speed (:func:`speed_lag` on the ``locked`` samples) and how far around it a report
    of one speed can be: the longer of the two update periods (a held report is up to
    a period old; from the log,
    :func:`~clutchcal.estimators.kalman.sensors.measurement_samples`), at least
    ``[kalman] lock_check_skew`` (a bus period: an export interpolated between the bus
    values shows no holds, every sample looks fresh)."""
    from clutchcal.estimators.kalman.sensors import measurement_samples, update_period

    dt = median_step(log.time)
    hold = max(update_period(measurement_samples(log, s))
               for s in ("engine_speed", "motor_speed"))
    lag = speed_lag(log.time, log["engine_speed"], log["motor_speed"], locked)
    return lag, max(hold * dt, params.kalman.lock_check_skew)


def fill_short_locks(state: np.ndarray, time: np.ndarray, min_time: float) -> np.ndarray:
    """``state`` with every locked stretch shorter than ``min_time`` [s] that has
    slipping on both sides made slipping: a slip the lock check sees in pieces (a
    clutch locking and breaking away again within a few samples is the reports'
    timing, not two mode switches; each switch of the model costs the filter its
    clutch-torque state)."""
    out = state.copy()
    n = out.shape[0]
    for a, b in runs(out == CLUTCH_LOCKED, ((0, n),)):
        if 0 < a and b < n and out[a - 1] == CLUTCH_SLIPPING and out[b] == CLUTCH_SLIPPING \
                and time[b] - time[a] < min_time:
            out[a:b] = CLUTCH_SLIPPING
    return out


def speeds_inconsistent(time: np.ndarray, engine_speed: np.ndarray,
                        motor_speed: np.ndarray, skew: float, tolerance: float,
                        lag: float = 0.0) -> np.ndarray:
    """(n,) bool: the engine speed cannot be the motor speed seen at another time.

    A locked clutch makes ω_e and ω_m one speed; their reports differ by the bus
    latencies' difference (``lag``: the engine's behind the motor's) and their holds
    (up to ``skew`` [s] around it). Over a fast speed change (a DCT shift's inertia
    phase) that difference alone is ``|ω̇| (lag ± skew)``, which a fixed threshold
    confuses with slip and a minimum duration (``[modes] min_lock_time``) waits out —
    while the clutch of a DCT shift can slip at its capacity for less than that. Here
    ω_e(t) is tested against the *range* of ω_m over ``[t − lag − skew, t − lag +
    skew]``: a locked clutch has ω_e(t) inside it up to the speeds' noise and quantum
    (``tolerance``, ``[modes] lock_speed_tolerance``); outside it by more than
    ``tolerance``, no timing of the reports explains the difference and the clutch
    slips — at once (no minimum duration), and over ± ``skew`` around (the held
    reports refresh at different instants: between them the test is blind). NaN
    speeds: False. Non-causal by ``skew`` (the mode pass reads the whole log, as the
    minimum-duration test does).
    """
    from scipy.ndimage import maximum_filter1d, minimum_filter1d

    we = np.asarray(engine_speed, dtype=np.float64)
    wm = np.asarray(motor_speed, dtype=np.float64)
    n = we.shape[0]
    if n < 2:
        return np.zeros(n, dtype=bool)
    dt = median_step(time)
    k = int(round(skew / dt)) if dt > 0 else 0
    sh = int(round(lag / dt)) if dt > 0 else 0
    bad = ~np.isfinite(wm)
    lo = minimum_filter1d(np.where(bad, np.inf, wm), 2 * k + 1, mode="nearest")
    hi = maximum_filter1d(np.where(bad, -np.inf, wm), 2 * k + 1, mode="nearest")
    if sh:                                  # ω_m's range about t − lag
        idx = np.clip(np.arange(n) - sh, 0, n - 1)
        lo, hi, bad = lo[idx], hi[idx], bad[idx]
    with np.errstate(invalid="ignore"):
        out = (we > hi + tolerance) | (we < lo - tolerance)
    out &= np.isfinite(we) & ~bad & np.isfinite(lo) & np.isfinite(hi)
    # a slip seen at t is a slip over the skew around it: the two held reports do not
    # refresh together, so the test is blind between their updates (no flicker)
    return maximum_filter1d(out.view(np.uint8), 2 * k + 1, mode="nearest").astype(bool)


def has_dct_flags(log: Log) -> bool:
    """Whether the log reports the transmission clutches (``clutch1_engaged`` or
    ``clutch2_engaged``); without them, in gear means the gear's own clutch engaged."""
    return "clutch1_engaged" in log or "clutch2_engaged" in log


def speeds_coupled(log: Log, params: Params, gear: np.ndarray, sl: slice = slice(None)
                   ) -> np.ndarray:
    """(m,) bool over ``sl``: the motor turns at gear ``gear``'s total ratio to the wheel,
    ``|ω_m − i_t i_f ω_w| < [modes] dct_slip_threshold``, and faster than ``[modes]
    lock_speed_tolerance`` (not at rest, where any ratio fits): the transmission is not
    in neutral there, whatever its flags say (module docstring). False out of gear."""
    gear = np.asarray(gear)
    dl, th = params.driveline, params.modes
    ratios = np.array((np.nan,) + tuple(dl.total_ratio(g)
                                        for g in range(1, len(dl.gear_ratios) + 1)))
    r = ratios[np.clip(gear, 0, ratios.size - 1)]
    wm = log["motor_speed"][sl]
    with np.errstate(invalid="ignore"):
        return (gear > 0) & (np.abs(wm - r * log["wheel_speed"][sl]) < th.dct_slip_threshold) \
            & (np.abs(wm) > th.lock_speed_tolerance)


def _discrete_at(log: Log, signals: tuple[np.ndarray, np.ndarray], idx):
    """The discrete inputs of a mode key at ``idx`` (a slice or sample indices): gear,
    clutch 1 and 2 engaged, engine clutch state and degraded (``signals``:
    :func:`mode_signals`)."""
    gear = np.rint(log.get("gear", 0.0)[idx]).astype(np.int64)
    if has_dct_flags(log):
        c1 = log.get("clutch1_engaged", 0.0)[idx] > 0.5
        c2 = log.get("clutch2_engaged", 0.0)[idx] > 0.5
    else:                  # no flags: in gear, the gear's own clutch engaged
        c1 = (gear > 0) & (gear % 2 == 1)
        c2 = (gear > 0) & (gear % 2 == 0)
    return gear, c1, c2, signals[0][idx], signals[1][idx]


def sample_modes(log: Log, params: Params, sl: slice = slice(None), *,
                 slip_threshold: float | None = None,
                 signals: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """(n, 4) int mode keys of each sample: engine clutch state, gear, kind, degraded.

    kind is neutral (gear 0 or no DCT clutch engaged), coupled (the gear's clutch alone
    engaged and not slipping by more than ``slip_threshold`` [rad/s], default ``[modes]
    dct_slip_threshold``) or shift (a DCT clutch transmits an unknown torque:
    clutch-to-clutch shifts, launch slip; and any degraded sample in gear).
    ``signals``: :func:`mode_signals` of the whole log (computed when None).
    """
    if slip_threshold is None:
        slip_threshold = params.modes.dct_slip_threshold
    if signals is None:
        signals = mode_signals(log, params)
    gear, c1, c2, ec, deg = _discrete_at(log, signals, sl)
    odd = gear % 2 == 1
    own = np.where(odd, c1 & ~c2, c2 & ~c1)
    # a DCT clutch that is engaged but slips (launch, shifts) transmits an unknown
    # torque: detected from the motor speed against its input shaft (else the wheel)
    wm = log["motor_speed"][sl]
    own &= dct_slip_speed(log, params, gear, sl) < slip_threshold
    kind = np.where((gear <= 0) | (~c1 & ~c2), NEUTRAL, np.where(own, COUPLED, SHIFT))
    # a shift's inertia phase: only the other clutch is engaged; its torque reaches
    # the wheel through the gear preselected on its shaft, the one whose ratio fits
    # that shaft's speed over the wheel speed (else the next gear up)
    other_only = (kind == SHIFT) & np.where(odd, c2 & ~c1, c1 & ~c2)
    if other_only.any():
        ng = len(params.driveline.gear_ratios)
        ww = log["wheel_speed"][sl]
        if "input_shaft1_speed" in log and "input_shaft2_speed" in log:
            ws_other = np.where(odd, log["input_shaft2_speed"][sl],
                                log["input_shaft1_speed"][sl])
        else:
            ws_other = wm
        alt = np.clip(gear + 1, 1, ng)
        for cand in (gear - 1, gear + 1):
            ok = (cand >= 1) & (cand <= ng)
            rc = np.array([params.driveline.total_ratio(int(g)) if 1 <= g <= ng else np.nan
                           for g in range(0, ng + 2)])[np.clip(cand, 0, ng + 1)]
            ra = np.array([params.driveline.total_ratio(int(g)) for g in range(1, ng + 1)]
                          )[alt - 1]
            better = ok & (ww > 1.0) & (np.abs(ws_other - rc * ww) < np.abs(ws_other - ra * ww))
            alt = np.where(better, cand, alt)
        gear = np.where(other_only, np.clip(alt, 1, ng), gear)
    kind = np.where(deg & (kind == COUPLED), SHIFT, kind)
    # a neutral the speeds contradict: the transmission carries an unknown torque
    kind = np.where((kind == NEUTRAL) & speeds_coupled(log, params, gear, sl), SHIFT, kind)
    gear = np.where(kind == NEUTRAL, 0, gear)
    return np.stack([ec, gear, kind, deg.astype(np.int64)], axis=1)


DISCRETE = ("gear", "clutch1_engaged", "clutch2_engaged", "engine_clutch_state",
            *DEGRADING_FLAGS)


def median_step(t: np.ndarray) -> float:
    """``np.median(np.diff(t))``, exactly, without the sort on (nearly) uniform time:
    the median of a subsample is checked to be both middle order statistics by two
    counts; otherwise the full median."""
    d = np.diff(np.asarray(t, dtype=np.float64))
    m = d.size
    if m < 256:
        return float(np.median(d))
    c = np.median(d[::max(1, m // 4096)])
    below = int(np.count_nonzero(d < c))
    upto = int(np.count_nonzero(d <= c))
    if below <= (m - 1) // 2 and m // 2 < upto:
        return float(c)
    return float(np.median(d))


def change_starts(log: Log, sl: slice = slice(None), names=DISCRETE,
                  extra: tuple[np.ndarray, ...] = ()) -> np.ndarray:
    """Indices (into ``sl``, > 0) where any of the signals ``names`` the log has, or
    any of the whole-log arrays ``extra``, changes value (NaN counts as a change)."""
    present = [log[k] for k in names if k in log] + list(extra)
    n = len(log.time[sl])
    if n < 2 or not present:
        return np.zeros(0, np.int64)
    ne = np.zeros(n - 1, dtype=bool)
    tmp = np.empty(n - 1, dtype=bool)
    for x in present:
        x = x[sl]
        np.not_equal(x[1:], x[:-1], out=tmp)
        ne |= tmp
    return np.flatnonzero(ne) + 1


def mode_code(keys: np.ndarray) -> np.ndarray:
    return ((keys[..., 0] * 64 + keys[..., 1]) * 4 + keys[..., 2]) * 2 + keys[..., 3]


def dense_runs(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    code = mode_code(keys)
    starts = np.r_[0, np.flatnonzero(np.diff(code)) + 1] if code.size else np.zeros(0, int)
    return np.r_[starts, code.size].astype(np.int64), keys[starts]


def mode_runs(log: Log, params: Params, sl: slice = slice(None), *,
              slip_threshold: float | None = None, starts: np.ndarray | None = None,
              signals: tuple[np.ndarray, np.ndarray] | None = None
              ) -> tuple[np.ndarray, np.ndarray]:
    """The runs of equal :func:`sample_modes` keys: ``edges`` (r+1,) and ``keys``
    (r, 4), without the per-sample keys.

    The discrete signals (:data:`DISCRETE`) are constant between their change points
    (``starts``, :func:`change_starts` when None); within such a stretch only the DCT
    slip test (in gear, own clutch engaged) and a shift's preselected gear depend on
    the sample, and only those are evaluated per sample. ``starts`` must include the
    change points of ``signals`` (:func:`mode_signals`, computed when None). Equal to
    ``sample_modes`` run-length encoded (tests/estimators/test_kalman.py).
    """
    if slip_threshold is None:
        slip_threshold = params.modes.dct_slip_threshold
    if signals is None:
        signals = mode_signals(log, params)
    n = len(log.time[sl])
    s0 = sl.start or 0
    dense = lambda: dense_runs(sample_modes(  # noqa: E731
        log, params, sl, slip_threshold=slip_threshold, signals=signals))
    if n < 2:
        return dense()
    if starts is None:
        starts = change_starts(log, sl, extra=signals)
    if starts.size > n // 64:
        return dense()
    e = np.r_[0, starts, n].astype(np.int64)
    at = e[:-1] + s0
    gear, c1, c2, ec, deg = _discrete_at(log, signals, at)
    odd = gear % 2 == 1
    neutral = (gear <= 0) | (~c1 & ~c2)
    own = np.where(odd, c1 & ~c2, c2 & ~c1)
    other = np.where(odd, c2 & ~c1, c1 & ~c2)
    shafts = "input_shaft1_speed" in log and "input_shaft2_speed" in log
    if not shafts:
        ratios = np.array((1.0,) + tuple(params.driveline.total_ratio(g)
                                         for g in range(1, len(params.driveline.gear_ratios) + 1)))
    wm_all = log["motor_speed"]
    out_s: list[int] = []
    out_k: list[tuple] = []

    def put(st: int, key: tuple) -> None:
        if not out_k or out_k[-1] != key:
            out_s.append(st)
            out_k.append(key)

    for j in range(at.size):
        a, b = int(e[j]), int(e[j + 1])
        ecj, dj = int(ec[j]), int(deg[j])
        g = int(gear[j])
        if neutral[j]:
            if g > 0:       # in gear with both clutches open: unless the speeds say not
                ok = speeds_coupled(log, params, np.full(b - a, g), slice(s0 + a, s0 + b))
                cut = np.flatnonzero(ok[1:] != ok[:-1]) + 1
                for i in np.r_[0, cut].tolist():
                    put(a + i, (ecj, g, SHIFT, dj) if ok[i] else (ecj, 0, NEUTRAL, dj))
            else:
                put(a, (ecj, 0, NEUTRAL, dj))
            continue
        if dj and own[j]:      # degraded in gear: the wheel side is cut (kind shift)
            put(a, (ecj, g, SHIFT, dj))
        elif own[j]:
            lo, hi = s0 + a, s0 + b
            if shafts:
                wc = log["input_shaft1_speed" if odd[j] else "input_shaft2_speed"][lo:hi]
                t = np.subtract(wm_all[lo:hi], wc)
            else:
                t = np.multiply(log["wheel_speed"][lo:hi], ratios[min(max(g, 0), ratios.size - 1)])
                np.subtract(wm_all[lo:hi], t, out=t)
            np.abs(t, out=t)
            ok = t < slip_threshold
            cut = np.flatnonzero(ok[1:] != ok[:-1]) + 1
            for i in np.r_[0, cut].tolist():
                put(a + i, (ecj, g, COUPLED if ok[i] else SHIFT, dj))
        elif other[j]:
            ed, ks = dense_runs(sample_modes(log, params, slice(s0 + a, s0 + b),
                                              slip_threshold=slip_threshold,
                                              signals=signals))
            for i, kk in zip(ed[:-1].tolist(), ks.tolist()):
                put(a + i, tuple(kk))
        else:
            put(a, (ecj, g, SHIFT, dj))
    return np.array(out_s + [n], dtype=np.int64), np.array(out_k, dtype=np.int64)


