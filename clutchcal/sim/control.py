"""Supervisory hybrid control of the paper's Tables 1–3, with TCU, TCS and ABS.

Every 10 ms the supervisor takes what the vehicle's controllers see (speeds, SOC,
pedals) and sets the plant's commands until the next tick.

- SOC modes (Table 1): charge below 30 %, normal 30–80 %, discharge above 80 %; leaving
  a mode needs 10 % of SOC past the threshold (debounce: charge mode ends at 40 %).
- Engine clutch (Table 1): engaged in charge mode except coasting and braking; in
  normal and discharge modes engaged while launching or accelerating with a torque
  demand above 40 % (hysteresis down to 30 %). Engagement is the P2 sequence: start
  the engine with the starter-generator, synchronise its speed with the motor's, close
  the clutch while it slips, lock (after 30 ms of lock seen).
- Transmission clutch (Table 2): open (neutral) at a stop in charge mode, so the
  engine charges the battery through the locked engine clutch (idle charging).
- Torque flow (Table 3): motor alone; motor plus engine above 40 % demand; engine to
  generator in charge mode; regenerative braking and coasting recuperation.
- Transmission: a speed/throttle shift schedule (``TrueVehicle.shift_up_kph``) over any
  number of gears, odd gears on input shaft 1 and even on 2. A DCT shifts clutch to
  clutch (torque phase, then inertia phase until the on-coming clutch locks); an AMT
  through a torque interruption (torque out, both clutches open while the motor
  synchronises, on-coming clutch closes). No engine clutch actuation while a shift
  runs, as the paper assumes (§3.2).
- TCS cuts the torque demand when the driven wheels' slip has exceeded its threshold
  for ``tcs_delay``; ABS releases the driven axle's brake on braking slip.

The supervisor is written as functions over a state held in two small arrays (integer
codes and floats, ``S_*`` and ``F_*``), writing the commands into a float array
(``C_*``), so that the plant's compiled 1 ms loop runs it (:mod:`clutchcal.sim._jit`);
:class:`Supervisor` wraps them for a single tick from Python.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from clutchcal.params import RPM
from clutchcal.sim._state import (  # noqa: F401  (the codes and layouts, re-exported)
    ACCEL, AMT_CLOSE, BRAKE, C_ABS, C_BRAKE_ACTIVE, C_BRAKE_FRONT, C_BRAKE_REAR, C_C1,
    C_C2, C_EC, C_FUEL, C_GEAR, C_GEAR1, C_GEAR2, C_LOAD, C_MODE, C_MOTOR, C_PHASE,
    C_SHIFT, C_STARTER, C_TCS, CHARGE, COAST, DISCHARGE, DT_CONTROL, ENGAGING,
    F_ABS, F_EC_CAP, F_LOCK_TIMER, F_MOTOR_I, F_OFF_TIMER, F_SPEED_I, F_TCS,
    INERTIA_PHASE, LAUNCH, LOCKED, N_COMMANDS, NO_SHIFT, NORMAL, OPEN, RELEASING,
    S_ENGINE_ON, S_FUEL, S_GEAR, S_MODE, S_NEUTRAL, S_PHASE, S_SHIFT, S_SHIFT_TO, S_TCS_TICKS,
    SLIP_ZERO_CAPACITY, STARTING, STOP, SYNCING, TORQUE_PHASE, initial_state)
from clutchcal.sim.gearbox import AMT_SYNC_TAU, amt_torque_factor, transmission
from clutchcal.sim.powertrain import (
    V_ABS_SLIP, V_AMT, V_AMT_TIME, V_C0, V_C2, V_EC_MAX, V_IDLE, V_J_DAMPER, V_J_ENGINE,
    V_J_MOTOR, V_MAP_SCALE, V_MOTOR_POWER, V_MOTOR_TORQUE, V_PEAK, V_RADIUS, V_STARTER,
    V_TCS_SLIP, V_TCS_TICKS, VehicleArrays, load_for, motor_limit, vehicle_arrays)
from clutchcal.sim.truth import ModelErrors, TrueVehicle


def update_mode(si, soc):
    """The SOC mode of Table 1 with its 10 % debounce."""
    md = si[S_MODE]
    if md == CHARGE and soc > 0.40:
        si[S_MODE] = NORMAL
    elif md == DISCHARGE and soc < 0.70:
        si[S_MODE] = NORMAL
    elif md == NORMAL and soc < 0.30:
        si[S_MODE] = CHARGE
    elif md == NORMAL and soc > 0.80:
        si[S_MODE] = DISCHARGE


def driving_state(throttle, brake, v):
    """STOP, BRAKE, COAST, LAUNCH or ACCEL from the pedals and the speed [m/s]."""
    if throttle < 0.02:
        if v < 0.3:
            return STOP
        return BRAKE if brake > 0.02 else COAST
    return LAUNCH if v < 4.0 else ACCEL


def engine_speed_control(sf, target, we, ff):
    """PI on engine speed giving a net torque demand [N m]."""
    e = target - we
    sf[F_SPEED_I] += 40.0 * e * DT_CONTROL
    sf[F_SPEED_I] = min(max(sf[F_SPEED_I], -60.0), 80.0)
    return ff + 4.0 * e + sf[F_SPEED_I]


def motor_speed_control(sf, target, wm, ff):
    """PI on motor speed giving a motor torque [N m]."""
    e = target - wm
    sf[F_MOTOR_I] += 30.0 * e * DT_CONTROL
    sf[F_MOTOR_I] = min(max(sf[F_MOTOR_I], -150.0), 150.0)
    return ff + 3.0 * e + sf[F_MOTOR_I]


def sup_step(si, sf, cmd, vp, ratio, up_kph, wot_w, wot_t, t, we, wm, wt, ww, v, soc,
             throttle, brake, ec_locked, c1_locked, c2_locked):
    """One 10 ms tick: update the state ``si``, ``sf`` and write the commands ``cmd``."""
    cmd[:] = 0.0
    update_mode(si, soc)
    state = driving_state(throttle, brake, v)
    mode = si[S_MODE]
    cmd[C_MODE] = mode
    c0, c2 = vp[V_C0], vp[V_C2]

    # driver demand at the transmission input [N m]
    demand = throttle * (vp[V_PEAK] + vp[V_MOTOR_TORQUE])

    # -- TCS and ABS (slip of the driven wheels against the body) --------------------
    slip = (ww * vp[V_RADIUS] - v) / max(v, 1.5)
    thr_tcs = vp[V_TCS_SLIP]
    if slip > thr_tcs and throttle > 0.02:
        si[S_TCS_TICKS] += 1
        if si[S_TCS_TICKS] > vp[V_TCS_TICKS]:  # the slip has lasted tcs_delay
            sf[F_TCS] = max(0.05, sf[F_TCS] - 0.08)
    else:
        si[S_TCS_TICKS] = 0
        if slip < min(0.03, 0.5 * thr_tcs):
            sf[F_TCS] = min(1.0, sf[F_TCS] + 0.012)
    cmd[C_TCS] = 1.0 if sf[F_TCS] < 0.999 else 0.0
    demand *= sf[F_TCS]
    thr_abs = vp[V_ABS_SLIP]
    if brake > 0.02 and slip < -thr_abs and v > 1.0:
        sf[F_ABS] = max(0.1, sf[F_ABS] - 0.12)
    elif slip > -min(0.05, 0.5 * thr_abs):
        sf[F_ABS] = min(1.0, sf[F_ABS] + 0.04)
    cmd[C_ABS] = 1.0 if sf[F_ABS] < 0.999 else 0.0

    # -- engine clutch request (Table 1) ---------------------------------------------
    if mode == CHARGE:
        want_ec = state == STOP or state == LAUNCH or state == ACCEL
    else:
        thr_on = 0.30 if si[S_PHASE] == LOCKED else 0.40
        want_ec = (state == LAUNCH or state == ACCEL) and throttle > thr_on
    shifting = si[S_SHIFT] != NO_SHIFT
    engine_clutch(si, sf, vp, we, wm, ec_locked, want_ec, shifting)
    phase = si[S_PHASE]

    # -- torque split (Table 3) ------------------------------------------------------
    ec_carrying = phase == ENGAGING or phase == LOCKED
    t_gen = 0.0
    if mode == CHARGE and phase == LOCKED:
        t_gen = 50.0 if state == STOP else 45.0
    if phase == LOCKED:
        if mode == CHARGE:
            t_eng = demand + t_gen
            t_mot = -t_gen
        else:
            share = 0.6 if mode == NORMAL else 0.35
            t_eng = share * demand
            t_mot = demand - t_eng
    else:
        t_eng = 0.0
        t_mot = demand
    # recuperation while coasting and braking (G), not below 8 km/h
    regen = 0.0
    brake_demand = brake * 4200.0
    if (state == COAST or state == BRAKE) and si[S_NEUTRAL] == 0 and v > 2.2:
        r_g = ratio[si[S_GEAR]]
        lim = min(110.0, motor_limit(vp[V_MOTOR_TORQUE], vp[V_MOTOR_POWER], wm))
        want = 12.0 + brake_demand / r_g
        regen = min(want, lim) * min(1.0, (v - 2.2) / 2.0)
        t_mot = -regen
        brake_demand = max(0.0, brake_demand - regen * r_g)
    cmd[C_BRAKE_FRONT] = 0.7 * brake_demand * sf[F_ABS]
    cmd[C_BRAKE_REAR] = 0.3 * brake_demand
    cmd[C_BRAKE_ACTIVE] = 1.0 if brake > 0.02 else 0.0
    # the transmission input torque the clutches must hold [N m]
    t_in = abs(t_mot) + (abs(t_eng) if ec_carrying else 0.0)
    amt_shift = vp[V_AMT] > 0.0 and si[S_SHIFT] != NO_SHIFT
    if amt_shift:
        # torque interruption: the driver's torque ramps out and back in (F_SHIFT_S of
        # the last tick; the shift step advances it below)
        f = amt_torque_factor(si, sf, vp)
        t_eng *= f
        t_mot *= f

    # -- engine load -----------------------------------------------------------------
    fuel = si[S_FUEL] != 0
    if fuel:
        if phase == LOCKED:
            cmd[C_LOAD] = load_for(wot_w, wot_t, c0, c2, t_eng, we)
            sf[F_SPEED_I] = 0.0
        elif phase == SYNCING or phase == ENGAGING:
            if phase == SYNCING:
                slip_target = 60.0 * RPM
            else:
                slip_target = max(0.0, 60.0 * RPM * (1.0 - sf[F_EC_CAP] / SLIP_ZERO_CAPACITY))
            ff = sf[F_EC_CAP] / vp[V_MAP_SCALE]
            cmd[C_LOAD] = load_for(wot_w, wot_t, c0, c2,
                                   engine_speed_control(sf, wm + slip_target, we, ff), we)
        else:
            cmd[C_LOAD] = load_for(wot_w, wot_t, c0, c2,
                                   engine_speed_control(sf, vp[V_IDLE], we, 0.0), we)
    cmd[C_FUEL] = 1.0 if fuel else 0.0
    cmd[C_STARTER] = vp[V_STARTER] if (si[S_ENGINE_ON] != 0 and not fuel) else 0.0

    # -- transmission ----------------------------------------------------------------
    transmission(si, sf, cmd, vp, ratio, up_kph, state, t_in, demand, v, wm, wt, throttle,
                 c1_locked, c2_locked)

    # motor: speed control in neutral with the engine clutch locked (idle charging),
    # and while an AMT synchronises the new gear
    if si[S_NEUTRAL] != 0 and phase == LOCKED:
        t_mot = motor_speed_control(sf, 1250.0 * RPM, wm, -t_gen)
        cmd[C_LOAD] = load_for(wot_w, wot_t, c0, c2, t_gen, we)
    elif si[S_NEUTRAL] != 0:
        t_mot = 0.0
        sf[F_MOTOR_I] = 0.0
    elif amt_shift and si[S_SHIFT] == INERTIA_PHASE:
        # proportional speed control with the time constant AMT_SYNC_TAU of the shift
        # time on the inertia the motor moves (its own, and the engine's when locked)
        j_sync = vp[V_J_MOTOR] + (vp[V_J_ENGINE] + vp[V_J_DAMPER] if phase == LOCKED else 0.0)
        t_mot = j_sync / (AMT_SYNC_TAU * vp[V_AMT_TIME]) * (ratio[si[S_SHIFT_TO]] * wt - wm)
    else:
        sf[F_MOTOR_I] = 0.0
    lim = motor_limit(vp[V_MOTOR_TORQUE], vp[V_MOTOR_POWER], wm)
    cmd[C_MOTOR] = min(max(t_mot, -lim), lim)
    cmd[C_EC] = sf[F_EC_CAP]
    cmd[C_PHASE] = si[S_PHASE]
    cmd[C_SHIFT] = si[S_SHIFT]


def engine_clutch(si, sf, vp, we, wm, ec_locked, want, shifting):
    """The engine clutch sequence: start, synchronise, engage, lock; release."""
    ph = si[S_PHASE]
    idle = vp[V_IDLE]
    if want:
        sf[F_OFF_TIMER] = 0.0
        if ph == OPEN or ph == RELEASING:
            ph = STARTING if si[S_FUEL] == 0 else SYNCING
            si[S_ENGINE_ON] = 1
        if ph == STARTING:
            if we > 450.0 * RPM:
                si[S_FUEL] = 1
            if si[S_FUEL] != 0 and we > 0.9 * idle:
                ph = SYNCING
                sf[F_LOCK_TIMER] = 0.0
        elif ph == SYNCING:
            # the engine is not synchronised onto a stopped motor: idle-charging
            # engagement (motor below idle) closes the clutch from idle directly
            target = max(wm, 0.0)
            if (abs(we - target - 60.0 * RPM) < 80.0 * RPM or wm < idle) and not shifting:
                sf[F_LOCK_TIMER] += DT_CONTROL
                if sf[F_LOCK_TIMER] >= 0.05:
                    ph = ENGAGING
                    sf[F_EC_CAP] = 0.0
                    sf[F_LOCK_TIMER] = 0.0
        elif ph == ENGAGING:
            sf[F_EC_CAP] = min(sf[F_EC_CAP] + 250.0 * DT_CONTROL, vp[V_EC_MAX])
            if ec_locked:
                sf[F_LOCK_TIMER] += DT_CONTROL
                if sf[F_LOCK_TIMER] >= 0.03:
                    ph = LOCKED
            else:
                sf[F_LOCK_TIMER] = 0.0
        elif ph == LOCKED:
            sf[F_EC_CAP] = min(sf[F_EC_CAP] + 600.0 * DT_CONTROL, vp[V_EC_MAX])
    else:
        if ph == LOCKED or ph == ENGAGING or ph == SYNCING or ph == STARTING:
            ph = RELEASING
        if ph == RELEASING:
            sf[F_EC_CAP] = max(0.0, sf[F_EC_CAP] - 1500.0 * DT_CONTROL)
            if sf[F_EC_CAP] == 0.0:
                ph = OPEN
        if ph == OPEN:
            sf[F_OFF_TIMER] += DT_CONTROL
            if si[S_MODE] != CHARGE or sf[F_OFF_TIMER] > 1.0:
                if sf[F_OFF_TIMER] > 0.5:
                    si[S_ENGINE_ON] = 0
                    si[S_FUEL] = 0
                    sf[F_SPEED_I] = 0.0
    si[S_PHASE] = ph


# -- one tick from Python ---------------------------------------------------------------
@dataclass
class Measurements:
    """What the controllers see each tick (true values; ECUs are not the sensors here)."""

    t: float
    we: float
    wm: float
    wt: float
    ww: float
    v: float
    soc: float
    throttle: float
    brake: float
    ec_locked: bool
    c1_locked: bool
    c2_locked: bool


@dataclass
class Commands:
    """Set points for the plant until the next tick (the ``C_*`` entries by name)."""

    fuel: bool
    load: float                    # engine load α [0, 1]
    starter: float                 # starter-generator torque on the crank [N m]
    motor_torque: float            # [N m]
    ec_capacity: float             # engine clutch capacity the TCU asks for [N m]
    c1_capacity: float             # transmission clutch capacities [N m]
    c2_capacity: float
    gear1: int                     # gear preselected on shaft 1 (odd) and 2 (even)
    gear2: int
    gear: int                      # gear reported on the bus (0 neutral)
    brake_front: float             # friction brake torque, driven axle / rear [N m]
    brake_rear: float
    brake_active: bool
    abs_active: bool
    tcs_active: bool
    mode: int                      # CHARGE, NORMAL, DISCHARGE
    ec_phase: int                  # OPEN ... RELEASING
    shift: int                     # NO_SHIFT ... AMT_CLOSE

    @classmethod
    def from_array(cls, c: np.ndarray) -> Commands:
        return cls(bool(c[C_FUEL]), c[C_LOAD], c[C_STARTER], c[C_MOTOR], c[C_EC], c[C_C1],
                   c[C_C2], int(c[C_GEAR1]), int(c[C_GEAR2]), int(c[C_GEAR]),
                   c[C_BRAKE_FRONT], c[C_BRAKE_REAR], bool(c[C_BRAKE_ACTIVE]),
                   bool(c[C_ABS]), bool(c[C_TCS]), int(c[C_MODE]), int(c[C_PHASE]),
                   int(c[C_SHIFT]))


class Supervisor:
    """The hybrid control unit, TCU, TCS and ABS, one tick at a time from Python (the
    plant runs :func:`sup_step` inside its compiled loop instead)."""

    def __init__(self, truth: TrueVehicle, errors: ModelErrors, soc0: float):
        self.vehicle: VehicleArrays = vehicle_arrays(truth, errors, DT_CONTROL)
        self.si, self.sf = initial_state(soc0)

    def step(self, m: Measurements) -> Commands:
        cmd = np.zeros(N_COMMANDS)
        va = self.vehicle
        sup_step(self.si, self.sf, cmd, va.vp, va.ratio, va.up_kph, va.wot_w, va.wot_t,
                 m.t, m.we, m.wm, m.wt, m.ww, m.v, m.soc, m.throttle, m.brake,
                 bool(m.ec_locked), bool(m.c1_locked), bool(m.c2_locked))
        return Commands.from_array(cmd)
