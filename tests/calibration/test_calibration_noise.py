"""The Kalman filter's noise identified by ALS on a simulated fleet vehicle
(clutchcal.calibration.noise.kalman_noise through ``calibrate``): the calibration file
carries the noise keys with their standard errors, applying it gives the filter those
values, and on another drive of the same vehicle the innovations are consistent with
them where ALS looked (the stationary spans) — within a stated range.

Development seed 1100 (never an evaluation seed), vehicle 1: two drives of 180 s as
``clutchcal simulate --fleet`` draws them; calibrate on drive 1, evaluate on drive 2.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from clutchcal.calibration.file import load_calibration, write_calibration
from clutchcal.calibration.noise import (
    MEASUREMENT_TERMS,
    NOT_APPLIED,
    NOT_IDENTIFIED,
    PROCESS_TERMS,
    kalman_innovation_spans,
)
from clutchcal.calibration.noise_als import autocovariance_model
from clutchcal.calibration.run import calibrate
from clutchcal.estimators.kalman.filtering import kalman_estimate
from clutchcal.evaluation.health import nis_by_sensor
from clutchcal.sim import simulate
from clutchcal.sim.fleet import EVALUATION_SEEDS, vehicle_drives
from clutchcal.sim.population import draw_vehicle

SEED, INDEX = 1100, 1
assert SEED not in EVALUATION_SEEDS


@pytest.fixture(scope="module")
def case():
    vehicle = draw_vehicle(SEED, INDEX)
    logs = [simulate(sc, seed=SEED * 100_000 + INDEX * 100 + k + 1, rate=vehicle.rate,
                     truth=vehicle.truth, errors=vehicle.errors, sensors=vehicle.sensors,
                     cache=False)
            for k, sc in enumerate(vehicle_drives(vehicle, seed=SEED, index=INDEX,
                                                  drives=2, duration=180.0))]
    run = calibrate(logs[:1], vehicle.params)
    return vehicle.params, run, logs


def _grid_nis(log, params, torque_constant) -> np.ndarray:
    """Mean NIS per speed of the stationary filter ALS runs (its spans: one gear,
    coupled, clutch locked or open), with the noise of ``params``."""
    systems, blocks, meta = kalman_innovation_spans(log, params,
                                                    torque_constant=torque_constant)
    pr = meta["prior"]
    th = np.array([sum(pr[k] ** 2 for k in g) for g in PROCESS_TERMS]
                  + [pr[k] ** 2 for k in MEASUREMENT_TERMS])
    num, den = np.zeros(3), np.zeros(3)
    for b in blocks:
        s = systems[b.system]
        S = autocovariance_model(s.A, s.C, s.L, s.Q0 + np.tensordot(th, s.Qs, 1),
                                 s.R0 + np.tensordot(th, s.Rs, 1), 1)[0]
        for i, c in enumerate(s.channels):
            num[c] += np.sum(b.e[:, i] ** 2) / S[i, i]
            den[c] += b.e.shape[0]
    return num / den


def _with_als(params, als):
    """``params`` with every identified ALS term applied by hand (the wheel speed's σ
    aside), as the calibration file would if NOT_APPLIED did not hold them back."""
    import dataclasses

    vals = {k: f.value for k, f in als.items() if f.identifiable and k != "wheel_speed_std"}
    return dataclasses.replace(params, kalman=dataclasses.replace(params.kalman, **vals))


def test_calibrate_writes_the_identified_noise_keys(case, tmp_path):
    params, run, _ = case
    als = run.identification.kalman_noise
    assert set(als) == {k for g in PROCESS_TERMS for k in g} | set(MEASUREMENT_TERMS)
    cal = run.calibration()
    identified = {k for k, f in als.items() if f.identifiable}
    # measured on this drive: these four identified, engine_error_std and
    # road_load_std not (relative standard errors 56 % and 31 %)
    assert identified >= {"engine_torque_noise", "motor_torque_noise", "wheel_torque_noise",
                          "engine_speed_std"}, {k: f.message for k, f in als.items()}
    # the process terms are reported, not written (NOT_APPLIED: measured worse)
    written = identified - set(NOT_APPLIED)
    assert not written & {k for g in PROCESS_TERMS for k in g}
    for k in written:
        assert cal.kalman[k] == pytest.approx(als[k].value)
        if math.isfinite(als[k].stderr):
            assert 0 < cal.kalman_stderr[k] <= 0.3 * cal.kalman[k]
    rep = cal.to_tables()["fit"]["kalman_noise"]
    for k in {k for g in PROCESS_TERMS for k in g} - written:
        assert k not in cal.kalman          # the prior stays
        if k in identified:
            assert rep[k].get("not_applied"), rep[k]
        else:
            assert rep[k]["identified"] is False and rep[k]["not_identifiable"]
    path = tmp_path / "cal.toml"
    write_calibration(cal, path)
    back = load_calibration(path)
    applied = back.apply(params).kalman
    for k in written - {"wheel_speed_std"}:
        assert getattr(applied, k) == pytest.approx(als[k].value, rel=1e-9)
    assert rep["method"].startswith("autocovariance least squares")
    for k in NOT_IDENTIFIED:
        assert rep[k]["identified"] is False and rep[k]["not_identifiable"]
    assert rep["wheel_speed_std"].get("applied", True) is False or \
        not rep["wheel_speed_std"]["identified"]


def test_identified_noise_is_consistent_on_another_drive(case):
    """On drive 2, the stationary filter's NIS (ALS's own spans) with the identified
    noise: the engine speed's within 0.7–1.5 and the motor speed's nearer 1 than
    with the prior, which is ~10x too cautious on this vehicle (measured: engine 0.17
    -> 1.17, motor 0.085 -> 0.44; the wheel speed's σ is not applied, 0.41 -> 0.53
    through the process noise)."""
    params, run, logs = case
    cal = run.calibration()
    ci = cal.torque_constant
    prior = _grid_nis(logs[1], params, ci)
    after = _grid_nis(logs[1], _with_als(params, run.identification.kalman_noise), ci)
    assert 0.7 <= after[0] <= 1.5, (after, prior)
    assert 0.25 <= after[1] <= 2.0, (after, prior)
    for j in (0, 1):
        assert abs(np.log(after[j])) < 0.5 * abs(np.log(prior[j])), (after, prior)


def test_filter_nis_on_another_drive_is_measured_and_stated(case):
    """The Kalman filter's mean NIS per sensor over all of drive 2 (health's
    definition, :func:`~clutchcal.evaluation.health.nis_by_sensor`) with the
    calibration, against the prior's. Measured: engine 0.10 -> 1.53, motor 1.46 ->
    1.94, wheel 0.34 -> 0.32. The goal 0.7–1.5 is met by none of the three: the
    engine's just above, the motor's mean is dominated by the motor side's
    innovations just after mode switches (lock-up, shifts: modes ALS does not see),
    the wheel speed's σ keeps its factor (NOT_APPLIED). The ranges here are those
    measurements with margin: a regression check, not the goal."""
    params, run, logs = case
    cal = run.calibration()
    kw = {"torque_constant": cal.torque_constant, "smooth": False}
    before = nis_by_sensor(kalman_estimate(logs[1], params, **kw).innovations)
    nis = nis_by_sensor(kalman_estimate(
        logs[1], _with_als(params, run.identification.kalman_noise), **kw).innovations)
    assert before["engine_speed"] < 0.3 and 1.0 <= nis["engine_speed"] <= 2.5, (before,
                                                                                nis)
    assert 1.0 <= nis["motor_speed"] <= 4.0, (before, nis)
    assert 0.15 <= nis["wheel_speed"] <= 0.6, (before, nis)
