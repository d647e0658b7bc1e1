"""The whole estimate chain against a reference written independently of it.

The reference here shares no code with the estimators' fast or reference paths but the
parameter values, :func:`~clutchcal.estimators.paper.reverse.alignment` (two integers) and
the road load function: the balance of eq. (21)-(25) is rebuilt with numpy from its
definition, and every filter — the observer of eq. (15)-(16), the reverse path's
stages, eq. (28) in both its clutchcal and its paper form, the C_i law of eq. (27) —
is the *continuous-time* system integrated with RK4 over each sample interval, the
input held as the estimator's docstrings state. So a wrong discretization (a pole, a
one-sample shift, a hold on the wrong side) fails here, where a comparison of the
compiled pass with a per-sample loop of the same difference equation cannot.
"""

from __future__ import annotations

import numpy as np
import pytest

from clutchcal.estimators.run import run_estimators
from clutchcal.estimators.modes import DEGRADING_FLAGS, engaged_ratio_reference, reverse_mode
from clutchcal.estimators.paper.reverse import alignment
from clutchcal.estimators.road_load import road_load
from clutchcal.estimators.paper.scaling import idle_charging_inputs
from clutchcal.params import default_params
from clutchcal.sim import simulate

from test_estimators import close

PARAMS = default_params()
SUB = 20      # RK4 steps per sample interval


def rk4(f, x, dt, sub=SUB):
    """x after ``dt`` of dx/dt = f(x) (``f`` with its inputs held)."""
    h = dt / sub
    for _ in range(sub):
        k1 = f(x)
        k2 = f(x + 0.5 * h * k1)
        k3 = f(x + 0.5 * h * k2)
        k4 = f(x + h * k3)
        x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def forward_reference(te, we, dt, jd, wo, zeta):
    """Eq. (15)-(16): state [ω̂_e, T̂_ec,f] from rest on sample 0, input held over
    [t_k, t_k+1), output the state at t_k."""
    l1, l2 = 2 * zeta * wo, jd * wo**2
    x = np.array([we[0], te[0]])
    out = np.empty(te.size)
    for k in range(te.size):
        out[k] = x[1]
        u, w = te[k], we[k]
        x = rk4(lambda s: np.array([(u - s[1]) / jd + l1 * (w - s[0]), -l2 * (w - s[0])]),
                x, dt)
    return out


def reverse_reference(log, params, quantum, dt):
    """Eq. (21)-(25) from the definition, then n first-order lags of τ_r/n each, in
    continuous time, each one's input (the balance, then the stage before's new sample)
    held over (t_k-1, t_k]; τ_r per gear by the law of [observer] reverse_torque_noise
    (see clutchcal.params.Observer)."""
    dl, veh, obs = params.driveline, params.vehicle, params.observer
    m, d = alignment(dt, params)
    n = len(log)
    ww = log["wheel_speed"]
    padded = np.concatenate([np.full(m - 1, ww[0]), ww])
    ww_avg = np.convolve(padded, np.ones(m) / m, mode="valid")
    late = np.maximum(np.arange(n) - d, 0)
    mode = reverse_mode(log["gear"], log["clutch1_engaged"], log["clutch2_engaged"])
    ratio = engaged_ratio_reference(mode, log["gear"], ww, log["input_shaft1_speed"],
                                    log["input_shaft2_speed"], dl.gear_ratios,
                                    dl.final_drive)
    md, rt = mode[late], ratio[late]
    wm, tm = log["motor_speed"][late], log["motor_torque"][late]
    s1, s2 = log["input_shaft1_speed"][late], log["input_shaft2_speed"][late]
    inv_r = np.where(md != 0, 1.0 / rt, 0.0)
    dq = np.zeros(n)
    dq[1:] = (veh.equivalent_inertia * np.diff(ww_avg) * inv_r[1:]
              + dl.motor_inertia * np.diff(wm)
              + np.where(md[1:] == 1, dl.input_inertia[0] * np.diff(s1),
                         np.where(md[1:] == 2, dl.input_inertia[1] * np.diff(s2), 0.0)))
    v = road_load(ww_avg, veh) * inv_r - tm
    c = (obs.wheel_speed_period / 6) ** (1 / 3) * (
        veh.equivalent_inertia * quantum / obs.reverse_torque_noise) ** (2 / 3)
    tau = np.where(md != 0, np.maximum(obs.reverse_filter_time_constant,
                                       c * np.abs(rt) ** (-2 / 3)),
                   obs.reverse_filter_time_constant)
    order = int(obs.reverse_filter_order)
    x = np.full(order, v[0])
    out = np.empty(n)
    for k in range(n):
        inp = dq[k] / dt + v[k]
        ts = tau[k] / order
        for i in range(order):
            x[i] = rk4(lambda s, u=inp: (u - s) / ts, np.array([x[i]]), dt)[0]
            inp = x[i]
        out[k] = x[-1]
    return out


def combination_reference(fwd, rev, degraded, dt, params):
    """Eq. (28) (``L_fb`` = ``[observer] paper_feedback_gain``): dT/dt = L_ff dT_r/dt + L_fb (T_f - T), in the w-form (w = T - r, r the
    running sum of L_ff ΔT_r), the sample just received held over (t_k-1, t_k]."""
    obs = params.observer
    r = 0.0
    w = fwd[0]
    out = np.empty(fwd.size)
    for k in range(fwd.size):
        lff = 0.0 if degraded[k] else obs.feedforward_gain
        lfb = obs.feedback_gain_degraded if degraded[k] else obs.paper_feedback_gain
        if k:
            r += lff * (rev[k] - rev[k - 1])
        target = fwd[k] - r
        w = rk4(lambda s: lfb * (target - s), np.array([w]), dt)[0]
        out[k] = w + r
    return out


def fusion_reference(fwd, rev, unused, dt, params, quantum, log):
    """clutchcal's combination (clutchcal.estimators.paper.combined, "clutchcal's
    combination"), rebuilt from its definition in continuous time: the forward estimate
    D samples late through n first-order lags of τ_r/n (the reverse path's, per gear),
    the matched innovation ν = T_r - that, its high-pass h (dh/dt = dν/dt - L h: ν's
    increment at the start of each interval, then the decay over it), the power s²
    (ds²/dt = L (h² - s²), h² held), the Wiener weight K = clip(1 - σ²/s², 0, 1), the
    hold after each unused sample (D + c τ_r samples, c from P^n's gamma tail), the gate,
    and T = T_f + e, de/dt = K dν/dt - L e (L_degraded and K = 0 where held)."""
    import math

    dl, veh, obs = params.driveline, params.vehicle, params.observer
    _, d = alignment(dt, params)
    n = fwd.size
    late = np.maximum(np.arange(n) - d, 0)
    mode = reverse_mode(log["gear"], log["clutch1_engaged"], log["clutch2_engaged"])
    ratio = engaged_ratio_reference(mode, log["gear"], log["wheel_speed"],
                                    log["input_shaft1_speed"], log["input_shaft2_speed"],
                                    dl.gear_ratios, dl.final_drive)
    md, rt = mode[late], ratio[late]
    c = (obs.wheel_speed_period / 6) ** (1 / 3) * (
        veh.equivalent_inertia * quantum / obs.reverse_torque_noise) ** (2 / 3)
    tau = np.where(md != 0, np.maximum(obs.reverse_filter_time_constant,
                                       c * np.abs(rt) ** (-2 / 3)),
                   obs.reverse_filter_time_constant)
    sig2 = np.where(md != 0, (veh.equivalent_inertia * quantum * np.sqrt(
        obs.wheel_speed_period / (6 * tau ** 3)) / np.abs(rt)) ** 2, 0.0)
    order = int(obs.reverse_filter_order)
    # c of the hold: the tail of a gamma(order) density beyond c tau is the tolerance
    tol = obs.fusion_settle_tolerance
    grid = np.linspace(0, 20, 200001)
    tails = np.exp(-grid * order) * sum((grid * order) ** i / math.factorial(i)
                                        for i in range(order))
    settle = float(grid[np.argmax(tails <= tol)])
    lfb, lfbd, gate = obs.feedback_gain, obs.feedback_gain_degraded, obs.fusion_gate
    x = np.full(order, fwd[0])
    h = s2 = e = 0.0
    left = 0
    nu_prev = None
    out = np.empty(n)
    for k in range(n):
        inp = fwd[late[k]]
        ts = tau[k] / order
        for i in range(order):
            x[i] = rk4(lambda s, u=inp: (u - s) / ts, np.array([x[i]]), dt)[0]
            inp = x[i]
        nu = rev[k] - x[-1]
        inc = 0.0 if nu_prev is None else nu - nu_prev
        nu_prev = nu
        hk = rk4(lambda z: -lfb * z, np.array([h + inc]), dt)[0]
        bad = unused[k] or (gate > 0 and hk * hk > gate * gate * (sig2[k] + s2))
        if bad:
            left, held = d + math.ceil(settle * tau[k] / dt - 1e-6), True
        elif left > 0:
            left, held = left - 1, True
        else:
            held = False
        if held:
            h = rk4(lambda z: -lfb * z, np.array([h]), dt)[0]
            e = rk4(lambda z: -lfbd * z, np.array([e]), dt)[0]
        else:
            h = hk
            s2 = rk4(lambda z: lfb * (h * h - z), np.array([s2]), dt)[0]
            kk = min(1.0, max(0.0, 1.0 - sig2[k] / s2)) if s2 > 0 else 1.0
            e = rk4(lambda z: -lfb * z, np.array([e + kk * inc]), dt)[0]
        out[k] = fwd[k] + e
    return out


@pytest.fixture(scope="module")
def paper():
    return simulate("paper", seed=1)


@pytest.mark.parametrize("start,stop", [(150, 550), (1400, 1800)])
def test_chain_equals_the_continuous_time_reference(paper, start, stop):
    # launch, engagement and the first shifts; then braking with the flags set
    log = paper.slice(start, stop)
    only = ["forward", "reverse", "combined", "combined_paper"]
    est = run_estimators(log, PARAMS, only=only)
    dt = float(np.mean(np.diff(log.time)))
    te = est.columns["torque_constant"] * log["engine_torque_nominal"]
    obs, dl = PARAMS.observer, PARAMS.driveline
    fwd = forward_reference(te, log["engine_speed"], dt, dl.engine_inertia,
                            obs.forward_bandwidth, obs.forward_damping)
    close(est.columns["forward"], fwd, 1e-7)
    rev = reverse_reference(log, PARAMS, est.meta["wheel_speed_resolution"], dt)
    close(est.columns["reverse"], rev, 1e-7)
    # clutchcal's combination with the mask it reports; the paper's with the flags alone
    unused = np.asarray(est.meta["combined_unused"])
    # then held to the slipping clutch's sign and capacity (estimators.engagement)
    from clutchcal.estimators.engagement import log_slip_bounds, project

    close(est.columns["combined"],
          project(fusion_reference(fwd, rev, unused, dt, PARAMS,
                                   est.meta["wheel_speed_resolution"], log),
                  log_slip_bounds(log, PARAMS)), 1e-6)
    assert np.all(est.engine_side["combined"][unused])
    flags = np.zeros(len(log), dtype=bool)
    for f in DEGRADING_FLAGS:
        flags |= log[f] > 0.5
    np.testing.assert_array_equal(est.engine_side["combined_paper"], flags)
    close(est.columns["combined_paper"],
          combination_reference(fwd, rev, flags, dt, PARAMS), 1e-7)
    if start == 1400:
        assert flags.any() and not flags.all()


def test_torque_constant_law_equals_the_continuous_time_reference(paper):
    # dC/dt = γ_s (r - C p) with r, p held over each window sample (eq. 27, corrected)
    est = run_estimators(paper, PARAMS, only=["nominal_scaled", "forward"])
    inputs = idle_charging_inputs(paper, PARAMS)
    dt = float(np.mean(np.diff(paper.time)))
    g = PARAMS.observer.scaling_gain
    c = est.torque_constant
    ref = np.full(len(paper), np.nan)
    update = dict(zip(inputs.index.tolist(), zip(inputs.r.tolist(), inputs.p.tolist())))
    for k in range(len(paper)):
        ref[k] = c
        if k in update:
            r, p = update[k]
            c = rk4(lambda s, r=r, p=p: g * (r - s * max(p, 0.0)), np.array([c]), dt)[0]
    assert len(update) > 100
    close(est.columns["torque_constant"], ref, 1e-9)
