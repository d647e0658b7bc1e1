"""The Kalman model's modes and the torque constant it scales the engine torque with.

Each sample of a log gets a mode key ``(engine_clutch_state, gear, kind, degraded)``
(:func:`sample_modes`; :func:`mode_runs` evaluates it per run of the discrete signals),
kind being neutral, coupled or shift (a DCT clutch slipping, detected from the motor
against the input-shaft speed beyond ``[kalman] dct_slip_threshold``).
:func:`estimate_torque_constant` fits C_i of eq. (26) over neutral idle charging
(eq. 25) when no calibrated value is given. Split from :mod:`.kalman_model`, which
builds the per-mode systems.
"""

from __future__ import annotations

import numpy as np

from clutchcal.estimators.modes import DEGRADING_FLAGS
from clutchcal.params import Params
from clutchcal.signals import CLUTCH_LOCKED, CLUTCH_OPEN, CLUTCH_SLIPPING, Log

NEUTRAL, COUPLED, SHIFT = 0, 1, 2


# -- torque constant ----------------------------------------------------------------

def estimate_torque_constant(log: Log, params: Params, *, min_samples: int = 50,
                             _starts: np.ndarray | None = None) -> float:
    """C_i of eq. (26) by least squares over neutral idle charging (eq. 25).

    With the engine clutch locked and the transmission in neutral, ``(J_d + J_m) ω̇ =
    C_i T'_e,n + T_m``; the speeds are differentiated centrally (offline) after a
    light smoothing. Returns 1.0 when the log has fewer than ``min_samples`` such
    samples or the fit is not physical (outside 0.5–2).
    """
    need = ("engine_speed", "motor_speed", "engine_torque_nominal", "motor_torque")
    if any(n not in log for n in need) or len(log) < 10:
        return 1.0
    dt = median_step(log.time)
    n = len(log)
    k = max(1, int(round(0.02 / dt)))
    gear = log.get("gear", 0.0)
    c1, c2 = log.get("clutch1_engaged", 0.0), log.get("clutch2_engaged", 0.0)
    state = log.get("engine_clutch_state", np.nan)
    # the window mask is a function of the discrete signals: evaluated once per
    # stretch between their change points
    if _starts is None:
        _starts = change_starts(log)
    e = np.r_[0, _starts, n].astype(np.int64)
    at = e[:-1]
    raw = ((gear[at] == 0) | ((c1[at] == 0) & (c2[at] == 0))) & (state[at] == CLUTCH_LOCKED)
    rp = np.r_[False, raw, False]
    w0 = np.flatnonzero(rp[1:-1] & ~rp[:-2])
    w1 = np.flatnonzero(rp[1:-1] & ~rp[2:])
    # keep away from the edges of the windows (the derivative straddles them): a
    # sample counts when its ±2k neighbourhood is inside one window (run erosion)
    starts, stops = e[w0] + 2 * k, e[w1 + 1] - 2 * k
    keep = stops > starts
    starts, stops = starts[keep], stops[keep]
    if int(np.sum(stops - starts)) < min_samples:
        return 1.0
    te_all = log["engine_torque_nominal"]
    idx_l, acc_l = [], []
    ker = np.ones(2 * k + 1) / (2 * k + 1)
    for s0, s1 in zip(starts.tolist(), stops.tolist()):
        # the smoothed speed and its gradient, computed on a margin wide enough
        # that the values at s0..s1-1 equal those over the whole log
        lo, hi = max(0, s0 - k - 2), min(n, s1 + k + 2)
        w = 0.5 * (log["engine_speed"][lo:hi] + log["motor_speed"][lo:hi])
        ws = np.convolve(w, ker, mode="same")
        acc = np.gradient(ws, log.time[lo:hi])
        idx_l.append(np.arange(s0, s1))
        acc_l.append(acc[s0 - lo:s1 - lo])
    idx = np.concatenate(idx_l)
    acc_sel = np.concatenate(acc_l)
    te_sel = te_all[idx]
    big = np.abs(te_sel) > 5.0
    idx, acc_sel, te_sel = idx[big], acc_sel[big], te_sel[big]
    if idx.size < min_samples:
        return 1.0
    jt = params.driveline.engine_inertia + params.driveline.motor_inertia
    rhs = jt * acc_sel - log["motor_torque"][idx]
    c = float(np.dot(te_sel, rhs) / np.dot(te_sel, te_sel))
    return c if 0.5 <= c <= 2.0 else 1.0


# -- modes --------------------------------------------------------------------------

def sample_modes(log: Log, params: Params, sl: slice = slice(None), *,
                 slip_threshold: float = 2.0) -> np.ndarray:
    """(n, 4) int mode keys of each sample: engine clutch state, gear, kind, degraded.

    kind is neutral (gear 0 or no DCT clutch engaged), coupled (the gear's clutch alone
    engaged and not slipping by more than ``slip_threshold`` [rad/s]) or shift (a DCT
    clutch transmits an unknown torque: clutch-to-clutch shifts, launch slip).
    """
    n = len(log.time[sl])
    gear = np.rint(log.get("gear", 0.0)[sl]).astype(np.int64)
    c1 = log.get("clutch1_engaged", 0.0)[sl] > 0.5
    c2 = log.get("clutch2_engaged", 0.0)[sl] > 0.5
    if "engine_clutch_state" in log:
        ec = np.rint(log["engine_clutch_state"][sl]).astype(np.int64)
    else:  # derived from the speeds
        slip = np.abs(log["engine_speed"][sl] - log["motor_speed"][sl])
        ec = np.where(slip < 2.0, CLUTCH_LOCKED, CLUTCH_SLIPPING)
    ec = np.clip(ec, CLUTCH_OPEN, CLUTCH_LOCKED)
    odd = gear % 2 == 1
    own = np.where(odd, c1 & ~c2, c2 & ~c1)
    # a DCT clutch that is engaged but slips (launch, shifts) transmits an unknown
    # torque: detected from the motor speed against its input shaft (else the wheel)
    wm = log["motor_speed"][sl]
    if "input_shaft1_speed" in log and "input_shaft2_speed" in log:
        wc = np.where(odd, log["input_shaft1_speed"][sl], log["input_shaft2_speed"][sl])
    else:
        ratios = np.array((1.0,) + tuple(params.driveline.total_ratio(g)
                                         for g in range(1, len(params.driveline.gear_ratios) + 1)))
        wc = ratios[np.clip(gear, 0, ratios.size - 1)] * log["wheel_speed"][sl]
    own &= np.abs(wm - wc) < slip_threshold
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
    deg = np.zeros(n, dtype=bool)
    for f in DEGRADING_FLAGS:
        if f in log:
            deg |= log[f][sl] > 0.5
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


def change_starts(log: Log, sl: slice = slice(None), names=DISCRETE) -> np.ndarray:
    """Indices (into ``sl``, > 0) where any of the signals ``names`` the log has
    changes value (NaN counts as a change)."""
    present = [k for k in names if k in log]
    n = len(log.time[sl])
    if n < 2 or not present:
        return np.zeros(0, np.int64)
    ne = np.zeros(n - 1, dtype=bool)
    tmp = np.empty(n - 1, dtype=bool)
    for k in present:
        x = log[k][sl]
        np.not_equal(x[1:], x[:-1], out=tmp)
        ne |= tmp
    return np.flatnonzero(ne) + 1


def _code(keys: np.ndarray) -> np.ndarray:
    return ((keys[..., 0] * 64 + keys[..., 1]) * 4 + keys[..., 2]) * 2 + keys[..., 3]


def _dense_runs(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    code = _code(keys)
    starts = np.r_[0, np.flatnonzero(np.diff(code)) + 1] if code.size else np.zeros(0, int)
    return np.r_[starts, code.size].astype(np.int64), keys[starts]


def mode_runs(log: Log, params: Params, sl: slice = slice(None), *,
              slip_threshold: float = 2.0, starts: np.ndarray | None = None
              ) -> tuple[np.ndarray, np.ndarray]:
    """The runs of equal :func:`sample_modes` keys: ``edges`` (r+1,) and ``keys``
    (r, 4), without the per-sample keys.

    The discrete signals (:data:`DISCRETE`) are constant between their change points
    (``starts``, :func:`change_starts` when None); within such a stretch only the DCT
    slip test (in gear, own clutch engaged) and a shift's preselected gear depend on
    the sample, and only those are evaluated per sample. Equal to
    ``sample_modes`` run-length encoded (tests/test_kalman.py).
    """
    n = len(log.time[sl])
    s0 = sl.start or 0
    if "engine_clutch_state" not in log or n < 2:
        return _dense_runs(sample_modes(log, params, sl, slip_threshold=slip_threshold))
    if starts is None:
        starts = change_starts(log, sl)
    if starts.size > n // 64:
        return _dense_runs(sample_modes(log, params, sl, slip_threshold=slip_threshold))
    e = np.r_[0, starts, n].astype(np.int64)
    at = e[:-1] + s0
    gear = np.rint(log.get("gear", 0.0)[at]).astype(np.int64)
    c1 = log.get("clutch1_engaged", 0.0)[at] > 0.5
    c2 = log.get("clutch2_engaged", 0.0)[at] > 0.5
    ec = np.clip(np.rint(log["engine_clutch_state"][at]).astype(np.int64),
                 CLUTCH_OPEN, CLUTCH_LOCKED)
    deg = np.zeros(at.size, dtype=bool)
    for f in DEGRADING_FLAGS:
        if f in log:
            deg |= log[f][at] > 0.5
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
        if neutral[j]:
            put(a, (ecj, 0, NEUTRAL, dj))
            continue
        g = int(gear[j])
        if own[j]:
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
            ed, ks = _dense_runs(sample_modes(log, params, slice(s0 + a, s0 + b),
                                              slip_threshold=slip_threshold))
            for i, kk in zip(ed[:-1].tolist(), ks.tolist()):
                put(a + i, tuple(kk))
        else:
            put(a, (ecj, g, SHIFT, dj))
    return np.array(out_s + [n], dtype=np.int64), np.array(out_k, dtype=np.int64)


