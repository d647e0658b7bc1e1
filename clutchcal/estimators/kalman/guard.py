"""What bounds the Kalman filter's and smoother's estimates, and what the engine side
contributes to them (:func:`clutchcal.estimators.kalman.filtering.kalman_estimate`).

- :func:`bounded`: where an estimate is non-finite, beyond ``[kalman]
  divergence_factor`` times the log's engine plus motor torque (:func:`torque_bound`)
  or beyond the clutch's logged capacity (:func:`capacity_bound`), the forward
  observer's estimate stands in;
- :func:`engine_side_slow`: with the engine clutch locked and the wheel side coupled
  (:func:`locked_coupled`), the estimate's part slower than ``[kalman]
  locked_crossover_time`` is the forward observer's.
"""

from __future__ import annotations

import numpy as np

from clutchcal.estimators.kalman.model import COUPLED, ModelData
from clutchcal.params import Kalman
from clutchcal.signals import CLUTCH_LOCKED, CLUTCH_OPEN, Log


def torque_bound(log: Log, ci: float, factor: float, margin: float) -> float:
    """[N m] ``factor`` times the log's largest ``|C_i T'_e,n| + |T_m|``, plus
    ``margin`` (``[kalman] divergence_factor`` and ``divergence_margin``): no clutch
    carries more than the engine and motor can drive."""
    te = np.abs(log["engine_torque_nominal"]) * abs(ci)
    tm = np.abs(log["motor_torque"])
    peak = float(np.nanmax(te, initial=0.0)) + float(np.nanmax(tm, initial=0.0))
    return factor * peak + margin


def locked_coupled(md: ModelData) -> tuple[np.ndarray, np.ndarray]:
    """(n,) bool twice: the engine clutch locked, in gear, the wheel side coupled and
    not degraded; and the engine clutch not open."""
    ok = np.array([mo.key[0] == CLUTCH_LOCKED and mo.key[2] == COUPLED and mo.key[3] == 0
                   for mo in md.modes])
    closed = np.array([mo.key[0] != CLUTCH_OPEN for mo in md.modes])
    return ok[md.mode], closed[md.mode]


def engine_side_slow(log: Log, est: np.ndarray, engine_side: np.ndarray,
                      where: np.ndarray, closed: np.ndarray, tau: float, *,
                      zero_phase: bool, weight: bool = False) -> np.ndarray:
    """Replace, in place, the slow part of ``est`` by ``engine_side``'s where ``where``.

    In a locked, coupled driveline the clutch torque is the engine side's algebraic
    value, ``C_i T'_e,n + ΔT_e - J_d ω̇``; beyond the engine torque error's correlation
    time ΔT_e has no mean, so a slow difference from the engine side alone (the forward
    observer, eq. 15-16) is the wheel side's model error (J_M, J_v, shaft, road load
    and grade, which the model cannot tell from ΔT_e there), not clutch torque. The
    difference ``engine_side - est`` over ``where`` (0 elsewhere) is low-passed (first
    order, time constant ``tau``; forward and backward for the smoother) and added,
    per log segment: the estimate keeps its fast part, and the correction fades out
    with ``tau`` after ``where`` ends (but is 0 where the clutch is open, ``closed``
    False: an open clutch carries nothing). Returns ``where``; with ``weight``, the
    low-passed indicator of ``where`` instead, (n,) in [0, 1]: how much of the estimate
    is the engine side's slow part there (``est``, ``engine_side`` are then unused).
    """
    if weight:
        w = np.zeros(est.shape[0])
        for a, b in log.segments:
            if b - a < 2:
                continue
            dt = float(np.median(np.diff(log.time[a:b])))
            al = float(np.exp(-dt / tau))
            c = (zero_phase_lowpass if zero_phase else lowpass_from_rest)(
                where[a:b].astype(np.float64), al)
            w[a:b] = np.where(closed[a:b], c, 0.0)
        return w
    for a, b in log.segments:
        if b - a < 2:
            continue
        dt = float(np.median(np.diff(log.time[a:b])))
        al = float(np.exp(-dt / tau))
        f, e = engine_side[a:b], est[a:b]
        d = np.where(where[a:b] & np.isfinite(f) & np.isfinite(e), f - e, 0.0)
        c = (zero_phase_lowpass if zero_phase else lowpass_from_rest)(d, al)
        est[a:b] += np.where(closed[a:b], c, 0.0)
    return where


def lowpass_from_rest(d: np.ndarray, al: float) -> np.ndarray:
    """The first-order low pass ``(1-al)/(1 - al z⁻¹)`` from rest (unit gain at DC):
    ``scipy.signal.lfilter``'s result by the compiled :func:`._kernels.lfilter3` (no
    scipy.signal import at ``estimate``)."""
    from clutchcal.estimators import _kernels

    num = np.array([1.0 - al, 0.0, 0.0])
    den = np.array([1.0, -al, 0.0])
    x = np.ascontiguousarray(d, dtype=np.float64)
    return _kernels.lfilter3(num, den, x, np.empty_like(x))


def zero_phase_lowpass(d: np.ndarray, al: float) -> np.ndarray:
    """:func:`lowpass_from_rest` forward, then backward (zero phase, the pole ``al``
    twice)."""
    return lowpass_from_rest(lowpass_from_rest(d, al)[::-1], al)[::-1]


def bounded(est: np.ndarray, fallback: np.ndarray, bound: float,
             cap: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Where ``est`` is non-finite, beyond ``bound`` or beyond ``cap`` (per sample),
    ``fallback`` stands in (in place). Returns those samples and the capacity ones."""
    bad = ~np.isfinite(est) | (np.abs(est) > bound)
    over = np.zeros(est.shape[0], dtype=bool) if cap is None else (np.abs(est) > cap) & ~bad
    bad |= over
    est[bad] = fallback[bad]
    return bad, over


def capacity_bound(log: Log, tu: Kalman) -> np.ndarray | None:
    """(n,) [N m] ``capacity_factor |T_ec,nom| + capacity_margin`` where the log has
    the nominal capacity (NaN: no bound there), else None."""
    if not tu.capacity_factor or "clutch_torque_nominal" not in log:
        return None
    c = np.abs(log["clutch_torque_nominal"]) * tu.capacity_factor + tu.capacity_margin
    return np.where(np.isfinite(c), c, np.inf)
