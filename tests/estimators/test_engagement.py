"""The slipping clutch's sign and capacity (:mod:`clutchcal.estimators.engagement`)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from clutchcal.estimators.engagement import project, slip_bounds
from clutchcal.estimators.modes import log_clutch_state
from clutchcal.estimators.run import ENGAGEMENT_PROJECTED, run_estimators
from clutchcal.evaluation.coverage import regime_masks
from clutchcal.evaluation.metrics import default_window
from clutchcal.params import default_params

PARAMS = default_params()


def test_the_truth_keeps_the_bounds_and_the_estimates_do_not(paper_log):
    """On the built-in paper drive the true clutch torque is inside the bounds at every
    sample where they apply (its sign is the slip's, its size within the map's
    capacity with its margin), while the forward observer and the Kalman filter leave
    them on most of those samples (measured 31 and 23 of 39)."""
    st = log_clutch_state(paper_log, PARAMS.modes)
    b = slip_bounds(paper_log, PARAMS, st)
    assert b is not None and b.active.sum() >= 30
    truth = paper_log["clutch_torque_true"]
    assert np.all((truth[b.active] >= b.lower[b.active]) & (truth[b.active] <= b.upper[b.active]))
    slip = paper_log["engine_speed"] - paper_log["motor_speed"]
    assert np.all(b.lower[b.active & (slip > 0)] == 0.0)
    assert np.all(b.upper[b.active & (slip < 0)] == 0.0)
    assert not np.isfinite(b.lower[~b.active]).any()
    off = run_estimators(paper_log, dataclasses.replace(PARAMS, modes=dataclasses.replace(
        PARAMS.modes, slip_sign_speed=0.0)), only=["forward", "kalman"])
    for k, at_least in (("forward", 25), ("kalman", 15)):
        e = off.columns[k]
        outside = b.active & ((e < b.lower) | (e > b.upper))
        assert outside.sum() >= at_least


def test_projection_brings_clutchcals_rows_closer_to_the_truth_in_the_engagement(paper_log):
    """Projected, clutchcal's rows are no farther from the truth at any sample (the
    truth keeps the bounds) and closer over the engagement windows (measured, Kalman
    24.9 -> 19.0 N m RMS there); the paper's rows are left as they are."""
    est = run_estimators(paper_log, PARAMS)
    off = run_estimators(paper_log, dataclasses.replace(PARAMS, modes=dataclasses.replace(
        PARAMS.modes, slip_sign_speed=0.0)))
    truth = paper_log["clutch_torque_true"]
    w, _ = default_window(paper_log)
    eng = regime_masks(paper_log)["engagement"] & w
    for k in est.estimators:
        a, b = est.columns[k], off.columns[k]
        if k not in ENGAGEMENT_PROJECTED:
            np.testing.assert_array_equal(a, b)
            continue
        ok = np.isfinite(a) & np.isfinite(b)
        assert np.all(np.abs(a - truth)[ok] <= np.abs(b - truth)[ok] + 1e-9)
        rms = lambda x: float(np.sqrt(np.mean((x[eng] - truth[eng]) ** 2)))  # noqa: E731
        assert rms(a) < 0.95 * rms(b), k
    assert any("held to the slipping clutch's sign" in n for n in est.notes)


def test_project_without_bounds_is_the_estimate():
    x = np.array([1.0, -2.0, np.nan])
    assert project(x, None) is x
