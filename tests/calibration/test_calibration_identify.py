"""Identification of the drive shaft, J_v, road load and wheel-speed timing (issue 12,
item 2) against the simulator's truth, on plants and sensors other than the built-in.

The scenario is short (15 s of motor-only driving: a launch through three gears, a
tip-out and a tip-in, a coast) so that each plant integrates in a few seconds; the
benchmark (benchmarks/bench_identification.py) covers the proving ground over a drawn
fleet.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from clutchcal.calibration.file import Calibration, load_calibration, write_calibration
from clutchcal.calibration.identify import identify
from clutchcal.calibration.noise import speed_noise
from clutchcal.calibration.sensor_timing import update_period
from clutchcal.params import RPM, default_params
from clutchcal.signals import Log
from clutchcal.sim import TRUE_VEHICLE, Scenario, SensorSet, simulate
from clutchcal.sim.truth import _default_sensors

SCENARIO = Scenario(
    name="ident-test", duration=15.0,
    throttle=((0, 0), (0.5, 0), (0.8, 0.3), (5, 0.3), (5.3, 0.05), (8, 0.05), (8.3, 0.3),
              (11, 0.3), (11.3, 0.0), (15, 0.0)),
    brake=((0, 0), (15, 0)), soc0=0.5, battery_energy=6e6)

#: (plant changes, wheel-speed period [s], wheel-speed latency [s], log rate [Hz])
VARIATIONS = {
    "heavy, soft shafts, 50 ms wheel speed at 200 Hz":
        (dict(mass=2200.0, shaft_stiffness=8000.0), 0.05, 0.010, 200.0),
    "light, stiff shafts, 10 ms and 35 ms late at 1 kHz":
        (dict(mass=1300.0, shaft_stiffness=17000.0), 0.01, 0.035, 1000.0),
}


@pytest.fixture(scope="module", params=list(VARIATIONS))
def case(request):
    changes, period, latency, rate = VARIATIONS[request.param]
    truth = replace(TRUE_VEHICLE, **changes)
    sensors = _default_sensors()
    sensors["wheel_speed"] = replace(sensors["wheel_speed"], period=period, latency=latency)
    log = simulate(SCENARIO, truth=truth, rate=rate, sensors=SensorSet(sensors))
    base = default_params()      # a nominal file that knows the mass, not J_v or k_o
    params = replace(base, vehicle=replace(base.vehicle, mass=truth.mass))
    return {"log": log, "truth": truth, "period": period,
            "latency": latency - sensors["motor_speed"].latency,
            "ident": identify([log], params), "sensors": sensors}


def test_shaft_stiffness_within_10_percent(case):
    k = case["ident"].fits["shaft_stiffness"]
    assert k.success, k.message
    assert abs(k.value / case["truth"].shaft_stiffness - 1) < 0.10
    assert 0 < k.stderr < 0.1 * k.value


def test_vehicle_inertia_within_3_percent(case):
    jv = case["ident"].fits["equivalent_inertia"]
    assert jv.success, jv.message
    assert abs(jv.value / case["truth"].equivalent_inertia - 1) < 0.03


def test_wheel_speed_period_and_latency(case):
    fits = case["ident"].fits
    assert fits["wheel_speed_period"].value == pytest.approx(case["period"], abs=1e-6)
    lat = fits["wheel_speed_latency"]
    assert lat.success, lat.message
    assert abs(lat.value - case["latency"]) < 0.002          # behind the motor speed
    q = case["sensors"]["wheel_speed"].resolution
    assert fits["wheel_speed_period"].extra["resolution"] == pytest.approx(q, rel=1e-3)


def test_speed_noise_per_update_is_the_sensors(case):
    s = case["sensors"]["engine_speed"]
    got = case["ident"].noise["engine_speed"]
    true = math.hypot(s.noise, s.resolution / math.sqrt(12))
    assert got.value == pytest.approx(true, rel=0.15)
    assert got.extra["period"] == pytest.approx(s.period, rel=1e-6)


def test_identified_values_round_trip_and_apply(case, tmp_path):
    ident = case["ident"]
    vals = ident.values()
    cal = Calibration(
        observer={k: v for k, (v, _) in vals["observer"].items()},
        observer_stderr={k: e for k, (_, e) in vals["observer"].items()},
        driveline={k: v for k, (v, _) in vals["driveline"].items()},
        driveline_stderr={k: e for k, (_, e) in vals["driveline"].items()},
        vehicle={k: v for k, (v, _) in vals.get("vehicle", {}).items()},
        vehicle_stderr={k: e for k, (_, e) in vals.get("vehicle", {}).items()})
    path = write_calibration(cal, tmp_path / "cal.toml")
    back = load_calibration(path)
    applied = back.apply(default_params())
    k = ident.fits["shaft_stiffness"].value
    assert applied.driveline.shaft_stiffness == k
    assert applied.vehicle.equivalent_inertia == ident.fits["equivalent_inertia"].value
    assert applied.observer.wheel_speed_latency == ident.fits["wheel_speed_latency"].value
    assert back.driveline_stderr["shaft_stiffness"] == ident.fits["shaft_stiffness"].stderr


def _steady_log(rate: float = 100.0, seconds: float = 30.0) -> Log:
    """Constant-speed cruise in 3rd gear: nothing rings, nothing accelerates."""
    rng = np.random.default_rng(5)
    p = default_params()
    n = int(seconds * rate)
    t = np.arange(n) / rate
    ww = np.full(n, 30.0)
    q = 0.03125 / 3.6 / 0.33
    wheel = np.round(np.repeat((ww + rng.normal(0, 0.002, n))[::2], 2)[:n] / q) * q
    motor = ww * p.driveline.total_ratio(3) + rng.normal(0, 0.3 * RPM, n)
    return Log(t, {"wheel_speed": wheel, "motor_speed": motor, "gear": np.full(n, 3.0),
                   "motor_torque": 20.0 + rng.normal(0, 0.4, n),
                   "engine_speed": np.zeros(n), "engine_clutch_state": np.zeros(n),
                   "clutch1_engaged": np.ones(n), "clutch2_engaged": np.zeros(n)},
               source="steady cruise")


def test_without_excitation_nothing_is_identified_and_it_says_so():
    ident = identify([_steady_log()], default_params())
    values = ident.values()
    assert "driveline" not in values and "vehicle" not in values
    assert "wheel_speed_latency" not in values.get("observer", {})
    reports = ident.reports()
    for name in ("shaft_stiffness", "equivalent_inertia", "wheel_speed_latency"):
        rep = reports[name]
        assert rep["identified"] is False and "value" not in rep
        assert "not identifiable" in rep["message"]
    # the update period needs no excitation beyond the wheel speed changing
    assert ident.fits["wheel_speed_period"].value == pytest.approx(0.02)


def test_update_period_of_a_log_written_at_the_bus_rate_is_only_bounded():
    t = np.arange(500) * 0.02
    x = np.sin(t)              # a new value every sample
    fit = update_period([Log(t, {"wheel_speed": x})])
    assert fit.value == pytest.approx(0.02) and fit.extra["bound"] == 1
    assert "bounded" in fit.message


def test_noise_of_a_held_white_signal_ignores_the_holds():
    rng = np.random.default_rng(3)
    n, k = 20000, 5                               # 1 kHz log, 5 ms bus period
    x = np.repeat(100.0 + rng.normal(0, 0.2, n // k), k)
    got = speed_noise([Log(np.arange(n) * 1e-3, {"motor_speed": x})], ["motor_speed"])
    assert got["motor_speed"].value == pytest.approx(0.2, rel=0.05)
    assert got["motor_speed"].extra["period"] == pytest.approx(0.005)


def test_a_wheel_speed_fresher_than_the_motor_speed_is_not_identifiable():
    """The latency fit is the wheel speed's delay behind the motor speed and may come
    out negative; a negative latency leaves its physical range: "not identifiable"
    (issue 20), not used (it was applied as 0 before; a fleet vehicle had failed on
    the negative value as a parameter)."""
    from clutchcal.calibration.identify import Identification
    from clutchcal.calibration.result import FitResult
    from clutchcal.params import default_params

    fit = FitResult(name="wheel_speed_latency", value=-0.002, stderr=0.0003, unit="s",
                    bounds=(-0.05, 0.25), success=True, message="ok", nfev=1,
                    residual_rms=0.0, r_squared=1.0, n_samples=100, n_effective=100.0)
    ident = Identification(fits={"wheel_speed_latency": fit})
    assert "wheel_speed_latency" not in ident.values().get("observer", {})
    assert ident.reports()["wheel_speed_latency"]["identified"] is False
    assert ident.summary_rows()[0][3] == "not identifiable"
    assert default_params()   # (nothing applied)


def test_calibrated_speed_noise_is_written_and_applied_to_the_kalman_filter(tmp_path):
    """Issue 17, item 5: one speed-noise definition (kalman.sensors.measurement_noise
    on the new samples), and the calibrated value is applied, not only reported."""
    from clutchcal.calibration.file import load_calibration, write_calibration
    from clutchcal.calibration.run import calibrate
    from clutchcal.estimators.kalman.model import noise_levels
    from clutchcal.estimators.kalman.sensors import measurement_noise, new_samples
    from clutchcal.params import default_params
    from clutchcal.sim import simulate

    from clutchcal.calibration.noise import NOT_APPLIED

    log = simulate("paper", seed=1)
    params = default_params()
    run = calibrate([log], params)
    cal = run.calibration()
    als = run.identification.kalman_noise
    for name in ("engine_speed", "motor_speed", "wheel_speed"):
        x, key = log[name], f"{name}_std"
        # the innovations' ALS value where it identified one (and it is applied),
        # else the speed's own new samples
        f = als.get(key)
        want = f.value if f is not None and f.identifiable and key not in NOT_APPLIED \
            else measurement_noise(x[new_samples(x)])
        assert cal.kalman[key] == pytest.approx(want, rel=1e-9)
    path = write_calibration(cal, tmp_path / "cal.toml")
    back = load_calibration(path)
    assert back.kalman == cal.kalman
    applied = back.apply(params).kalman
    assert applied.engine_speed_std == cal.kalman["engine_speed_std"]
    assert applied.wheel_speed_std == pytest.approx(
        cal.kalman["wheel_speed_std"] * params.kalman.wheel_noise_factor)
    # on the drive it was calibrated on, the filter's own estimate is the same σ where
    # the speed's own new samples gave the calibrated one (ALS's: within 0.2 %)
    masks = {k: new_samples(log[k]) for k in ("engine_speed", "motor_speed", "wheel_speed")}
    assert noise_levels(log, applied, masks) == pytest.approx(
        noise_levels(log, params.kalman, masks), rel=2e-3)


def test_not_identifiable_is_never_ok():
    """Issue 20 item 4: a relative standard error above the threshold, or a value
    outside its physical range (a negative latency), is "not identifiable"."""
    from clutchcal.calibration.result import MAX_RELATIVE_STDERR, FitResult, identifiable

    def fit(name, value, stderr):
        return FitResult(name, value, stderr, "s", (-0.05, 0.25), True, "", 1, 0.0, 1.0,
                         100, 100.0)

    assert fit("wheel_speed_latency", 0.02, 0.001).status == "ok"
    assert fit("wheel_speed_latency", -0.0171, 0.0132).status == "not identifiable"
    assert fit("shaft_stiffness", 1e4, 0.5e4).status == "not identifiable"
    assert fit("shaft_stiffness", 1e4, 0.9 * MAX_RELATIVE_STDERR * 1e4).status == "ok"
    assert "physical range" in identifiable("wheel_speed_latency", -0.01, 0.001)[1]
