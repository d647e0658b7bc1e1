"""The wheel speed's delay as a pure delay (``[kalman] wheel_delay_clone = 1``, issue 19
item 3): a cloned wheel-speed state captured at each measurement's instant (stochastic
cloning), the capture a one-step mode of its own, so the kernels keep their 9 states.

- :func:`delay_captures` keeps the measurements one clone can carry;
- the clone is the wheel speed at the capture instant (the exact filter's states);
- the fast kernels equal the per-sample reference with clones;
- on a vehicle whose wheel speed arrives 40 ms late every 50 ms the estimate is as
  good as the lag model's (measured: kalman 8.62 -> 8.60, smoother 7.59 -> 7.62 N m at
  100 Hz; 9.44 -> 9.45, 8.73 -> 8.74 at 1 kHz): no gain, because the wheel speed is
  weighted low (NIS 0.02 there) and its phase hardly reaches the clutch torque. A
  measured null result, kept as a bound against a regression.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from clutchcal.estimators.kalman.filtering import filter_exact, filter_fast
from clutchcal.estimators.kalman.model import IWS, IWW, delay_captures, prepare
from clutchcal.estimators.run import run_estimators
from clutchcal.evaluation.metrics import default_window
from clutchcal.params import default_params
from clutchcal.sim import TRUE_VEHICLE, simulate
from clutchcal.sim.truth import SensorSet


def _clone(params, on=1.0):
    return dataclasses.replace(params, kalman=params.kalman.replace(wheel_delay_clone=on))


@pytest.fixture(scope="module")
def late_log():
    """The paper drive with the wheel speed sampled every 50 ms and 40 ms late."""
    base = SensorSet.for_vehicle(TRUE_VEHICLE)
    ws = dataclasses.replace(base.sensors["wheel_speed"], latency=0.04, period=0.05, gate=0.0)
    return simulate("paper", seed=1, sensors=SensorSet.for_vehicle(TRUE_VEHICLE,
                                                                   wheel_speed=ws))


@pytest.fixture(scope="module")
def late_params():
    return default_params().with_observer(wheel_speed_latency=0.04, wheel_speed_period=0.0)


def test_delay_captures():
    new = np.zeros(30, bool)
    new[[0, 5, 10, 15, 20]] = True
    used, step = delay_captures(new, 3)
    assert np.flatnonzero(used).tolist() == [5, 10, 15, 20]
    assert np.flatnonzero(step).tolist() == [1, 6, 11, 16]       # steps into 2, 7, ...
    used, step = delay_captures(new, 7)           # beyond the period: every other one
    assert np.flatnonzero(used).tolist() == [10, 20]
    assert np.flatnonzero(step).tolist() == [2, 12]


def test_clone_is_the_wheel_speed_at_capture(late_log, late_params):
    log = late_log.slice(1000, 1600)
    md = prepare(log, _clone(late_params), torque_constant=1.25)
    cap = np.array([mo.key[4] for mo in md.modes])[md.mode].astype(bool)
    assert cap.sum() > 50
    xf, _, Pp, _ = filter_exact(md)
    c = np.flatnonzero(cap) + 1                      # the captured samples
    c = c[c < xf.shape[0]]
    # the predicted clone equals the predicted wheel speed at capture (their variances
    # too, but for the clone's 1e-3 rad/s regularisation)
    assert np.allclose(Pp[c, IWS, IWS], Pp[c, IWW, IWW] + 1e-6, rtol=1e-9, atol=1e-12)
    assert np.abs(xf[c, IWS] - xf[c, IWW]).max() < 1e-2
    # and is held until the measurement arrives (between captures it moves only by
    # the updates of the engine and motor speeds through its correlation)
    wheel = (md.mask >> 2) & 1
    assert wheel[1:].sum() <= cap.sum() + 1
    # the fast kernels follow the reference with the clones
    v = np.empty(md.u.shape[0])
    _, X, _ = filter_fast(md, keep_states=True, var_out=v)
    assert np.abs(X - xf).max() < 1e-6 * max(1.0, np.abs(xf).max())


def test_pure_delay_no_worse_than_the_lag(late_log, late_params):
    w, _ = default_window(late_log)
    rms = {}
    for on in (0.0, 1.0):
        est = run_estimators(late_log, _clone(late_params, on),
                             only=["forward", "kalman", "smoother"])
        rms[on] = {k: float(np.sqrt(np.mean((est.columns[k][w] - est.reference[w]) ** 2)))
                   for k in ("kalman", "smoother")}
    for k in ("kalman", "smoother"):
        assert rms[1.0][k] <= 1.02 * rms[0.0][k], (k, rms)
