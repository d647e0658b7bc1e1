"""The reverse path's balance filter P^n, the combination's current-sample form, and
what they are for: eq. (28) beating the forward observer with production sensors."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from clutchcal.estimators import run_estimators
from clutchcal.estimators.combined import combined_estimate
from clutchcal.estimators.derivative import (
    balance_filter,
    balance_filter_reference,
    balance_poles,
)
from clutchcal.estimators.modes import reverse_mode
from clutchcal.estimators.reverse import (
    alignment,
    reverse_torque,
    reverse_torque_reference,
)
from clutchcal.metrics import evaluate
from clutchcal.params import default_params
from clutchcal.sim import simulate

PARAMS = default_params()


def close(a, b, rtol=1e-9):
    a, b = np.asarray(a), np.asarray(b)
    scale = max(1.0, float(np.max(np.abs(b))))
    np.testing.assert_allclose(a, b, rtol=0, atol=rtol * scale)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 150), tau=st.floats(0.0, 0.3),
       order=st.integers(1, 4), dt=st.sampled_from([0.001, 0.01, 0.02]))
def test_balance_filter_fast_equals_reference(seed, n, tau, order, dt):
    rng = np.random.default_rng(seed)
    dq = rng.standard_normal(n)
    dq[0] = 0.0
    v = rng.standard_normal(n) * 50
    keep = dq.copy()
    close(balance_filter(dq, v, dt, tau, order), balance_filter_reference(dq, v, dt, tau, order))
    np.testing.assert_array_equal(dq, keep)      # not overwritten without scratch


def test_balance_filter_starts_at_rest_unit_dc_gain_and_lag():
    dt, tau = 0.01, 0.04
    n = 400
    v = np.full(n, 30.0)
    np.testing.assert_allclose(balance_filter(np.zeros(n), v, dt, tau, 2), 30.0, atol=1e-9)
    _, b, den = balance_poles(dt, tau, 2)
    assert abs(b.sum() / den.sum() - 1.0) < 1e-12
    # a ramp of the momentum: the rate is reached, late by the filter's lag (τ less
    # half a sample per stage, the current-sample discretization)
    dq = np.full(n, 2.0 * dt)
    dq[0] = 0.0
    y = balance_filter(dq, np.zeros(n), dt, tau, 2)
    np.testing.assert_allclose(y[-1], 2.0, rtol=1e-9)
    lag = np.sum(2.0 - y[1:]) * dt / 2.0
    assert tau - 2 * dt < lag < tau


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 120), order=st.integers(1, 3))
def test_reverse_fast_equals_reference_every_order(seed, n, order):
    rng = np.random.default_rng(seed)
    params = PARAMS.with_observer(reverse_filter_order=float(order))
    gear = rng.integers(0, 7, n).astype(float)
    mode = reverse_mode(gear, rng.integers(0, 2, n).astype(float),
                        rng.integers(0, 2, n).astype(float))
    ratio = np.where(mode == 0, 1.0, rng.choice([14.76, 8.58, 6.15], n))
    args = (rng.standard_normal(n) * 50, 200 + np.cumsum(rng.standard_normal(n)),
            20 + np.cumsum(rng.standard_normal(n)) * 0.1, mode, ratio, 0.01, params)
    for shafts in ((200 + rng.standard_normal(n), 120 + rng.standard_normal(n)),
                   (None, None)):
        kw = {"shaft1": shafts[0], "shaft2": shafts[1]}
        fast = reverse_torque(*args, **kw)
        close(fast, reverse_torque(*args, reference=True, **kw))
        close(fast, reverse_torque_reference(*args, **kw))


def test_alignment_does_not_flip_with_the_last_bit_of_dt():
    for dt in (0.01, 0.01 * (1 - 1e-14), 0.01 * (1 + 1e-14), 0.009999999999999787):
        assert alignment(dt, PARAMS) == (2, 3)


def test_degraded_combination_is_the_forward_estimate_of_the_same_sample():
    n = 50
    rng = np.random.default_rng(3)
    f = np.cumsum(rng.standard_normal(n)) * 10
    r = rng.standard_normal(n) * 100
    lff, lfb = np.zeros(n), np.full(n, 1e4)
    close(combined_estimate(f, r, lff, lfb, 0.01), f, rtol=1e-12)
    close(combined_estimate(f, r, lff, lfb, 0.01, reference=True), f, rtol=1e-12)


@pytest.mark.parametrize("scenario", ["paper", "proving-ground"])
def test_combined_beats_forward_beats_nominal(scenario):
    """Table 4's order, causal, with the default gains and the production sensors."""
    log = simulate(scenario, seed=2)
    m = evaluate(log, run_estimators(log, PARAMS, only=["nominal_scaled", "forward",
                                                         "reverse", "combined"]))
    rms = m.rms_nm
    assert rms["nominal_scaled"] > rms["forward"] > rms["combined"]
    if scenario == "paper":
        assert m.improvement_pct["combined"] >= 30.4
        assert m.improvement_pct["forward"] >= 12.4
