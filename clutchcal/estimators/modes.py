"""Operating states the estimators switch on, derived per sample from a log's arrays.

- the engine clutch state (open / slipping / locked), from ``engine_clutch_state`` or,
  without it, from the speeds and the nominal capacity;
- the reverse path's equation (eq. 22, 23 or 25) and the total ratio ``i_t i_f`` of the
  gear on the engaged input shaft;
- the idle-charging windows of §3.3 (neutral, engine clutch locked, engine running).

Convention (the usual DCT layout, and the simulator's): clutch 1 / input shaft 1 carry
the odd gears, clutch 2 / input shaft 2 the even gears.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from clutchcal.estimators import _kernels
from clutchcal.estimators._kernels import EMPTY, f64
from clutchcal.params import RPM
from clutchcal.signals import CLUTCH_LOCKED, CLUTCH_OPEN, CLUTCH_SLIPPING

#: Samples per piece of the mode functions that run over a whole log.
_CHUNK = 1 << 16

#: Flags that switch eq. (28) to its degraded gains (and that the Kalman model treats as
#: unmodelled load: brakes, ABS, TCS).
DEGRADING_FLAGS = ("brake_active", "abs_active", "tcs_active")

#: Reverse-path equation per sample.
NEUTRAL, SHAFT1, SHAFT2 = 0, 1, 2

#: Engine speed above which the engine counts as running [rad/s].
ENGINE_RUNNING_SPEED = 500.0 * RPM
#: Speed difference below which the engine clutch counts as locked [rad/s].
LOCK_SPEED_TOLERANCE = 20.0 * RPM
#: Wheel speed below which the gear is taken from the bus, not from speeds [rad/s].
RATIO_MIN_WHEEL_SPEED = 1.0


def clutch_state(engine_speed: np.ndarray, motor_speed: np.ndarray,
                 clutch_torque_nominal: np.ndarray | None,
                 reported: np.ndarray | None = None) -> np.ndarray:
    """Engine clutch state 0 open, 1 slipping, 2 locked (``engine_clutch_state``).

    The reported state is used when the log has it; otherwise locked where
    ``|ω_e - ω_m|`` is below :data:`LOCK_SPEED_TOLERANCE` and the nominal capacity is
    positive (or unknown), open where the capacity is below 1 N m, slipping otherwise.
    """
    args = (engine_speed, motor_speed, clutch_torque_nominal, reported)
    n = max((np.shape(a)[0] for a in args if a is not None and np.ndim(a) > 0), default=0)
    if n > _CHUNK:       # cache-sized pieces: no log-sized temporaries
        out = np.empty(n, dtype=np.int8)
        for s in range(0, n, _CHUNK):
            sl = slice(s, min(s + _CHUNK, n))
            out[sl] = clutch_state(*(a if a is None or np.ndim(a) == 0 else a[sl]
                                     for a in args))
        return out
    if reported is not None:
        return np.rint(reported).astype(np.int8)
    locked = np.abs(engine_speed - motor_speed) < LOCK_SPEED_TOLERANCE
    if clutch_torque_nominal is None:
        return np.where(locked, CLUTCH_LOCKED, CLUTCH_OPEN).astype(np.int8)
    open_ = clutch_torque_nominal < 1.0
    return np.where(open_, CLUTCH_OPEN,
                    np.where(locked, CLUTCH_LOCKED, CLUTCH_SLIPPING)).astype(np.int8)


def _gear_int(gear: np.ndarray) -> np.ndarray:
    """The reported gear as small integers (rounded; negative means reverse/invalid)."""
    g = np.asarray(gear)
    if g.dtype.kind in "iu":
        return g.astype(np.int16, copy=False)
    return np.rint(g).astype(np.int16)


def reverse_mode(gear: np.ndarray, clutch1: np.ndarray, clutch2: np.ndarray) -> np.ndarray:
    """Which equation the reverse path uses: eq. (22), (23) or (25).

    Eq. (25) (:data:`NEUTRAL`) in neutral (gear 0) or with both DCT clutches open; eq.
    (22) with clutch 1 engaged only, eq. (23) with clutch 2 only; with both engaged
    (the torque phase of a shift) the shaft of the reported gear's parity (odd: 1).
    """
    c1, c2 = clutch1 > 0.5, clutch2 > 0.5
    g = _gear_int(gear)
    odd = (g & 1).astype(bool)
    # c1 only -> 1, c2 only -> 2, both -> by parity; computed as small integers
    mode = c1.astype(np.int8)
    mode += c2.view(np.int8) * 2
    both = mode == 3
    if np.any(both):
        mode[both] = np.where(odd[both], SHAFT1, SHAFT2)
    mode[g <= 0] = NEUTRAL
    return mode


def engaged_ratio(mode: np.ndarray, gear: np.ndarray, wheel_speed: np.ndarray,
                  shaft1: np.ndarray | None, shaft2: np.ndarray | None,
                  gear_ratios: tuple[float, ...], final_drive: tuple[float, ...]
                  ) -> np.ndarray:
    """Total ratio ``i_t i_f`` of the gear on the engaged shaft (1 in neutral) [-].

    The bus reports the gear late in a shift (the on-coming shaft is already engaged),
    so where the input shaft speed is known and the wheels turn, the gear is the one of
    that shaft's parity whose ratio is nearest ``ω_c / ω_w`` in log scale (compared as
    ``|ω_c| > sqrt(R_a R_b) |ω_w|`` against the geometric midpoints, no logarithms);
    otherwise the reported gear (clipped to the gears there are).
    """
    ratios = np.asarray(gear_ratios, dtype=np.float64) * np.asarray(final_drive)
    lut, (mids1, mids2, base) = _ratio_tables(tuple(ratios.tolist()))
    shafts = shaft1 is not None and shaft2 is not None
    return _kernels.engaged_ratio(
        np.ascontiguousarray(mode, dtype=np.int8), f64(gear), f64(wheel_speed),
        f64(shaft1) if shafts else EMPTY, f64(shaft2) if shafts else EMPTY,
        ratios, lut, mids1, mids2, base, RATIO_MIN_WHEEL_SPEED,
        np.empty(np.shape(mode)[0]))


def engaged_ratio_reference(mode, gear, wheel_speed, shaft1, shaft2, gear_ratios,
                            final_drive) -> np.ndarray:
    """Reference path of :func:`engaged_ratio`: a plain per-sample loop, nearest ratio
    of the engaged shaft's gears in log scale."""
    ratios = [float(g) * float(f) for g, f in zip(gear_ratios, final_drive)]
    ng = len(ratios)
    out = []
    for k in range(len(mode)):
        md = int(mode[k])
        if md == NEUTRAL:
            out.append(1.0)
            continue
        w = abs(float(wheel_speed[k]))
        if shaft1 is not None and shaft2 is not None and w > RATIO_MIN_WHEEL_SPEED:
            par = 0 if md == SHAFT1 else 1           # gear index parity: 0 -> odd gears
            cand = [ratios[i] for i in range(ng) if i % 2 == par] or [1.0]
            sh = abs(float(shaft1[k] if md == SHAFT1 else shaft2[k]))
            out.append(min(cand, key=lambda r: abs(np.log(sh / w) - np.log(r))
                           if sh > 0 else r))
        else:
            gk = float(gear[k])
            g = min(max(int(round(gk)) if np.isfinite(gk) else 0, 1), ng)   # NaN: none
            out.append(ratios[g - 1])
    return np.asarray(out)


_NEVER = 1e300   # a midpoint ratio no shaft speed reaches (|ω_w| > 1 where used)


@lru_cache(maxsize=16)
def _ratio_tables(ratios: tuple[float, ...]
                  ) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray, int]]:
    """``(lut, (mids_1, mids_2, base))`` of :func:`engaged_ratio`: the ratios of each
    shaft's gears in ascending order (``[1.0]`` for a shaft without gears), shaft 2's
    from ``base`` on; the geometric midpoints per shaft, padded to a common length."""
    ratios_ = np.asarray(ratios)
    ng = ratios_.shape[0]
    lut: list[float] = []
    mids = []
    base = 0
    for par in (0, 1):                       # gear index parity: 0 -> odd
        cand = np.arange(ng)[np.arange(ng) % 2 == par]
        order = cand[np.argsort(ratios_[cand])]
        if par == 1:
            base = len(lut)
        lut += list(ratios_[order]) if order.size else [1.0]
        mids.append(np.sqrt(ratios_[order][1:] * ratios_[order][:-1]) if order.size > 1
                    else np.empty(0))
    k = max(m.size for m in mids)
    mids = [np.concatenate((m, np.full(k - m.size, _NEVER))) for m in mids]
    return np.asarray(lut), (mids[0], mids[1], base)


def idle_charging(gear: np.ndarray, clutch1: np.ndarray, clutch2: np.ndarray,
                  state: np.ndarray, engine_speed: np.ndarray,
                  engine_torque_nominal: np.ndarray, *, min_torque: float = 5.0
                  ) -> np.ndarray:
    """Idle-charging windows of §3.3: neutral, engine clutch locked, engine running.

    Neutral is gear 0 with both DCT clutches open (no torque through the transmission,
    so eq. 25 holds, and no launch about to begin); running is ``ω_e`` above :data:`ENGINE_RUNNING_SPEED` with a raw
    nominal torque above ``min_torque`` [N m] (the law's gain is proportional to it).
    """
    return _kernels.idle_charging(
        f64(gear), f64(clutch1), f64(clutch2), np.ascontiguousarray(state, np.int8),
        f64(engine_speed), f64(engine_torque_nominal), CLUTCH_LOCKED,
        ENGINE_RUNNING_SPEED, float(min_torque), np.empty(np.shape(gear)[0], dtype=bool))


def shifting(mode: np.ndarray, gear: np.ndarray, clutch1: np.ndarray,
             clutch2: np.ndarray) -> np.ndarray:
    """DCT shifts: both clutches engaged (torque phase) or the engaged clutch not the
    one of the reported gear (inertia phase, before the bus reports the new gear).

    Eq. (22)/(23) assume one transmission clutch carries the torque (§3.2: the engine
    clutch is not actuated during shifts, so the paper leaves them out).
    """
    g = _gear_int(gear)
    both = (clutch1 > 0.5) & (clutch2 > 0.5)
    # wrong: shaft 1 (mode 1) with an even gear or shaft 2 (mode 2) with an odd one,
    # i.e. mode == SHAFT1 + (g odd)
    par = (g & 1).astype(np.int8)
    par += np.int8(SHAFT1)
    both |= mode == par
    both &= g > 0
    return both


def hold(flag: np.ndarray, time: np.ndarray, seconds: float) -> np.ndarray:
    """``flag`` extended by ``seconds`` after each time it clears."""
    if seconds <= 0 or not np.any(flag):
        return flag
    idx = np.where(flag, np.arange(flag.shape[0]), -1)
    last = np.maximum.accumulate(idx)
    t_last = np.where(last >= 0, time[np.maximum(last, 0)], -np.inf)
    return flag | (time - t_last <= seconds)
