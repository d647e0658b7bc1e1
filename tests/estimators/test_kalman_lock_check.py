"""The locked mode's speed-consistency test (issue 19 item 7, DCT shifts where the
engine clutch slips while its flag says locked): a locked clutch whose two speed
reports differ only by their latencies and holds stays locked, a slip shorter than
``[modes] min_lock_time`` is slipping at once, and the engine speed's lag behind the
motor speed comes from the log."""

import numpy as np

from clutchcal.estimators.kalman.modes import speed_lag, speeds_inconsistent

T = np.arange(0, 2.0, 0.001)
TOL = 4.2            # [modes] lock_speed_tolerance, 40 rpm


def _held(x, period, latency, phase=0.0):
    """A bus report of x(T): sampled every ``period`` from ``phase`` on, ``latency``
    late, held."""
    ts = np.floor((T - latency - phase) / period) * period + phase
    return np.interp(ts, T, x)


def _speed():
    """Two upshifts' inertia phases (90 rad/s in 0.15 s) and a tip-in."""
    return (300.0 - 600.0 * np.clip(T - 0.3, 0, 0.15) - 600.0 * np.clip(T - 1.2, 0, 0.15)
            + 200.0 * np.clip(T - 0.7, 0, 0.3))


def test_latency_and_hold_alone_are_not_slip():
    w = _speed()
    we = _held(w, 0.01, 0.012)                     # engine 12 ms late
    wm = _held(w, 0.01, 0.002, 0.005)              # motor 2 ms late, other phase
    assert np.max(np.abs(we - wm)) > 2 * TOL       # a plain threshold says slip
    lag = speed_lag(T, we, wm, np.ones(T.size, bool))
    assert 0.005 < lag < 0.015                     # 10 ms, within the phase's half period
    assert not speeds_inconsistent(T, we, wm, 0.01, TOL, lag).any()


def test_short_slip_is_found_at_once():
    wm = _speed()
    slip = np.where((T >= 0.40) & (T < 0.47), 15.0, 0.0)   # 70 ms at 15 rad/s
    we_, wm_ = _held(wm + slip, 0.01, 0.012), _held(wm, 0.01, 0.002, 0.005)
    lag = speed_lag(T, we_, wm_, np.abs(we_ - wm_) < 2 * TOL)
    out = speeds_inconsistent(T, we_, wm_, 0.01, TOL, lag)
    on = np.flatnonzero(out)
    assert on.size and 0.40 <= T[on[0]] <= 0.43 and 0.47 <= T[on[-1]] <= 0.50
    assert not out[(T < 0.38) | (T > 0.52)].any()


def test_nan_speeds_are_no_slip_and_no_lag():
    we = np.full(T.size, 100.0)
    wm = np.full(T.size, np.nan)
    assert not speeds_inconsistent(T, we, wm, 0.01, TOL).any()
    assert speed_lag(T, we, wm, np.ones(T.size, bool)) == 0.0


def test_short_lock_between_slips_is_slip():
    from clutchcal.estimators.kalman.modes import fill_short_locks
    from clutchcal.signals import CLUTCH_LOCKED as L, CLUTCH_SLIPPING as S

    t = np.arange(12) * 0.01
    st = np.array([S, S, L, L, S, S, L, L, L, L, L, L])
    out = fill_short_locks(st, t, 0.1)
    assert (out[:6] == S).all() and (out[6:] == L).all()     # the trailing lock stays
    long = np.array([S] + [L] * 10 + [S])
    assert (fill_short_locks(long, t, 0.1)[1:11] == L).all()  # 100 ms: a real lock


def test_engine_speed_delay_is_aligned_away():
    """The engine speed made 30 ms later than the simulator's (8 ms behind the motor
    speed's 2 ms): the filter that aligns the identified lag away is closer to the
    truth than the one that does not, and it finds the lag."""
    import dataclasses

    from clutchcal.estimators.kalman.filtering import kalman_filter
    from clutchcal.estimators.kalman.modes import mode_signals
    from clutchcal.evaluation.metrics import default_window
    from clutchcal.params import default_params
    from clutchcal.signals import CLUTCH_LOCKED, Log
    from clutchcal.sim import simulate

    log = simulate("paper", seed=3)
    params = default_params()
    k = 3                                            # 30 ms at 100 Hz
    sig = dict(log.signals)
    we = log["engine_speed"]
    sig["engine_speed"] = np.r_[np.full(k, we[0]), we[:-k]]
    late = Log(log.time, sig, dict(log.units), log.source, log.segments, log.meta)
    locked = mode_signals(late, params)[0] == CLUTCH_LOCKED
    lag = speed_lag(late.time, late["engine_speed"], late["motor_speed"], locked)
    assert 0.030 < lag < 0.045                       # 30 + the simulator's 6 ms
    w, _ = default_window(late)
    ref = late["clutch_torque_true"]
    rms = {}
    for on in (0.0, 1.0):
        p = dataclasses.replace(params, kalman=params.kalman.replace(engine_delay_align=on))
        y = kalman_filter(late, p, torque_constant=1.25)
        rms[on] = float(np.sqrt(np.mean((y[w] - ref[w]) ** 2)))
    assert rms[1.0] < 0.9 * rms[0.0], rms
