"""Driveline Kalman filter and RTS smoother (clutchcal.estimators.kalman).

- the exact time-varying path equals filterpy's KalmanFilter and rts_smoother (1e-9);
- the modal LTI runner equals the per-sample recursion; the doubling DARE equals scipy's;
- the steady-state path equals the exact one when its transient stretches cover every
  run, and stays within a stated tolerance with none;
- on the simulator's truth, the smoother beats the combined and forward observers and the
  filter beats the combined observer.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
from filterpy.kalman import KalmanFilter
from filterpy.kalman import rts_smoother as fp_rts

from clutchcal.estimators import kalman_lti
from clutchcal.estimators.kalman import (dare, filter_exact, kalman_estimate,
                                         kalman_filter, rts_smoother, smoother_exact,
                                         steady_gains)
from clutchcal.estimators.kalman_model import N_STATE, KalmanTuning, prepare
from clutchcal.params import default_params
from clutchcal.signals import Log
from clutchcal.sim import simulate


@pytest.fixture(scope="module")
def paper():
    return simulate("paper", seed=1)


@pytest.fixture(scope="module")
def params():
    return default_params()


def _close(a, b, rtol=1e-9):
    """Equal to ``rtol`` of each column's scale."""
    a, b = np.asarray(a), np.asarray(b)
    scale = np.maximum(np.abs(b).reshape(b.shape[0], -1).max(axis=0), 1e-12)
    err = np.abs(a - b).reshape(a.shape[0], -1).max(axis=0) / scale
    return float(err.max())


def _filterpy(md):
    kf = KalmanFilter(dim_x=N_STATE, dim_z=3, dim_u=3)
    kf.x = md.x0.copy()
    kf.P = md.P0.copy()
    n = md.u.shape[0]
    xs, Ps, Fs, Qs = np.zeros((n, N_STATE)), np.zeros((n, N_STATE, N_STATE)), [], []
    for k in range(n):
        if k:
            mo = md.modes[md.mode[k - 1]]
            kf.F, kf.B, kf.Q = mo.F, mo.G, mo.Q
            kf.predict(u=md.u[k - 1])
        mo = md.modes[md.mode[k]]
        Fs.append(mo.F)   # filterpy's rts_smoother: Fs[k] takes x_k to x_{k+1}
        Qs.append(mo.Q)
        kf.update(md.y[k], R=mo.R, H=mo.H)
        xs[k], Ps[k] = kf.x, kf.P
    return xs, Ps, np.array(Fs), np.array(Qs)


@pytest.mark.parametrize("start", [200, 2300, 2600])
def test_exact_equals_filterpy(paper, params, start):
    """Slices with engagement/slip/lock/shift switches, neutral idle charging, braking."""
    log = paper.slice(start, start + 400)
    md = prepare(log, params, torque_constant=1.25)
    assert np.count_nonzero(np.diff(md.mode)) >= 2
    xf, Pf = filter_exact(md)
    fx, fP, Fs, Qs = _filterpy(md)
    assert _close(xf, fx) < 1e-9
    assert _close(Pf, fP) < 1e-9
    # filterpy's rts_smoother has no inputs: smooth the deviation from the inputs'
    # deterministic response (exact by linearity), then add it back
    xu = np.zeros_like(xf)
    for k in range(1, xf.shape[0]):
        mo = md.modes[md.mode[k - 1]]
        xu[k] = mo.F @ xu[k - 1] + mo.G @ md.u[k - 1]
    sx, sP, _, _ = fp_rts(fx - xu, fP, Fs, Qs)
    xs, Ps = smoother_exact(md, xf, Pf)
    assert _close(xs, sx + xu) < 1e-9
    assert _close(Ps, sP) < 1e-9


def test_modal_runner_equals_loop(paper, params):
    md = prepare(paper, params)
    rng = np.random.default_rng(7)
    for mo in md.modes[::3]:
        g = steady_gains(mo)
        for M, mf in ((g.Phi, g.filt), (g.J, g.smooth)):
            s = rng.standard_normal((257, N_STATE))
            x0 = rng.standard_normal(N_STATE)
            out = rng.standard_normal(N_STATE)
            y, x_last, X = kalman_lti.run(mf, s, x0, out=out, full=True)
            x, ref = x0.copy(), np.zeros_like(s)
            for k in range(s.shape[0]):
                x = M @ x + s[k]
                ref[k] = x
            # rounding amplified by the modal transforms' condition (up to ~1e5)
            assert _close(X, ref) < 1e-6
            assert np.allclose(y, ref @ out, rtol=1e-6, atol=1e-6 * np.abs(ref @ out).max())
            assert np.allclose(x_last, ref[-1], rtol=1e-6, atol=1e-6 * np.abs(ref).max())


def test_doubling_dare_equals_scipy(paper, params):
    md = prepare(paper, params)
    for mo in md.modes[::4]:
        P = dare(mo.F, mo.H, mo.Q, mo.R)
        Pref = sla.solve_discrete_are(mo.F.T, mo.H.T, mo.Q, mo.R)
        assert np.abs(P - Pref).max() <= 1e-7 * np.abs(Pref).max()


def test_steady_with_full_transients_is_exact(paper, params):
    log = paper.slice(2200, 3200)
    ex = kalman_estimate(log, params, method="exact", smooth=False)
    st = kalman_estimate(log, params, transient_steps=10**9, smooth=False)
    assert np.abs(st.clutch_torque - ex.clutch_torque).max() < 1e-8


def test_steady_close_to_exact(paper, params):
    """Stated tolerance of the steady-state path (no transient stretches): RMS
    difference below 10 N m over the paper drive (measured 6.4 N m; the difference
    lives in the first ~0.2 s after mode switches), and below 1 N m with 100 exact
    steps after each switch (measured 0.09 N m)."""
    ex = kalman_estimate(paper, params, method="exact", smooth=False).clutch_torque
    st = kalman_estimate(paper, params, smooth=False).clutch_torque
    st100 = kalman_estimate(paper, params, smooth=False, transient_steps=100).clutch_torque
    assert np.sqrt(np.mean((st - ex) ** 2)) < 10.0
    assert np.sqrt(np.mean((st100 - ex) ** 2)) < 1.0


def test_public_functions(paper, params):
    y = kalman_filter(paper, params)
    s = rts_smoother(paper, params)
    assert y.shape == s.shape == (len(paper),)
    assert np.isfinite(y).all() and np.isfinite(s).all()
    # open clutch: exactly no torque
    open_ = paper["engine_clutch_state"] == 0
    assert np.all(y[open_] == 0) and np.all(s[open_] == 0)
    # C_i given is used
    r = kalman_estimate(paper, params, torque_constant=1.1, smooth=False)
    assert r.torque_constant == 1.1
    # 0.05 with the plant's exact clutch lock in the log (C_i 1.209); the TCU's flag says
    # locked from 23.44 s while the clutch slips again until 23.53 s (the motor's idle
    # speed control loads it before its capacity is up), so its window takes slipping
    # samples: C_i 1.183
    assert abs(kalman_estimate(paper, params, smooth=False).torque_constant - 1.25) < 0.08


def test_segments_restart(paper, params):
    """A gap restarts the filter: each segment equals the filter run on it alone."""
    n = len(paper)
    cut = 2500
    log = Log(paper.time, dict(paper.signals), dict(paper.units), paper.source,
              ((0, cut), (cut, n)), paper.meta)
    tu = KalmanTuning(engine_speed_std=0.06, motor_speed_std=0.035, wheel_speed_std=0.14)
    y = kalman_filter(log, params, torque_constant=1.25, tuning=tu)
    alone = kalman_filter(paper.slice(cut, n), params, torque_constant=1.25, tuning=tu)
    assert np.allclose(y[cut:], alone, atol=1e-9)


def _rms(est, ref, w):
    return float(np.sqrt(np.mean((est[w] - ref[w]) ** 2)))


@pytest.mark.parametrize("scenario", ["paper", "proving-ground"])
def test_beats_combined_on_truth(scenario, params):
    from clutchcal.estimators import run_estimators
    from clutchcal.metrics import evaluate

    log = simulate(scenario, seed=3)
    est = run_estimators(log, params)
    m = evaluate(log, est).rms_nm
    assert m["smoother"] < m["combined"] and m["smoother"] < m["forward"]
    assert m["kalman"] < m["combined"]


@pytest.mark.parametrize("transient_steps", [0, 1, 3])
def test_blocked_equals_modal(paper, params, transient_steps):
    """The blocked fast path (kalman_block) equals the modal runner, filter and smoother."""
    from clutchcal.estimators.kalman import (_Trace, filter_steady, filter_steady_modal,
                                             smoother_steady, smoother_steady_modal)
    md = prepare(paper, params)
    y0, X = filter_steady_modal(md, full=True, transient_steps=transient_steps)
    s0 = smoother_steady_modal(md, X)
    tr = _Trace()
    y1, _ = filter_steady(md, transient_steps=transient_steps, trace=tr, block=16)
    s1 = smoother_steady(md, tr, block=16)
    scale = np.abs(y0).max()
    assert np.abs(y1 - y0).max() < 1e-6 * scale
    assert np.abs(s1 - s0).max() < 1e-6 * scale


@pytest.mark.parametrize("drop", [(), ("input_shaft1_speed", "input_shaft2_speed"),
                                  ("engine_clutch_state",), ("brake_active", "gear")])
def test_mode_runs_equal_sample_modes(paper, params, drop):
    """The run-level mode keys equal the per-sample keys, run-length encoded."""
    from clutchcal.estimators import kalman_model as km
    log = Log(paper.time, {k: v for k, v in paper.signals.items() if k not in drop})
    n = len(log)
    for sl in (slice(None), slice(n // 3, n - 17)):
        keys = km.sample_modes(log, params, sl)
        e1, k1 = km._dense_runs(keys)
        e2, k2 = km.mode_runs(log, params, sl)
        assert np.array_equal(e1, e2) and np.array_equal(k1, k2)
        assert len(e1) > 3
    assert km.median_step(log.time) == float(np.median(np.diff(log.time)))
    t = np.cumsum(np.random.default_rng(3).uniform(0.5, 1.5, 5000))
    assert km.median_step(t) == float(np.median(np.diff(t)))


@pytest.mark.parametrize("nan_at", [None, 40, 95])
def test_zero_output_blocks(paper, params, nan_at):
    """Modes without a clutch-torque output (clutch open) skip the output products;
    the boundary states are those of the full products, and non-finite data still
    gives NaN outputs."""
    import dataclasses

    from clutchcal.estimators import kalman_block as kb
    from clutchcal.estimators.kalman import block_form, steady_gains
    md = prepare(paper, params)
    mo = next(m for m in md.modes if not np.any(m.h) and not np.any(m.d))
    bf = block_form(mo, 16)
    assert bf.Wfx is not None and bf.Wsx is not None
    full = dataclasses.replace(bf, Wfx=None, Wsx=None)
    rng = np.random.default_rng(5)
    n = 16 * 8 + 1
    chans = [rng.standard_normal(n) for _ in range(6)]
    if nan_at is not None:
        chans[4][nan_at] = np.nan
    u = np.vstack(chans[:3])[:, 1:]
    u = np.hstack([u, np.zeros((3, 1))])
    x0 = rng.standard_normal(N_STATE)
    g = steady_gains(mo)
    out = []
    for f in (bf, full):
        y = np.full(n, 7.0)
        Xb = kb.filter_blocks(f, chans, 1, 8, x0, y, u)
        ys = np.full(n, 7.0)
        v = kb.smoother_blocks(f, chans, 1, 8, Xb, g.J @ x0, ys, u)
        out.append((y, Xb, ys, v))
    for p, q in zip(*out):
        np.testing.assert_allclose(p, q, rtol=1e-12, atol=1e-9)
    if nan_at is not None:
        assert np.isnan(out[0][0][1:]).any()


@pytest.mark.parametrize("source", ["sim", "sample_log"])
def test_no_spike_at_shift_start(paper, params, source):
    """A DCT shift starts with the torque the motor was transmitting (T_c = T_s / R
    carried across the switch, kalman_model.build_mode), not 0: at every switch from
    coupled into a shift, the filter's one-sample jump exceeds the truth's own jump by
    less than 25 N m (was 70–145 N m, single-sample spikes of about −100 N m; now at
    most 15 N m), and the smoother's too."""
    from pathlib import Path

    from clutchcal.batch import read_input
    from clutchcal.estimators import kalman_model as km
    if source == "sim":
        log = paper
    else:
        log = read_input(Path(__file__).parent.parent / "sample_logs" / "paper.csv")
        log = log[0] if isinstance(log, tuple) else log
    md = prepare(log, params)
    e = md.meta["runs"]
    starts = [a for a in e[1:-1].tolist()
              if md.modes[md.mode[a]].key[2] == km.SHIFT
              and md.modes[md.mode[a - 1]].key[2] == km.COUPLED]
    assert len(starts) >= 3
    r = kalman_estimate(log, params)
    tr = log["clutch_torque_true"]
    for y in (r.clutch_torque, r.clutch_torque_smoothed):
        excess = [abs(y[a] - y[a - 1]) - abs(tr[a] - tr[a - 1]) for a in starts]
        assert max(excess) < 25.0, excess


def test_mode_change_on_the_last_sample():
    """A one-sample last run (e.g. a flag that changes on the last sample) neither
    breaks the smoother nor predicts twice in the filter: it equals the modal path."""
    import dataclasses

    from clutchcal.estimators.kalman import (_Trace, filter_steady, filter_steady_modal,
                                             smoother_steady)

    md = prepare(simulate("paper", seed=1), default_params())
    n = md.u.shape[0]
    mode = md.mode.copy()
    mode[-1] = (mode[-1] + 1) % len(md.modes)
    edges = np.r_[0, np.flatnonzero(np.diff(mode)) + 1, n]
    md2 = dataclasses.replace(md, mode=mode, meta={**md.meta, "runs": edges})
    y0, _ = filter_steady_modal(md2, full=True)
    tr = _Trace()
    y1, _ = filter_steady(md2, trace=tr)
    np.testing.assert_allclose(y1, y0, rtol=0, atol=1e-6 * np.abs(y0).max())
    ys = smoother_steady(md2, tr)
    assert np.all(np.isfinite(ys))
