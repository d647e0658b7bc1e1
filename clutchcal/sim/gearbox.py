"""The transmission's control: shift schedule, launch, DCT and AMT shifts.

Odd gears are on input shaft 1 (clutch 1), even gears on shaft 2 (clutch 2), for any
number of gears. The schedule upshifts from gear k above ``shift_up_kph[k-1] +
shift_throttle_kph · throttle`` and downshifts below that less
``shift_hysteresis_kph`` (:class:`~clutchcal.sim.truth.TrueVehicle`); a shift
preselects the target on the idle shaft, then

- DCT: clutch to clutch: a torque phase (0.2 s) hands the torque over, an inertia
  phase brings the motor to the new gear's speed until the on-coming clutch locks;
- AMT: through a torque interruption: the driver's torque ramps out while the
  off-going clutch opens, both clutches stay open while the motor synchronises its
  speed (speed control), the on-coming clutch closes while the torque ramps back in.

The reported gear is the old one until the on-coming clutch locks. The functions are
compiled into the plant's loop (:mod:`clutchcal.sim._jit`).
"""

from __future__ import annotations

from clutchcal.params import RPM
from clutchcal.sim._state import (
    AMT_CLOSE, C_C1, C_C2, C_GEAR, C_GEAR1, C_GEAR2, CHARGE, DT_CONTROL, ENGAGING,
    F_MOTOR_I, F_SHIFT_S, INERTIA_PHASE, NO_SHIFT, S_GEAR, S_GEAR1, S_GEAR2, S_LAUNCHING,
    S_MODE, S_NEUTRAL, S_PHASE, S_SHIFT, S_SHIFT_FROM, S_SHIFT_TO, STOP, SYNCING,
    TORQUE_PHASE)
from clutchcal.sim.powertrain import V_AMT, V_AMT_TIME, V_DCT_CAP, V_N_GEARS, V_SHIFT_HYST, V_SHIFT_THR


def schedule(si, vp, up_kph, v_kph, throttle):
    """The gear the shift schedule wants from the engaged one."""
    g = si[S_GEAR]
    thr = vp[V_SHIFT_THR]
    if g < vp[V_N_GEARS] and v_kph > up_kph[g - 1] + thr * throttle:
        return g + 1
    if g > 1 and v_kph < up_kph[g - 2] + thr * throttle - vp[V_SHIFT_HYST]:
        return g - 1
    return g



def transmission(si, sf, cmd, vp, ratio, up_kph, state, t_in, driver, v, wm, wt,
                 throttle, c1_locked, c2_locked):
    """Neutral, launch, shift schedule and shifts: the transmission clutch commands."""
    hold = min(vp[V_DCT_CAP], 1.4 * t_in + 80.0)
    # Table 2: neutral at a stop in charge mode
    want_neutral = si[S_MODE] == CHARGE and state == STOP and si[S_SHIFT] == NO_SHIFT
    if want_neutral and si[S_NEUTRAL] == 0 and v < 0.3:
        si[S_NEUTRAL] = 1
        si[S_GEAR], si[S_GEAR1], si[S_GEAR2] = 1, 1, 2
    if si[S_NEUTRAL] != 0 and state != STOP:
        si[S_NEUTRAL] = 0
        si[S_LAUNCHING] = 1
    cap1 = cap2 = 0.0
    gear = si[S_GEAR]
    if si[S_NEUTRAL] != 0:
        pass
    elif si[S_SHIFT] != NO_SHIFT:
        on = 0 if si[S_SHIFT_TO] % 2 == 1 else 1
        locked_on = c1_locked if on == 0 else c2_locked
        if vp[V_AMT] > 0.0:
            cap1, cap2 = amt_shift_step(si, sf, vp, ratio, wm, wt, hold, locked_on)
        else:
            cap1, cap2 = dct_shift_step(si, sf, ratio, wm, wt, t_in, hold, locked_on)
    else:
        target = schedule(si, vp, up_kph, v * 3.6, throttle)
        on = 0 if gear % 2 == 1 else 1
        ph = si[S_PHASE]
        cap = hold
        if target != gear and ph != SYNCING and ph != ENGAGING:
            si[S_SHIFT] = TORQUE_PHASE
            si[S_SHIFT_TO] = target
            si[S_SHIFT_FROM] = gear
            sf[F_SHIFT_S] = 0.0
            if on == 0:
                si[S_GEAR2] = target
            else:
                si[S_GEAR1] = target
        elif si[S_LAUNCHING] != 0:
            # launch from standstill with the clutch slipping (charge mode): the
            # clutch carries the driver's demand and holds the engine near 1400 rpm
            cap = driver + 5.0 * (wm - 1400.0 * RPM)
            cap = min(max(cap, 0.0), hold)
            if wt * ratio[gear] >= wm - 1.0:
                si[S_LAUNCHING] = 0
        if on == 0:
            cap1 = cap
        else:
            cap2 = cap
    cmd[C_C1] = cap1
    cmd[C_C2] = cap2
    cmd[C_GEAR1] = si[S_GEAR1]
    cmd[C_GEAR2] = si[S_GEAR2]
    cmd[C_GEAR] = 0 if si[S_NEUTRAL] != 0 else si[S_GEAR]


def dct_shift_step(si, sf, ratio, wm, wt, t_in, hold, locked_on):
    """A clutch-to-clutch shift: torque phase (0.2 s), then inertia phase until the
    on-coming clutch locks. Returns the capacities of clutch 1 and 2 [N m]."""
    to = si[S_SHIFT_TO]
    off = 0 if si[S_SHIFT_FROM] % 2 == 1 else 1
    c_off = c_on = 0.0
    sf[F_SHIFT_S] += DT_CONTROL
    s = sf[F_SHIFT_S]
    if si[S_SHIFT] == TORQUE_PHASE:
        f = min(1.0, s / 0.2)
        c_off = hold * (1.0 - f)
        c_on = (t_in + 30.0) * f
        if f >= 1.0:
            si[S_SHIFT] = INERTIA_PHASE
            sf[F_SHIFT_S] = 0.0
    else:
        # inertia phase: the excess torque that synchronises the motor ramps in and
        # fades with the remaining slip, so the speed lands softly on the new gear
        slip = abs(wm - ratio[to] * wt)
        excess = 10.0 + 80.0 * min(1.0, s / 0.15) * min(1.0, slip / (300.0 * RPM))
        c_on = t_in + excess
        if locked_on or s > 1.5:
            si[S_GEAR] = to
            si[S_SHIFT] = NO_SHIFT
            c_on = hold
    return (c_off, c_on) if off == 0 else (c_on, c_off)


#: Shares of ``amt_shift_time``: torque out, least synchronisation, closing.
AMT_OUT, AMT_SYNC, AMT_CLOSE_SHARE = 0.3, 0.3, 0.4
#: The AMT's synchronisation is done when the motor is this close to the new gear's
#: input speed [rad/s]; a phase that has not ended after 4 nominal times ends anyway.
AMT_SYNC_TOL = 20.0 * RPM
#: Time constant of the AMT's motor speed synchronisation, as a share of the shift time.
AMT_SYNC_TAU = 0.1
AMT_TIMEOUT = 4.0


def amt_torque_factor(si, sf, vp):
    """The share of the driver's torque an AMT shift lets through (1 outside one)."""
    ph = si[S_SHIFT]
    s, total = sf[F_SHIFT_S], vp[V_AMT_TIME]
    if ph == TORQUE_PHASE:
        return max(0.0, 1.0 - s / (AMT_OUT * total))
    if ph == INERTIA_PHASE:
        return 0.0
    if ph == AMT_CLOSE:
        return min(1.0, s / (AMT_CLOSE_SHARE * total))
    return 1.0


def amt_shift_step(si, sf, vp, ratio, wm, wt, hold, locked_on):
    """An AMT-like shift through a torque interruption: the off-going clutch opens as
    the torque ramps out, both clutches stay open while the motor synchronises, the
    on-coming clutch closes. Returns the capacities of clutch 1 and 2 [N m]."""
    to = si[S_SHIFT_TO]
    off = 0 if si[S_SHIFT_FROM] % 2 == 1 else 1
    total = vp[V_AMT_TIME]
    c_off = c_on = 0.0
    sf[F_SHIFT_S] += DT_CONTROL
    s = sf[F_SHIFT_S]
    ph = si[S_SHIFT]
    if ph == TORQUE_PHASE:
        f = min(1.0, s / (AMT_OUT * total))
        c_off = hold * (1.0 - f)
        if f >= 1.0:
            si[S_SHIFT] = INERTIA_PHASE
            sf[F_SHIFT_S] = 0.0
            sf[F_MOTOR_I] = 0.0
    elif ph == INERTIA_PHASE:
        slip = abs(wm - ratio[to] * wt)
        if (slip < AMT_SYNC_TOL and s >= AMT_SYNC * total) or s > AMT_TIMEOUT * total:
            si[S_SHIFT] = AMT_CLOSE
            sf[F_SHIFT_S] = 0.0
    else:
        f = min(1.0, s / (AMT_CLOSE_SHARE * total))
        c_on = hold * f
        if (locked_on and f >= 1.0) or s > AMT_TIMEOUT * total:
            si[S_GEAR] = to
            si[S_SHIFT] = NO_SHIFT
            c_on = hold
    return (c_off, c_on) if off == 0 else (c_on, c_off)


