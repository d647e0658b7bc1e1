"""The parameter tables of the vehicle and the paper's estimators, :class:`Params`,
and the built-in nominal vehicle.

The Kalman filter's noise model, the health thresholds and the identification
settings are in :mod:`clutchcal.params.tuning`; every field is documented through
:func:`clutchcal.params.fields.key`.

See :mod:`clutchcal.params` for the file format; loading and validation are in
:mod:`clutchcal.params.load`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from typing import Any

from clutchcal.params.checks import check_observer
from clutchcal.params.fields import key, key_metadata
from clutchcal.params.tuning import Health, Identify, Kalman

#: Standard gravity [m/s²].
G = 9.80665
#: One revolution per minute [rad/s].
RPM = math.pi / 30.0


@dataclass(frozen=True)
class Driveline:
    """Driveline inertias and ratios of eq. (1)–(6), (14)–(25).

    Attributes
    ----------
    engine_inertia : J_d [kg m²], engine, flywheel and damper lumped (eq. 14)
    motor_inertia : J_m [kg m²], motor rotor and clutch housing (eq. 21, 25)
    input_inertia : (J_e1, J_e2) [kg m²], effective transmission inertia seen from
        clutch 1 and clutch 2 (eq. 4–5, 22–23)
    gear_ratios : i_t per gear [-], gear 1 first
    final_drive : i_f per gear [-] (a DCT has one final drive per input shaft)
    shaft_stiffness : k_o [N m/rad] of eq. (12), both drive shafts together, seen at
        the wheel (optional; the default is a generic value for a front-driven car of
        1.2–2.5 t, not any one vehicle's: ``calibrate`` identifies it from a log)
    shaft_damping : b_o [N m s/rad] of eq. (12), at the wheel (optional; generic)
    """

    engine_inertia: float = field(metadata=key_metadata('kg m^2',
        'J_d, engine, flywheel and damper lumped (eq. 14)',
        "required in a user's file; built-in value from public specifications of a mid-size P2 hybrid (clutchcal.params docstring)"))
    motor_inertia: float = field(metadata=key_metadata('kg m^2',
        'J_m, motor rotor and clutch housing (eq. 21, 25)',
        "required in a user's file; built-in value from public specifications of a mid-size P2 hybrid (clutchcal.params docstring)"))
    input_inertia: tuple[float, float] = field(metadata=key_metadata('kg m^2',
        '(J_e1, J_e2), transmission inertia seen from clutch 1 and 2 (eq. 4-5)',
        "required in a user's file; built-in value from public specifications of a mid-size P2 hybrid (clutchcal.params docstring)"))
    gear_ratios: tuple[float, ...] = field(metadata=key_metadata('-',
        'i_t per gear, gear 1 first',
        "required in a user's file; built-in value from public specifications of a mid-size P2 hybrid (clutchcal.params docstring)"))
    final_drive: tuple[float, ...] = field(metadata=key_metadata('-',
        'i_f per gear (a DCT has one final drive per input shaft)',
        "required in a user's file; built-in value from public specifications of a mid-size P2 hybrid (clutchcal.params docstring)"))
    shaft_stiffness: float = key(10000.0, 'N m/rad',
        'k_o of eq. (12), both drive shafts at the wheel',
        'class default (generic front-driven car of 1.2-2.5 t); calibrate identifies it')
    shaft_damping: float = key(200.0, 'N m s/rad',
        'b_o of eq. (12), at the wheel',
        'class default (generic); calibrate identifies it')

    def total_ratio(self, gear: int) -> float:
        """i_t i_f of a gear (1-based) [-]."""
        return self.gear_ratios[gear - 1] * self.final_drive[gear - 1]


@dataclass(frozen=True)
class Vehicle:
    """Vehicle and road-load parameters of eq. (6), (13), (24).

    Attributes
    ----------
    mass : m_v [kg]
    wheel_radius : r_w [m], dynamic rolling radius
    equivalent_inertia : J_v [kg m²], the vehicle's inertia seen at the wheel
    rolling_resistance : K_rr [-]
    drag_area : C_d·A [m²]
    air_density : ρ [kg/m³]
    """

    mass: float = field(metadata=key_metadata('kg',
        'm_v',
        "required in a user's file; built-in value from public specifications of a mid-size P2 hybrid (clutchcal.params docstring)"))
    wheel_radius: float = field(metadata=key_metadata('m',
        'r_w, dynamic rolling radius',
        "required in a user's file; built-in value from public specifications of a mid-size P2 hybrid (clutchcal.params docstring) (205/60 R16 tyre)"))
    equivalent_inertia: float = field(metadata=key_metadata('kg m^2',
        "J_v, the vehicle's inertia seen at the wheel",
        "required in a user's file; built-in value from public specifications of a mid-size P2 hybrid (clutchcal.params docstring); 10 % high as in the paper, section 4.1"))
    rolling_resistance: float = field(metadata=key_metadata('-',
        'K_rr',
        "required in a user's file; built-in value from public specifications of a mid-size P2 hybrid (clutchcal.params docstring) (low-rolling-resistance tyres)"))
    drag_area: float = field(metadata=key_metadata('m^2',
        'C_d A',
        "required in a user's file; built-in value from public specifications of a mid-size P2 hybrid (clutchcal.params docstring)"))
    air_density: float = field(metadata=key_metadata('kg/m^3',
        'rho',
        "required in a user's file; built-in value: standard air at 20 C, sea level"))


@dataclass(frozen=True)
class Observer:
    """Gains of the estimators (§3.1–3.4).

    Default tuning (clutchcal.estimators): ω_o = 20 rad/s (3 Hz) keeps the observer
    below the driveline's first torsional modes and the engine torque report's transient
    lead; τ = 60 ms filters the motor acceleration of the scaling law; the reverse path's
    balance filter, two critically damped stages with τ_r = 40 ms of total lag (two
    wheel-speed bus periods), filters the quantized 50 Hz wheel speed to a few N m at the
    clutch;
    L_fb = 8 rad/s (``paper_feedback_gain``, eq. 28) puts the complementary crossover
    between the reverse path's offset (slow) and the forward path's lag (fast), 16 rad/s
    (``feedback_gain``) in clutchcal's delay-matched combination; while degraded L_fb = 100 rad/s so the
    estimate follows the forward one within a few samples; γ_s = 0.02 gives a 1.2 s
    time constant at a 40 N m charging load (§4.2 tuned the law to finish within one
    short idle-charging window).

    Attributes
    ----------
    forward_bandwidth : ω_o [rad/s] of the unknown input observer (eq. 15–16,
        19–20): l_f1 = 2ζω_o, l_f2 = J_d ω_o²
    forward_damping : ζ [-]
    feedforward_gain : L_ff [-] of eq. (28), normally 1
    feedback_gain : L_fb [1/s], the crossover of clutchcal's combination (the
        ``combined`` row, :func:`clutchcal.estimators.paper.combined.fused_estimate`): below it
        the estimate is the forward one. Default 16 rad/s, chosen on the development
        fleets (seeds 7 and 8, calibrate on one drive, estimate another; 12-32 rad/s
        within 0.3 % of each other, 8 rad/s 1 % worse: it passed more of the reverse
        path's 1-2 Hz errors, J_v times the acceleration and the road load)
    paper_feedback_gain : L_fb [1/s] of the paper's eq. (28) (the ``combined_paper``
        row), chosen on the built-in paper scenario (seeds 1-3)
    feedback_gain_degraded : L_fb [1/s] while brake, ABS or TCS is active (L_ff = 0)
    scaling_gain : γ_s [1/(N m s)] of eq. (27), torque-constant update gain
    derivative_time_constant : τ [s] of the causal filtered derivative s/(τs+1) (the
        motor acceleration of the scaling law, eq. 25-27)
    reverse_filter_time_constant : τ_r [s], the total lag of the reverse path's causal
        balance filter P^n (n stages of τ_r/n) on Δq/dt + v (eq. 22-25), the shortest
        used in any gear; default two wheel-speed bus periods
    reverse_filter_order : n [-], stages of that filter (rounded; 2: critically damped)
    wheel_speed_period : update period [s] of the wheel speed on the bus; the reverse
        path averages the wheel speed over one period, which removes the sample-and-hold
        staircase of a slower message (0: no averaging)
    degrade_in_shifts : 1 to treat DCT shifts like brake/ABS/TCS in eq. (28), 0 not to
        (eq. 22-23 hold with one transmission clutch carrying torque)
    degraded_hold : [s] the degraded gains of eq. (28) stay this long after the
        condition clears (the reverse path's filter still holds the disturbance)
    wheel_speed_latency : age [s] of the wheel speed when it arrives; the reverse path
        delays its other inputs by this plus the averaging delay, so every term of the
        balance of eq. (21)-(24) refers to the same instant
    wheel_speed_resolution : quantum [rad/s] of the logged wheel speed (one CAN step);
        0: estimated from the log's own steps
        (:func:`clutchcal.estimators.paper.reverse.wheel_speed_quantum`). It sizes the reverse
        path's filter per gear (see ``reverse_torque_noise``)
    wheel_speed_noise : σ [rad/s] of the noise the logged wheel speed carries beyond its
        quantum (sensor noise, the tone ring's per-revolution error); -1: estimated from
        the log (:func:`clutchcal.estimators.speed_noise.noise_equivalent_quantum`)
    reverse_torque_noise : target [N m] for the clutch-torque noise that the wheel
        speed's quantization leaves after the reverse path's filter; per gear the filter
        lag is the shortest (at least ``reverse_filter_time_constant``) that keeps
        ``J_v q sqrt(T / (6 τ³)) / (i_t i_f)`` below it (q the resolution, T the period;
        :func:`clutchcal.estimators.paper.reverse.filter_time_constants`). 0: one τ_r in every
        gear
    fusion_settle_tolerance : [-] after a degraded sample the wheel side stays unused
        until the reverse filter P^n has forgotten all but this fraction of it (the
        input delay plus ``c τ_r``, :func:`clutchcal.estimators.paper.combined.settle_factor`;
        1 % is 3.3 τ_r for n = 2); 0: only the input delay
    fusion_gate : normalized-innovation gate of clutchcal's combination: where the
        high-passed innovation (reverse against the delay-matched forward estimate)
        exceeds this many times its expected spread, sqrt(wheel-side noise² + its
        recent power), the wheel side is inconsistent with the engine side and the
        estimate falls back to the forward one (0: no gate)
    shaft_acceleration : 1 to take the vehicle acceleration of eq. (24) from the engaged
        input shaft (ω̇_c / (i_t i_f), TCU speed, no wheel-speed latency), 0 for the
        paper's wheel speed (default: the input shaft sits on the light side of the drive
        shafts' compliance, so at their ~4 Hz mode its acceleration overstates the
        vehicle's many times over; see clutchcal.estimators.paper.reverse)
    """

    forward_bandwidth: float = key(20.0, 'rad/s',
        'omega_o of the unknown input observer (eq. 15-20)',
        "chosen on the built-in paper scenario (simulated, seeds 1-3, 100 Hz), checked on the proving ground; below the driveline's first torsional modes")
    forward_damping: float = key(0.8, '-',
        "zeta of the observer's poles",
        'chosen on the built-in paper scenario (simulated, seeds 1-3, 100 Hz), checked on the proving ground')
    feedforward_gain: float = key(1.0, '-',
        'L_ff of eq. (28)',
        'the paper, eq. (28) (normally 1)')
    feedback_gain: float = key(16.0, '1/s',
        "L_fb, crossover of clutchcal's delay-matched combination",
        'chosen on development seeds 7 and 8 of the simulated fleet (12-32 rad/s within 0.3 %, 8 rad/s 1 % worse)')
    paper_feedback_gain: float = key(8.0, '1/s',
        "L_fb of the paper's eq. (28) (the combined_paper row)",
        'chosen on the built-in paper scenario (seeds 1-3)')
    feedback_gain_degraded: float = key(100.0, '1/s',
        'L_fb while brake, ABS or TCS is active',
        'chosen on the built-in paper scenario (simulated, seeds 1-3, 100 Hz), checked on the proving ground')
    scaling_gain: float = key(0.02, '1/(N m s)',
        'gamma_s of eq. (27), torque-constant update gain',
        "chosen to finish within the built-in paper scenario's one idle-charging window (simulated, seeds 1-3), as the paper's section 4.2 did")
    derivative_time_constant: float = key(0.06, 's',
        'tau of the causal filtered derivative of the motor speed (eq. 25-27)',
        'class default')
    wheel_speed_period: float = key(0.02, 's',
        'update period of the wheel speed on the bus (0: no averaging)',
        'the Hyundai/Kia wheel-speed message (20 ms, 50 Hz); calibrate identifies it')
    wheel_speed_latency: float = key(0.02, 's',
        'age of the wheel speed when it arrives',
        'the Hyundai/Kia wheel-speed message (20 ms); calibrate identifies it')
    degrade_in_shifts: float = key(1.0, '-',
        '1: DCT shifts degrade the combination like brake/ABS/TCS, 0: not',
        'class default')
    degraded_hold: float = key(0.0, 's',
        'the degraded gains stay this long after the condition clears',
        'class default (off)')
    shaft_acceleration: float = key(0.0, '-',
        '1: vehicle acceleration of eq. (24) from the input shaft, 0: from the wheel speed',
        'the paper (wheel speed)')
    reverse_filter_time_constant: float = key(0.04, 's',
        "tau_r, total lag of the reverse path's balance filter",
        'chosen on the built-in paper scenario (simulated, seeds 1-3, 100 Hz), checked on the proving ground (two wheel-speed bus periods)')
    reverse_filter_order: float = key(2.0, '-',
        "n, stages of the reverse path's balance filter",
        'chosen on the built-in paper scenario (simulated, seeds 1-3, 100 Hz), checked on the proving ground')
    wheel_speed_resolution: float = key(0.0, 'rad/s',
        "quantum of the logged wheel speed (0: from the log's own steps)",
        'class default (estimated from the log)')
    wheel_speed_noise: float = key(-1.0, 'rad/s',
        "sigma of the wheel speed's noise beyond its quantum: sensor noise and the tone "
        "ring's per-revolution error (-1: from the log)",
        'class default (estimated from the log)')
    reverse_torque_noise: float = key(6.0, 'N m',
        "target clutch-torque noise the wheel speed's quantization leaves after the reverse filter",
        'chosen by a sweep (0/3/4/6/12 N m) on the built-in paper and proving-ground scenarios and the heavy and light plants (simulated, seed 1)')
    fusion_settle_tolerance: float = key(0.01, '-',
        'share of a degraded sample the reverse filter must have forgotten before the wheel side is used',
        'class default (1 %)')
    fusion_gate: float = key(8.0, '-',
        "normalized-innovation gate of clutchcal's combination (0: no gate)",
        'chosen on development seeds 7 and 8 of the simulated fleet (4, 8 and 16 within 0.2 % at the median)')


@dataclass(frozen=True)
class Modes:
    """Thresholds of the operating modes, defined once in
    :mod:`clutchcal.estimators.modes` and used by the estimators, the calibration
    windows, the events and the report (the ``[modes]`` table, optional).

    The defaults are generic values for a passenger-car P2 hybrid (idle 700-900 rpm,
    speed sensors of a few rpm), not the built-in simulator's true values;
    ``lock_speed_tolerance`` was checked on the built-in scenarios (each field's
    ``source`` metadata, docs/provenance.md).

    Attributes
    ----------
    lock_speed_tolerance : |ω_e - ω_m| [rad/s] below which a running engine counts as
        locked to the motor (when the log has no ``engine_clutch_state``)
    min_lock_time : [s] a derived lock shorter than this is a speed crossing, not a
        lock-up
    open_capacity : nominal clutch capacity [N m] below which the clutch is open
    engine_running_speed : ω_e [rad/s] above which the engine runs (500 rpm)
    idle_min_torque : raw nominal engine torque [N m] above which the engine drives the
        generator in idle charging (§3.3)
    idle_settle_time : [s] left out after an idle-charging window opens (the clutch has
        just locked; the filters of eq. 25-27 restart)
    ratio_min_wheel_speed : |ω_w| [rad/s] below which the engaged ratio is the bus gear's,
        not measured from the shaft and wheel speeds
    standstill_speed : vehicle speed [m/s] below which the vehicle stands still
    wheel_slip_ratio : |r_w ω_w - v_x| / max(|v_x|, ``wheel_slip_min_speed``) above which
        the driven wheels slip (with ``vehicle_speed`` logged): the degraded condition
    wheel_slip_min_speed : [m/s], see ``wheel_slip_ratio``
    max_road_acceleration : |r_w ω̇_w| [m/s²] the road cannot give a car (above ~1.2 g):
        the wheels spin or lock, the degraded condition
    torque_bound : |T̂_ec,r| [N m] beyond which the wheel side has left any physical
        range (0: ``torque_bound_factor`` x the largest engine or motor torque of the
        log plus ``torque_bound_margin``); the combination then runs on the engine side
    torque_bound_factor : [-], see ``torque_bound``
    torque_bound_margin : [N m], see ``torque_bound``
    dct_slip_threshold : |ω_m - ω_c| [rad/s], motor against the engaged input shaft
        (or i_t i_f ω_w without shaft speeds), beyond which an engaged transmission
        clutch slips and carries an unknown torque (the Kalman model's mode *shift*);
        a few quanta (~3 rpm each) of a TCU speed signal; the one definition of DCT
        slip (the Kalman mode, the calibration's in-gear windows and the events' shifts)
    event_torque_threshold : [N m] engine or motor torque above which that machine
        drives, for the torque-flow modes of :func:`clutchcal.evaluation.events.hybrid_modes`
    slip_sign_speed : |ω_e - ω_m| [rad/s] beyond which a slipping clutch's torque takes
        the slip's sign and stays within its logged capacity
        (:func:`clutchcal.estimators.engagement.slip_bounds`); below it the two speeds'
        different bus latencies may give the logged slip the wrong sign (0: off)
    """

    lock_speed_tolerance: float = key(40.0 * RPM, 'rad/s',
        '|w_e - w_m| below which a running engine counts as locked',
        '40 rpm, checked on the built-in paper and proving-ground scenarios (simulated; 99.6 / 99.7 % agreement with the logged state, 20 rpm 96.9 / 98.9 %)')
    min_lock_time: float = key(0.1, 's',
        'a derived lock shorter than this is a speed crossing',
        'class default')
    open_capacity: float = key(1.0, 'N m',
        'nominal clutch capacity below which the clutch is open',
        'class default')
    engine_running_speed: float = key(500.0 * RPM, 'rad/s',
        'w_e above which the engine runs',
        'class default (500 rpm, below a 700-900 rpm idle)')
    idle_min_torque: float = key(5.0, 'N m',
        'raw nominal engine torque above which idle charging runs (paper, section 3.3)',
        'class default')
    idle_settle_time: float = key(0.5, 's',
        'left out after an idle-charging window opens',
        'class default')
    ratio_min_wheel_speed: float = key(1.0, 'rad/s',
        "|w_w| below which the engaged ratio is the bus gear's",
        'class default')
    standstill_speed: float = key(0.2, 'm/s',
        'vehicle speed below which the vehicle stands still',
        'class default')
    wheel_slip_ratio: float = key(0.15, '-',
        'wheel slip ratio above which the driven wheels slip (degraded)',
        'class default')
    wheel_slip_min_speed: float = key(2.0, 'm/s',
        "speed floor of the wheel slip ratio's denominator",
        'class default')
    max_road_acceleration: float = key(12.0, 'm/s^2',
        '|r_w dw_w/dt| the road cannot give a car (~1.2 g): degraded',
        'physics: tyre adhesion ~1.2 g')
    torque_bound: float = key(0.0, 'N m',
        '|T_ec,r| beyond which the wheel side left any physical range (0: torque_bound_factor x peak + torque_bound_margin)',
        'class default (derived from the log)')
    torque_bound_factor: float = key(2.0, '-',
        "factor on the log's largest engine or motor torque for the derived torque_bound",
        'class default (a clutch carries no more than engine and motor drive, with margin)')
    torque_bound_margin: float = key(100.0, 'N m',
        'added to the derived torque_bound',
        'class default')
    dct_slip_threshold: float = key(2.0, 'rad/s',
        '|w_m - w_c| beyond which an engaged transmission clutch slips (the one DCT slip definition)',
        'class default (a few ~3 rpm quanta of a TCU speed)')
    event_torque_threshold: float = key(10.0, 'N m',
        "engine or motor torque above which that machine drives (events' torque-flow modes)",
        'class default')
    slip_sign_speed: float = key(10.0, 'rad/s',
        "|w_e - w_m| beyond which a slipping clutch's torque has the slip's sign and is within its logged capacity (0: off)",
        'chosen on development data (built-in paper and proving-ground drives, development fleet seed 1100, two vehicles): 0/10/20/40/80 rad/s, 10 best on each')


@dataclass(frozen=True)
class Params:
    """The estimator's whole vehicle model; ``source`` says where it was read from."""

    driveline: Driveline
    vehicle: Vehicle
    observer: Observer = field(default_factory=Observer)
    source: str = "built-in default"
    kalman: Kalman = field(default_factory=Kalman)
    modes: Modes = field(default_factory=Modes)
    identify: Identify = field(default_factory=Identify)
    health: Health = field(default_factory=Health)

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """The tables as plain TOML-ready values (tuples become lists)."""
        out = {}
        for name in TABLES:
            d = asdict(getattr(self, name))
            out[name] = {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}
        return out

    def with_observer(self, **changes: float) -> Params:
        """A copy with observer gains changed (validated)."""
        obs = replace(self.observer, **changes)
        check_observer(obs, self.source)
        return replace(self, observer=obs)


#: The tables of a parameter file, in order.
TABLES = ("driveline", "vehicle", "observer", "kalman", "modes", "identify", "health")


# -- the built-in vehicle ------------------------------------------------------------

#: Nominal driveline of the built-in vehicle (also the simulator's nominal values).
DEFAULT_DRIVELINE = Driveline(
    engine_inertia=0.20,
    motor_inertia=0.05,
    input_inertia=(0.015, 0.015),
    gear_ratios=(3.6, 2.2, 1.5, 1.1, 0.9, 0.75),
    final_drive=(4.1, 3.9, 4.1, 3.9, 4.1, 3.9),
)

#: Nominal vehicle of the built-in simulator, with J_v 10 % high as in §4.1.
DEFAULT_VEHICLE = Vehicle(
    mass=1650.0,
    wheel_radius=0.33,
    equivalent_inertia=203.0,
    rolling_resistance=0.009,
    drag_area=0.68,
    air_density=1.2,
)


def default_params() -> Params:
    """The built-in nominal model of the simulated vehicle (see module docstring)."""
    return Params(DEFAULT_DRIVELINE, DEFAULT_VEHICLE, Observer(), "built-in default",
                  Kalman(), Modes(), Identify(), Health())
