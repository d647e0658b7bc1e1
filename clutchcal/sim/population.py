"""A population of P2 hybrids that differ from the built-in one, and what their owners know.

:func:`draw_vehicle` draws one vehicle of the fleet — plant (:class:`TrueVehicle`),
ECU errors (:class:`ModelErrors`), sensors and logging raster — from the documented
ranges of :data:`VEHICLE_RANGES`. It is a deterministic function of ``(seed, index)``,
so vehicle 7 of a fleet is the same whether the fleet has 10 vehicles or 40 and
whichever process draws it.

:func:`catalogue_params` is the parameter file the vehicle's engineer would really
have: catalogue values with realistic errors (mass and inertias off by up to 10–20 %,
the tyre's catalogue radius), nothing about the road, and no drive-shaft stiffness or
damping (those keys are left to their class defaults for ``calibrate`` to identify).
The wheel-speed bus period is known (it is the message's cycle time in the DBC); its
latency is not.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from clutchcal.params import RPM, Driveline, Observer, Params, Vehicle
from clutchcal.sim.truth import MODEL_ERRORS, TRUE_VEHICLE, ModelErrors, Sensor, SensorSet, TrueVehicle

_KPH = 1 / 3.6

#: What varies across the fleet: (quantity, range, note). The README and
#: ``clutchcal simulate --help`` print this table.
VEHICLE_RANGES: tuple[tuple[str, str, str], ...] = (
    ("mass", "1,200–2,500 kg", "catalogue value off by ±8 %"),
    ("wheel radius", "0.29–0.36 m", "catalogue ±2 %"),
    ("engine + flywheel inertia J_d", "0.14–0.30 kg m²", "catalogue ±15 %"),
    ("motor inertia", "0.03–0.09 kg m²", "catalogue ±10 %"),
    ("input-shaft inertias", "0.010–0.025 kg m² each", "catalogue ±15 %"),
    ("transmission", "DCT (2 in 3) or AMT-like (torque interruption)", ""),
    ("gears", "5–8; 1st 3.3–4.6, top 0.62–0.85, geometric", "exact in the catalogue"),
    ("final drive", "3.1–4.4 (a DCT: two, 2–8 % apart)", "exact"),
    ("shift speeds", "upshift to the next gear at 1,100–1,450 rpm of its input", ""),
    ("drive shafts k_o, b_o (eq. 12)", "6,000–18,000 N m/rad; 125–375 N m s/rad",
     "±50 % of 12,000 / 250; not in the catalogue"),
    ("road load", "K_rr 0.007–0.013, C_d·A 0.55–0.85 m²", "catalogue ±20 %"),
    ("J_v at the wheel", "m r² + wheels", "catalogue −12 … +15 %"),
    ("engine", "peak 110–260 N m", ""),
    ("motor", "150–300 N m, 30–70 kW", ""),
    ("true C_i (eq. 26)", "0.75–1.30", "ECU torque = true / C_i"),
    ("clutch map", "capacity ×0.85–1.25 of the nominal map", ""),
    ("torque-sensor inertia J_s", "30–60 % of the secondary flywheel", ""),
    ("TCS", "acts after 0.05–0.30 s of wheel slip", "wheels spin before the flag"),
    ("wheel speed", "every 10 / 20 / 50 ms, 0–40 ms late, 0.01–0.0625 km/h steps",
     "period known, latency not"),
    ("engine torque", "steps of 0.39 % or 1 % of the peak torque, 5–20 ms late", ""),
    ("speed noise", "engine 1–3 rpm, motor 0.2–0.6 rpm", ""),
    ("engine-clutch state", "the TCU's flag, 10–50 ms late", ""),
    ("log raster", "100 Hz (1/2), 200 Hz (3/10), 1 kHz (1/5)", ""),
)


@dataclass(frozen=True)
class FleetVehicle:
    """One vehicle of a fleet: its truth, its sensors and its owner's parameter file.

    Attributes
    ----------
    name : e.g. ``"v007"``
    truth, errors : the plant and its ECUs' errors
    sensors : its bus
    rate : its logging raster [Hz]
    params : the catalogue parameter file (never the truth)
    soc0, battery_energy : the battery at the start of its drives [-], [J]
    """

    name: str
    truth: TrueVehicle
    errors: ModelErrors
    sensors: SensorSet
    rate: float
    params: Params
    soc0: float
    battery_energy: float

    @property
    def peak_power(self) -> float:
        """Engine plus motor peak power [W], for planning drives."""
        w_e = max(self.truth.engine_max_torque_rpm, key=lambda p: p[0] * p[1])
        return w_e[0] * RPM * w_e[1] + self.truth.motor_max_power


def _ratios(rng: np.random.Generator, n: int) -> tuple[float, ...]:
    first, top = rng.uniform(3.3, 4.6), rng.uniform(0.62, 0.85)
    # progressive spacing: steps shrink towards the top gears
    u = np.linspace(0.0, 1.0, n) ** float(rng.uniform(0.8, 1.0))
    return tuple(round(float(first * (top / first) ** x), 4) for x in u)


def draw_vehicle(seed: int, index: int) -> FleetVehicle:
    """Vehicle ``index`` of the fleet drawn with ``seed`` (see :data:`VEHICLE_RANGES`)."""
    rng = np.random.default_rng([int(seed), int(index)])
    u = rng.uniform
    tv = TRUE_VEHICLE
    transmission = "dct" if rng.random() < 2 / 3 else "amt"
    n_gears = int(rng.integers(6, 9) if transmission == "dct" else rng.integers(5, 7))
    ratios = _ratios(rng, n_gears)
    fd = float(u(3.1, 4.4))
    if transmission == "dct":  # odd gears on shaft 1, even on shaft 2, two final drives
        fd2 = fd * float(u(0.92, 0.98))
        final = tuple(round(fd if g % 2 == 1 else fd2, 4) for g in range(1, n_gears + 1))
    else:
        final = (round(fd, 4),) * n_gears
    radius = float(u(0.29, 0.36))
    up_rpm = float(u(1100.0, 1450.0))
    # upshift from gear k when gear k+1's input would turn at up_rpm (zero throttle)
    shift_up = tuple(round(up_rpm * RPM * radius / (ratios[k + 1] * final[k + 1]) * 3.6, 2)
                     for k in range(n_gears - 1))
    engine_scale = float(u(110.0, 260.0)) / max(t for _, t in tv.engine_max_torque_rpm)
    curve = tuple((w, round(t * engine_scale, 2)) for w, t in tv.engine_max_torque_rpm)
    engine_peak = max(t for _, t in curve)
    motor_torque = float(u(150.0, 300.0))
    damper = float(u(0.05, 0.10))
    truth = dataclasses.replace(
        tv,
        engine_inertia=float(u(0.09, 0.20)), damper_inertia=damper,
        sensor_inertia=damper * float(u(0.3, 0.6)),
        damper_stiffness=tv.damper_stiffness * float(u(0.7, 1.3)),
        motor_inertia=float(u(0.03, 0.09)),
        shaft_inertia=(float(u(0.010, 0.025)), float(u(0.010, 0.025))),
        output_inertia=float(u(0.15, 0.35)),
        gear_ratios=ratios, final_drive=final,
        shaft_stiffness=12000.0 * float(u(0.5, 1.5)),
        shaft_damping=250.0 * float(u(0.5, 1.5)),
        wheel_inertia_driven=float(u(1.8, 3.2)), wheel_inertia_rear=float(u(1.8, 3.2)),
        mass=float(u(1200.0, 2500.0)), wheel_radius=radius,
        rolling_resistance=float(u(0.007, 0.013)), drag_area=float(u(0.55, 0.85)),
        front_load_fraction=float(u(0.55, 0.65)),
        engine_max_torque_rpm=curve,
        motor_max_torque=motor_torque, motor_max_power=float(u(30e3, 70e3)),
        clutch_max_capacity=engine_peak * float(u(2.4, 3.0)),
        dct_clutch_capacity=(engine_peak + motor_torque) * float(u(1.7, 2.1)),
        transmission=transmission, shift_up_kph=shift_up,
        tcs_delay=float(u(0.05, 0.30)),
    )
    errors = dataclasses.replace(
        MODEL_ERRORS,
        engine_torque_scale=1.0 / float(u(0.75, 1.30)),
        engine_torque_lag=float(u(0.02, 0.05)),
        clutch_map_scale=float(u(0.85, 1.25)),
        fuel_film_gain=float(u(0.2, 0.5)),
    )
    rate = float(rng.choice([100.0, 200.0, 1000.0], p=[0.5, 0.3, 0.2]))
    sensors, wheel_period = _sensors(rng, truth, engine_peak)
    params = catalogue_params(truth, wheel_period, rng)
    return FleetVehicle(name=f"v{index:03d}", truth=truth, errors=errors, sensors=sensors,
                        rate=rate, params=params, soc0=float(u(0.31, 0.48)),
                        battery_energy=float(u(1.5e6, 5e6)))


def _sensors(rng: np.random.Generator, truth: TrueVehicle, engine_peak: float
             ) -> tuple[SensorSet, float]:
    u = rng.uniform
    r = truth.wheel_radius
    period = float(rng.choice([0.01, 0.02, 0.05], p=[0.3, 0.5, 0.2]))
    latency = round(float(u(0.0, 0.04)), 4)
    step_kph = float(rng.choice([0.01, 0.03125, 0.0625]))
    torque_step = round(engine_peak) * float(rng.choice([0.00390625, 0.01]))
    sensors = SensorSet.for_vehicle(
        truth,
        engine_speed=Sensor(0.01, float(u(0.004, 0.015)), 0.25 * RPM, float(u(1, 3)) * RPM),
        motor_speed=Sensor(0.01, float(u(0.001, 0.005)), 0.5 * RPM, float(u(0.2, 0.6)) * RPM),
        wheel_speed=Sensor(period, latency, step_kph * _KPH / r, 0.0),
        vehicle_speed=Sensor(period, latency, step_kph * _KPH, 0.0),
        engine_torque_nominal=Sensor(0.01, float(u(0.005, 0.02)), torque_step,
                                     float(u(0.2, 1.0))),
        motor_torque=Sensor(0.01, float(u(0.002, 0.01)), float(rng.choice([0.1, 0.5])),
                            float(u(0.2, 0.8))),
        flywheel_torque_raw=Sensor(0.001, 0.0, 0.05, float(u(0.5, 1.5))),
        engine_clutch_state=Sensor(0.01, float(u(0.01, 0.05)), 0.0, 0.0))
    return sensors, period


def catalogue_params(truth: TrueVehicle, wheel_speed_period: float,
                     rng: np.random.Generator) -> Params:
    """The parameter file the vehicle's owner has: catalogue values with errors.

    Drive-shaft stiffness and damping are left at their class defaults, the road and
    the weather are unknown, and only the wheel-speed period (the DBC cycle time) is
    known of the sensors.
    """
    u = rng.uniform
    mass = truth.mass * float(u(0.92, 1.08))
    radius = truth.wheel_radius * float(u(0.98, 1.02))
    driveline = Driveline(
        engine_inertia=round(truth.flywheel_inertia * float(u(0.85, 1.15)), 4),
        motor_inertia=round(truth.motor_inertia * float(u(0.9, 1.1)), 4),
        input_inertia=tuple(round(j * float(u(0.85, 1.15)), 4) for j in truth.shaft_inertia),
        gear_ratios=truth.gear_ratios, final_drive=truth.final_drive)
    vehicle = Vehicle(
        mass=round(mass, 1), wheel_radius=round(radius, 4),
        equivalent_inertia=round(truth.equivalent_inertia * float(u(0.88, 1.15)), 2),
        rolling_resistance=round(truth.rolling_resistance * float(u(0.8, 1.2)), 5),
        drag_area=round(truth.drag_area * float(u(0.8, 1.2)), 4), air_density=1.2)
    observer = dataclasses.replace(Observer(), wheel_speed_period=wheel_speed_period)
    return Params(driveline, vehicle, observer, source="fleet catalogue")
