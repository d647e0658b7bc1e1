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


# -- scale and offset: T_e = C_i T'_e,n + b ------------------------------------------

def _ar1(rng, n, sigma, a=0.95):
    """Autocorrelated residuals (a steady window's are anything but white)."""
    e = rng.normal(0.0, sigma * np.sqrt(1 - a * a), n)
    out = np.empty(n)
    out[0] = rng.normal(0.0, sigma)
    for k in range(1, n):
        out[k] = a * out[k - 1] + e[k]
    return out


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_scale_and_offset_of_known_windows_are_recovered_within_their_stderrs(seed):
    from clutchcal.calibration.torque_constant import scale_offset_fit

    rng = np.random.default_rng(seed)
    c_true, b_true = 1.18, -4.2
    blocks = []
    for load in (20.0, 45.0, 80.0, 150.0, 220.0):      # several operating points
        p = load + rng.normal(0.0, 0.5, 400)
        blocks.append((p, c_true * p + b_true + _ar1(rng, p.size, 1.0)))
    fit = scale_offset_fit(blocks, [50] * len(blocks))
    assert fit.identifiable, fit.why
    assert abs(fit.scale - c_true) < 3 * fit.scale_stderr
    assert abs(fit.offset - b_true) < 3 * fit.offset_stderr
    # honest errors: not the white-noise ones of 2000 samples
    assert fit.n_effective < 0.5 * fit.samples
    assert fit.offset_stderr > 0.05


def test_one_load_idle_charging_cannot_separate_scale_from_offset():
    from clutchcal.calibration.torque_constant import scale_offset_fit

    rng = np.random.default_rng(7)
    p = 45.0 + rng.normal(0.0, 0.3, 3000)            # idle charging: one load
    fit = scale_offset_fit([(p, 1.2 * p - 5.0 + _ar1(rng, p.size, 1.0))], [100])
    assert not fit.identifiable
    assert abs(fit.correlation) > 0.99


@pytest.mark.parametrize("offset", [5.0, -5.0])
def test_proving_ground_with_an_ecu_offset_recovers_scale_and_offset(offset):
    # the simulator's ECU adds a map offset; its torque sensor's quasi-steady spans
    # span the loads that idle charging (one load) does not
    log = simulate("proving-ground", seed=1,
                   errors=replace(MODEL_ERRORS, engine_torque_offset=offset))
    truth = log.meta["truth"]
    c_true = truth["torque_constant"]
    b_true = -offset * c_true                 # true = C_i (ECU - offset)
    fit = fit_torque_constant([log], PARAMS)
    assert fit.success and fit.extra["offset_identifiable"] == 1.0, fit.message
    assert fit.extra["sensor_seconds"] > 10 and fit.extra["idle_seconds"] > 10
    b, b_se = fit.extra["offset"], fit.extra["offset_stderr"]
    assert abs(fit.value / c_true - 1) < 0.01, (fit.value, c_true)
    assert abs(b - b_true) < 1.5 and abs(b - b_true) < 3 * b_se, (b, b_se, b_true)
    # through the origin, the offset is absorbed into C_i: the error the fit removes
    bare = Log(log.time, {k: log[k] for k in log.names if k != "flywheel_torque_raw"},
               source="no sensor")
    origin = fit_torque_constant([bare], PARAMS)
    assert abs(origin.value / c_true - 1) > 0.05


def test_idle_charging_at_one_load_says_offset_not_identifiable():
    log = simulate("paper", seed=1, errors=replace(MODEL_ERRORS, engine_torque_offset=5.0))
    bare = Log(log.time, {k: log[k] for k in log.names if k != "flywheel_torque_raw"},
               source="no sensor")
    fit = fit_torque_constant([bare], PARAMS)
    assert fit.success
    assert fit.extra["offset_identifiable"] == 0.0
    assert abs(fit.extra["scale_offset_correlation"]) > 0.99
    assert "offset not identifiable" in fit.message and "through the origin" in fit.message
    # the scale-only fit is kept, and the calibration file gets no offset
    from clutchcal.calibration.run import calibrate
    from clutchcal.calibration.torque_constant import offset_of

    assert offset_of(fit) == (None, None)
    cal = calibrate([bare], PARAMS, identify_vehicle=False).calibration()
    assert cal.torque_constant == pytest.approx(fit.value)
    assert cal.torque_offset is None and "torque_offset" not in cal.to_tables()["engine"]


def test_every_estimator_applies_the_one_correction():
    from clutchcal.estimators.paper.scaling import corrected_engine_torque
    from clutchcal.estimators.run import run_estimators

    te = np.array([0.0, 10.0, -3.0, 0.0, 50.0])
    assert corrected_engine_torque(te, 1.2, 4.0).tolist() == pytest.approx(
        [0.0, 16.0, 0.4, 0.0, 64.0])         # no offset where the ECU reports 0 (not firing)
    log = simulate("paper", seed=1)
    rows = ["nominal_scaled", "forward", "kalman"]
    plain = run_estimators(log, PARAMS, only=rows, calibration=_Cal(torque_constant=1.25))
    shifted = run_estimators(log, PARAMS, only=rows,
                             calibration=_Cal(torque_constant=1.25, torque_offset=6.0))
    fires = log["engine_torque_nominal"] != 0
    d = shifted.columns["nominal_scaled"] - plain.columns["nominal_scaled"]
    assert np.allclose(d[fires], 6.0) and np.allclose(d[~fires], 0.0)
    # the forward observer and the Kalman filter see the same +6 N m while the engine
    # fires with the clutch locked (they estimate the clutch torque from that input)
    locked = fires & (log["engine_clutch_state"] == 2)
    for k in ("forward", "kalman"):
        dk = shifted.columns[k] - plain.columns[k]
        assert np.median(dk[locked]) == pytest.approx(6.0, abs=1.0), k


def test_calibration_file_round_trips_the_offset(tmp_path):
    import tomllib

    from clutchcal.calibration import Calibration
    from clutchcal.calibration.file import load_calibration, write_calibration
    from clutchcal.errors import ParameterError

    cal = Calibration(torque_constant=1.1834, torque_constant_stderr=0.004,
                      torque_offset=-3.25, torque_offset_stderr=0.61)
    p = write_calibration(cal, tmp_path / "cal.toml")
    assert tomllib.loads(p.read_text())["engine"] == {
        "torque_constant": 1.1834, "torque_constant_stderr": 0.004,
        "torque_offset": -3.25, "torque_offset_stderr": 0.61}
    back = load_calibration(p)
    assert back == cal and back.torque_offset == -3.25
    # no offset key: None (0, the paper's eq. 26), and the file stays as it was
    plain = Calibration(torque_constant=1.2)
    q = write_calibration(plain, tmp_path / "plain.toml")
    assert "torque_offset" not in q.read_text()
    assert load_calibration(q).torque_offset is None
    for text, match in (("[engine]\ntorque_offset = 2.0\n", "without torque_constant"),
                        ("[engine]\ntorque_constant = 1.2\ntorque_offset = \"x\"\n",
                         "torque_offset"),
                        ("[engine]\ntorque_constant = 1.2\ntorque_offst = 1.0\n",
                         "torque_offst")):
        bad = tmp_path / "bad.toml"
        bad.write_text(text)
        with pytest.raises(ParameterError, match=match):
            load_calibration(bad)
