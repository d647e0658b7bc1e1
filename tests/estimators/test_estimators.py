"""Estimators: the fast paths equal the per-sample references; behaviour against truth."""

from __future__ import annotations

import numpy as np
import pytest
from golden import golden
from hypothesis import given, settings
from hypothesis import strategies as st

from clutchcal.errors import MissingSignalsError
from clutchcal.estimators.run import ESTIMATORS, run_estimators
from clutchcal.estimators.paper.combined import combined_estimate
from clutchcal.estimators.derivative import (
    derivative_plus_lowpass,
    derivative_plus_lowpass_reference,
    lowpass,
    lowpass_reference,
)
from clutchcal.estimators.paper.forward import (
    feedforward_form,
    feedforward_signal,
    forward_observer,
)
from clutchcal.estimators.modes import reverse_mode
from clutchcal.estimators.paper.reverse import reverse_torque, reverse_torque_reference
from clutchcal.params import default_params
from clutchcal.sim import simulate

PARAMS = default_params()


@pytest.fixture(scope="module")
def paper():
    return simulate("paper", seed=1)


def close(a, b, tol=1e-9):
    """``a`` equals ``b`` to ``tol`` of ``b``'s largest magnitude (at least 1): the
    fast paths against their per-sample references (imported by the other tests)."""
    a, b = np.asarray(a), np.asarray(b)
    scale = max(1.0, float(np.max(np.abs(b)))) if b.size else 1.0
    np.testing.assert_allclose(a, b, rtol=0, atol=tol * scale)


def test_run_estimators_fast_equals_reference_on_a_slice(paper):
    # a slice with engine-clutch engagement and the first shift, 4 s at 100 Hz
    log = paper.slice(150, 550)
    only = list(ESTIMATORS)
    fast = run_estimators(log, PARAMS, only=only)
    ref = run_estimators(log, PARAMS, only=only, reference=True)
    for k in only:
        close(fast.columns[k], ref.columns[k])


def test_idle_charging_slice_fast_equals_reference(paper):
    log = paper.slice(2300, 2750)   # engine start, lock, idle charging
    fast = run_estimators(log, PARAMS, only=["combined", "nominal_scaled"])
    ref = run_estimators(log, PARAMS, only=["combined", "nominal_scaled"], reference=True)
    close(fast.columns["torque_constant"], ref.columns["torque_constant"])
    close(fast.columns["combined"], ref.columns["combined"])


def test_restart_after_gap(paper):
    # the wheel speed's quantum and noise given: figures estimated from the whole log
    # would differ between the log and its second segment alone
    params = PARAMS.with_observer(wheel_speed_resolution=0.0263, wheel_speed_noise=0.0)
    log = paper.slice(400, 1000)
    gapped = type(log)(log.time, dict(log.signals), dict(log.units), log.source,
                       ((0, 300), (300, 600)), log.meta)
    est = run_estimators(gapped, params, only=["forward", "reverse", "combined"])
    second = run_estimators(log.slice(300, 600), params, only=["forward", "reverse",
                                                              "combined"])
    for k in ("forward", "reverse", "combined"):
        close(est.columns[k][300:], second.columns[k])


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 120),
       tau=st.floats(0.005, 0.5), dt=st.sampled_from([0.001, 0.01, 0.02]))
def test_derivative_fast_equals_reference(seed, n, tau, dt):
    rng = np.random.default_rng(seed)
    q = np.cumsum(rng.standard_normal(n))
    v = rng.standard_normal(n) * 50
    close(derivative_plus_lowpass(q, v, dt, tau), derivative_plus_lowpass_reference(q, v, dt, tau))
    close(lowpass(v, dt, tau), lowpass_reference(v, dt, tau))


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 150),
       w=st.floats(1.0, 60.0), zeta=st.floats(0.3, 1.5), ff=st.booleans(),
       scaled=st.booleans())
def test_forward_fast_equals_reference(seed, n, w, zeta, ff, scaled):
    rng = np.random.default_rng(seed)
    te = 80 + np.cumsum(rng.standard_normal(n))
    we = 150 + np.cumsum(rng.standard_normal(n)) * 0.3
    scale = 1 + 0.1 * rng.random(n) if scaled else None
    ctn = np.cumsum(rng.standard_normal(n)) * 10
    state = np.repeat(rng.integers(0, 3, n // 7 + 1), 7)[:n].astype(np.int8)
    g = feedforward_signal(ctn, state) if ff else None
    kw = dict(engine_inertia=0.2, bandwidth=w, damping=zeta)
    ref = forward_observer(te, we, 0.01, feedforward=g, scale=scale, reference=True, **kw)
    close(forward_observer(te, we, 0.01, feedforward=g, scale=scale, **kw), ref)
    if ff:   # the feedforward form from the plain observer's output, in one pass
        plain = forward_observer(te, we, 0.01, scale=scale, **kw)
        close(feedforward_form(plain, ctn, state, 0.01, **kw), ref)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 150))
def test_reverse_fast_equals_reference(seed, n):
    rng = np.random.default_rng(seed)
    gear = rng.integers(0, 7, n).astype(float)
    c1 = rng.integers(0, 2, n).astype(float)
    c2 = rng.integers(0, 2, n).astype(float)
    mode = reverse_mode(gear, c1, c2)
    ratio = np.where(mode == 0, 1.0, rng.choice([14.76, 8.58, 6.15], n))
    args = (rng.standard_normal(n) * 50, 200 + np.cumsum(rng.standard_normal(n)),
            20 + np.cumsum(rng.standard_normal(n)) * 0.1, mode, ratio, 0.01, PARAMS)
    s1, s2 = 200 + rng.standard_normal(n), 120 + rng.standard_normal(n)
    grade = rng.standard_normal(n) * 0.02
    for shafts in ((s1, s2), (None, None)):
        kw = dict(shaft1=shafts[0], shaft2=shafts[1], road_grade=grade)
        fast = reverse_torque(*args, **kw)
        close(fast, reverse_torque(*args, reference=True, **kw))
        close(fast, reverse_torque_reference(*args, **kw))


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 200))
def test_combined_fast_equals_reference(seed, n):
    rng = np.random.default_rng(seed)
    flags = rng.random(n) < 0.1
    flags = np.cumsum(flags) % 2 == 1
    lff = np.where(flags, 0.0, 1.0)
    lfb = np.where(flags, 100.0, 8.0)
    f = np.cumsum(rng.standard_normal(n))
    r = np.cumsum(rng.standard_normal(n)) + 20
    close(combined_estimate(f, r, lff, lfb, 0.01),
          combined_estimate(f, r, lff, lfb, 0.01, reference=True))


def test_combined_is_bumpless_when_feedforward_returns():
    n = 200
    f = np.full(n, 50.0)
    r = np.full(n, 50.0)
    r[100:] = 250.0                  # the reverse path is off by 200 N m from sample 100
    flags = np.zeros(n, dtype=bool)
    flags[90:150] = True             # ... while the brake is on
    lff = np.where(flags, 0.0, 1.0)
    lfb = np.where(flags, 100.0, 8.0)
    t = combined_estimate(f, r, lff, lfb, 0.01)
    assert np.max(np.abs(np.diff(t))) < 1e-6    # no jump at 90, 100 or 150
    np.testing.assert_allclose(t, 50.0, atol=1e-9)


def test_scaling_law_learns_the_true_torque_constant(paper):
    from clutchcal.calibration import Calibration

    est = run_estimators(paper, PARAMS, calibration=Calibration(torque_constant=1.0),
                         only=["forward"])
    ci = est.columns["torque_constant"]
    truth = paper.meta["truth"]["torque_constant"]
    assert ci[0] == 1.0
    # one 2.8 s idle-charging window, time constant 1/(γ_s T') ≈ 1.25 s: most of the way
    assert 0.85 * (truth - 1.0) < ci[-1] - 1.0 < 1.02 * (truth - 1.0)
    # the batch estimate ("calibrated beforehand") is what nominal_scaled uses by default
    est2 = run_estimators(paper, PARAMS, only=["nominal_scaled"])
    assert abs(est2.torque_constant - truth) < 0.01 * truth
    np.testing.assert_allclose(est2.columns["nominal_scaled"],
                               est2.torque_constant * paper["engine_torque_nominal"])


def test_estimates_follow_truth_in_steady_driving(paper):
    est = run_estimators(paper, PARAMS)
    t = paper.time
    m = (t > 6.0) & (t < 8.0)            # gear 3, engine and motor, steady throttle
    ref = est.reference[m]
    rms = {k: np.sqrt(np.mean((est.columns[k][m] - ref) ** 2)) for k in est.estimators}
    g = lambda k: golden("estimators.steady_driving", k)  # noqa: E731
    assert rms["forward"] < g("forward_max_nm") and rms["combined"] < g("combined_max_nm")
    # the baseline misses J_d dω_e/dt while the engine accelerates
    assert rms["forward"] < rms["nominal_scaled"] < g("nominal_scaled_max_nm")
    # the reverse path has the offset of §3.2 (J_v 10 % high, transmission inertia)
    assert abs(np.mean(est.columns["reverse"][m] - ref)) > g("reverse_offset_min_nm")


def test_missing_signals_are_listed_with_who_needs_them(paper):
    log = paper.with_signals()
    sigs = {k: v for k, v in log.signals.items() if k not in ("wheel_speed", "motor_torque")}
    log = type(log)(log.time, sigs, {}, "x.csv", log.segments, log.meta)
    with pytest.raises(MissingSignalsError) as e:
        run_estimators(log, PARAMS)
    assert "wheel_speed" in str(e.value) and "reverse" in str(e.value)
    est = run_estimators(log, PARAMS, only=["forward", "nominal_scaled"])
    assert set(est.estimators) == {"forward", "nominal_scaled"}


def test_offline_is_labelled(paper):
    est = run_estimators(paper.slice(0, 800), PARAMS, only=["reverse"], offline=True)
    assert "zero-phase" in est.derivative
    assert np.all(np.isfinite(est.columns["reverse"]))


def test_shaft_acceleration_equals_wheel_form_when_shafts_are_geared_wheels():
    # ω_c = i_t i_f ω_w exactly, no wheel-speed latency or averaging: the deviation of
    # eq. (24) (vehicle acceleration from the input shaft) is the paper's form.
    rng = np.random.default_rng(3)
    n = 300
    p = PARAMS.with_observer(wheel_speed_period=0.0, wheel_speed_latency=0.0)
    gear = np.full(n, 3.0)
    c1, c2 = np.ones(n), np.zeros(n)
    mode = reverse_mode(gear, c1, c2)
    ratio = np.full(n, 1.5 * 4.1)
    ww = 20 + np.cumsum(rng.standard_normal(n)) * 0.05
    args = (rng.standard_normal(n) * 50, ratio * ww, ww, mode, ratio, 0.01)
    kw = dict(shaft1=ratio * ww, shaft2=ratio * ww * 0.7)
    wheel = reverse_torque(*args, p, **kw)
    shaft = reverse_torque(*args, p.with_observer(shaft_acceleration=1.0), **kw)
    close(shaft, wheel)
    assert PARAMS.observer.shaft_acceleration == 0.0     # the paper's form by default


def test_degraded_mask_is_what_the_combination_uses(paper):
    from clutchcal.estimators.run import degraded_mask
    from clutchcal.estimators.paper.combined import combination_gains
    from clutchcal.estimators.modes import shifting

    mask = degraded_mask(paper, PARAMS)
    mode = reverse_mode(paper["gear"], paper["clutch1_engaged"], paper["clutch2_engaged"])
    flags = (paper["brake_active"] > 0.5) | (paper["abs_active"] > 0.5) \
        | (paper["tcs_active"] > 0.5)
    expect = flags | shifting(mode, paper["gear"], paper["clutch1_engaged"],
                              paper["clutch2_engaged"])
    np.testing.assert_array_equal(mask, expect)
    assert mask.any() and not mask.all()
    # the combined column is clutchcal's combination given this mask (or more: where
    # the reverse estimate left its bound or was too coarse), segment by segment
    est = run_estimators(paper, PARAMS, only=["forward", "reverse", "combined"])
    unused = np.asarray(est.meta["combined_unused"])
    assert np.all(unused[mask])
    weight = np.asarray(est.meta["combined_weight"])
    assert np.all(weight[unused] == 0.0) and np.all((weight >= 0) & (weight <= 1))
    np.testing.assert_array_equal(est.engine_side["combined"], unused | (weight == 0.0))
    # and the paper's row is eq. (28) with the flags alone
    est = run_estimators(paper, PARAMS, only=["forward", "reverse", "combined_paper"])
    lff, lfb = combination_gains(flags, 1.0, PARAMS.observer.paper_feedback_gain,
                                 PARAMS.observer.feedback_gain_degraded)
    (s, e), = paper.segments
    dt = float((paper.time[e - 1] - paper.time[s]) / (e - s - 1))
    close(est.columns["combined_paper"], combined_estimate(est.columns["forward"],
                                                           est.columns["reverse"], lff, lfb,
                                                           dt))
    held = degraded_mask(paper, PARAMS.with_observer(degraded_hold=0.5))
    assert held.sum() > mask.sum() and np.all(held[mask])


def test_a_gap_between_segments_changes_nothing_in_them(paper):
    # the same samples with 100 s of nothing after the first 20 s: each segment's
    # estimates, C_i's step and the metrics' seconds ignore the gap
    from clutchcal.evaluation.metrics import evaluate
    from clutchcal.signals import Log

    n = len(paper)
    cut = n // 2
    t = paper.time.copy()
    t[cut:] += 100.0
    segs = ((0, cut), (cut, n))
    one = Log(paper.time, dict(paper.signals), {}, "cut", segs, {})
    gap = Log(t, dict(paper.signals), {}, "gap", segs, {})
    a, b = (run_estimators(x, PARAMS, only=list(ESTIMATORS)) for x in (one, gap))
    for k in ESTIMATORS + ("torque_constant",):
        np.testing.assert_allclose(b.columns[k], a.columns[k], rtol=0, atol=1e-9, err_msg=k)
    ma, mb = evaluate(one, a), evaluate(gap, b)
    assert mb.seconds == pytest.approx(ma.seconds) and ma.seconds < 1.01 * ma.samples * one.dt


def test_kalman_rows_are_dropped_only_when_they_cannot_run_on_the_log(monkeypatch):
    """issue 13: a numerical failure on this log is a note (the paper's rows stay);
    any other exception is a bug and propagates."""
    import numpy as np

    from clutchcal.estimators.run import run_estimators
    from clutchcal.estimators.kalman import filtering as kalman
    from clutchcal.params import default_params
    from clutchcal.sim import simulate

    log = simulate("paper", seed=1).slice(0, 1500)

    def singular(*a, **k):
        raise np.linalg.LinAlgError("Singular matrix")

    monkeypatch.setattr(kalman, "kalman_estimate", singular)
    est = run_estimators(log, default_params())
    assert "combined" in est.columns and "kalman" not in est.columns
    assert any("kalman, smoother: left out" in n and "Singular matrix" in n
               for n in est.notes), est.notes

    def bug(*a, **k):
        raise KeyError("a bug")

    monkeypatch.setattr(kalman, "kalman_estimate", bug)
    import pytest

    with pytest.raises(KeyError):
        run_estimators(log, default_params())


def test_run_available_names_each_left_out_estimator_with_its_reason(paper_log):
    from clutchcal.estimators.available import run_available
    from clutchcal.params import default_params
    from clutchcal.signals import Log

    keep = ("engine_speed", "engine_torque_nominal", "wheel_speed", "gear")
    log = Log(paper_log.time, {k: paper_log[k] for k in keep}, {}, "engine-only",
              paper_log.segments, {})
    est, notes = run_available(log, default_params())
    assert set(est.estimators) == {"nominal_raw", "nominal_scaled", "forward"}
    left = est.meta["left_out"]
    assert left["forward_feedforward"] == "missing clutch_torque_nominal"
    assert "motor_torque" in left["reverse"] and "motor_torque" in left["kalman"]
    assert set(left) == {"forward_feedforward", "reverse", "combined", "combined_paper",
                         "kalman", "smoother"}
    assert any(n.startswith("left out forward_feedforward") for n in notes)
