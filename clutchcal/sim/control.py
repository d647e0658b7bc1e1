"""Supervisory hybrid control of the paper's Tables 1–3, with TCU, TCS and ABS.

An ECU is a state machine, so :class:`Supervisor` is the one mutable object of the
simulator. Every 10 ms it takes what the vehicle's controllers see (speeds, SOC,
pedals) and returns :class:`Commands` for the plant.

- SOC modes (Table 1): charge below 30 %, normal 30–80 %, discharge above 80 %; leaving
  a mode needs 10 % of SOC past the threshold (debounce: charge mode ends at 40 %).
- Engine clutch (Table 1): engaged in charge mode except coasting and braking; in
  normal and discharge modes engaged while launching or accelerating with a torque
  demand above 40 % (hysteresis down to 30 %). Engagement is the P2 sequence: start
  the engine with the starter-generator, synchronise its speed with the motor's, close
  the clutch while it slips, lock.
- Transmission clutch (Table 2): open (neutral) at a stop in charge mode, so the
  engine charges the battery through the locked engine clutch (idle charging).
- Torque flow (Table 3): motor alone; motor plus engine above 40 % demand; engine to
  generator in charge mode; regenerative braking and coasting recuperation.
- DCT: a speed/throttle shift schedule and clutch-to-clutch shifts (torque phase, then
  inertia phase until the on-coming clutch locks). No engine clutch actuation while a
  shift runs, as the paper assumes (§3.2).
"""

from __future__ import annotations

from dataclasses import dataclass

from clutchcal.params import RPM
from clutchcal.sim.powertrain import EngineMap, motor_limit
from clutchcal.sim.truth import ModelErrors, TrueVehicle

CHARGE, NORMAL, DISCHARGE = "charge", "normal", "discharge"
DT_CONTROL = 0.01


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
    """Set points for the plant until the next tick."""

    fuel: bool = False
    load: float = 0.0              # engine load α [0, 1]
    starter: float = 0.0           # starter-generator torque on the crank [N m]
    motor_torque: float = 0.0      # [N m]
    ec_capacity: float = 0.0       # engine clutch capacity the TCU asks for [N m]
    c1_capacity: float = 0.0       # DCT clutch capacities [N m]
    c2_capacity: float = 0.0
    gear1: int = 1                 # gear preselected on shaft 1 (odd) and 2 (even)
    gear2: int = 2
    gear: int = 1                  # gear reported on the bus (0 neutral)
    brake_front: float = 0.0       # friction brake torque, driven axle / rear [N m]
    brake_rear: float = 0.0
    brake_active: bool = False
    abs_active: bool = False
    tcs_active: bool = False
    mode: str = NORMAL
    ec_phase: str = "open"


class Supervisor:
    """The hybrid control unit, TCU, TCS and ABS of the simulated vehicle."""

    #: engine clutch capacity [N m] at which the engine's slip target reaches zero
    SLIP_ZERO_CAPACITY = 80.0
    # engine clutch phases
    OPEN, STARTING, SYNCING, ENGAGING, LOCKED, RELEASING = (
        "open", "starting", "syncing", "engaging", "locked", "releasing")

    def __init__(self, truth: TrueVehicle, errors: ModelErrors, soc0: float):
        self.tv = truth
        self.engine_peak_torque = max(tq for _, tq in truth.engine_max_torque_rpm)
        self.err = errors
        self.engine = EngineMap(truth)
        self.mode = CHARGE if soc0 < 0.30 else (DISCHARGE if soc0 > 0.80 else NORMAL)
        self.ec_phase = self.OPEN
        self.ec_cap = 0.0
        self.engine_on = False
        self.fuel = False
        self.gear = 1                 # engaged gear (1..6)
        self.gears = [1, 2]           # preselected on shaft 1, shaft 2
        self.neutral = False
        self.launching = False
        self.shift: dict | None = None
        self.speed_i = 0.0            # engine speed controller integrator
        self.motor_i = 0.0            # motor speed controller integrator
        self.tcs = 1.0
        self.abs = 1.0
        self.off_timer = 0.0
        self.lock_timer = 0.0

    # -- helpers ------------------------------------------------------------------
    def _ratio(self, gear: int) -> float:
        return self.tv.total_ratio(gear)

    def _update_mode(self, soc: float) -> None:
        if self.mode == CHARGE and soc > 0.40:
            self.mode = NORMAL
        elif self.mode == DISCHARGE and soc < 0.70:
            self.mode = NORMAL
        elif self.mode == NORMAL and soc < 0.30:
            self.mode = CHARGE
        elif self.mode == NORMAL and soc > 0.80:
            self.mode = DISCHARGE

    @staticmethod
    def _driving_state(m: Measurements) -> str:
        if m.throttle < 0.02:
            if m.v < 0.3:
                return "stop"
            return "brake" if m.brake > 0.02 else "coast"
        return "launch" if m.v < 4.0 else "accel"

    def _engine_speed_control(self, target: float, we: float, ff: float) -> float:
        """PI on engine speed giving a net torque demand [N m]."""
        e = target - we
        self.speed_i += 40.0 * e * DT_CONTROL
        self.speed_i = min(max(self.speed_i, -60.0), 80.0)
        return ff + 4.0 * e + self.speed_i

    def _motor_speed_control(self, target: float, wm: float, ff: float) -> float:
        e = target - wm
        self.motor_i += 30.0 * e * DT_CONTROL
        self.motor_i = min(max(self.motor_i, -150.0), 150.0)
        return ff + 3.0 * e + self.motor_i

    def _schedule(self, v_kph: float, throttle: float) -> int:
        up = [16.0, 30.0, 48.0, 66.0, 86.0]
        g = self.gear
        if g < 6 and v_kph > up[g - 1] + 22.0 * throttle:
            return g + 1
        if g > 1 and v_kph < up[g - 2] + 22.0 * throttle - 12.0:
            return g - 1
        return g

    # -- the tick -----------------------------------------------------------------
    def step(self, m: Measurements) -> Commands:
        tv, c = self.tv, Commands()
        self._update_mode(m.soc)
        state = self._driving_state(m)
        c.mode = self.mode

        # driver demand at the transmission input [N m]
        demand = m.throttle * (self.engine_peak_torque + tv.motor_max_torque)

        # -- TCS and ABS (slip of the driven wheels against the body) ------------------
        slip = (m.ww * tv.wheel_radius - m.v) / max(m.v, 1.5)
        if slip > 0.06 and m.throttle > 0.02:
            self.tcs = max(0.05, self.tcs - 0.08)
        elif slip < 0.03:
            self.tcs = min(1.0, self.tcs + 0.012)
        c.tcs_active = self.tcs < 0.999
        demand *= self.tcs
        if m.brake > 0.02 and slip < -0.12 and m.v > 1.0:
            self.abs = max(0.1, self.abs - 0.12)
        elif slip > -0.05:
            self.abs = min(1.0, self.abs + 0.04)
        c.abs_active = self.abs < 0.999

        # -- engine clutch request (Table 1) ------------------------------------------------
        if self.mode == CHARGE:
            want_ec = state in ("stop", "launch", "accel")
        else:
            thr_on = 0.30 if self.ec_phase == self.LOCKED else 0.40
            want_ec = state in ("launch", "accel") and m.throttle > thr_on
        shifting = self.shift is not None
        self._engine_clutch(m, want_ec, shifting)

        # -- torque split (Table 3) ---------------------------------------------------------------
        ec_carrying = self.ec_phase in (self.ENGAGING, self.LOCKED)
        t_gen = 0.0
        if self.mode == CHARGE and self.ec_phase == self.LOCKED:
            t_gen = 50.0 if state == "stop" else 45.0
        if self.ec_phase == self.LOCKED:
            if self.mode == CHARGE:
                t_eng = demand + t_gen
                t_mot = -t_gen
            else:
                share = 0.6 if self.mode == NORMAL else 0.35
                t_eng = share * demand
                t_mot = demand - t_eng
        else:
            t_eng = 0.0
            t_mot = demand
        # recuperation while coasting and braking (G), not below 8 km/h
        regen = 0.0
        brake_demand = m.brake * 4200.0
        if state in ("coast", "brake") and not self.neutral and m.v > 2.2:
            ratio = self._ratio(self.gear)
            lim = min(110.0, motor_limit(tv, m.wm))
            want = 12.0 + brake_demand / ratio
            regen = min(want, lim) * min(1.0, (m.v - 2.2) / 2.0)
            t_mot = -regen
            brake_demand = max(0.0, brake_demand - regen * ratio)
        c.brake_front = 0.7 * brake_demand * self.abs
        c.brake_rear = 0.3 * brake_demand
        c.brake_active = m.brake > 0.02

        # -- engine load ----------------------------------------------------------------------------
        eng = self.engine
        if self.fuel:
            if self.ec_phase == self.LOCKED:
                c.load = eng.load_for(t_eng, m.we)
                self.speed_i = 0.0
            elif self.ec_phase in (self.SYNCING, self.ENGAGING):
                slip_target = 60.0 * RPM if self.ec_phase == self.SYNCING else max(
                    0.0, 60.0 * RPM * (1.0 - self.ec_cap / self.SLIP_ZERO_CAPACITY))
                ff = self.ec_cap / self.err.clutch_map_scale
                c.load = eng.load_for(
                    self._engine_speed_control(m.wm + slip_target, m.we, ff), m.we)
            else:
                c.load = eng.load_for(self._engine_speed_control(tv.idle_speed, m.we, 0.0),
                                      m.we)
        c.fuel = self.fuel
        c.starter = tv.starter_torque if (self.engine_on and not self.fuel) else 0.0

        # -- transmission -------------------------------------------------------------------------
        t_in = abs(t_mot) + (abs(t_eng) if ec_carrying else 0.0)
        self._transmission(m, state, t_in, demand, c)

        # motor: speed control in neutral with the engine clutch locked (idle charging)
        if self.neutral and self.ec_phase == self.LOCKED:
            t_mot = self._motor_speed_control(1250.0 * RPM, m.wm, -t_gen)
            c.load = eng.load_for(t_gen, m.we)
        elif self.neutral:
            t_mot = 0.0
            self.motor_i = 0.0
        else:
            self.motor_i = 0.0
        lim = motor_limit(tv, m.wm)
        c.motor_torque = min(max(t_mot, -lim), lim)
        c.ec_capacity = self.ec_cap
        c.ec_phase = self.ec_phase
        return c

    # -- engine clutch sequence --------------------------------------------------------------------
    def _engine_clutch(self, m: Measurements, want: bool, shifting: bool) -> None:
        tv = self.tv
        ph = self.ec_phase
        if want:
            self.off_timer = 0.0
            if ph in (self.OPEN, self.RELEASING):
                ph = self.STARTING if not self.fuel else self.SYNCING
                self.engine_on = True
            if ph == self.STARTING:
                if m.we > 450.0 * RPM:
                    self.fuel = True
                if self.fuel and m.we > 0.9 * tv.idle_speed:
                    ph = self.SYNCING
                    self.lock_timer = 0.0
            elif ph == self.SYNCING:
                # the engine is not synchronised onto a stopped motor: idle-charging
                # engagement (motor below idle) closes the clutch from idle directly
                target = max(m.wm, 0.0)
                if (abs(m.we - target - 60.0 * RPM) < 80.0 * RPM or m.wm < tv.idle_speed) \
                        and not shifting:
                    self.lock_timer += DT_CONTROL
                    if self.lock_timer >= 0.05:
                        ph = self.ENGAGING
                        self.ec_cap = 0.0
                        self.lock_timer = 0.0
            elif ph == self.ENGAGING:
                self.ec_cap = min(self.ec_cap + 250.0 * DT_CONTROL, tv.clutch_max_capacity)
                if m.ec_locked:
                    self.lock_timer += DT_CONTROL
                    if self.lock_timer >= 0.03:
                        ph = self.LOCKED
                else:
                    self.lock_timer = 0.0
            elif ph == self.LOCKED:
                self.ec_cap = min(self.ec_cap + 600.0 * DT_CONTROL, tv.clutch_max_capacity)
        else:
            if ph in (self.LOCKED, self.ENGAGING, self.SYNCING, self.STARTING):
                ph = self.RELEASING
            if ph == self.RELEASING:
                self.ec_cap = max(0.0, self.ec_cap - 1500.0 * DT_CONTROL)
                if self.ec_cap == 0.0:
                    ph = self.OPEN
            if ph == self.OPEN:
                self.off_timer += DT_CONTROL
                if self.mode != CHARGE or self.off_timer > 1.0:
                    if self.off_timer > 0.5:
                        self.engine_on = False
                        self.fuel = False
                        self.speed_i = 0.0
        self.ec_phase = ph

    # -- DCT --------------------------------------------------------------------------------------------
    def _transmission(self, m: Measurements, state: str, t_in: float, driver: float,
                      c: Commands) -> None:
        tv = self.tv
        hold = min(tv.dct_clutch_capacity, 1.4 * t_in + 80.0)
        # Table 2: neutral at a stop in charge mode
        want_neutral = self.mode == CHARGE and state == "stop" and self.shift is None
        if want_neutral and not self.neutral and m.v < 0.3:
            self.neutral = True
            self.gear = 1
            self.gears = [1, 2]
        if self.neutral and state != "stop":
            self.neutral = False
            self.launching = True
        caps = [0.0, 0.0]
        if self.neutral:
            pass
        elif self.shift is not None:
            caps = self._shift_step(m, t_in, hold)
        else:
            target = self._schedule(m.v * 3.6, m.throttle)
            on = 0 if self.gear % 2 == 1 else 1
            if target != self.gear and self.ec_phase not in (self.SYNCING, self.ENGAGING):
                self.shift = {"target": target, "s": 0.0, "phase": "torque",
                              "from": self.gear}
                self.gears[1 - on] = target
                caps[on] = hold
            elif self.launching:
                # launch from standstill with the clutch slipping (charge mode): the
                # clutch carries the driver's demand and holds the engine near 1400 rpm
                cap = driver + 5.0 * (m.wm - 1400.0 * RPM)
                caps[on] = min(max(cap, 0.0), hold)
                if m.wt * self._ratio(self.gear) >= m.wm - 1.0:
                    self.launching = False
            else:
                caps[on] = hold
        c.c1_capacity, c.c2_capacity = caps
        c.gear1, c.gear2 = self.gears
        c.gear = 0 if self.neutral else self.gear

    def _shift_step(self, m: Measurements, t_in: float, hold: float) -> list[float]:
        sh = self.shift
        frm, to = sh["from"], sh["target"]
        off = 0 if frm % 2 == 1 else 1
        on = 1 - off
        caps = [0.0, 0.0]
        sh["s"] += DT_CONTROL
        locked_on = m.c1_locked if on == 0 else m.c2_locked
        if sh["phase"] == "torque":
            f = min(1.0, sh["s"] / 0.2)
            caps[off] = hold * (1.0 - f)
            caps[on] = (t_in + 30.0) * f
            if f >= 1.0:
                sh["phase"], sh["s"] = "inertia", 0.0
        else:
            # inertia phase: the excess torque that synchronises the motor ramps in and
            # fades with the remaining slip, so the speed lands softly on the new gear
            slip = abs(m.wm - self._ratio(to) * m.wt)
            excess = 10.0 + 80.0 * min(1.0, sh["s"] / 0.15) * min(1.0, slip / (300.0 * RPM))
            caps[on] = t_in + excess
            if locked_on or sh["s"] > 1.5:
                self.gear = to
                self.shift = None
                caps[on] = hold
        return caps
