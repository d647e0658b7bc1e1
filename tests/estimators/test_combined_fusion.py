"""clutchcal's combination (:func:`clutchcal.estimators.paper.combined.fused_estimate`): the
compiled pass against its per-sample loop, the properties it is built on (a change both
paths see cancels; no wheel side, no change), and what it is for: on a simulated vehicle
that is not the built-in one it is no worse than the forward observer, and where the
wheel speed is inconsistent with the engine side it falls back to the forward estimate.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from golden import golden
from hypothesis import given, settings
from hypothesis import strategies as st

from clutchcal.estimators.run import run_estimators
from clutchcal.estimators.paper.combined import (
    fused_estimate,
    quantization_noise,
    settle_factor,
)
from clutchcal.evaluation.metrics import default_window, evaluate
from clutchcal.params import default_params

from test_estimators import close

PARAMS = default_params()


def _p_n(x, d, tau, dt, order):
    """P^n (order stages of tau/order, at rest on x[0]) of x delayed by d samples."""
    out = np.empty(x.size)
    st_ = np.full(order, x[0])
    for k in range(x.size):
        p = math.exp(-dt * order / tau[k]) if tau[k] > 0 else 0.0
        u = x[max(k - d, 0)]
        for i in range(order):
            u = p * st_[i] + (1 - p) * u
            st_[i] = u
        out[k] = u
    return out


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 200), d=st.integers(0, 6),
       order=st.integers(1, 3), gate=st.sampled_from([0.0, 3.0, 8.0]),
       dt=st.sampled_from([0.001, 0.01, 0.02]))
def test_fast_pass_equals_the_per_sample_loop(seed, n, d, order, gate, dt):
    rng = np.random.default_rng(seed)
    fwd = np.cumsum(rng.normal(0, 5, n)) + 50
    rev = fwd + rng.normal(0, 8, n) + 20
    rev[rng.random(n) < 0.03] = np.nan           # a reverse estimate that is not finite
    deg = rng.random(n) < 0.1
    tau = rng.choice([0.0, 0.04, 0.09], n)
    noise2 = rng.uniform(0, 40, n)
    args = (fwd, rev, deg, tau, noise2, d, order, dt, 16.0, 100.0, gate,
            settle_factor(order, 0.01))
    out, k = fused_estimate(*args)
    ref, kr = fused_estimate(*args, reference=True)
    close(out, ref)
    close(k, kr)
    assert np.all((k >= 0) & (k <= 1)) and np.all(k[deg] == 0)


def test_settle_factor_is_the_gamma_tail():
    # n = 1: exp(-c) = tol; n = 2: (1 + 2c) exp(-2c) = tol; tol 0: no hold
    assert settle_factor(1, 0.01) == pytest.approx(math.log(100), rel=1e-9)
    c = settle_factor(2, 0.01)
    assert (1 + 2 * c) * math.exp(-2 * c) == pytest.approx(0.01, rel=1e-6)
    assert settle_factor(2, 0.0) == 0.0
    assert settle_factor(3, 0.05) < settle_factor(3, 0.01)


def test_quantization_noise_is_zero_in_neutral_and_scales_with_j_v_q_over_r():
    mode = np.array([0, 1, 1, 2])
    ratio = np.array([10.0, 10.0, 5.0, 5.0])
    tau = np.full(4, 0.04)
    s2 = quantization_noise(mode, ratio, tau, 0.03, 0.02, 150.0)
    expect = (150.0 * 0.03 * math.sqrt(0.02 / (6 * 0.04**3)) / ratio) ** 2
    assert s2[0] == 0.0
    close(s2[1:], expect[1:], 1e-12)
    assert s2[2] == pytest.approx(4 * s2[1])                 # half the ratio: 4x the power
    assert not quantization_noise(mode, ratio, tau, 0.0, 0.02, 150.0).any()


def test_a_change_both_paths_see_cancels_and_no_wheel_side_changes_nothing():
    # the reverse estimate is the forward one through the reverse path's delay and filter
    # (plus an offset): the matched innovation is constant, the estimate is the forward
    # one exactly, however fast the forward estimate moves
    rng = np.random.default_rng(3)
    n, d, dt = 600, 3, 0.01
    fwd = np.repeat(rng.uniform(0, 200, 12), 50) + rng.normal(0, 2, n)
    tau = np.where(np.arange(n) < 300, 0.04, 0.08)
    rev = _p_n(fwd, d, tau, dt, 2) - 35.0
    out, k = fused_estimate(fwd, rev, np.zeros(n, bool), tau, np.zeros(n), d, 2, dt,
                            16.0, 100.0, 8.0, settle_factor(2, 0.01))
    close(out, fwd, 1e-12)
    # wheel side never used: the forward estimate, sample for sample
    out, k = fused_estimate(fwd, rng.normal(0, 500, n), np.ones(n, bool), tau,
                            np.zeros(n), d, 2, dt, 16.0, 100.0, 8.0, 3.3)
    close(out, fwd, 1e-12)
    assert not k.any()


def test_the_weight_follows_the_innovation_against_the_wheel_sides_noise():
    # truth steps; the forward estimate lags it (first order, 0.2 s), the reverse sees
    # it D + τ_r late with white noise of σ. Where the innovation is only that noise
    # (long after each step) the weight is mostly 0 and the estimate the forward one;
    # over the steps the weight rises and the part of the forward lag above the
    # crossover is corrected (measured: 10 % of the RMS at L_fb = 16 rad/s, where the
    # lag's content is mostly below it)
    rng = np.random.default_rng(11)
    n, d, dt, sigma = 3000, 3, 0.01, 4.0
    truth = np.repeat(rng.uniform(20, 220, 10), 300)
    a = math.exp(-dt / 0.2)
    fwd = np.empty(n)
    x = truth[0]
    for i in range(n):
        x = a * x + (1 - a) * truth[i]
        fwd[i] = x
    tau = np.full(n, 0.04)
    rev = _p_n(truth, d, tau, dt, 2) + rng.normal(0, sigma, n)
    out, k = fused_estimate(fwd, rev, np.zeros(n, bool), tau, np.full(n, sigma**2), d,
                            2, dt, 16.0, 100.0, 8.0, settle_factor(2, 0.01))
    quiet = (np.arange(n) % 300) > 200
    assert np.mean(k[quiet] == 0.0) > 0.5
    assert np.sqrt(np.mean((out - fwd)[quiet] ** 2)) < 0.5 * sigma
    rms = lambda e: float(np.sqrt(np.mean(e ** 2)))  # noqa: E731
    assert rms(out - truth) < golden("estimators.fusion", "fused_over_forward_max") * rms(
        fwd - truth)


@pytest.mark.parametrize("index", range(6))
def test_no_worse_than_forward_on_vehicles_it_was_not_built_with(index):
    """Vehicles of the development fleet seed 9 (not an evaluation seed; not the
    built-in plant: other masses, shafts, ratios, sensors, rasters), one 90 s drive
    each, the catalogue parameter file, C_i from the log's idle charging. Measured:
    combined / forward 0.98-1.022 on these six (eq. 28 with the shift mask, before:
    1.00-1.113). On the realistic fleet (issue 19 item 1: tone-ring error, noise on the
    wheel speed) the combination was 1.05-4.1 x forward on five of them (74.57 / 18.03,
    46.16 / 29.22, 59.57 / 22.55, 25.98 / 24.70, 29.69 / 23.70 N m for 0, 1, 2, 4, 5);
    with the wheel side's noise counting what the wheel speed carries beyond its grid
    (:func:`clutchcal.estimators.speed_noise.noise_equivalent_quantum`: white noise and
    the tone ring's per-revolution error) all six hold: the combination equals forward
    on 0, 2, 5 (the wheel side weighed out; white noise alone still passed the ring at
    28.17 / 18.03, 43.69 / 22.55, 27.60 / 23.70 N m). Stated margin: 3 %."""
    from clutchcal.sim import simulate
    from clutchcal.sim.fleet import vehicle_drives
    from clutchcal.sim.population import draw_vehicle

    seed = 9
    v = draw_vehicle(seed, index)
    sc = vehicle_drives(v, seed=seed, index=index, drives=1, duration=90.0)[0]
    log = simulate(sc, seed=seed * 1000 + index, rate=v.rate, truth=v.truth,
                   errors=v.errors, sensors=v.sensors, cache=False)
    est = run_estimators(log, v.params, only=["forward", "reverse", "combined"])
    rms = evaluate(log, est).rms_nm
    assert rms["combined"] <= golden("estimators.fusion", "combined_over_forward_max") * rms[
        "forward"]


def test_falls_back_where_the_wheel_speed_is_inconsistent():
    """An unflagged wheel-speed fault: +0.6 rad/s on the wheel speed alone for 1 s (a
    slipping sensor ring or a spin onset the flags do not show; 9 m/s² for one bus
    period, below ``max_road_acceleration``, and no vehicle speed logged to see it), the
    plant's clutch torque unchanged, placed where the clean log's combination uses the
    wheel side. The normalized-innovation gate sets the wheel side's weight to 0 over
    most of it and the estimate stays with the forward one (measured 3.7 N m against
    the forward 4.0; 23.7 without the gate); the paper's eq. (28) takes the step's
    acceleration as torque (28.6 N m)."""
    from clutchcal.sim import simulate

    log = simulate("paper", seed=2)
    ref = log["clutch_torque_true"]
    win, _ = default_window(log)
    clean = run_estimators(log, PARAMS, only=["forward", "reverse", "combined"])
    used = win & (log["gear"] >= 1) & (log["engine_clutch_state"] == 2) \
        & ~np.asarray(clean.meta["combined_unused"])
    run = np.flatnonzero(np.convolve(used, np.ones(300), "valid") == 300)
    assert run.size
    start = int(run[run.size // 2]) + 100
    span = slice(start, start + 100)
    sigs = {k: v for k, v in log.signals.items() if k != "vehicle_speed"}
    ww = log["wheel_speed"].copy()
    ww[span] += 0.6
    sigs["wheel_speed"] = ww
    bad = log.__class__(log.time, sigs, dict(log.units), log.source, log.segments, log.meta)
    est = run_estimators(bad, PARAMS, only=["forward", "reverse", "combined",
                                            "combined_paper"])
    k = np.asarray(est.meta["combined_weight"])
    assert not np.asarray(est.meta["combined_unused"])[span].any()   # no flag saw it
    assert np.mean(k[span] == 0.0) > 0.75                 # the gate holds the wheel side out
    assert np.all(np.asarray(est.engine_side["combined"])[span][k[span] == 0.0])
    rms = {n: float(np.sqrt(np.mean((est.columns[n][span] - ref[span]) ** 2)))
           for n in ("forward", "combined", "combined_paper")}
    g = lambda k: golden("estimators.fusion", k)  # noqa: E731
    assert rms["combined"] < g("gated_over_forward_max") * rms["forward"] + g("gated_margin_nm")
    assert rms["combined_paper"] > g("paper_over_gated_min") * rms["combined"]
