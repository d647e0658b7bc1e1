"""Random drives for a fleet: the driver's pedals, the road and the weather.

:func:`random_drive` strings driving phases together until the drive is long enough:
launches (gentle to aggressive), accelerations, tip-ins and tip-outs, coasting,
cruising at a held speed, braking to a stop (with recuperation, so the battery charges
while braking), ABS stops on a low-μ patch, and stops long enough for idle charging
when the battery is low. The road carries a grade profile (about −8 … +8 %) and low-μ
patches (μ about 0.15–0.4); the weather a mean headwind with gusts. Nothing here is
told to the estimators.

Road features are placed over distance (a patch is where it is, whatever the speed);
the distance at which a phase happens is predicted with a point-mass model of the
vehicle (:func:`_kinematics`), and a low-μ patch is made long enough to cover the
prediction's error. Every phase is listed in ``Scenario.events`` with its planned time
span, for reference.
"""

from __future__ import annotations

import numpy as np

from clutchcal.sim.scenarios import Scenario

#: Ranges the drives are drawn from (documented in the README and ``simulate --help``).
DRIVE_RANGES: tuple[tuple[str, str, str], ...] = (
    ("launch", "pedal 0.15–0.95 within 0.3–1.5 s, held 4–12 s", "gentle to aggressive"),
    ("tip-in / tip-out", "pedal steps of ±0.2–0.5 within 0.2–0.6 s", "driveline oscillation"),
    ("cruise", "PI driver holding the speed reached, 6–20 s", "steady top gears"),
    ("coast", "pedals released for 2–6 s", "recuperation"),
    ("braking", "brake pedal 0.15–0.5 to a stop", "charging while braking"),
    ("ABS stop", "brake pedal 0.6–0.9 on μ 0.15–0.4 (1 drive in 3)", "ABS flag"),
    ("low-μ launch", "μ 0.15–0.4 over the first 25–60 m (1 drive in 3)",
     "wheels spin before TCS acts"),
    ("stop", "3–15 s at rest", "idle charging when SOC is low"),
    ("grade", "−8 … +8 % in sections of 150–500 m (flat in 1 of 3)", "unknown to the estimator"),
    ("wind", "mean −3 … +8 m/s headwind, gusts ±0–4 m/s every 1–4 s", "unknown to the estimator"),
)


def _kinematics(throttle, brake, t_end: float, *, mass: float, power: float,
                dt: float = 0.05) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Point-mass speed [m/s] and distance [m] over time for the pedal breakpoints:
    power-limited traction, 9 m/s² of full braking, rolling resistance and drag of a
    generic car."""
    t = np.arange(0.0, t_end + dt, dt)
    th = np.interp(t, *zip(*throttle))
    br = np.interp(t, *zip(*brake))
    v = np.zeros_like(t)
    for i in range(1, t.size):
        vi = v[i - 1]
        a = (th[i] * min(4.0, power / (mass * max(vi, 1.0))) - 9.0 * br[i]
             - (0.1 + 0.42 * vi * vi / mass) * (vi > 0))
        v[i] = max(0.0, vi + a * dt)
    x = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * dt)])
    return t, v, x


def random_drive(rng: np.random.Generator, *, name: str, duration: float, mass: float,
                 power: float, soc0: float, battery_energy: float) -> Scenario:
    """Draw one drive of about ``duration`` seconds.

    Parameters
    ----------
    rng
        The generator (the drive is a deterministic function of its state).
    name
        The scenario's name.
    duration
        Length of the drive [s].
    mass, power
        The vehicle's mass [kg] and peak drive power [W], to predict where the phases
        happen (for placing the road's patches).
    soc0, battery_energy
        Initial state of charge [-] and usable battery energy [J].
    """
    thr: list[tuple[float, float]] = [(0.0, 0.0)]
    brk: list[tuple[float, float]] = [(0.0, 0.0)]
    events: list[tuple[str, float, float]] = []
    cruise: list[tuple[float, float, float]] = []
    t = float(rng.uniform(1.0, 2.0))
    low_mu_launch = rng.random() < 1 / 3
    abs_stop = rng.random() < 1 / 3
    abs_planned: tuple[float, float] | None = None

    def pedal(seq, at, value):
        seq.append((at, value))

    moving = False
    while t < duration - 4.0:
        if not moving:  # launch
            level = float(rng.uniform(0.15, 0.95))
            ramp = float(rng.uniform(0.3, 1.5))
            hold = float(rng.uniform(4.0, 12.0))
            pedal(thr, t, 0.0)
            pedal(thr, t + ramp, level)
            pedal(thr, t + ramp + hold, level)
            events.append(("launch", t, t + ramp + hold))
            t += ramp + hold
            moving = True
            continue
        kind = rng.choice(["tip", "cruise", "coast", "stop"], p=[0.3, 0.25, 0.2, 0.25])
        level = thr[-1][1]
        if kind == "tip":
            step = float(rng.uniform(0.2, 0.5)) * (1 if level < 0.5 else -1)
            new = float(np.clip(level + step, 0.0, 1.0))
            ramp = float(rng.uniform(0.2, 0.6))
            hold = float(rng.uniform(3.0, 8.0))
            pedal(thr, t + ramp, new)
            pedal(thr, t + ramp + hold, new)
            events.append(("tip_in" if new > level else "tip_out", t, t + ramp + 2.0))
            t += ramp + hold
        elif kind == "cruise":
            span = float(rng.uniform(6.0, 20.0))
            tt, v, _ = _kinematics(thr + [(t + 0.5, level)], brk + [(t, 0.0)], t,
                                   mass=mass, power=power)
            cruise.append((round(t, 3), round(t + span, 3),
                           round(float(np.clip(v[-1], 3.0, 36.0)), 3)))
            pedal(thr, t + span, level)
            events.append(("cruise", t, t + span))
            t += span
        elif kind == "coast":
            span = float(rng.uniform(2.0, 6.0))
            pedal(thr, t + 0.4, 0.0)
            pedal(thr, t + span, 0.0)
            events.append(("coast", t, t + span))
            t += span
            kind = "stop" if rng.random() < 0.5 else "coast"
        if kind == "stop":  # brake to a stop, then rest
            hard = abs_stop and abs_planned is None
            level = float(rng.uniform(0.6, 0.9) if hard else rng.uniform(0.15, 0.5))
            pedal(thr, t + 0.3, 0.0)
            pedal(brk, t + 0.3, 0.0)
            pedal(brk, t + 0.8, level)
            tt, v, _ = _kinematics(thr + [(t + 60, 0.0)], brk + [(t + 60, level)],
                                   t + 60.0, mass=mass, power=power)
            after = (tt > t + 0.8) & (v < 0.05)
            t_stop = float(tt[np.argmax(after)]) if after.any() else t + 20.0
            rest = float(rng.uniform(3.0, 15.0))
            pedal(brk, t_stop + rest - 0.3, min(level, 0.2))
            pedal(brk, t_stop + rest, 0.0)
            events.append(("abs_stop" if hard else "braking", t, t_stop))
            events.append(("stop", t_stop, t_stop + rest))
            if hard:
                abs_planned = (t + 0.8, t_stop)
            t = t_stop + rest
            moving = False
    t_end = max(t, duration)
    pedal(thr, t_end, thr[-1][1])
    pedal(brk, t_end, brk[-1][1])

    # the road, over distance: predicted positions place the patches
    throttle, brake = _monotone(thr), _monotone(brk)
    tt, _, xx = _kinematics(throttle, brake, t_end, mass=mass, power=power)
    x_end = float(xx[-1]) + 200.0
    mu = [(0.0, 1.0)]
    if low_mu_launch:
        first = next(e for e in events if e[0] == "launch")  # from rest at x = 0
        length = float(rng.uniform(25.0, 60.0))
        low = float(rng.uniform(0.15, 0.4))
        mu = [(0.0, low), (length, low), (length + 1.0, 1.0)]
        events.append(("low_mu_launch", first[1], first[2]))
    if abs_planned is not None:
        xa = float(np.interp(abs_planned[0], tt, xx))
        xb = float(np.interp(abs_planned[1], tt, xx))
        low = float(rng.uniform(0.15, 0.4))
        a, b = max(xa - 15.0, mu[-1][0] + 1.0), xb + 25.0
        mu += [(a, 1.0), (a + 1.0, low), (b, low), (b + 1.0, 1.0)]
    grade = [(0.0, 0.0)]
    if rng.random() < 2 / 3:
        x = float(rng.uniform(50.0, 200.0))
        while x < x_end:
            g = float(np.arctan(rng.uniform(-0.08, 0.08)))
            grade += [(x, grade[-1][1]), (x + 30.0, g)]
            x += float(rng.uniform(150.0, 500.0))
    mean_wind = float(rng.uniform(-3.0, 8.0))
    gust = float(rng.uniform(0.0, 4.0))
    wind = [(0.0, mean_wind)]
    tw = 0.0
    while tw < t_end:
        tw += float(rng.uniform(1.0, 4.0))
        wind.append((tw, mean_wind + gust * float(rng.uniform(-1.0, 1.0))))
    return Scenario(
        name=name, duration=float(round(t_end, 3)), throttle=throttle, brake=brake,
        soc0=soc0, battery_energy=battery_energy, mu=_monotone(mu), grade=_monotone(grade),
        wind=_monotone(wind), cruise=tuple(cruise),
        events=tuple((k, round(a, 3), round(b, 3)) for k, a, b in events),
        description=f"random drive: {len(events)} phases"
        + (", low-μ launch" if low_mu_launch else "") + (", ABS stop" if abs_planned else ""))


def _monotone(points) -> tuple[tuple[float, float], ...]:
    """Breakpoints with strictly increasing x (later points win on ties), rounded to
    1 ms / 1 mm so that the scenario prints and compares exactly."""
    out: list[tuple[float, float]] = []
    for x, y in points:
        x, y = round(float(x), 3), round(float(y), 6)
        while out and out[-1][0] >= x:
            out.pop()
        out.append((x, y))
    return tuple(out)
