"""The Kalman filter and smoother on vehicles they were not built with, and their modes.

- on development-seed vehicles of :mod:`clutchcal.sim.population` (seed 7, not the
  built-in vehicle: another mass, shafts, sensors, grade and wind), with the
  calibration that ``calibrate`` produces from the vehicle's first drive (C_i, shaft
  stiffness and damping, J_v, wheel-speed period and latency, speed noise), the
  filter and the smoother beat the forward observer by at least 25 % RMS on its
  second drive;
- the model's modes are :mod:`clutchcal.estimators.modes`': a reported lock with the
  speeds apart for ``[modes] min_lock_time`` is slipping, a shorter disagreement is
  not; wheel slip seen in the log is degraded, and degraded in gear cuts the wheel side
  (kind shift); the run-level keys equal the per-sample ones with such masks;
- C_i and the road load are the other estimators' (one fit, one model).
"""

from __future__ import annotations

import numpy as np
import pytest
from golden import golden

from clutchcal.estimators.kalman import modes as km
from clutchcal.estimators.run import run_estimators
from clutchcal.estimators.road_load import road_load
from clutchcal.evaluation.metrics import evaluate
from clutchcal.params import default_params
from clutchcal.signals import CLUTCH_LOCKED, CLUTCH_SLIPPING, Log
from clutchcal.sim import simulate
from clutchcal.sim.fleet import EVALUATION_SEEDS, vehicle_drives
from clutchcal.sim.population import draw_vehicle

DEV_SEED = 7
assert DEV_SEED not in EVALUATION_SEEDS


def _drive(index: int, drive: int = 2):
    """Drive ``drive`` (1 or 2) of vehicle ``index`` of the development fleet seed 7,
    as ``simulate --fleet 40 --seed 7`` writes it (180 s)."""
    v = draw_vehicle(DEV_SEED, index)
    sc = vehicle_drives(v, seed=DEV_SEED, index=index, drives=2, duration=180.0)[drive - 1]
    log = simulate(sc, seed=DEV_SEED * 100_000 + index * 100 + drive, rate=v.rate,
                   truth=v.truth, errors=v.errors, sensors=v.sensors, cache=False)
    return v, log


def _second_drive(index: int):
    return _drive(index, 2)


#: On the realistic fleet neither vehicle has a flywheel torque sensor (one in four
#: has). Calibration from speeds and motor torque alone (issue 19 item 6) gives
#: vehicle 25 its J_v (+0.2 %), shaft stiffness (-4.1 % of the series) and latency;
#: on vehicle 18's first drive the shaft is not identifiable (one span rings:
#: k_o 13990 +- 6500 N m/rad), so no [driveline] value. Strict: unmark when it is.
#: With J_v (+4.8 %: the motor torque reads 3.6 % high) and the wheel-speed timing,
#: measured on this branch: filter / smoother over forward 1.004 / 0.923 on vehicle 18
#: (0.890 / 0.862 with C_i and the noise alone, before).
_NO_SHAFT = pytest.mark.xfail(strict=True, reason="issue 19 item 6: the drive shaft is "
                              "not identifiable on vehicle 18's first drive")


@pytest.mark.parametrize("index", [pytest.param(18, marks=_NO_SHAFT), 25])
def test_kalman_beats_forward_on_another_vehicle(index):
    """Vehicle 18: an AMT car of 2.45 t, wheel speed every 50 ms; 25: a DCT car of 1.56 t,
    20 ms (both 100 Hz, with grade and wind). The calibration is what ``calibrate``
    finds on the vehicle's first drive, not the simulator's truth. Measured (filter /
    smoother over forward, branch honest): 0.574 / 0.653 and 0.514 / 0.441; on the
    realistic fleet, vehicle 25 calibrated without a torque sensor: 0.559 / 0.529."""
    from clutchcal.calibration.run import calibrate

    v, first = _drive(index, 1)
    _, log = _drive(index, 2)
    assert v.params.vehicle.mass != v.truth.mass      # the catalogue file, not the truth
    cal = calibrate([first], v.params).calibration()
    # what calibrate identified is what the estimators get (nothing from the truth)
    assert cal.torque_constant is not None and cal.driveline and cal.vehicle and cal.kalman
    est = run_estimators(log, v.params, calibration=cal,
                         only=("forward", "kalman", "smoother"))
    rms = evaluate(log, est, params=v.params).rms_nm
    g = lambda k: golden("estimators.kalman_vehicles", k)  # noqa: E731
    assert rms["kalman"] <= g("kalman_over_forward_max") * rms["forward"], rms
    assert rms["smoother"] <= g("smoother_over_forward_max") * rms["forward"], rms
    assert any("engine side alone" in n for n in est.notes)


def _paper():
    return simulate("paper", seed=1)


def test_a_lock_with_the_speeds_apart_is_slipping_when_it_lasts():
    log = _paper()
    p = default_params()
    ec0, _ = km.mode_signals(log, p)
    locked = np.flatnonzero(ec0 == CLUTCH_LOCKED)
    a = int(locked[len(locked) // 2])
    dt = float(np.median(np.diff(log.time)))
    long_n = int(np.ceil(p.modes.min_lock_time / dt)) + 5
    short_n = max(1, int(p.modes.min_lock_time / dt) // 3)
    assert np.all(ec0[a:a + long_n] == CLUTCH_LOCKED)
    for n, expect in ((long_n, CLUTCH_SLIPPING), (short_n, CLUTCH_LOCKED)):
        sig = dict(log.signals)
        we = sig["engine_speed"].copy()
        we[a:a + n] += 3 * p.modes.lock_speed_tolerance
        sig["engine_speed"] = we
        ec, _ = km.mode_signals(Log(log.time, sig, dict(log.units), log.source,
                                    log.segments, log.meta), p)
        assert np.all(ec[a:a + n] == expect)
        assert np.array_equal(ec[:a], ec0[:a])


def test_wheel_slip_is_degraded_and_cuts_the_wheel_side():
    log = _paper()
    p = default_params()
    keys0 = km.sample_modes(log, p)
    coupled = np.flatnonzero((keys0[:, 2] == km.COUPLED) & (keys0[:, 3] == 0))
    a = int(coupled[len(coupled) // 2])
    sig = dict(log.signals)
    ww = sig["wheel_speed"].copy()
    ww[a:a + 30] *= 1.5                   # the driven wheels spin, no TCS flag
    sig["wheel_speed"] = ww
    spun = Log(log.time, sig, dict(log.units), log.source, log.segments, log.meta)
    _, deg = km.mode_signals(spun, p)
    assert deg[a:a + 30].all()
    assert np.array_equal(deg[:a - 50], keys0[:a - 50, 3] == 1)   # elsewhere as before
    keys = km.sample_modes(spun, p)
    assert np.all(keys[a:a + 30, 3] == 1) and np.all(keys[a:a + 30, 2] == km.SHIFT)
    e1, k1 = km.dense_runs(keys)
    e2, k2 = km.mode_runs(spun, p)
    assert np.array_equal(e1, e2) and np.array_equal(k1, k2)


def test_torque_constant_and_road_load_are_the_other_estimators():
    from clutchcal.estimators.kalman.model import road_load_model
    from clutchcal.estimators.paper.scaling import batch_torque_constant, idle_charging_inputs

    log = _paper()
    p = default_params()
    fit = batch_torque_constant(idle_charging_inputs(log, p))
    assert fit is not None and km.estimate_torque_constant(log, p) == fit[0]
    assert np.array_equal(road_load_model(log, p), road_load(log["wheel_speed"], p.vehicle))
