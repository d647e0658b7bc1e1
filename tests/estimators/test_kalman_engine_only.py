"""The Kalman filter on the engine side alone agrees with the engine-side observer
(issue 20): a truck-like log, a conventional drive (the motor does nothing, its torque
logged as 0, motor speed = input-shaft speed) whose map leaves the transmission clutch
flags 0 (a single-clutch vehicle has none), was read as *neutral* by the model; the
motor-side balance ``J_M ω̇_m = T_ec + T_m`` then made the clutch torque the motor's
inertia torque, a fifth to a tenth of the forward observer's, with every wheel-speed
measurement failing the NIS gate. Neutral is now only what the speeds allow
(:func:`clutchcal.estimators.kalman.modes.speeds_coupled`)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from clutchcal.estimators.kalman.modes import NEUTRAL, SHIFT, sample_modes, speeds_coupled
from clutchcal.estimators.run import run_estimators
from clutchcal.params import default_params
from clutchcal.signals import CLUTCH_LOCKED, Log
from clutchcal.sim import TRUE_VEHICLE, simulate


@pytest.fixture(scope="module")
def truck_like():
    """The paper drive of a car whose motor does nothing (1 mN m), logged as a
    conventional vehicle's map would: motor torque 0, DCT flags 0, no shaft speeds."""
    truth = dataclasses.replace(TRUE_VEHICLE, motor_max_torque=1e-3, motor_max_power=1e-3)
    log = simulate("paper", seed=1, truth=truth)
    drop = ("input_shaft1_speed", "input_shaft2_speed", "flywheel_torque_raw")
    sigs = {k: v for k, v in log.signals.items() if k not in drop}
    zero = np.zeros(len(log))
    sigs.update(motor_torque=zero, clutch1_engaged=zero, clutch2_engaged=zero)
    upd = {k: v for k, v in log.updates.items() if k not in drop}
    return Log(log.time, sigs, dict(log.units), log.source, log.segments, log.meta, upd)


def test_engine_only_kalman_agrees_with_forward_on_a_truck_like_log(truck_like):
    log, p = truck_like, default_params()
    est = run_estimators(log, p)
    gear = np.rint(log["gear"]).astype(int)
    # driving in gear, engine clutch locked: the span the truck log is made of
    span = (log["engine_clutch_state"] == CLUTCH_LOCKED) & speeds_coupled(log, p, gear) \
        & (log["engine_torque_nominal"] > 10)
    assert span.sum() > 500
    eo = np.asarray(est.meta["kalman"]["engine_only"])
    assert eo[span].mean() > 0.9                 # no wheel side: engine side alone
    f, ref = est.columns["forward"][span], est.reference[span]
    rms = lambda e: float(np.sqrt(np.mean(e * e)))  # noqa: E731
    # measured (this span, 1029 samples): mean forward 26.4 N m, kalman 25.8, smoother
    # 24.0 (old code 6.1, 5.7); RMS against forward 3.9 / 6.3 (old 20.5 / 20.8);
    # against the truth forward 8.8, kalman 9.0, smoother 11.4 (old 28.6 / 28.9; the
    # truth's mean is 34.5: C_i 1.25 is unknown to all, no idle charging to fit it)
    for name, vs_truth in (("kalman", 1.1), ("smoother", 1.4)):
        k = est.columns[name][span]
        assert abs(k.mean() - f.mean()) < 0.15 * abs(f.mean()), name
        assert rms(k - f) < 0.3 * rms(f), name
        assert rms(k - ref) < vs_truth * rms(f - ref), name
    # the model's modes there: not neutral (its transmission torque is free)
    keys = sample_modes(log, p)
    assert (keys[span, 2] == SHIFT).mean() > 0.9 and not (keys[span, 2] == NEUTRAL).any()
