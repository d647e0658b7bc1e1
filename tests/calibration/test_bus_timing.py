"""Update periods from the bus's delivery instants, not from the raster's pattern.

A development-seed fleet vehicle (seed 7, never an evaluation seed) whose wheel speed
arrives with per-frame jitter: the raster's held-sample pattern has no common divisor
(intervals of 17-23 samples at 1 kHz), so the pattern-based rule reads one sample;
the delivery instants the simulated log carries give the bus period itself.
"""

from __future__ import annotations

import numpy as np
import pytest

from clutchcal.calibration.sensor_timing import update_grid, update_period
from clutchcal.estimators.kalman.sensors import measurement_samples, new_samples
from clutchcal.sim import simulate
from clutchcal.sim.fleet import EVALUATION_SEEDS, vehicle_drives
from clutchcal.sim.population import draw_vehicle

SEED = 7
assert SEED not in EVALUATION_SEEDS


@pytest.fixture(scope="module")
def jittered():
    """The first vehicle of seed 7 whose wheel speed has > 1 ms of jitter, 30 s of its
    first drive at 1 kHz."""
    for i in range(40):
        v = draw_vehicle(SEED, i)
        ws = v.sensors.sensors["wheel_speed"]
        if ws.jitter > 0.001 and ws.period >= 0.01:
            break
    sc = vehicle_drives(v, seed=SEED, index=i, drives=1, duration=30.0)[0]
    log = simulate(sc, seed=SEED * 100_000 + i * 100 + 1, rate=1000.0, truth=v.truth,
                   errors=v.errors, sensors=v.sensors, cache=False)
    return v, ws, log


def test_the_period_comes_from_the_delivery_instants(jittered):
    _, ws, log = jittered
    fit = update_period([log], "wheel_speed")
    assert fit.success, fit.message
    assert "bus delivery instants" in fit.computed_from
    assert abs(fit.value - ws.period) < 0.05 * ws.period, (fit.value, ws.period)
    k, _, _ = update_grid(log, "wheel_speed")
    assert k == round(ws.period / log.dt)


def test_without_the_instants_the_raster_pattern_is_all_there_is(jittered):
    """The same samples with the delivery instants dropped (a CSV of the same drive):
    the fallback reads the held pattern, which jitter leaves with no common period."""
    _, ws, log = jittered
    bare = type(log)(log.time, dict(log.signals), dict(log.units), log.source,
                     log.segments, dict(log.meta))
    assert bare.fresh("wheel_speed") is None
    np.testing.assert_array_equal(measurement_samples(bare, "wheel_speed"),
                                  new_samples(bare["wheel_speed"]) | _starts(bare))
    # every bus delivery is one measurement, and only deliveries are
    assert measurement_samples(log, "wheel_speed").sum() == pytest.approx(
        30.0 / ws.period, rel=0.05)


def _starts(log):
    s = np.zeros(len(log), dtype=bool)
    s[[a for a, _ in log.segments]] = True
    return s


def test_held_free_puts_each_value_at_its_delivery_instant():
    """A ramp sampled by a sender every 20 ms, delivered with jitter between the samples
    of a 100 Hz raster: between the delivery instants ``held_free`` gives the ramp as
    delivered, exactly (it is linear); the raster grid puts each value at the first
    sample that shows it, up to 10 ms late (5 ms on average), which a latency fit
    reads as latency."""
    from clutchcal.calibration.sensor_timing import delivery_grid, held_free
    from clutchcal.signals import Log

    rng = np.random.default_rng(5)
    t = np.arange(0.0, 4.0, 0.01)
    sent = np.arange(0.0, 4.0, 0.02)
    arrive = sent + 0.0031 + rng.uniform(0.0, 0.004, sent.size)   # 3.1-7.1 ms late
    slope = 2.0
    j = np.searchsorted(arrive, t + 1e-12, side="right") - 1
    x = np.where(j >= 0, slope * sent[np.clip(j, 0, None)], 0.0)
    log = Log(t, {"wheel_speed": x}, {"wheel_speed": "rad/s"}, updates={"wheel_speed":
                                                                        arrive})
    grid = delivery_grid(log, "wheel_speed")
    assert grid[2] is not None
    inner = slice(10, t.size - 10)
    exact = slope * np.interp(t, arrive, sent)          # the ramp as delivered
    got = held_free(t, x, 0, t.size, grid)
    np.testing.assert_allclose(got[inner], exact[inner], atol=1e-9)
    # the raster grid alone: late by the raster's rounding, on average half a sample
    raster = held_free(t, x, 0, t.size, grid[:2])
    lag = np.mean(exact[inner] - raster[inner]) / slope
    assert 0.002 < lag < 0.01, lag
