"""Engine torque constant C_i (§3.3, eq. 25-27) against the simulator's known truth."""

from dataclasses import replace

import numpy as np
import pytest

from clutchcal.calibration.torque_constant import fit_torque_constant, replay_scaling_law
from clutchcal.calibration.windows import idle_charging_windows
from clutchcal.errors import CalibrationError
from clutchcal.params import default_params
from clutchcal.signals import Log
from clutchcal.sim import MODEL_ERRORS, TRUE_VEHICLE, simulate

PARAMS = default_params()
#: Plant variations (the same in the sensor, torque-constant and gain tests, so each
#: plant is integrated once per test session: the simulator caches its traces).
VARIATIONS = {
    "default (J_s 0.035, C_i 1.25)": (TRUE_VEHICLE, MODEL_ERRORS),
    "light sensor, C_i 1.43": (replace(TRUE_VEHICLE, sensor_inertia=0.02),
                               replace(MODEL_ERRORS, engine_torque_scale=0.7)),
    "heavy sensor and secondary, C_i 0.91": (
        replace(TRUE_VEHICLE, sensor_inertia=0.06, damper_inertia=0.09, engine_inertia=0.11),
        replace(MODEL_ERRORS, engine_torque_scale=1.1)),
    "soft damper, C_i 1.11": (replace(TRUE_VEHICLE, damper_stiffness=600.0),
                              replace(MODEL_ERRORS, engine_torque_scale=0.9)),
}


@pytest.mark.parametrize("variation", list(VARIATIONS))
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_paper_scenario_recovers_true_torque_constant_within_2_percent(variation, seed):
    truth, errors = VARIATIONS[variation]
    log = simulate("paper", seed=seed, truth=truth, errors=errors)
    fit = fit_torque_constant([log], PARAMS)
    true = log.meta["truth"]["torque_constant"]
    assert fit.success, fit.message
    assert abs(fit.value / true - 1) < 0.02, (fit.value, true)
    assert abs(fit.value - true) < 5 * fit.stderr + 0.005 * true
    assert fit.n_effective <= fit.n_samples


@pytest.mark.parametrize("seed", [1, 2])
def test_proving_ground_recovers_true_torque_constant(seed):
    fit = fit_torque_constant([simulate("proving-ground", seed=seed)], PARAMS)
    assert abs(fit.value / 1.25 - 1) < 0.02


def test_idle_charging_window_is_the_neutral_locked_stop():
    log = simulate("paper", seed=1)
    spans, origin = idle_charging_windows(log, thresholds=default_params().modes)
    assert len(spans) == 1
    i0, i1 = spans[0]
    # the scenario lists idle charging at 24.5-28 s; neutral ends when the launch begins
    assert 23.5 < log.time[i0] < 24.6 and 26.0 < log.time[i1 - 1] < 27.0
    assert "engine_clutch_state" in origin


def test_no_idle_window_is_a_clear_error_naming_the_kept_value():
    log = simulate("paper", seed=1)
    # neither neutral nor the torque sensor (whose spans would serve)
    no_neutral = Log(log.time, {k: log[k] for k in log.names if k != "flywheel_torque_raw"},
                     source="no neutral").with_signals(gear=np.ones(len(log)))
    with pytest.raises(CalibrationError, match="no idle-charging window: C_i not "
                                               "calibrated, kept 1.00"):
        fit_torque_constant([no_neutral], PARAMS)
    bare = Log(log.time, {"engine_speed": log["engine_speed"]}, source="bare")
    with pytest.raises(CalibrationError, match="C_i not calibrated"):
        fit_torque_constant([bare], PARAMS)


def test_replay_of_eq27_converges_at_the_rate_gamma_sets():
    log = simulate("proving-ground", seed=1)
    target = fit_torque_constant([log], PARAMS).value
    slow = replay_scaling_law([log], PARAMS, target=target, gamma=0.002)
    fast = replay_scaling_law([log], PARAMS, target=target, gamma=0.05)
    assert slow.initial == 1.0 and 1.0 < slow.final < target
    assert slow.time_constant_s == pytest.approx(1 / (0.002 * 40.0), rel=0.1)
    # the first-order law removes 1 - exp(-t/τ) of the error
    expect = 1 - np.exp(-slow.seconds / slow.time_constant_s)
    assert slow.converged_fraction == pytest.approx(expect, abs=0.05)
    assert abs(fast.final / target - 1) < 0.01 and fast.settle_time_s < 3.0
    # the γ_s it says would settle in the window time does settle
    enough = replay_scaling_law([log], PARAMS, target=target, gamma=slow.gamma_to_settle * 1.2)
    assert np.isfinite(enough.settle_time_s) and enough.settle_time_s <= enough.seconds


def test_replay_is_the_estimate_chains_own_causal_law():
    # from the same start value, the replay ends where the chain's C_i column ends
    from clutchcal.estimators.run import run_estimators

    log = simulate("paper", seed=2)
    est = run_estimators(log, PARAMS, only=["nominal_scaled", "forward"])
    fit = fit_torque_constant([log], PARAMS)
    rep = replay_scaling_law([log], PARAMS, target=fit.value, initial=0.9)
    chain = run_estimators(log, PARAMS, only=["forward"],
                           calibration=_Cal(torque_constant=0.9))
    assert rep.final == pytest.approx(float(chain.columns["torque_constant"][-1]), rel=1e-12)
    # and the chain's start value (the same fit, white-residual error) is the fit's value
    # on the idle-charging windows alone (a log without the torque sensor, whose spans
    # calibrate adds; the chain fits the log's idle charging only)
    bare = Log(log.time, {k: log[k] for k in log.names if k != "flywheel_torque_raw"},
               source="no sensor")
    fit = fit_torque_constant([bare], PARAMS)
    assert fit.extra["sensor_seconds"] == 0 and not fit.extra["offset_identifiable"]
    assert est.torque_constant == pytest.approx(fit.value, rel=1e-12)


def test_a_failed_fit_is_not_replayed():
    log = simulate("paper", seed=1)
    with pytest.raises(CalibrationError, match="not physical"):
        replay_scaling_law([log], PARAMS, target=5.0)


def _Cal(**kw):
    from clutchcal.calibration import Calibration

    return Calibration(**kw)
