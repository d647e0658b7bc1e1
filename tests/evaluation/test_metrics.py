"""Metrics: the documented JSON keys, one stated window, the reference torque."""

from __future__ import annotations

import json

import numpy as np
import pytest

from clutchcal.calibration import Calibration
from clutchcal.estimators.run import run_estimators
from clutchcal.estimators.reference import reference_torque
from clutchcal.evaluation.metrics import default_window, evaluate
from clutchcal.params import default_params
from clutchcal.sim import simulate


@pytest.fixture(scope="module")
def paper():
    return simulate("paper", seed=1)


def test_metrics_keys_window_and_ordering(paper):
    est = run_estimators(paper, default_params())
    m = evaluate(paper, est)
    d = json.loads(m.to_json())
    assert set(d) == {"reference", "window", "rms_nm", "improvement_pct", "left_out",
                      "engine_side_fraction", "causality", "coverage_pct",
                      "coverage_by_regime_pct", "regime_samples", "rms_by_regime_nm"}
    assert set(d["coverage_pct"]) == {"kalman", "smoother"}
    assert d["left_out"] == {}              # every estimator ran on this log
    assert d["engine_side_fraction"]["forward"] == 1.0
    assert 0 < d["engine_side_fraction"]["combined"] < 1
    assert d["causality"]["forward"] == "calibrated on this log"
    assert d["reference"] == "clutch_torque_true"
    assert set(d["window"]) == {"description", "samples", "seconds"}
    assert "engine clutch not open" in d["window"]["description"]
    assert {"nominal_raw", "nominal_scaled", "forward", "forward_feedforward", "reverse",
            "combined"} <= set(d["rms_nm"])
    assert "nominal_scaled" not in d["improvement_pct"]
    rms = d["rms_nm"]
    assert rms["nominal_raw"] > rms["nominal_scaled"] > rms["forward"]
    assert d["improvement_pct"]["forward"] >= 12.4          # the paper's Table 4
    assert rms["combined"] < rms["nominal_scaled"]
    mask, _ = default_window(paper)
    assert d["window"]["samples"] == int(mask.sum())
    text = m.table()
    assert "RMS error (N.m)" in text and "Combined" in text
    # the engagement is its own row, per estimator, on the window's engagement samples
    from clutchcal.evaluation.coverage import regime_masks

    regimes = regime_masks(paper)
    ref = est.reference
    for regime in ("engagement", "cruise"):
        w = mask & regimes[regime] & np.isfinite(ref)
        assert d["regime_samples"][regime] == int(w.sum()) > 0
        for k in ("forward", "kalman"):
            direct = np.sqrt(np.mean((est.columns[k][w] - ref[w]) ** 2))
            assert d["rms_by_regime_nm"][k][regime] == pytest.approx(direct, rel=1e-12)
    # the engagement is where every estimator does worst (issue 19 item 7)
    for k in ("forward", "kalman", "smoother"):
        assert d["rms_by_regime_nm"][k]["engagement"] > d["rms_by_regime_nm"][k]["cruise"]


def test_every_row_on_the_same_window(paper):
    est = run_estimators(paper, default_params(), only=["forward", "nominal_scaled"])
    w = np.zeros(len(paper), dtype=bool)
    w[600:900] = True
    m = evaluate(paper, est, window=w, description="6-9 s")
    err = est.columns["forward"][w] - paper["clutch_torque_true"][w]
    assert m.rms_nm["forward"] == pytest.approx(np.sqrt(np.mean(err ** 2)))
    assert m.samples == 300 and m.window_description == "6-9 s"


def test_flywheel_reference_uses_the_calibrated_inertia(paper):
    sigs = {k: v for k, v in paper.signals.items() if k != "clutch_torque_true"}
    log = type(paper)(paper.time, sigs, {}, "fly.csv", paper.segments, paper.meta)
    js = paper.meta["truth"]["sensor_inertia"]
    name, ref = reference_torque(log, Calibration(sensor_inertia=js))
    assert name == "flywheel_torque_calibrated"
    err = (ref - paper["clutch_torque_true"])[200:]
    assert np.sqrt(np.mean(err ** 2)) < 3.0
    with pytest.warns(UserWarning, match="raw flywheel"):
        name, raw = reference_torque(log, None)
    np.testing.assert_array_equal(raw, log["flywheel_torque_raw"])
