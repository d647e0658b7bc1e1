"""Driveline Kalman filter and RTS smoother (clutchcal.estimators.kalman.filtering).

- the per-sample numpy reference equals filterpy's KalmanFilter and rts_smoother
  (1e-9) when every sample is a measurement;
- the compiled fast path equals the reference, filter and smoother, with held samples,
  mode switches and NIS rejections (1e-6 N m), and over a whole drive (RMS);
- raster-free: the same drive at 50 Hz to 1 kHz, on the built-in vehicle and on a
  heavier one on softer shafts, and a log upsampled by linear interpolation, give
  RMS errors within ±10 % of the 100 Hz figure;
- robust: a wheel that spins without a TCS flag fails the NIS gate and leaves the
  estimate where it was; a diverging estimate falls back to the forward one, bounded,
  and says so;
- the model takes its vehicle and sensor numbers from the parameter file.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from golden import golden
from filterpy.kalman import KalmanFilter
from filterpy.kalman import rts_smoother as fp_rts

from clutchcal.estimators.kalman import filtering as K
from clutchcal.estimators.kalman.filtering import (clutch_output, filter_exact, filter_fast,
                                         kalman_estimate, kalman_filter, rts_smoother,
                                         smoother_exact, smoother_fast)
from clutchcal.estimators.kalman.model import N_STATE, prepare
from clutchcal.estimators.kalman.sensors import new_samples, update_period
from clutchcal.errors import ParameterError
from clutchcal.params import default_params, params_from_dict
from clutchcal.signals import Log
from clutchcal.sim import simulate, simulate_trace
from clutchcal.sim.scenarios import get_scenario
from clutchcal.sim.sensors import sense, to_log
from clutchcal.sim.truth import MODEL_ERRORS, TRUE_VEHICLE, SensorSet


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
    """Every sample a measurement and no gate: the reference is filterpy's filter."""
    log = paper.slice(start, start + 400)
    md = dataclasses.replace(prepare(log, params, torque_constant=1.25), mask=None)
    assert np.count_nonzero(np.diff(md.mode)) >= 2
    xf, Pf, Pp, acc = filter_exact(md)
    assert acc.all()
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
    xs, Ps = smoother_exact(md, xf, Pf, Pp)
    assert _close(xs, sx + xu) < 1e-9
    assert _close(Ps, sP) < 1e-8      # (covariances: rounding of tiny entries)


def _spiked(log: Log, at: int, width: int, size: float) -> Log:
    """The log with the wheel speed ``size`` rad/s high over ``width`` samples (a spin
    with no TCS flag), without ``vehicle_speed`` (so that only the NIS gate, not the
    wheel-slip test of the degraded condition, can see a small spike)."""
    sig = {k: v for k, v in log.signals.items() if k != "vehicle_speed"}
    w = sig["wheel_speed"].copy()
    w[at:at + width] += size
    sig["wheel_speed"] = w
    return Log(log.time, sig, dict(log.units), log.source, log.segments, log.meta)


@pytest.mark.parametrize("rate,start,length,spike", [
    (100, 200, 600, False), (100, 2200, 900, True), (1000, 22000, 6000, False),
    (1000, 2000, 5000, True), (50, 1000, 800, True)])
def test_fast_equals_reference(params, rate, start, length, spike):
    """The compiled kernels (lazy covariance, covariance reuse, Bryson–Frazier
    smoother) equal the per-sample numpy filter and RTS smoother: held samples
    (1 kHz: engine and motor speed new every 10th sample, wheel speed every 20th), mode
    switches and wheel speeds rejected by the NIS gate. Measured: filter within
    1e-9 N m, smoother within 1e-7 N m (1.1e-5 N m at 50 Hz with degraded shift modes,
    whose free transmission torque conditions the backward pass worse); bound 1e-5 N m
    on the filter, 3e-5 N m on the smoother (a gain one part in 10⁶ off breaks it)."""
    log = simulate("paper", seed=1, rate=rate).slice(start, start + length)
    if spike:
        log = _spiked(log, length // 2, max(2, length // 20), 0.5)
    md = prepare(log, params, torque_constant=1.25)
    assert np.count_nonzero(np.diff(md.mode)) >= 1
    gate = params.kalman.nis_gate
    xf, Pf, Pp, acc = filter_exact(md, gate=gate)
    xs, _ = smoother_exact(md, xf, Pf, Pp)
    yf, X, trace = filter_fast(md, gate=gate, keep_states=True)
    ys = smoother_fast(md, trace)
    if spike:
        assert trace[3].rejected > 0
    assert np.array_equal(trace[3].accepted, acc)
    assert np.abs(yf - clutch_output(md, xf)).max() < 1e-5
    assert np.abs(ys - clutch_output(md, xs)).max() < 3e-5
    assert _close(X, xf) < 1e-8
    # without the states the filter jumps over held samples (F^g, Σ F^j G)
    yf2, _, trace2 = filter_fast(md, gate=gate)
    ys2 = smoother_fast(md, trace2)
    assert np.array_equal(trace2[3].accepted, acc)
    assert np.abs(yf2 - clutch_output(md, xf)).max() < 1e-5
    assert np.abs(ys2 - clutch_output(md, xs)).max() < 1e-5


def test_fast_close_to_exact_over_a_drive(paper, params):
    """Over the whole paper drive (some 50 mode switches) the fast path with its
    covariance reuse stays within 1e-6 N m of the exact per-sample filter and smoother
    at every sample (measured: 5e-8 / 6e-8 N m; the filter's own error is ~10 N m).
    The smoother's old open-loop Bryson–Frazier forward pass drifted away from the RTS
    reference as the log went on: 5e-6 N m here, 2e-4 on the proving ground and up to
    683 N m through a shift on a fleet vehicle (dev seed 7, v006); anchored to the
    filter's covariance at its updates it stays at rounding (1e-6 N m there)."""
    ex = kalman_estimate(paper, params, method="exact")
    fa = kalman_estimate(paper, params)
    assert ex.switches > 30     # 39 with the TCU's engine-clutch flag, speed-checked
    for a, b in ((fa.clutch_torque, ex.clutch_torque),
                 (fa.clutch_torque_smoothed, ex.clutch_torque_smoothed)):
        assert np.abs(a - b).max() < 1e-6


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
    r = kalman_estimate(paper, params)
    # per estimate, the look-ahead of the engine-speed alignment (10 ms on this drive),
    # the bands
    assert len(r.notes) == 4 and "engine side alone" in r.notes[0]
    assert "t + 10 ms, a fixed lag" in r.notes[2] and r.look_ahead == pytest.approx(0.01)
    assert "±2σ bands" in r.notes[3]
    assert 0.05 < r.engine_only.mean() < 0.95
    # the forward estimate stands in only where the clutch's capacity bound is left:
    # 10 / 8 samples (0.2 %) at the first engine start and a lock-up of the paper drive
    for k in ("kalman", "smoother"):
        assert 0 < r.fallback[k].sum() <= 12
    assert "beyond the clutch's capacity on 0.2 %" in r.notes[0]
    loose = kalman_estimate(paper, params.__class__(**{
        **params.__dict__, "kalman": params.kalman.replace(capacity_factor=0.0)}))
    assert not loose.fallback["kalman"].any() and not loose.fallback["smoother"].any()


def test_segments_restart(paper, params):
    """A gap restarts the filter: each segment equals the filter run on it alone (the
    filter's own recursion: without the forward observer's slow part while locked,
    whose C_i law of eq. 27 carries across gaps)."""
    n = len(paper)
    cut = 2500
    log = Log(paper.time, dict(paper.signals), dict(paper.units), paper.source,
              ((0, cut), (cut, n)), paper.meta)
    tu = params.kalman.replace(engine_speed_std=0.06, motor_speed_std=0.035,
                               wheel_speed_std=0.14, locked_crossover_time=0.0)
    y = kalman_filter(log, params, torque_constant=1.25, tuning=tu)
    alone = kalman_filter(paper.slice(cut, n), params, torque_constant=1.25, tuning=tu)
    assert np.allclose(y[cut:], alone, atol=1e-9)


@pytest.mark.parametrize("scenario", ["paper", "proving-ground"])
def test_beats_combined_on_truth(scenario, params):
    from clutchcal.estimators.run import run_estimators
    from clutchcal.evaluation.metrics import evaluate

    log = simulate(scenario, seed=3)
    est = run_estimators(log, params)
    m = evaluate(log, est).rms_nm
    assert m["smoother"] < m["combined"] and m["smoother"] < m["forward"]
    assert m["kalman"] < m["combined"]
    assert any("engine side alone" in nt for nt in est.notes)


# -- raster-free ------------------------------------------------------------------

PLANTS = {
    "built-in": (TRUE_VEHICLE, MODEL_ERRORS),
    "heavy, soft shafts": (dataclasses.replace(TRUE_VEHICLE, mass=2300.0,
                                               shaft_stiffness=7000.0, shaft_damping=150.0),
                           dataclasses.replace(MODEL_ERRORS, engine_torque_scale=0.9)),
}
RATES = (50.0, 100.0, 200.0, 500.0, 1000.0)


def _rms_at(log: Log, est: np.ndarray, step: float = 0.02) -> float:
    """RMS against the truth at the instants every ``step`` [s] that every raster has."""
    k = max(1, int(round(step / log.dt)))
    ref = log["clutch_torque_true"][::k]
    return float(np.sqrt(np.mean((est[::k] - ref) ** 2)))


@pytest.mark.parametrize("plant", list(PLANTS))
def test_raster_free(params, plant):
    """The same drive logged at 50, 100, 200, 500 and 1000 Hz: filter and smoother RMS
    within ±10 % of the 100 Hz figure (the figures are on docs/results/accuracy.md).
    The 50 Hz log drops every other bus value of the 100 Hz speeds and torques, so it
    is held to ±20 %."""
    truth, errors = PLANTS[plant]
    trace = simulate_trace(get_scenario("paper"), truth=truth, errors=errors)
    out = {}
    for r in RATES:
        sig = sense(trace, truth, errors, SensorSet(), r, np.random.default_rng(1))
        log = to_log(sig, source=f"{plant} at {r:g} Hz", meta={})
        res = kalman_estimate(log, params)
        out[r] = (_rms_at(log, res.clutch_torque), _rms_at(log, res.clutch_torque_smoothed))
    base = out[100.0]
    for r, v in out.items():
        band = 0.2 if r == 50.0 else 0.1
        for got, ref in zip(v, base):
            assert abs(got / ref - 1) <= band, (r, out)


def test_upsampled_log_not_more_informative(params, tmp_path):
    """A 100 Hz log resampled to 1 kHz (``--rate``: linear interpolation) measures as
    often as the 100 Hz log and gives the same RMS within 10 % (a filter that took every
    raster sample as a measurement would count each bus value ten times)."""
    from pathlib import Path

    from clutchcal.batch import read_input
    path = Path(__file__).resolve().parents[2] / "sample_logs" / "paper.csv"
    if not path.exists():
        pytest.skip("sample_logs/paper.csv absent")
    got = []
    for rate in (None, 1000.0):
        log = read_input(path, rate=rate)
        log = log[0] if isinstance(log, tuple) else log
        new = new_samples(log["wheel_speed"])
        got.append((new.sum() / (log.time[-1] - log.time[0]), log))
    (n100, l100), (n1k, l1k) = got
    assert abs(n1k / n100 - 1) < 0.05
    r100 = _rms_at(l100, kalman_estimate(l100, params).clutch_torque)
    r1k = _rms_at(l1k, kalman_estimate(l1k, params).clutch_torque)
    assert abs(r1k / r100 - 1) < 0.1, (r100, r1k)


def test_new_samples():
    """Held and interpolated samples are not measurements; a constant signal is
    measured once per update period."""
    rng = np.random.default_rng(4)
    bus = np.round(np.cumsum(rng.standard_normal(200)) * 3) / 3     # one per 10 ms
    held = np.repeat(bus, 10)                                        # 1 kHz, held
    new = new_samples(held)
    changed = np.r_[True, bus[1:] != bus[:-1]]
    # every bus value: the changed ones, and a repeat on schedule is a measurement too
    assert np.array_equal(np.flatnonzero(new), np.arange(0, 2000, 10))
    assert update_period(new) == 10
    # a log with every other sample held (a 50 Hz signal on a 100 Hz raster)
    h2 = np.repeat(np.cumsum(rng.standard_normal(300)) + 100.0, 2)
    assert np.array_equal(np.flatnonzero(new_samples(h2)), np.arange(0, 600, 2))
    t = np.arange(200) * 0.01
    grid = np.arange(1991) * 0.001
    interp = np.interp(grid, t, bus)                                 # upsampled
    ni = new_samples(interp)
    assert set(np.flatnonzero(ni)) <= set(range(0, 1991, 10))
    assert abs(int(ni.sum()) - int(new.sum())) <= 2     # as many as the held log has
    flat = np.r_[np.repeat(bus[:20], 10), np.full(500, bus[19]), np.repeat(bus[20:40], 10)]
    nf = new_samples(flat)
    assert 45 <= nf[200:700].sum() <= 51          # once per period while constant
    full = rng.standard_normal(300)
    assert new_samples(full).all()


# -- robust ----------------------------------------------------------------------

def test_nis_gate_rejects_wheel_spin(params):
    """A wheel spinning 4 rad/s above the car for 0.6 s, no TCS flag: the gate rejects
    those wheel speeds and the estimate stays within a few N m of the clean one;
    without the gate it is pulled away by far more."""
    log = simulate("paper", seed=1, rate=100)
    a = 1000                                  # locked, in gear, cruising (832-1404)
    bad = _spiked(log, a, 60, 4.0)
    clean = kalman_estimate(log, params)
    gated = kalman_estimate(bad, params)
    ungated = kalman_estimate(bad, dataclasses.replace(
        params, kalman=params.kalman.replace(nis_gate=0.0)))
    w = slice(a - 10, a + 100)
    d_g = np.abs(gated.clutch_torque[w] - clean.clutch_torque[w]).max()
    d_u = np.abs(ungated.clutch_torque[w] - clean.clutch_torque[w]).max()
    # the spiked span's wheel-speed measurements (with the delay a pure delay,
    # [kalman] wheel_delay_clone = 1, one clone carries one at a time: every other one
    # of this 20 ms bus 30 ms late), nearly all rejected
    spiked = int(np.count_nonzero((prepare(bad, params).mask[a:a + 60] >> 2) & 1))
    assert spiked >= 12
    assert gated.wheel_rejected >= 0.8 * spiked > ungated.wheel_rejected
    assert d_g < 0.25 * d_u, (d_g, d_u)
    assert gated.engine_only[a + 10:a + 60].all()


def test_divergence_falls_back_bounded(params):
    """A wheel speed gone wild (a sensor fault, gate off) drives the estimate far past
    what engine and motor can give: there the forward estimate stands in, the result
    is bounded and the note says where."""
    log = simulate("paper", seed=1, rate=100)
    bad = _spiked(log, 1000, 300, 400.0)
    # a fault neither the wheel-slip test of the degraded condition (off here) nor the
    # NIS gate (off) sees; without them the wheel side is cut and nothing diverges
    # (the locked engine-side slow part off: the comparison below is of the fallback)
    p = dataclasses.replace(params, kalman=params.kalman.replace(nis_gate=0.0,
                                                                 locked_crossover_time=0.0),
                            modes=dataclasses.replace(params.modes, wheel_slip_ratio=1e9,
                                                      max_road_acceleration=1e9))
    raw = kalman_estimate(bad, dataclasses.replace(
        p, kalman=p.kalman.replace(divergence_factor=1e9, capacity_factor=0.0)))
    bound = K._torque_bound(bad, raw.torque_constant, p.kalman.divergence_factor,
                              p.kalman.divergence_margin)
    assert np.abs(raw.clutch_torque_smoothed).max() > bound
    res = kalman_estimate(bad, p)
    for name, y in (("kalman", res.clutch_torque), ("smoother", res.clutch_torque_smoothed)):
        assert np.abs(y).max() <= bound
    assert res.fallback["smoother"].any()
    assert "forward estimate on 0.0 %" not in res.notes[1]
    # where it did not diverge, the estimate is its own
    keep = ~res.fallback["smoother"]
    guarded = kalman_estimate(bad, dataclasses.replace(
        params, kalman=params.kalman.replace(nis_gate=0.0)))
    assert np.abs(guarded.clutch_torque_smoothed).max() < 0.6 * bound
    assert np.array_equal(res.clutch_torque_smoothed[keep], raw.clutch_torque_smoothed[keep])
    # with it on, the slow part is taken from the bounded estimate: still bounded
    on = kalman_estimate(bad, dataclasses.replace(p, kalman=p.kalman.replace(
        locked_crossover_time=params.kalman.locked_crossover_time)))
    for y in (on.clutch_torque, on.clutch_torque_smoothed):
        assert np.abs(y).max() <= bound


# -- the parameter file --------------------------------------------------------------

def test_model_numbers_from_the_parameter_file(params):
    """Shaft stiffness and damping come from [driveline], the wheel-speed lag from the
    [observer] sensor keys, the noise model from [kalman]; unknown or non-physical
    [kalman] keys are errors naming the key."""
    from clutchcal.estimators.kalman.model import ITH, IWS, IWW, build_mode
    key, sig = (0, 3, 1, 0), np.array([0.2, 0.05, 0.07])
    m0 = build_mode(key, params, params.kalman, 0.01, sig)
    soft = dataclasses.replace(params, driveline=dataclasses.replace(
        params.driveline, shaft_stiffness=5000.0))
    m1 = build_mode(key, soft, params.kalman, 0.01, sig)
    assert not np.allclose(m0.F[IWW, ITH], m1.F[IWW, ITH])
    lag = params.kalman.wheel_lag(params.observer)
    assert lag == pytest.approx(params.observer.wheel_speed_latency
                                + 0.5 * params.observer.wheel_speed_period)
    assert m0.F[IWS, IWS] == pytest.approx(np.exp(-0.01 / lag), rel=1e-9)
    d = default_params().to_dict()
    d["kalman"] = {"nis_gate": 4.0, "road_load_std": 120.0}
    p = params_from_dict(d)
    assert p.kalman.nis_gate == 4.0 and p.kalman.road_load_std == 120.0
    for bad, what in (({"wheel_lag": 0.02}, "wheel_lag"), ({"road_load_std": -1.0},
                                                            "road_load_std")):
        d["kalman"] = bad
        with pytest.raises(ParameterError, match=what):
            params_from_dict(d)


# -- modes ---------------------------------------------------------------------------

@pytest.mark.parametrize("drop", [(), ("input_shaft1_speed", "input_shaft2_speed"),
                                  ("engine_clutch_state",), ("brake_active", "gear")])
def test_mode_runs_equal_sample_modes(paper, params, drop):
    """The run-level mode keys equal the per-sample keys, run-length encoded."""
    from clutchcal.estimators.kalman import modes as km
    log = Log(paper.time, {k: v for k, v in paper.signals.items() if k not in drop})
    n = len(log)
    for sl in (slice(None), slice(n // 3, n - 17)):
        keys = km.sample_modes(log, params, sl)
        e1, k1 = km.dense_runs(keys)
        e2, k2 = km.mode_runs(log, params, sl)
        assert np.array_equal(e1, e2) and np.array_equal(k1, k2)
        assert len(e1) > 3
    assert km.median_step(log.time) == float(np.median(np.diff(log.time)))
    t = np.cumsum(np.random.default_rng(3).uniform(0.5, 1.5, 5000))
    assert km.median_step(t) == float(np.median(np.diff(t)))


@pytest.mark.parametrize("source", ["sim", "sample_log"])
def test_no_spike_at_shift_start(paper, params, source):
    """A DCT shift starts with the torque the motor was transmitting (T_c = T_s / R
    carried across the switch, kalman_model.build_mode), not 0: at every switch from
    coupled into a shift, the filter's one-sample jump exceeds the truth's own jump by
    less than 25 N m (was 70–145 N m, single-sample spikes of about −100 N m), and the
    smoother's too."""
    from pathlib import Path

    from clutchcal.batch import read_input
    from clutchcal.estimators.kalman import modes as km
    if source == "sim":
        log = paper
    else:
        log = read_input(Path(__file__).resolve().parents[2] / "sample_logs" / "paper.csv")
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
        assert max(excess) < golden("estimators.kalman_shifts", "step_excess_max_nm"), excess


def test_mode_change_on_the_last_sample(params):
    """A one-sample last run (a flag that changes on the last sample) breaks neither
    path: the fast filter and smoother equal the reference."""
    md = prepare(simulate("paper", seed=1).slice(0, 800), params)
    n = md.u.shape[0]
    mode = md.mode.copy()
    mode[-1] = (mode[-1] + 1) % len(md.modes)
    edges = np.r_[0, np.flatnonzero(np.diff(mode)) + 1, n]
    md2 = dataclasses.replace(md, mode=mode, meta={**md.meta, "runs": edges})
    xf, Pf, Pp, _ = filter_exact(md2, gate=9.0)
    xs, _ = smoother_exact(md2, xf, Pf, Pp)
    yf, _, tr = filter_fast(md2, gate=9.0)
    ys = smoother_fast(md2, tr)
    assert np.abs(yf - clutch_output(md2, xf)).max() < 1e-5
    assert np.abs(ys - clutch_output(md2, xs)).max() < 1e-5


@pytest.mark.parametrize("torque_constant", [None, 1.0, 1.2])
def test_every_row_is_the_same_whatever_only_asks_for(paper, params, torque_constant):
    """Each estimator's column is bit-identical alone and in the full run, with and
    without a calibration's C_i (the Kalman rows' fallback and locked slow part are the
    forward row computed with the same C_i, not a forward run of their own)."""
    from clutchcal.calibration.file import Calibration
    from clutchcal.estimators.run import ESTIMATORS, run_estimators

    cal = None if torque_constant is None else Calibration(torque_constant=torque_constant)
    full = run_estimators(paper, params, calibration=cal)
    rows = [*ESTIMATORS, "kalman", "smoother"]
    assert set(rows) <= set(full.columns)
    for name in rows:
        alone = run_estimators(paper, params, calibration=cal, only=(name,))
        assert set(alone.columns) - {"torque_constant", "clutch_torque_true"} == {name}
        np.testing.assert_array_equal(alone.columns[name], full.columns[name], err_msg=name)
