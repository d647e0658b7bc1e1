"""Identification on drawn fleet vehicles (development seed 7, never an evaluation
seed): an ordinary 180 s random drive of a vehicle that is not the built-in one, its
owner's catalogue parameter file, the J_s of the same log where it has the flywheel
torque sensor — as ``calibrate`` runs it — against the simulator's truth: J_v within
3 %, the drive-shaft stiffness within 10 % of the series stiffness of shaft and tyre
(the driveline mode's: what the speeds ring at), the wheel-speed latency within 2 ms
of its delay behind the motor speed; on vehicles with the sensor (15, 35) and without
(18, 25: speeds and motor torque alone, issue 19 item 6); and the grade fit of
:mod:`clutchcal.calibration.grade` on its own.
"""

from __future__ import annotations

import numpy as np
import pytest

from clutchcal.calibration.grade import hat_basis, inertia_fit
from clutchcal.calibration.identify import identify
from clutchcal.calibration.sensor import fit_sensor_inertia
from clutchcal.sim import simulate
from clutchcal.sim.fleet import EVALUATION_SEEDS, truth_summary, vehicle_drives
from clutchcal.sim.population import draw_vehicle

SEED = 7
assert SEED not in EVALUATION_SEEDS
#: Vehicles with the flywheel torque sensor (index % 4 == 3) and without.
WITH_SENSOR, WITHOUT_SENSOR = (15, 35), (18, 25)

#: The realistic fleet's measured misses, per (test, vehicle); strict: each one that
#: comes to pass must be unmarked. Measured on this branch (identify on drive 1):
MISSES = {
    ("inertia", 15): "J_v -4.2 % of the truth (139.6 +- 0.8 against 145.7), identified",
    ("inertia", 35): "J_v not identifiable: 144.9 +- 7.0 (+8.6 %) not determined to 2 %",
    ("inertia", 18): "J_v +4.8 % (264.3 +- 1.7 against 252.1); the motor torque reads "
                     "3.6 % high and no speed can separate that scale from J_v",
    ("stiffness", 35): "k_o not identifiable (7770 +- 2900 N m/rad, -25 % of the series)",
    ("stiffness", 18): "k_o not identifiable (13990 +- 6500 N m/rad: 1 span rings)",
    ("figure", 35): "no J_v, so no road-load trace",
}


def _expect(request, test: str, index: int) -> None:
    """Mark this case strict-xfail where :data:`MISSES` lists it."""
    why = MISSES.get((test, index))
    if why:
        request.applymarker(pytest.mark.xfail(strict=True, reason="issue 19: " + why))


@pytest.fixture(scope="module", params=[*WITH_SENSOR, *WITHOUT_SENSOR])
def fleet_case(request):
    vehicle = draw_vehicle(SEED, request.param)
    scenario = vehicle_drives(vehicle, seed=SEED, index=request.param, drives=1,
                              duration=180.0)[0]
    log = simulate(scenario, seed=SEED * 100_000 + request.param * 100 + 1,
                   rate=vehicle.rate, truth=vehicle.truth, errors=vehicle.errors,
                   sensors=vehicle.sensors, cache=False)
    truth = truth_summary(vehicle)
    assert truth["torque_sensor"] == (request.param in WITH_SENSOR)
    js = fit_sensor_inertia([log]) if truth["torque_sensor"] else None
    ident = identify([log], vehicle.params, sensor_inertia=js.value if js and js.success
                     else None)
    return ident, truth, log, vehicle.params, request.param


def test_fleet_vehicle_inertia_within_3_percent(fleet_case, request):
    ident, truth, _, _, index = fleet_case
    _expect(request, "inertia", index)
    jv = ident.fits["equivalent_inertia"]
    assert jv.success, jv.message
    assert abs(jv.value / truth["equivalent_inertia"] - 1) < 0.03
    assert 0 < jv.stderr <= 0.02 * jv.value
    assert jv.extra["torque_sensor"] == int(truth["torque_sensor"])
    assert jv.extra["body_speed"] == 1 and jv.extra["informative_windows"] >= 2


def test_fleet_vehicle_stiffness_within_10_percent_of_the_series(fleet_case, request):
    # the series stiffness of shaft and tyre carcass: the driveline mode's (the shaft's
    # own truth is what a hub-speed twist would give in a rigid-tyre world)
    ident, truth, _, _, index = fleet_case
    _expect(request, "stiffness", index)
    k = ident.fits["shaft_stiffness"]
    assert k.success, k.message
    assert abs(k.value / truth["series_stiffness"] - 1) < 0.10


def test_fleet_vehicle_latency_within_2_ms(fleet_case, request):
    # the wheel speed's delay behind the motor speed's: bus latency and mean jitter of
    # each, and half the wheel speed's counting gate (a mean over the gate is late by
    # half of it; the manifest's wheel_speed_delay)
    ident, truth, _, _, index = fleet_case
    _expect(request, "latency", index)
    lat = ident.fits["wheel_speed_latency"]
    m = truth["bus"]["motor_speed"]
    delay = truth["wheel_speed_delay"] - m["latency"] - m["jitter"] / 2
    assert lat.success, lat.message
    assert abs(lat.value - delay) < 0.002


def test_a_fit_not_made_says_why(fleet_case):
    ident, *_ = fleet_case
    for name, fit in ident.fits.items():
        if not fit.success:
            assert fit.message.startswith(("not identifiable", "wheel-speed latency at")), \
                (name, fit.message)
    for what, why in ident.skipped:
        assert "not identifiable" in why, (what, why)


def test_the_report_figure_of_the_inertia_fit_closes_the_balance(fleet_case, request):
    from clutchcal.calibration.vehicle_inertia import road_load_trace

    ident, _, log, params, index = fleet_case
    _expect(request, "figure", index)
    f = ident.fits
    lat = f["wheel_speed_latency"].value
    tr = road_load_trace(log, params, f["equivalent_inertia"], f["drag_area"], latency=lat)
    assert tr is not None
    miss = np.sqrt(np.mean((tr["measured"] - tr["model"]) ** 2))
    assert miss < 0.05 * np.ptp(tr["measured"])


def _grade_case(rng, *, steps: bool):
    """Windows of a vehicle crossing grade ramps; with ``steps`` the drive torque
    steps within each window (tip-ins), else it is held (a cruise controller)."""
    jv, spacing = 150.0, 30.0
    blocks = []
    ramps = np.array([0.0, 120.0, 150.0, 420.0, 450.0, 900.0])
    grade_force = np.array([0.0, 0.0, 250.0, 250.0, -150.0, -150.0])     # N m
    x0 = 0.0
    for w in range(6):
        t = np.arange(0.0, 8.0, 0.025)
        v = 12.0 + 2.0 * w
        x = x0 + v * t
        c = np.interp(x, ramps, grade_force)
        if steps:
            acc = 0.6 * np.tanh((t - 2.0 - 0.5 * w) / 0.3) + 0.1 * rng.standard_normal(t.size)
            y = jv * acc + c
        else:
            y = np.full(t.size, 100.0)
            acc = (y - c) / jv
        y = y + 2.0 * rng.standard_normal(t.size)
        B, ids = hat_basis(x, spacing)
        blocks.append((acc, y, B, [("log", int(i)) for i in ids]))
        x0 = x[-1] + 40.0
    return blocks, jv


def test_grade_as_a_function_of_position_leaves_inertia_to_the_torque_steps():
    rng = np.random.default_rng(3)
    blocks, jv = _grade_case(rng, steps=True)
    fit = inertia_fit(blocks, [20] * len(blocks))
    assert abs(fit.value / jv - 1) < 0.02
    assert fit.stderr_hac < 0.02 * jv
    assert np.isfinite(fit.stderr_jackknife) and fit.stderr >= fit.stderr_hac


def test_without_torque_steps_the_grade_absorbs_the_acceleration():
    # the acceleration is all the grade's: the fit must not claim a J_v it cannot see
    # (its standard error is far above what fit_road_load accepts)
    from clutchcal.calibration.vehicle_inertia import MAX_INERTIA_RSE

    blocks, jv = _grade_case(np.random.default_rng(4), steps=False)
    fit = inertia_fit(blocks, [20] * len(blocks))
    assert not abs(fit.stderr_hac / fit.value) <= MAX_INERTIA_RSE
