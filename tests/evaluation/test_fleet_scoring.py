"""Fleet scoring: pooled, median and worst RMS, losses to forward, fit errors."""

from __future__ import annotations

import math

import numpy as np

import pytest

from clutchcal.evaluation.fleet import FleetRow, fleet_summary, summary_table


def rows():
    return [
        FleetRow("a.csv", "v0", 100, {"forward": 10.0, "combined": 8.0, "kalman": 12.0},
                 fitted={"torque_constant": 1.02, "wheel_speed_latency": 0.021},
                 truth={"torque_constant": 1.0, "wheel_speed_latency_behind_motor": 0.02}),
        FleetRow("b.csv", "v1", 300, {"forward": 20.0, "combined": 30.0, "kalman": 10.0},
                 fitted={"torque_constant": 0.95}, truth={"torque_constant": 1.0}),
        FleetRow("c.csv", "v2", 0, error="c.csv: not a log"),
        FleetRow("d.csv", "v3", 100, {"forward": 30.0, "kalman": 31.0}),
    ]


def test_pooled_weights_samples_and_worst_and_losses_are_per_log():
    s = fleet_summary(rows())
    assert s["logs"] == 4 and s["failed"] == [{"log": "c.csv", "error": "c.csv: not a log"}]
    f = s["estimators"]["forward"]
    assert f["pooled_rms_nm"] == pytest.approx(math.sqrt((100 * 100 + 300 * 400 + 100 * 900) / 500))
    assert (f["median_rms_nm"], f["worst_rms_nm"], f["worst_log"]) == (20.0, 30.0, "d.csv")
    c = s["estimators"]["combined"]
    assert c["logs"] == 2 and c["worse_than_forward"] == 1
    assert c["median_ratio_to_forward"] == pytest.approx((0.8 + 1.5) / 2)
    k = s["estimators"]["kalman"]
    # 1.2 and 31/30 = 1.033 are worse than forward; only 1.2 by more than 5 %
    assert (k["worse_than_forward"], k["worse_than_forward_by_5pct"]) == (2, 1)
    assert k["worst_ratio_to_forward"] == pytest.approx(1.2)


def test_fit_errors_against_the_truth():
    s = fleet_summary(rows())
    assert s["fits"]["torque_constant"]["median_abs"] == pytest.approx(3.5)
    assert s["fits"]["torque_constant"]["worst_log"] == "b.csv"
    assert s["fits"]["wheel_speed_latency_ms"]["worst_abs"] == pytest.approx(1.0)
    text = summary_table(s)
    assert "failed: c.csv" in text and "kalman" in text


def test_log_estimate_frame_is_its_columns(paper_log):
    """``LogEstimate.frame`` (documented) exists and holds the columns."""
    from clutchcal.batch import estimate_log

    from clutchcal.params import default_params

    est = estimate_log(paper_log, params=default_params(), only=("forward",))
    df = est.frame
    assert list(df.columns) == list(est.columns)
    np.testing.assert_array_equal(df["forward"].to_numpy(), est.columns["forward"])


def test_goals_count_refusals_as_misses_and_split_by_torque_sensor():
    """:func:`fleet_goals` scores each goal on known rows: Kalman ratios, combined losses,
    fits per sensor group (a refused fit is a miss), NIS range, band coverage."""
    from clutchcal.evaluation.fleet import fleet_goals, goals_table

    truth = {"torque_constant": 1.0, "torque_offset": 3.0, "series_stiffness": 5000.0,
             "shaft_stiffness": 9000.0, "equivalent_inertia": 100.0}
    rs = [FleetRow("a", "v0", 100, {"forward": 10.0, "kalman": 8.0, "combined": 9.9},
                   fitted={"torque_constant": 1.01, "torque_offset": 4.5,
                           "shaft_stiffness": 5200.0, "equivalent_inertia": 101.0},
                   truth={**truth, "torque_sensor": False},
                   nis={"wheel_speed": 1.1, "motor_speed": 0.9},
                   coverage_pct={"kalman": 95.0}),
          FleetRow("b", "v1", 100, {"forward": 10.0, "kalman": 11.0, "combined": 10.2},
                   fitted={"torque_constant": 1.05},       # offset, stiffness, J_v refused
                   truth={**truth, "torque_sensor": False},
                   nis={"wheel_speed": 3.0}, coverage_pct={"kalman": 80.0})]
    g = {x["goal"]: x for x in fleet_goals(rs)}
    k = g["Kalman <= 0.85 x forward on >= 90 % of logs"]
    assert (k["measured"].split()[0], k["met"]) == ("1/2", False)
    assert g["Kalman never above 1.05 x forward"]["misses"] == ["b 1.100"]
    assert g["combined no worse than forward on any log"]["misses"] == ["b 1.0200"]
    ci = g["torque_constant within 2 on >= 90 % (without torque sensor)"]
    assert (ci["measured"], ci["misses"]) == ("1/2", ["b +5.00"])
    off = g["torque_offset_nm within 2 on >= 90 % (without torque sensor)"]
    assert off["misses"] == ["b refused"] and off["measured"] == "1/2"
    # stiffness against the series stiffness (5200 vs 5000: +4 %), not the shaft's own
    st = g["shaft_stiffness within 10 on >= 90 % (without torque sensor)"]
    assert st["misses"] == ["b refused"]
    assert not any("with torque sensor" in x for x in g)       # no vehicle has one
    assert not any(x.startswith("sensor_inertia") for x in g)  # J_s needs the sensor
    assert g["mean NIS per sensor in 0.7-1.5 on >= 90 % of logs"]["misses"] == \
        ["b wheel_speed 3"]
    assert g["kalman ±2σ band covers 90-98 % of the window on every log"]["misses"] == \
        ["b 80.0 %"]
    assert "MISS" in goals_table(fleet_goals(rs))


def test_regime_rows_and_coverage_in_the_summary():
    rs = [FleetRow("a", "v0", 100, {"forward": 10.0, "kalman": 8.0},
                   rms_by_regime_nm={"forward": {"engagement": 20.0, "cruise": 2.0},
                                     "kalman": {"engagement": 25.0, "cruise": 1.0}},
                   coverage_pct={"kalman": 93.0}),
          FleetRow("b", "v1", 100, {"forward": 10.0, "kalman": 8.0},
                   rms_by_regime_nm={"forward": {"engagement": 10.0},
                                     "kalman": {"engagement": 5.0}},
                   coverage_pct={"kalman": 99.0})]
    s = fleet_summary(rs)
    e = s["regimes"]["engagement"]["kalman"]
    assert e["logs"] == 2 and e["median_rms_nm"] == pytest.approx(15.0)
    assert e["median_ratio_to_forward"] == pytest.approx((1.25 + 0.5) / 2)
    assert s["regimes"]["cruise"]["kalman"]["logs"] == 1
    c = s["coverage"]["kalman"]
    assert (c["logs_in_90_98"], c["lowest_pct"]) == (1, 93.0)
    assert "per regime" in summary_table(s)
