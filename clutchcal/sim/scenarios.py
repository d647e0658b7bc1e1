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
    events=(("launch", 1.0, 5.0), ("engine_motor_accel", 3.0, 12.0),
            ("charge_accel", 12.0, 14.0), ("coasting", 14.4, 16.0),
            ("braking", 16.0, 24.0), ("idle_charging", 24.5, 28.0),
            ("charge_launch", 28.0, 30.0), ("motor_only", 31.0, 40.0)),
)

PROVING_GROUND = Scenario(
    name="proving-ground",
    duration=180.0,
    description="§5 / Figs 7-12: EV launch then engine engagement, up- and downshifts, "
    "TCS on a low-μ patch, a hill and a headwind the estimator is not told about, "
    "braking, idle charging, engine-only acceleration in charge mode with braking",
    throttle=((0.0, 0.0), (2.0, 0.0), (2.5, 0.25), (9.5, 0.25), (10.0, 0.62),
              (22.0, 0.62), (23.0, 0.3), (34.0, 0.3), (35.0, 0.7), (44.0, 0.7),
              (45.0, 0.0), (52.0, 0.0), (53.0, 0.55), (75.0, 0.55), (76.0, 0.0),
              (96.0, 0.0), (97.0, 0.5), (120.0, 0.5), (121.0, 0.0),
              (146.0, 0.0), (146.5, 0.42), (178.0, 0.42), (179.0, 0.0), (180.0, 0.0)),
    brake=((0.0, 0.0), (45.0, 0.0), (45.2, 0.0), (47.0, 0.0), (52.0, 0.0),
           (76.5, 0.0), (77.0, 0.35), (88.0, 0.35), (89.0, 0.2), (92.0, 0.2),
           (92.4, 0.0), (121.5, 0.0), (122.0, 0.6), (126.0, 0.6), (127.0, 0.25),
           (131.0, 0.25), (131.5, 0.15), (137.0, 0.15), (137.4, 0.0),
           (168.0, 0.0), (168.3, 0.12), (171.0, 0.12), (171.3, 0.0), (180.0, 0.0)),
    soc0=0.36,
    battery_energy=2.0e6,
    mu=((0.0, 1.0), (300.0, 1.0), (301.0, 0.22), (360.0, 0.22), (361.0, 1.0),
        (1500.0, 1.0), (1501.0, 0.3), (1560.0, 0.3), (1561.0, 1.0)),
    grade=((0.0, 0.0), (800.0, 0.0), (850.0, 0.06), (1100.0, 0.06), (1150.0, 0.0)),
    wind=((0.0, 0.0), (95.0, 0.0), (97.0, 9.0), (120.0, 9.0), (122.0, 0.0)),
    events=(("ev_launch", 2.0, 10.0), ("engagement", 10.0, 13.0),
            ("engine_motor_accel", 12.0, 22.0), ("tcs", 28.0, 40.0),
            ("braking", 77.0, 92.0), ("hill_headwind", 97.0, 120.0),
            ("abs", 122.0, 131.0), ("charge_accel_braking", 146.0, 178.0)),
)

SCENARIOS: dict[str, Scenario] = {s.name: s for s in (PAPER, PROVING_GROUND)}


def get_scenario(name: str) -> Scenario:
    """The scenario called ``name``; an error lists the known ones."""
    try:
        return SCENARIOS[name]
    except KeyError:
        raise ClutchcalError(f"unknown scenario {name!r}",
                             hint=f"known: {', '.join(SCENARIOS)}") from None
