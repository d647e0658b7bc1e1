"""Speed noise beyond the quantization (:mod:`clutchcal.estimators.speed_noise`)."""

from __future__ import annotations

import numpy as np
import pytest

from clutchcal.estimators.speed_noise import (noise_equivalent_quantum,
                                               per_revolution_std, white_noise_std)
from clutchcal.signals import quantization_step


def test_white_noise_beyond_quantization():
    """:func:`white_noise_std`: 0 on a purely quantized signal (where the spread of its
    second differences is not), the white noise's σ where there is some on top of the
    grid, and a tone ring's per-revolution error counted as noise."""
    rng = np.random.default_rng(3)
    t = np.arange(0, 60, 0.02)                      # updates every 20 ms
    speed = 40 + 10 * np.sin(2 * np.pi * t / 30)    # rad/s, a slow drive
    q = 0.03
    quantized = np.round(speed / q) * q
    step = quantization_step(np.diff(quantized)[np.diff(quantized) != 0])
    assert step == pytest.approx(q, rel=1e-6)
    # a staircase (a quantum held over many updates) gives 0, and so does a grid crossed
    # at every update (its error is not independent of the slope: 0.19 q before the floor)
    assert white_noise_std(np.round((40 + 0.2 * t) / q) * q, q) == 0.0
    assert white_noise_std(quantized, step) == 0.0
    noisy = np.round((speed + rng.normal(0, 0.05, t.size)) / q) * q
    assert white_noise_std(noisy, q) == pytest.approx(0.05, rel=0.15)
    ring = 1e-3 * speed * np.sin(np.cumsum(speed) * 0.02)   # 0.1 % at 1/rev
    # the quadratic over 7 updates follows part of a 6 Hz ring: a part of it counts
    assert 0.25 < white_noise_std(np.round((speed + ring) / q) * q, q) / (0.04 / np.sqrt(2)) < 1
    assert white_noise_std(quantized[:10], q) == 0.0        # too short to tell


def _ring_speed(amplitude, period=0.01, seed=5):
    """A wheel at 30-60 rad/s, relative per-revolution error ``amplitude`` (first and
    second harmonic), quantized at 0.01 rad/s, updates every ``period``."""
    rng = np.random.default_rng(seed)
    t = np.arange(0, 120, period)
    speed = 45 + 15 * np.sin(2 * np.pi * t / 40)
    theta = np.cumsum(speed) * period + rng.uniform(0, 2 * np.pi)
    ring = amplitude * speed * (np.sin(theta + 0.3) + 0.5 * np.sin(2 * theta + 1.1))
    return t, speed, np.round((speed + ring) / 0.01) * 0.01


@pytest.mark.parametrize("period", [0.01, 0.02])
def test_per_revolution_error_is_measured_at_the_rotation_harmonics(period):
    """The per-revolution σ against the one put in (relative 0.2 % at 1/rev and 0.1 % at
    2/rev on a 30-60 rad/s wheel: σ = 0.002 · 45 · sqrt((1 + 0.25) / 2) ≈ 0.071 rad/s
    at the median speed), 0 without one; the local fit (7 updates) sees only part of it
    at 10 ms updates (a 45 rad/s wheel turns at 7 Hz), which is why it is measured
    apart."""
    _, speed, x = _ring_speed(0.002, period)
    expected = 0.002 * 45 * np.sqrt(1.25 / 2)
    assert per_revolution_std(x, period, 0.01) == pytest.approx(expected, rel=0.15)
    _, _, clean = _ring_speed(0.0, period)
    assert per_revolution_std(clean, period, 0.01) == 0.0
    assert noise_equivalent_quantum(clean, period, 0.01) == pytest.approx(0.01)
    q = noise_equivalent_quantum(x, period, 0.01)
    assert q >= np.sqrt(0.01 ** 2 + 12 * (0.85 * expected) ** 2)
    if period == 0.01:
        assert white_noise_std(x, 0.01) < 0.5 * expected


def test_quadratic_weights_are_savitzky_golays():
    from scipy.signal import savgol_coeffs

    from clutchcal.estimators.speed_noise import _quadratic_smoothing

    for n in (5, 7, 11):
        np.testing.assert_allclose(_quadratic_smoothing(n), savgol_coeffs(n, 2), atol=1e-12)
