"""Driving scenarios: the driver's pedals and the road.

``paper`` reproduces the drive of the paper's §4.1 and Fig. 3; ``proving-ground``
covers the experiment of §5 and Figs 7–12. Pedals are given over time; the road
(friction coefficient, grade) over distance, so a patch is where it is whatever the
speed; wind over time. Every event the report should find is listed in
``Scenario.events`` with its time span, so tests can check detection against it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from clutchcal.errors import ClutchcalError

Breakpoints = tuple[tuple[float, float], ...]


@dataclass(frozen=True)
class Scenario:
    """One drive.

    Attributes
    ----------
    name : scenario name
    duration : [s]
    throttle, brake : pedal positions in [0, 1] as (time [s], value) breakpoints,
        linear in between
    soc0 : initial battery state of charge [-]
    battery_energy : usable battery energy [J]
    mu : tyre-road friction coefficient as (distance [m], value) breakpoints
    grade : road grade angle [rad] as (distance [m], value) breakpoints
    wind : headwind [m/s] as (time [s], value) breakpoints
    cruise : (t_start, t_end, speed [m/s]): the driver holds that speed with the
        throttle (a PI driver around the scripted pedal) instead of following it
    events : (kind, t_start, t_end) of what the drive contains, for reference
    description : one line
    """

    name: str
    duration: float
    throttle: Breakpoints
    brake: Breakpoints
    soc0: float
    battery_energy: float
    mu: Breakpoints = ((0.0, 1.0),)
    grade: Breakpoints = ((0.0, 0.0),)
    wind: Breakpoints = ((0.0, 0.0),)
    cruise: tuple[tuple[float, float, float], ...] = ()
    events: tuple[tuple[str, float, float], ...] = field(default_factory=tuple)
    description: str = ""


PAPER = Scenario(
    name="paper",
    duration=40.0,
    description="§4.1 / Fig. 3: engine+motor acceleration, charge mode from ~12 s, "
    "coasting, braking from 16 s to a stop at 24 s, idle charging, launch in charge "
    "mode, motor only after ~30 s",
    throttle=((0.0, 0.0), (1.0, 0.0), (1.6, 0.46), (14.0, 0.46), (14.4, 0.0),
              (26.8, 0.0), (27.3, 0.27), (32.0, 0.27), (33.0, 0.16),
              (40.0, 0.16)),
    brake=((0.0, 0.0), (16.0, 0.0), (16.5, 0.42), (23.0, 0.42), (23.6, 0.2),
           (26.6, 0.2), (26.9, 0.0), (40.0, 0.0)),
    soc0=0.422,
    battery_energy=1.6e6,
    events=(("ev_launch", 1.0, 2.0), ("engagement", 2.0, 2.5),
            ("engine_motor_accel", 2.5, 11.8), ("charge_accel", 11.8, 14.4),
            ("coasting", 14.4, 16.0), ("braking", 16.0, 22.5),
            ("idle_charging", 23.3, 27.2), ("charge_launch", 27.3, 30.7),
            ("motor_only", 30.7, 40.0)),
)

PROVING_GROUND = Scenario(
    name="proving-ground",
    duration=180.0,
    description="§5 / Figs 7-12: EV launch then engine engagement, up- and downshifts, "
    "TCS on a low-μ patch, a hill and a headwind the estimator is not told about, "
    "ABS braking to a stop, idle charging, engine-only acceleration in charge mode "
    "with the brake dragged",
    throttle=((0.0, 0.0), (2.0, 0.0), (2.5, 0.25), (10.0, 0.25), (10.5, 0.55),
              (18.0, 0.55), (18.5, 0.0), (28.0, 0.0), (28.5, 0.8), (36.0, 0.8),
              (37.0, 0.3), (46.0, 0.3), (47.0, 0.5), (68.0, 0.5), (69.0, 0.0),
              (100.0, 0.0), (100.5, 0.45), (124.0, 0.45), (125.0, 0.0), (150.0, 0.0),
              (150.5, 0.25), (157.0, 0.25), (158.0, 0.06), (170.0, 0.06),
              (171.0, 0.0), (180.0, 0.0)),
    brake=((0.0, 0.0), (20.0, 0.0), (20.5, 0.45), (26.0, 0.45), (26.5, 0.15),
           (27.9, 0.15), (28.2, 0.0),
           (79.0, 0.0), (79.5, 0.6), (86.0, 0.6), (87.0, 0.25), (99.5, 0.25),
           (100.0, 0.0), (118.0, 0.0), (118.3, 0.12), (122.0, 0.12), (122.3, 0.0),
           (126.0, 0.0), (126.5, 0.4), (140.0, 0.4), (140.5, 0.2), (149.5, 0.2),
           (150.0, 0.0), (172.0, 0.0), (172.5, 0.4), (180.0, 0.4)),
    soc0=0.44,
    battery_energy=6.0e6,
    mu=((0.0, 1.0), (322.0, 1.0), (323.0, 0.2), (385.0, 0.2), (386.0, 1.0),
        (1240.0, 1.0), (1241.0, 0.3), (1286.0, 0.3), (1287.0, 1.0)),
    grade=((0.0, 0.0), (720.0, 0.0), (760.0, 0.06), (1260.0, 0.06), (1300.0, 0.0)),
    wind=((0.0, 0.0), (46.0, 0.0), (48.0, 9.0), (68.0, 9.0), (70.0, 0.0)),
    cruise=((158.0, 171.0, 45.0 / 3.6),),
    events=(("ev_launch", 2.5, 10.3), ("engagement", 10.3, 12.0),
            ("engine_motor_accel", 12.0, 18.2), ("braking", 20.5, 27.0),
            ("tcs", 29.5, 36.9), ("hill_headwind", 57.0, 69.0), ("abs", 79.3, 80.6),
            ("idle_charging", 85.5, 100.0), ("charge_launch", 100.0, 106.0),
            ("charge_accel", 106.0, 118.0), ("charge_accel_braking", 118.0, 122.3),
            ("ev_drive", 150.5, 158.0), ("cruise", 158.0, 171.0)),
)

SCENARIOS: dict[str, Scenario] = {s.name: s for s in (PAPER, PROVING_GROUND)}


def get_scenario(name: str) -> Scenario:
    """The scenario called ``name``; an error lists the known ones."""
    try:
        return SCENARIOS[name]
    except KeyError:
        raise ClutchcalError(f"unknown scenario {name!r}",
                             hint=f"known: {', '.join(SCENARIOS)}") from None
