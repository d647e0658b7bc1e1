"""The hybrid driveline, eq. (1)–(13), integrated with fixed 1 ms steps.

Bodies (speeds [rad/s]; the vehicle body's speed is v/r_w):

    engine ─damper─ flywheel ─EC─ motor ─C1/C2─ transmission ─drive shaft─ wheels ─tyre─ body
      ω_e    (8)       ω_d    (9)   ω_m  (10-11)     ω_t          (12)       ω_w    (13)  v/r_w

The damper (eq. 8) and the drive shaft (eq. 12) are springs with dampers, integrated
semi-implicitly (speeds first, then twists). Every dry-friction element — the engine
clutch (9), the DCT clutches (10–11), the tyre, the brakes, rolling resistance and the
engine's Coulomb friction — is a velocity-level friction constraint solved each step
for the impulse that keeps it stuck if that impulse fits its capacity, and otherwise
lets it slip at its capacity (time-stepping stick–slip, solved by projected
Gauss–Seidel). So a locked clutch has exactly equal speeds on both sides, and no
friction torque ever exceeds its capacity.

The transmission is lumped at the final-drive output (ω_t): input shaft k turns at
R_k ω_t with R_k = i_t i_f of the gear preselected on it, so its inertia appears as
J_shaft,k R_k² (eq. 4–5 are this balance seen from each clutch). Preselecting a gear
makes a shaft's speed jump (the synchroniser's work, logged as a loss).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from contextvars import ContextVar
from dataclasses import dataclass

import numpy as np

from clutchcal.params import G
from clutchcal.sim.control import DT_CONTROL, Commands, Measurements, Supervisor
from clutchcal.sim.powertrain import EngineMap
from clutchcal.sim.scenarios import Scenario
from clutchcal.sim.truth import ModelErrors, TrueVehicle

H = 1e-3  # integration step [s]
_STEPS_PER_TICK = round(DT_CONTROL / H)
#: Called as ``hook(t, duration)`` [s] about every simulated second while
#: :func:`integrate` runs (the command line's progress bar); None: nothing is called.
INTEGRATION_PROGRESS: ContextVar[Callable[[float, float], None] | None] = \
    ContextVar("INTEGRATION_PROGRESS", default=None)


@dataclass(frozen=True)
class Trace:
    """Every plant quantity at every integration step (arrays of equal length)."""

    columns: dict[str, np.ndarray]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    @property
    def time(self) -> np.ndarray:
        return self.columns["t"]


def _pgs(v, inv, contacts, iters=60, tol=1e-10):
    """Projected Gauss–Seidel on friction impulses.

    ``v`` are body speeds after the smooth forces, ``inv`` inverse inertias, each
    contact ``[(body, coef), ...], bound, impulse`` with relative speed
    ``sum(coef * v[body])``; the impulse acts on body ``b`` as ``coef * p``.
    Impulses are updated in place (warm start from the last step); ``v`` too.
    """
    for c in contacts:  # warm start
        rows, bound, p = c[0], c[1], c[2]
        p = min(max(p, -bound), bound)
        c[2] = p
        for b, k in rows:
            v[b] += inv[b] * k * p
    for _ in range(iters):
        change = 0.0
        for c in contacts:
            rows, bound, p = c[0], c[1], c[2]
            g = 0.0
            w = 0.0
            for b, k in rows:
                g += k * v[b]
                w += k * k * inv[b]
            if w == 0.0:
                continue
            pn = p - g / w
            pn = bound if pn > bound else (-bound if pn < -bound else pn)
            dp = pn - p
            if dp != 0.0:
                for b, k in rows:
                    v[b] += inv[b] * k * dp
                c[2] = pn
                a = abs(dp)
                if a > change:
                    change = a
        if change < tol:
            break


def _interp(bp, x):
    """Piecewise-linear (x, y) breakpoints at scalar x, held at both ends."""
    if x <= bp[0][0]:
        return bp[0][1]
    for (x0, y0), (x1, y1) in zip(bp, bp[1:]):
        if x <= x1:
            return y0 + (y1 - y0) * (x - x0) / (x1 - x0) if x1 > x0 else y1
    return bp[-1][1]


def integrate(scenario: Scenario, truth: TrueVehicle, errors: ModelErrors) -> Trace:
    """Drive ``scenario`` with the plant ``truth``; return the 1 kHz :class:`Trace`."""
    tv = truth
    n = int(round(scenario.duration / H)) + 1
    t_grid = np.arange(n) * H
    throttle = np.clip(np.interp(t_grid, *zip(*scenario.throttle)), 0, 1).tolist()
    brake = np.clip(np.interp(t_grid, *zip(*scenario.brake)), 0, 1).tolist()
    wind = np.interp(t_grid, *zip(*scenario.wind)).tolist()
    eng = EngineMap(tv)
    sup = Supervisor(tv, errors, scenario.soc0)

    r = tv.wheel_radius
    j_body = tv.mass * r * r + tv.wheel_inertia_rear
    inv_e, inv_d, inv_m = 1 / tv.engine_inertia, 1 / tv.damper_inertia, 1 / tv.motor_inertia
    inv_w, inv_v = 1 / tv.wheel_inertia_driven, 1 / j_body
    kd, bd, ko, bo = tv.damper_stiffness, tv.damper_damping, tv.shaft_stiffness, tv.shaft_damping
    c2f = tv.engine_friction[1]
    kiss, cmax = tv.clutch_kiss_point, tv.clutch_max_capacity
    gain = cmax / (1 - kiss)
    tau_a = tv.clutch_actuator_lag
    tau1, tau2 = tv.engine_lag
    tau_ecu = errors.engine_torque_lag
    cap_ramp = 3000.0 * H  # DCT clutch pressure slew [N m per step]

    # state
    we = wd = wm = wt = ww = wv = 0.0
    th_d = th_o = x = 0.0
    ti1 = ti2 = tecu = 0.0      # indicated torque lag states; ECU's torque model
    film = 0.0                  # low-passed load: the fuel film's memory
    tm = 0.0                    # motor torque
    xa = 0.0                    # engine clutch actuator position
    cap1 = cap2 = 0.0           # DCT clutch capacities (pressure-limited)
    soc = scenario.soc0
    gears = [1, 2]
    ratios = [tv.total_ratio(1), tv.total_ratio(2)]
    # contacts: [(rows), bound, impulse]
    k_ec = [[(1, 1.0), (2, -1.0)], 0.0, 0.0]
    k_c1 = [[(2, 1.0), (3, -ratios[0])], 0.0, 0.0]
    k_c2 = [[(2, 1.0), (3, -ratios[1])], 0.0, 0.0]
    k_eng = [[(0, 1.0)], 0.0, 0.0]
    k_tyre = [[(4, 1.0), (5, -1.0)], 0.0, 0.0]
    k_bf = [[(4, 1.0)], 0.0, 0.0]
    k_br = [[(5, 1.0)], 0.0, 0.0]
    k_roll = [[(5, 1.0)], 0.0, 0.0]
    group_b = [k_ec, k_c1, k_c2]
    group_c = [k_tyre, k_bf, k_br, k_roll]
    tyre_stuck = True
    cmd = Commands()
    cruise_i = 0.0

    names = ("t we wd wm wt ww wv x Te Tecu Tm Tec cap_ec xa Tc1 Tc2 R1 R2 gear c1cap c2cap "
             "Td To Tbf Tbr Ftyre soc throttle brake grade wind mu starter fuel ec_phase "
             "mode tcs abs brake_active ec_locked c1_locked c2_locked Pin Ploss Estore").split()
    rec = {k: [0.0] * n for k in names}
    phase_code = {"open": 0, "starting": 1, "syncing": 2, "engaging": 3, "locked": 4,
                  "releasing": 5}
    mode_code = {"charge": 0, "normal": 1, "discharge": 2}
    ec_locked = c1_locked = c2_locked = False
    sync_loss = 0.0
    bounds_ec = 0.0

    hook = INTEGRATION_PROGRESS.get()
    hook_every = max(_STEPS_PER_TICK, round(1.0 / H) // _STEPS_PER_TICK * _STEPS_PER_TICK)
    for i in range(n):
        t = i * H
        th, br, vw = throttle[i], brake[i], wind[i]
        grade = _interp(scenario.grade, x)
        mu = _interp(scenario.mu, x)
        v = wv * r
        for t0, t1, v_set in scenario.cruise:
            if t0 <= t < t1:  # PI driver holding the speed, starting from the pedal
                cruise_i += 0.01 * (v_set - v) * H
                th = min(max(th + 0.03 * (v_set - v) + cruise_i, 0.0), 1.0)
        if i % _STEPS_PER_TICK == 0:
            if hook is not None and i % hook_every == 0:
                hook(t, scenario.duration)
            cmd = sup.step(Measurements(t, we, wm, wt, ww, v, soc, th, br,
                                        ec_locked, c1_locked, c2_locked))
            for k in (0, 1):
                g_new = cmd.gear1 if k == 0 else cmd.gear2
                if g_new != gears[k]:
                    j_sh = tv.shaft_inertia[k]
                    r_old, r_new = ratios[k], tv.total_ratio(g_new)
                    sync_loss += 0.5 * j_sh * (r_old**2 - r_new**2) * wt * wt
                    gears[k], ratios[k] = g_new, r_new
            k_c1[0][1] = (3, -ratios[0])
            k_c2[0][1] = (3, -ratios[1])
        j_t = tv.output_inertia + tv.shaft_inertia[0] * ratios[0] ** 2 \
            + tv.shaft_inertia[1] * ratios[1] ** 2
        inv_t = 1 / j_t

        # engine: indicated torque with manifold and combustion lag; the ECU's model
        t_cmd = cmd.load * eng.indicated_max(we) if cmd.fuel else 0.0
        # wall wetting: after a load step the mixture runs lean (rich after a drop)
        # until the fuel film settles; the ECU's torque model does not know it
        film += H / errors.fuel_film_time * (cmd.load - film)
        t_true = t_cmd * (1.0 - errors.fuel_film_gain * (cmd.load - film))
        ti1 += H / tau1 * (t_true - ti1)
        ti2 += H / tau2 * (ti1 - ti2)
        tecu += H / tau_ecu * (t_cmd - tecu)
        t_e_smooth = ti2 - c2f * we * abs(we)
        # motor torque response
        tm += H / tv.motor_lag * (cmd.motor_torque - tm)
        # engine clutch actuator: the TCU inverts the nominal map
        x_cmd = kiss + cmd.ec_capacity / (gain * errors.clutch_map_scale) \
            if cmd.ec_capacity > 0 else 0.0
        xa += H / tau_a * (x_cmd - xa)
        cap_ec = gain * (xa - kiss) if xa > kiss else 0.0
        # DCT clutch pressures slew toward their commands
        cap1 += min(max(cmd.c1_capacity - cap1, -cap_ramp), cap_ramp)
        cap2 += min(max(cmd.c2_capacity - cap2, -cap_ramp), cap_ramp)

        # springs
        t_d = kd * th_d + bd * (we - wd)
        t_o = ko * th_o + bo * (wt - ww)
        vrel = v + vw
        f_aero = 0.5 * tv.air_density * tv.drag_area * vrel * abs(vrel)
        f_grade = tv.mass * G * math.sin(grade)
        normal = tv.mass * G * math.cos(grade)

        vel = [we + H * inv_e * (t_e_smooth + cmd.starter - t_d),
               wd + H * inv_d * t_d,
               wm + H * inv_m * tm,
               wt - H * inv_t * t_o,
               ww + H * inv_w * t_o,
               wv - H * inv_v * r * (f_aero + f_grade)]
        inv = [inv_e, inv_d, inv_m, inv_t, inv_w, inv_v]

        k_eng[1] = eng.c0 * H
        _pgs(vel, inv, [k_eng])
        bounds_ec = cap_ec * H
        k_ec[1] = bounds_ec
        k_c1[1] = cap1 * H
        k_c2[1] = cap2 * H
        _pgs(vel, inv, group_b)
        mu_eff = mu if tyre_stuck else mu * tv.mu_slide_ratio
        k_tyre[1] = mu_eff * tv.front_load_fraction * normal * r * H
        k_bf[1] = cmd.brake_front * H
        k_br[1] = cmd.brake_rear * H
        k_roll[1] = tv.rolling_resistance * normal * r * H
        _pgs(vel, inv, group_c)

        # friction torques (on the first body of each contact)
        t_ec = -k_ec[2] / H       # transmitted from flywheel to motor
        t_c1 = -k_c1[2] / H
        t_c2 = -k_c2[2] / H
        f_tyre = -k_tyre[2] / H / r
        t_eng_fric = k_eng[2] / H  # on the crank (negative while turning forward)

        ec_locked = cap_ec > 0 and abs(k_ec[2]) < bounds_ec * (1 - 1e-9)
        c1_locked = cap1 > 0 and abs(k_c1[2]) < k_c1[1] * (1 - 1e-9)
        c2_locked = cap2 > 0 and abs(k_c2[2]) < k_c2[1] * (1 - 1e-9)
        tyre_stuck = abs(k_tyre[2]) < k_tyre[1] * (1 - 1e-9)

        # energy bookkeeping (powers at the new speeds)
        we_n, wd_n, wm_n, wt_n, ww_n, wv_n = vel
        p_in = (t_e_smooth + t_eng_fric + cmd.starter) * we_n + tm * wm_n
        p_loss = (abs(t_ec * (wd_n - wm_n)) + abs(t_c1 * (wm_n - ratios[0] * wt_n))
                  + abs(t_c2 * (wm_n - ratios[1] * wt_n)) + abs(f_tyre * r * (ww_n - wv_n))
                  + abs(k_bf[2] / H * ww_n) + abs((k_br[2] + k_roll[2]) / H * wv_n)
                  + bd * (we_n - wd_n) ** 2 + bo * (wt_n - ww_n) ** 2
                  + f_aero * wv_n * r + f_grade * wv_n * r)

        # state update: twists from the new speeds (semi-implicit Euler)
        th_d += H * (we_n - wd_n)
        th_o += H * (wt_n - ww_n)
        x += H * wv_n * r
        # battery: motor efficiency 0.9 both ways, 300 W accessories
        p_mot = tm * wm_n
        p_bat = (p_mot / 0.9 if p_mot > 0 else p_mot * 0.9) + 300.0 \
            + (cmd.starter * we_n / 0.8 if cmd.starter else 0.0)
        soc -= p_bat * H / scenario.battery_energy

        row = rec
        row["t"][i] = t
        row["we"][i], row["wd"][i], row["wm"][i] = we, wd, wm
        row["wt"][i], row["ww"][i], row["wv"][i], row["x"][i] = wt, ww, wv, x
        row["Te"][i] = t_e_smooth + t_eng_fric
        row["Tecu"][i] = (tecu - eng.friction(we)) if cmd.fuel else 0.0
        row["Tm"][i], row["Tec"][i], row["cap_ec"][i], row["xa"][i] = tm, t_ec, cap_ec, xa
        row["Tc1"][i], row["Tc2"][i] = t_c1, t_c2
        row["R1"][i], row["R2"][i] = ratios
        row["gear"][i] = cmd.gear
        row["c1cap"][i], row["c2cap"][i] = cap1, cap2
        row["Td"][i], row["To"][i] = t_d, t_o
        row["Tbf"][i], row["Tbr"][i] = -k_bf[2] / H, -k_br[2] / H
        row["Ftyre"][i] = f_tyre
        row["soc"][i], row["throttle"][i], row["brake"][i] = soc, th, br
        row["grade"][i], row["wind"][i], row["mu"][i] = grade, vw, mu
        row["starter"][i], row["fuel"][i] = cmd.starter, float(cmd.fuel)
        row["ec_phase"][i] = phase_code[cmd.ec_phase]
        row["mode"][i] = mode_code[cmd.mode]
        row["tcs"][i], row["abs"][i] = float(cmd.tcs_active), float(cmd.abs_active)
        row["brake_active"][i] = float(cmd.brake_active)
        row["ec_locked"][i] = float(ec_locked)
        row["c1_locked"][i], row["c2_locked"][i] = float(c1_locked), float(c2_locked)
        row["Pin"][i], row["Ploss"][i] = p_in, p_loss
        we, wd, wm, wt, ww, wv = vel
        row["Estore"][i] = (0.5 * (tv.engine_inertia * we * we + tv.damper_inertia * wd * wd
                                   + tv.motor_inertia * wm * wm + j_t * wt * wt
                                   + tv.wheel_inertia_driven * ww * ww + j_body * wv * wv
                                   + kd * th_d * th_d + ko * th_o * th_o)
                            + sync_loss)
    cols = {k: np.asarray(vv, dtype=np.float64) for k, vv in rec.items()}
    return Trace(cols)
