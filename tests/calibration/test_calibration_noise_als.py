"""Autocovariance least squares (clutchcal.calibration.noise_als) on a simulated
linear-Gaussian system with known Q and R: recovered within its standard errors."""

import numpy as np
import pytest

from clutchcal.calibration.noise_als import (
    AlsSystem,
    InnovationBlock,
    als_solve,
    autocovariance_model,
    steady_gain,
)

# a two-state system (a speed driven by a Gauss-Markov torque, as the driveline's
# engine-torque error state) and two measurements (the speed, and the sum)
A = np.array([[1.0, 0.01], [0.0, 0.97]])
C = np.array([[1.0, 0.0], [1.0, 0.5]])
Q_TRUE = (0.02 ** 2, 0.3 ** 2)
R_TRUE = (0.05 ** 2, 0.2 ** 2)


def _bases():
    Qs = np.zeros((4, 2, 2))
    Rs = np.zeros((4, 2, 2))
    Qs[0, 0, 0] = Qs[1, 1, 1] = 1.0
    Rs[2, 0, 0] = Rs[3, 1, 1] = 1.0
    return Qs, Rs


def _simulate(n, seed, L):
    rng = np.random.default_rng(seed)
    w = rng.standard_normal((n, 2)) * np.sqrt(Q_TRUE)
    v = rng.standard_normal((n, 2)) * np.sqrt(R_TRUE)
    x = np.zeros(2)
    xh = np.zeros(2)
    e = np.empty((n, 2))
    for k in range(n):
        y = C @ x + v[k]
        e[k] = y - C @ xh
        xh = A @ (xh + L @ e[k])
        x = A @ x + w[k]
    return e


def test_autocovariance_model_matches_simulation():
    """The model's C_0, C_1 are those of a long simulated innovation sequence."""
    L = steady_gain(A, C, np.diag([1e-3, 1e-2]), np.diag([1e-2, 1e-2]))   # a wrong prior
    Cm = autocovariance_model(A, C, L, np.diag(Q_TRUE), np.diag(R_TRUE), 3)
    e = _simulate(200_000, 7, L)[1000:]
    c0 = e.T @ e / len(e)
    c1 = e[1:].T @ e[:-1] / (len(e) - 1)
    # within 4 sampling σ: σ(ĉ_ab) ≈ √(c_aa c_bb / n) (a white sequence's)
    tol = 4 * np.sqrt(np.outer(np.diag(c0), np.diag(c0)) / len(e))
    assert np.all(np.abs(c0 - Cm[0]) < tol + 0.03 * np.abs(Cm[0]))
    assert np.all(np.abs(c1 - Cm[1]) < tol)
    assert np.abs(Cm[1]).max() > 10 * tol.max()     # the wrong gain: lag 1 not white


@pytest.mark.parametrize("seed", [9, 1101])
def test_als_recovers_q_and_r_within_stderr(seed):
    """From a filter with a prior 10x off, ALS finds each of (Q diag, R diag) within
    3 of its jackknife standard errors, each standard error below 15 % of the value."""
    Qs, Rs = _bases()
    prior_q, prior_r = np.diag([10 * Q_TRUE[0], Q_TRUE[1] / 10]), np.diag(
        [R_TRUE[0] / 10, 10 * R_TRUE[1]])
    L = steady_gain(A, C, prior_q, prior_r)
    sys = AlsSystem(A, C, L, np.zeros((2, 2)), np.zeros((2, 2)), Qs, Rs)
    e = _simulate(60_000, seed, L)[500:]
    blocks = [InnovationBlock(0, b) for b in np.array_split(e, 12)]
    res = als_solve([sys], blocks, lags=15)
    truth = np.array([*Q_TRUE, *R_TRUE])
    assert res.blocks == 12 and res.lags == 15
    assert np.all(res.stderr < 0.15 * truth), (res.theta, res.stderr)
    assert np.all(np.abs(res.theta - truth) < 3 * res.stderr), (res.theta, truth, res.stderr)


def test_als_two_systems_share_theta():
    """Two systems (different A) with the same noise: stacked, the same θ, tighter."""
    Qs, Rs = _bases()
    L = steady_gain(A, C, np.diag(Q_TRUE), np.diag(R_TRUE))
    sys = AlsSystem(A, C, L, np.zeros((2, 2)), np.zeros((2, 2)), Qs, Rs)
    e = _simulate(30_000, 1102, L)[500:]
    one = als_solve([sys], [InnovationBlock(0, b) for b in np.array_split(e, 8)], 15)
    e2 = _simulate(30_000, 1103, L)[500:]
    two = als_solve([sys, sys], [InnovationBlock(0, b) for b in np.array_split(e, 8)]
                    + [InnovationBlock(1, b) for b in np.array_split(e2, 8)], 15)
    truth = np.array([*Q_TRUE, *R_TRUE])
    assert np.all(np.abs(two.theta - truth) < 3 * two.stderr)
    assert np.mean(two.stderr / one.stderr) < 0.9


def test_no_block_long_enough():
    Qs, Rs = _bases()
    sys = AlsSystem(A, C, np.zeros((2, 2)), np.zeros((2, 2)), np.zeros((2, 2)), Qs, Rs)
    with pytest.raises(ValueError, match="longer than"):
        als_solve([sys], [InnovationBlock(0, np.zeros((5, 2)))], 10)
