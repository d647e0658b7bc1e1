"""Health verdicts without ground truth (clutchcal.evaluation.health), against runs
made wrong on purpose: the built-in drives are ok, a flipped motor-torque sign or a
wheel speed in rpm are caught, the NIS has one definition."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from clutchcal.estimators.available import run_available
from clutchcal.evaluation.health import NOT_USABLE, OK, assess, nis_by_sensor
from clutchcal.params import default_params
from clutchcal.signals import Log
from clutchcal.sim import simulate


@pytest.fixture(scope="module")
def paper():
    return simulate("paper", seed=1)


def _with(log, **sig):
    s = dict(log.signals)
    s.update(sig)
    return Log(log.time, s, dict(log.units), log.source, log.segments, log.meta)


def _verdicts(log, params=None, cal=None):
    params = params or default_params()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        est, _ = run_available(log, params, cal)
        return assess(log, est, params, calibration=cal)


def test_nis_definition():
    w = np.array([1.0, -2.0, 0.5])      # ν/s
    s = np.array([1.0, 0.25, 4.0])      # s
    assert nis_by_sensor({"wheel_speed": (w, s)}) == {"wheel_speed": pytest.approx(
        np.mean([1.0, 1.0, 1.0]))}
    assert nis_by_sensor({"x": (np.empty(0), np.empty(0))}) == {}


@pytest.mark.parametrize("scenario", ["paper", "proving-ground"])
def test_builtin_drives_are_ok(scenario):
    v = _verdicts(simulate(scenario, seed=1))
    assert {k: x.verdict for k, x in v.items()} == {k: OK for k in v}
    assert v["kalman"].figures["nis"]["wheel_speed"] < 1.0


def test_flipped_motor_torque_is_not_usable(paper):
    v = _verdicts(_with(paper, motor_torque=-paper["motor_torque"]))
    for k in ("combined", "kalman", "smoother"):
        assert v[k].verdict == NOT_USABLE, (k, v[k].reasons)


def test_wheel_speed_in_rpm_leaves_reverse_not_usable(paper):
    v = _verdicts(_with(paper, wheel_speed=paper["wheel_speed"] * 60 / (2 * math.pi)))
    assert v["reverse"].verdict == NOT_USABLE
    assert any("unit" in r for r in v["reverse"].reasons)
    assert v["kalman"].verdict != OK


def test_a_calibration_off_the_logs_idle_charging_is_doubtful(paper):
    from clutchcal.calibration.file import Calibration
    from clutchcal.estimators.kalman.modes import estimate_torque_constant

    ci = estimate_torque_constant(paper, default_params())
    v = _verdicts(paper, cal=Calibration(torque_constant=1.3 * ci))
    assert v["forward"].verdict != OK and "C_i" in v["forward"].reasons[0]
    assert v["nominal_raw"].verdict == OK


def test_every_rule_reads_documented_health_keys():
    from dataclasses import fields

    from clutchcal.evaluation.health import RULES
    from clutchcal.params import Health

    documented = {f.name: f.metadata for f in fields(Health)}
    for rule in RULES:
        for k in (rule.doubtful, rule.unusable):
            if k is not None:
                assert documented[k].get("doc") and documented[k].get("source"), k
        assert rule.doubtful or rule.unusable


@pytest.mark.parametrize("rule", range(8))
def test_each_ladder_at_its_thresholds(rule):
    """Below the doubtful threshold nothing, above it doubtful, above the not-usable
    one not usable — or doubtful for an estimator the rule cannot rule out."""
    from clutchcal.evaluation.health import DOUBTFUL, RULES

    r, h = RULES[rule], default_params().health
    lo = r.scale * getattr(h, r.doubtful) if r.doubtful else None
    hi = r.scale * getattr(h, r.unusable) if r.unusable else None
    name = (r.only or r.unusable_for or ("kalman",))[0]
    if lo is not None:
        assert r.level(0.999 * lo, h, name) is None
        assert r.level(1.001 * lo, h, name) == (DOUBTFUL, lo)
    if hi is not None:
        assert r.level(1.001 * hi, h, name) == (NOT_USABLE, hi)
        if r.unusable_for is not None:
            assert r.level(1.001 * hi, h, "forward") == (DOUBTFUL, hi)


# The verdicts of the paper drive's deliberately wrong runs, as the threshold ladders
# gave them before they became one table (commit d17f36e; 29 runs of
# benchmarks/bench_health.py's faults on paper, proving ground, fleet 1200 v000-v001
# and the truck stand-in compared identical, verdict and number of reasons)
_PINNED = {
    "ci_x1.3": {"combined": "doubtful", "combined_paper": "doubtful", "forward": "doubtful",
                    "forward_feedforward": "doubtful", "kalman": "doubtful", "nominal_raw": "ok",
                    "nominal_scaled": "doubtful", "reverse": "doubtful", "smoother": "doubtful"},
    "motor_sign": {"combined": "not usable", "combined_paper": "not usable",
                       "forward": "doubtful", "forward_feedforward": "doubtful",
                       "kalman": "not usable", "nominal_raw": "ok", "nominal_scaled": "doubtful",
                       "reverse": "not usable", "smoother": "not usable"},
    "wheel_unit": {"combined": "doubtful", "combined_paper": "doubtful", "forward": "ok",
                       "forward_feedforward": "ok", "kalman": "doubtful", "nominal_raw": "ok",
                       "nominal_scaled": "ok", "reverse": "not usable", "smoother": "doubtful"},
    "vehicle": {"combined": "doubtful", "combined_paper": "doubtful", "forward": "doubtful",
                    "forward_feedforward": "doubtful", "kalman": "not usable", "nominal_raw": "ok",
                    "nominal_scaled": "doubtful", "reverse": "doubtful", "smoother": "not usable"},
}


@pytest.mark.parametrize("fault", sorted(_PINNED))
def test_verdicts_of_the_wrong_runs_are_those_of_the_ladders(paper, fault):
    from clutchcal.calibration.file import Calibration
    from clutchcal.estimators.kalman.modes import estimate_torque_constant
    from clutchcal.sim.population import draw_vehicle

    params, cal, log = default_params(), None, paper
    if fault == "ci_x1.3":
        cal = Calibration(torque_constant=1.3 * estimate_torque_constant(paper, params),
                          torque_constant_stderr=0.005)
    elif fault == "motor_sign":
        log = _with(paper, motor_torque=-paper["motor_torque"])
    elif fault == "wheel_unit":
        log = _with(paper, wheel_speed=paper["wheel_speed"] * 60 / (2 * math.pi))
    else:
        params = draw_vehicle(1300, 0).params
    v = _verdicts(log, params, cal)
    assert {k: x.verdict for k, x in v.items()} == _PINNED[fault]


def _late(log, seconds):
    k = round(seconds / float(np.median(np.diff(log.time))))
    x = log["wheel_speed"]
    return _with(log, wheel_speed=np.r_[np.full(k, x[0]), x[:-k]])


def test_the_wheel_speeds_lag_is_the_one_calibrate_fits(paper):
    """The health's lag (no truth, no calibration module) and calibrate's latency fit
    agree on the log as it is and 100 ms late: the lag moves by the delay."""
    from clutchcal.calibration.sensor_timing import fit_wheel_speed_latency
    from clutchcal.evaluation.wheel_lag import wheel_lag

    p = default_params()
    for log in (paper, _late(paper, 0.1)):
        fit = fit_wheel_speed_latency([log], p).value
        assert wheel_lag(log, p)["wheel_lag_ms"] == pytest.approx(1e3 * fit, abs=3.0)
    assert wheel_lag(_late(paper, 0.1), p)["wheel_lag_ms"] - wheel_lag(
        paper, p)["wheel_lag_ms"] == pytest.approx(100.0, abs=3.0)


@pytest.mark.parametrize("scenario", ["paper", "proving-ground"])
def test_a_wheel_speed_100_ms_late_makes_the_wheel_side_doubtful(scenario):
    log = simulate(scenario, seed=1)
    late = _verdicts(_late(log, 0.1))
    for k in ("reverse", "combined", "kalman", "smoother"):
        assert late[k].verdict != OK
        assert any("lags the motor speed by" in r for r in late[k].reasons), late[k].reasons
    assert late["forward"].verdict == OK       # the engine side does not use it
    sound = _verdicts(log)["kalman"].figures
    assert sound["wheel_lag_off_ms"] < 10
