"""The estimators' tuning tables: the Kalman filter's noise model (``[kalman]``), the
health verdict's thresholds (``[health]``) and the identification settings
(``[identify]``). Each field is documented through :func:`clutchcal.params.fields.key`
(unit, meaning, where its default comes from)."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

from clutchcal.params.checks import check_table
from clutchcal.params.fields import key

if TYPE_CHECKING:
    from clutchcal.params.tables import Observer


@dataclass(frozen=True)
class Kalman:
    """Noise model of the driveline Kalman filter and RTS smoother (``[kalman]``).

    Everything here is optional with a generic default for the class of vehicle (a
    front-driven P2 hybrid of 1.2-2.5 t with a ~150 N m engine and a ~200 N m motor),
    derived as stated per key; the field metadata's ``source`` says, per key, what
    each default was chosen on (``engine_error_std`` and ``feedback_gain`` on
    development seeds of the simulated fleet, most others from the class of vehicle,
    see docs/provenance.md). Process noise is
    white, given in continuous time (the discrete variance per step is the intensity
    squared times the step, so nothing depends on the log's rate); measurement noise is
    per *measurement* (a new bus value), not per log sample
    (:mod:`clutchcal.estimators.kalman.sensors`). The drive-shaft stiffness and damping
    of the model are ``[driveline] shaft_stiffness``/``shaft_damping``; the wheel-speed
    sensor's lag is ``[observer] wheel_speed_latency`` plus half of its
    ``wheel_speed_period`` (a wheel speed is a pulse count over its period: its value
    is the mean over that period, centred half a period back).

    Attributes
    ----------
    engine_torque_noise : [N m √s] unmodelled torque on the engine (damper and
        friction ripple): a few N m at the observer's ~1-3 Hz bandwidth
    motor_torque_noise : [N m √s] the same on the motor (its torque report's ripple)
    wheel_torque_noise : [N m √s] unmodelled torque at the wheel (tyre, road
        unevenness, differential): ~20 N m at the shafts' ~4 Hz mode
    clutch_torque_rate : [N m /√s] random walk of a slipping clutch's torque: an
        actuator closes from kiss point to ~400 N m capacity in ~0.5 s
    locked_clutch_noise : [N m √s] on the algebraic clutch torque while locked
    engine_error_std : [N m] stationary σ of the engine torque report's error left
        after C_i (eq. 26) has scaled it: the ±10 % steady-state accuracy of an ECU's
        torque map (docs/reference/conventions.md) is mostly a scale, which C_i removes; what remains is
        the map's shape error over its operating range, ~±2 % of a ~150 N m engine
        taken as ±1σ (3 N m; the whole ±10 % as ±2σ, 8 N m, lets the error state,
        observable in a locked driveline only through the wheel side, take up that
        side's model errors: docs/results/tuning.md)
    engine_error_time : [s] its correlation time: the ECU torque model's transient
        error (fuel film, manifold filling) lasts a few tenths of a second
    road_load_std : [N m] stationary σ of the road load beyond eq. (13) at the wheel:
        ~3 % grade or a strong headwind on a 2 t car at r_w 0.33 m, or a 10 % J_v error
        at 1 m/s²
    road_load_time : [s] its correlation time (grade and wind change over seconds)
    shift_torque_rate : [N m /√s] random walk of a DCT clutch's torque in a shift
        (~1000 N m at the wheel side within a 0.25 s shift)
    shift_start_std : [N m] σ of that torque about the coupled shaft torque
    damper_speed_noise : [rad/s] σ of the engine speed about the motor speed while
        locked, at any instant (the torsional damper's twist rate; a deviation, not an
        increment, so it does not scale with the step: ~0.02 rad/s, a tenth of a
        2 rpm speed quantum)
    degraded_deweight : wheel-speed variance factor while brake, ABS or TCS is active
        (the wheel is braked or spinning: its speed says little about the driveline)
    degraded_load_factor : road-load intensity factor while degraded (brake torque:
        ~3000 N m within a second)
    engine_speed_std, motor_speed_std, wheel_speed_std : [rad/s] σ of one
        measurement; 0: from the log (quantisation step and white noise)
    wheel_noise_factor : factor on the wheel speed's σ estimated from the log: its
        quantisation error is not white (at a steady speed one quantum persists over
        many updates), 4 is the σ of a quantum held over ~16 updates against q/√12
    nis_gate : normalized innovation squared (χ², one degree of freedom) beyond which
        a wheel-speed measurement is inconsistent with the model and is not used
        (9: a 3σ gate, 0.3 % false rejections of consistent data); 0 disables
    divergence_factor : the estimate counts as diverged where |T| exceeds this
        multiple of the largest |C_i T'_e,n| + |T_m| in the log (plus 50 N m); the
        forward observer's estimate stands in there (a clutch carries no more than
        the engine and motor can drive)
    locked_crossover_time : [s] with the engine clutch locked and the wheel side
        coupled, the estimate's part slower than this (first order) is replaced by the
        forward observer's (:func:`clutchcal.estimators.kalman.filtering._engine_side_slow`):
        beyond the engine torque error's correlation time the model's difference from
        the engine side is the wheel side's model error, not clutch torque; default
        ``engine_error_time``'s 0.3 s (0: off)
    capacity_factor : where the log has ``clutch_torque_nominal`` (the clutch map's
        capacity), the estimate also counts as out of bounds where |T| exceeds this
        multiple of it plus ``capacity_margin``: a clutch carries no more than its
        capacity, and a production clutch map is within ~±20 % of the real one (0
        disables)
    capacity_margin : [N m], see ``capacity_factor`` (the map's error at a small
        capacity: its kiss point)
    engine_torque_error_fraction : [-] σ of the engine torque report relative to itself
        beyond C_i (its operating-point and transient error, which the ΔT_e state's
        ``engine_error_std`` does not reach), carried by the ±2σ bands where the engine
        clutch is closed: an ECU torque-accuracy spec of ±10 % taken as 2σ
    engine_torque_lag_std : [s] σ of the time shift between the engine torque report
        and the real torque (the ECU's torque model against the manifold and fuel-film
        dynamics), carried by the bands where the clutch is closed as the report's
        change over ±that time: in a torque ramp (after a shift, a tip-in) the report
        leads or trails by tens of ms
    wheel_delay_clone : 1: the wheel-speed sensor's delay (``[observer]
        wheel_speed_latency`` + ½ ``wheel_speed_period``) is a pure delay, the sensor
        state a clone of the wheel speed taken at each measurement's capture instant
        (stochastic cloning; one clone, so with a delay beyond the update period only
        every m-th measurement is used); 0 (default): a first-order lag of that time
        constant
    lock_check : 1: where the flag says locked, ω_e outside the range of ω_m about
        its lag (by more than ``[modes] lock_speed_tolerance``) is slip at
        once (:func:`clutchcal.estimators.kalman.modes.speeds_inconsistent`); 0
        (default): off
    lock_check_skew : [s] the least half-width of that range's window about the
        engine speed's lag behind the motor speed (identified from the log's locked
        spans); the longer of the two speeds' update periods where the log shows them
        (:func:`clutchcal.estimators.kalman.modes.lock_check_window`): a bus period,
        for an export interpolated between bus values
    engine_delay_align : 1 (default): the engine speed's delay behind the motor
        speed (the log's own, :func:`clutchcal.estimators.kalman.modes.speed_lag`) and
        ``engine_torque_delay`` are pure delays, aligned away before the filter
        (:func:`clutchcal.estimators.kalman.model.signal_shifts`; non-causal by them);
        0: not modelled
    engine_torque_delay : [s] the engine torque report's delay behind the motor's
        signals, with ``engine_delay_align`` (0: none assumed; no log shows it)
    initial_clutch_torque_std : [N m] initial σ of the clutch torque state
    pinned_twist_std : [rad] per-step σ of the shaft twist where the wheel side is not
        coupled (the twist is pinned, 1 mrad)
    neutral_torque_std : [N m] per-step σ of the transmission clutch torque in neutral
    """

    engine_torque_noise: float = key(4.0, 'N m s^0.5',
        'process noise on the engine (damper, friction ripple)',
        'class default (generic for a front-driven P2 hybrid of 1.2-2.5 t, see the class docstring)')
    motor_torque_noise: float = key(4.0, 'N m s^0.5',
        'process noise on the motor (torque report ripple)',
        'class default (generic for a front-driven P2 hybrid of 1.2-2.5 t, see the class docstring)')
    wheel_torque_noise: float = key(60.0, 'N m s^0.5',
        'unmodelled torque at the wheel',
        'class default (generic for a front-driven P2 hybrid of 1.2-2.5 t, see the class docstring)')
    clutch_torque_rate: float = key(600.0, 'N m/s^0.5',
        "random walk of a slipping clutch's torque",
        'class default (generic for a front-driven P2 hybrid of 1.2-2.5 t, see the class docstring)')
    locked_clutch_noise: float = key(1.0, 'N m s^0.5',
        'noise on the algebraic clutch torque while locked',
        'class default (generic for a front-driven P2 hybrid of 1.2-2.5 t, see the class docstring)')
    engine_error_std: float = key(3.0, 'N m',
        "stationary sigma of the engine torque report's error after C_i",
        'ECU map shape error, ~2 % of a 150 N m engine as 1 sigma; chosen on development seed 7 of the simulated fleet (calibrate on drive 1, estimate drive 2; 8/4/3/2/1 N m tried)')
    engine_error_time: float = key(0.3, 's',
        'correlation time of that error',
        'class default (generic for a front-driven P2 hybrid of 1.2-2.5 t, see the class docstring)')
    road_load_std: float = key(200.0, 'N m',
        'stationary sigma of the road load beyond eq. (13) at the wheel',
        'class default (generic for a front-driven P2 hybrid of 1.2-2.5 t, see the class docstring) (~3 % grade on a 2 t car)')
    road_load_time: float = key(5.0, 's',
        'correlation time of the extra road load',
        'class default (generic for a front-driven P2 hybrid of 1.2-2.5 t, see the class docstring)')
    shift_torque_rate: float = key(2000.0, 'N m/s^0.5',
        "random walk of a DCT clutch's torque in a shift",
        'class default (generic for a front-driven P2 hybrid of 1.2-2.5 t, see the class docstring)')
    shift_start_std: float = key(0.5, 'N m',
        'sigma of that torque about the coupled shaft torque',
        'class default (generic for a front-driven P2 hybrid of 1.2-2.5 t, see the class docstring)')
    damper_speed_noise: float = key(0.02, 'rad/s',
        'sigma of the engine speed about the motor speed while locked',
        'class default (generic for a front-driven P2 hybrid of 1.2-2.5 t, see the class docstring) (a tenth of a 2 rpm quantum)')
    degraded_deweight: float = key(1e4, '-',
        'wheel-speed variance factor while brake, ABS or TCS is active',
        'class default (generic for a front-driven P2 hybrid of 1.2-2.5 t, see the class docstring)')
    degraded_load_factor: float = key(3000.0, '-',
        'road-load intensity factor while degraded',
        'class default (generic for a front-driven P2 hybrid of 1.2-2.5 t, see the class docstring)')
    engine_speed_std: float = key(0.0, 'rad/s',
        'sigma of one engine-speed measurement (0: from the log)',
        'class default (from the log)')
    motor_speed_std: float = key(0.0, 'rad/s',
        'sigma of one motor-speed measurement (0: from the log)',
        'class default (from the log)')
    wheel_speed_std: float = key(0.0, 'rad/s',
        'sigma of one wheel-speed measurement (0: from the log or the calibration)',
        "class default (from the log; calibrate's [noise] value applies)")
    wheel_noise_factor: float = key(4.0, '-',
        "factor on the wheel speed's sigma estimated from the log",
        'class default: a quantum held over ~16 updates against q/sqrt(12)')
    nis_gate: float = key(9.0, '-',
        'normalized innovation squared beyond which a wheel-speed measurement is not used',
        'chi-square, 1 dof, 3 sigma (0.3 % false rejections)')
    divergence_factor: float = key(3.0, '-',
        'multiple of the largest |C_i T_e| + |T_m| beyond which the estimate counts as diverged',
        'class default (generic for a front-driven P2 hybrid of 1.2-2.5 t, see the class docstring)')
    divergence_margin: float = key(50.0, 'N m',
        'added to that bound',
        'class default (generic for a front-driven P2 hybrid of 1.2-2.5 t, see the class docstring)')
    locked_crossover_time: float = key(0.3, 's',
        "locked and coupled, the estimate's part slower than this is the forward observer's",
        "class default: engine_error_time's 0.3 s, not swept")
    capacity_factor: float = key(1.25, '-',
        "multiple of the clutch map's capacity beyond which the estimate is out of bounds (0: off)",
        'class default: a physical bound (a production clutch map is within ~20 %), not fitted')
    capacity_margin: float = key(20.0, 'N m',
        "added to that bound (the map's error at its kiss point)",
        'class default (generic for a front-driven P2 hybrid of 1.2-2.5 t, see the class docstring)')
    engine_torque_error_fraction: float = key(0.05, '-',
        "sigma of the engine torque report relative to itself beyond C_i, carried by the bands where the clutch is closed",
        'an ECU torque-accuracy spec of +-10 % (issue 19: the realistic ECU is inside a +-10 % spec) taken as 2 sigma; not fitted to any truth')
    engine_torque_lag_std: float = key(0.05, 's',
        "sigma of the time shift between the engine torque report and the real torque, carried by the bands where the clutch is closed",
        'Guzzella & Onder, Introduction to Modeling and Control of IC Engine Systems (2010): manifold filling 0.05-0.15 s and an ECU torque model lagging it by 20-50 ms; the upper end of the latter as 1 sigma; not fitted to any truth')
    wheel_delay_clone: float = key(0.0, '-',
        "1: the wheel speed's delay as a pure delay (a cloned state captured at each measurement's instant); 0: a first-order lag",
        'stochastic cloning (Roumeliotis & Burdick, ICRA 2002; issue 19 item 3); off by default: no gain measured where one clone carries every measurement (paper drive, 40 ms late every 50 ms: kalman RMS 8.62 -> 8.60 N m), its gains elsewhere come from the measurements one clone cannot carry')
    lock_check: float = key(0.0, '-',
        "1: where the clutch flag says locked, an engine speed that no timing of the two speed reports explains (outside the motor speed's range over +- the reports' skew by more than [modes] lock_speed_tolerance) is slip at once; 0: the flag and [modes] min_lock_time alone",
        'issue 19 item 7 (DCT shifts slipping at capacity for ~90 ms, shorter than min_lock_time); off by default: on, the built-in drives gain (paper kalman 7.29 -> 7.17, smoother 7.47 -> 7.45 N m) but development fleet seed 1200 (calibrated workflow) loses on 6 of 8 vehicles (kalman +1 to +7 %), v002 unchanged (30.3 -> 30.2): its shift slip is in the direction of the speeds lag, which the hold blurs')
    lock_check_skew: float = key(0.01, 's',
        "least half-width of the lock check's window about the engine speed's lag behind the motor speed (identified from the log); the longer update period of the two speeds where the log shows it",
        'a 10 ms CAN frame, the usual period of engine and motor speed reports (opendbc; the fleet class has 10/20 ms engine, 10 ms motor speed); where a log is an interpolated export, no hold is visible and this stands for it')
    engine_delay_align: float = key(1.0, '-',
        "1: the engine speed's delay behind the motor speed (identified from the log's locked spans, whole samples) and engine_torque_delay are pure delays, aligned away before the filter (non-causal by them); 0: not modelled",
        'issue 19 item 3; measured on development fleet seed 1200 (calibrated workflow): kalman v002 30.3 -> 9.6 N m (its shifts 72.8 -> 20.4), 6 of 8 vehicles better or equal, v000 22.7 -> 23.1; paper 7.29 -> 7.09, proving ground 7.33 -> 7.31')
    engine_torque_delay: float = key(0.0, 's',
        "delay of the engine torque report behind the motor signals, with engine_delay_align (0: none assumed)",
        'not identified by calibrate (no log shows it without a torque sensor); 0 assumes none. The fleet class range (engine torque 5-25 ms, motor torque 2-15 ms late) puts it at about +10 ms +- 10 ms')
    initial_clutch_torque_std: float = key(50.0, 'N m',
        'initial sigma of the clutch torque state',
        'class default (generic for a front-driven P2 hybrid of 1.2-2.5 t, see the class docstring)')
    pinned_twist_std: float = key(1e-3, 'rad',
        'per-step sigma that pins the shaft twist where the wheel side is not coupled',
        'class default (1 mrad)')
    neutral_torque_std: float = key(0.5, 'N m',
        'per-step sigma that pins the transmission clutch torque in neutral',
        'class default (0.5 N m)')

    def replace(self, **changes: Any) -> Kalman:
        """A copy with fields changed (validated)."""
        k = replace(self, **changes)
        check_table(k, "kalman", "<replace>")
        return k

    def wheel_lag(self, observer: Observer) -> float:
        """[s] first-order lag of the wheel-speed sensor: latency plus half a period."""
        return max(observer.wheel_speed_latency + 0.5 * observer.wheel_speed_period, 1e-4)


@dataclass(frozen=True)
class Health:
    """Thresholds of the health verdict of :mod:`clutchcal.evaluation.health` and the
    one assumption of the uncertainty bands that no other table states (``[health]``,
    optional). Each field's metadata gives its unit, meaning and where its default
    comes from; none is fitted to the built-in simulator's truth."""

    uncalibrated_torque_constant_std: float = key(
        0.10, "-", "σ of C_i (eq. 26) where neither a calibration file nor the log's "
        "idle charging gives one (C_i = 1 then): the variance (σ C_i T'_e,n)² joins "
        "every band that uses the engine torque",
        "the paper notes (docs/reference/conventions.md): an ECU's torque map is within ±10 % in steady state")
    nis_doubtful: float = key(
        50.0, "-", "mean normalized innovation squared of a sensor (1 for a model "
        "consistent with it) above which the estimator is doubtful",
        "the built-in paper drive (a development scenario): 0.3 engine, 0.09 wheel, "
        "22.5 motor speed, whose NIS has a heavy tail in engagements and shifts (5.8 % "
        "beyond 3σ, max 1.5e4) that the model does not follow; a wrong unit or sign "
        "is orders of magnitude above")
    nis_unusable: float = key(
        1000.0, "-", "mean NIS of a sensor above which the estimator is not usable",
        "a model whose innovations are ~30σ on average does not describe the log")
    gated_doubtful: float = key(
        0.05, "-", "share of wheel-speed measurements failing the NIS gate above which "
        "the estimator is doubtful", "the 3σ gate rejects 0.3 % of consistent data")
    gated_unusable: float = key(
        0.5, "-", "share gated above which the estimator is not usable (the wheel side "
        "mostly disagrees with the model)", "more than half: the model, not the data")
    engine_side_doubtful: float = key(
        0.9, "-", "share of the log on the engine side alone (no wheel speed used) "
        "above which the Kalman filter and smoother are doubtful: they are then the "
        "forward observer with extra steps", "judgement: a drive has braking and "
        "shifts, but not 90 % of them (the paper drive: 39 %)")
    engine_side_unusable: float = key(
        0.99, "-", "share of the log on the engine side alone above which the Kalman "
        "filter and smoother are not usable when the wheel speed they were given "
        "contradicts their model (more than gated_doubtful of it failed the NIS gate) "
        "or they differ from the forward observer by more than disagreement_doubtful: "
        "the filter then has no information of its own to set against the forward "
        "observer, and the one independent sensor it had refutes its driveline model",
        "judgement: below 1 % of the log with a wheel speed used is no fusion (sound "
        "drives: the paper 39 %, the proving ground 44 %, development fleet 1200 "
        "vehicles 0-1 68-71 %); a truck-like log mapped with motor "
        "speed = input-shaft speed and motor torque 0 runs on the engine side on "
        "100 % of it with 32-99.9 % of its wheel speeds gated")
    fallback_doubtful: float = key(
        0.01, "-", "share of the log on the forward fallback (diverged or beyond the "
        "clutch capacity) above which the estimator is doubtful", "judgement")
    fallback_unusable: float = key(
        0.2, "-", "share on the fallback above which it is not usable", "judgement")
    out_of_bound_doubtful: float = key(
        0.05, "-", "share of the log on which the wheel-side estimate is beyond the "
        "physical torque bound (no engine and motor drive that) above which the "
        "wheel-side estimators are doubtful",
        "judgement: a sound reverse path crosses the bound in shifts and engagements "
        "only (0.4-0.85 % of the paper and proving-ground drives and development "
        "fleet 1200 vehicles 0-1; a wheel speed in rpm 70-85 %)")
    out_of_bound_unusable: float = key(
        0.2, "-", "share beyond the torque bound above which the reverse estimate is not "
        "usable (the combinations, which then run on the forward estimate, doubtful)",
        "judgement: a fifth of the log is no transient")
    disagreement_doubtful: float = key(
        0.35, "-", "RMS difference of two independent estimates over the window, "
        "relative to the RMS of the engine-side one, above which both are doubtful",
        "the estimators' own errors are ~10 % of the torque RMS on a sound log")
    disagreement_unusable: float = key(
        0.7, "-", "relative RMS difference above which the wheel-side estimate is not "
        "usable", "a tenfold disagreement is 0.9")
    agreement_time: float = key(
        0.5, "s", "time constant over which the wheel side (reverse) and the engine "
        "side (forward) are averaged before they are compared: the reverse estimate's "
        "quantization noise averages out, a scale or sign error stays",
        "longer than the shaft modes (3-8 Hz), shorter than a gear")
    latency_tolerance: float = key(
        0.05, "s", "difference between the wheel speed's delay behind the motor speed "
        "in locked gear (the log's own, clutchcal.calibration.sensor_timing) and the "
        "[observer] wheel_speed_latency the estimators are told, above which the "
        "estimators that use the wheel speed are doubtful",
        "judgement: 2.5 periods of a 20 ms wheel speed, above the spread of sound "
        "sensors (issue 19's latencies 0-40 ms): the development fleet 1200's "
        "vehicles 0-3 lag 1-38 ms behind the motor speed where their files say 20 ms, "
        "the built-in drives 18 ms; a wheel speed 100 ms late lags 99-139 ms")
    torque_constant_mismatch: float = key(
        0.1, "-", "relative difference between the calibration's C_i and the one this "
        "log's own idle charging gives (eq. 25) above which every estimator that uses "
        "C_i is doubtful", "the paper notes (docs/reference/conventions.md): an ECU's torque map is within ±10 %")
    min_rate: float = key(
        10.0, "Hz", "slowest raster and slowest signal update rate the dynamic "
        "estimators (all but nominal_raw, nominal_scaled) run on",
        "the observers' poles (ω_o = 20 rad/s ≈ 3.2 Hz) need samples well faster: "
        "the --rate limit")
    min_wheel_rate: float = key(
        10.0, "Hz", "slowest wheel-speed update rate for the wheel-side estimators",
        "the shaft mode at 3-8 Hz")


@dataclass(frozen=True)
class Identify:
    """Settings of the identification in ``calibrate`` (the ``[identify]`` table,
    optional): filter bands and window limits that depend on the vehicle's dynamics
    and its sensors, not on the method.

    Attributes
    ----------
    sensor_cutoff : [Hz] zero-phase low-pass of the motor-speed derivative in the J_s
        fit (:mod:`clutchcal.calibration.sensor`), below a dual-mass flywheel's
        ~20 Hz resonance
    sensor_max_lag : [s] largest lag of the flywheel torque sensor searched in that fit
    sensor_min_speed_change : [rad/s] smallest motor-speed change of a J_s window
    torque_constant_min_window : [s] shortest idle-charging window used for C_i
        (:mod:`clutchcal.calibration.torque_constant`)
    shaft_band_low, shaft_band_high : [Hz] zero-phase band-pass of the drive-shaft fit
        (:mod:`clutchcal.calibration.shaft`); it must hold the shafts' mode
        sqrt(k_o (1/J_v + 1/((J_d + J_m)(i_t i_f)^2)))/(2 pi) in every gear (2.4 Hz
        in gear 1 to 11 Hz in gear 6 on the built-in vehicle)
    timing_cutoff : [Hz] low-pass of the wheel-speed latency fit
        (:mod:`clutchcal.calibration.sensor_timing`), below the drive-shaft modes
    road_load_cutoff : [Hz] low-pass of the J_v and road-load balance
        (:mod:`clutchcal.calibration.vehicle_inertia`), below the drive-shaft modes
    torque_offset_prior_std : [N m] σ of the engine ECU's torque offset where the logs
        cannot identify it: a C_i fitted through the origin then carries
        ``torque_offset_prior_std / mean fit torque`` in its standard error
        (:func:`clutchcal.calibration.torque_constant.fit_torque_constant`), so the
        bands that propagate σ(C_i) are not narrower than what is not known
    """

    sensor_cutoff: float = key(10.0, 'Hz',
        "zero-phase low-pass of the J_s fit's speed derivative",
        "class default: below a dual-mass flywheel's ~20 Hz resonance")
    sensor_max_lag: float = key(0.03, 's',
        'largest flywheel-sensor lag searched in the J_s fit',
        'class default (a few CAN periods)')
    sensor_min_speed_change: float = key(10.0, 'rad/s',
        'smallest motor-speed change of a J_s window',
        'class default')
    torque_constant_min_window: float = key(0.5, 's',
        'shortest idle-charging window used for C_i',
        'class default')
    shaft_band_low: float = key(0.7, 'Hz',
        "low edge of the shaft fit's band-pass",
        "class default: below the shafts' lowest mode, sqrt(k_o (1/J_v + 1/((J_d+J_m)(i_t i_f)^2)))/(2 pi), 2.4 Hz in gear 1 of the built-in vehicle")
    shaft_band_high: float = key(15.0, 'Hz',
        "high edge of the shaft fit's band-pass",
        "class default: above that mode in the top gear (11 Hz on the built-in vehicle), below the dual-mass flywheel's ~20 Hz")
    timing_cutoff: float = key(1.5, 'Hz',
        'low-pass of the wheel-speed latency fit',
        'class default: below drive-shaft modes of 3-8 Hz')
    road_load_cutoff: float = key(1.0, 'Hz',
        'low-pass of the J_v and road-load balance',
        'class default: below drive-shaft modes')
    torque_offset_prior_std: float = key(5.0, 'N m',
        "sigma of the ECU torque offset where the logs cannot identify it (widens C_i's stderr)",
        'judgement: a production ECU torque report within about +-10 % or +-5 N m at low load; '
        'the friction model alone is ~14 N m at idle speed with a +-35 % error')
