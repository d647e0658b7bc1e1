"""Autocovariance least squares (ALS): noise intensities from a filter's innovations.

The method of Odelson, Rajamani & Rawlings (2006, *Automatica* 42:303–308) in the
form of Rajamani & Rawlings (2009, *Automatica* 45:142–148): for a linear system
``x+ = A x + w`` (``w ~ N(0, Q)``), ``y = C x + v`` (``v ~ N(0, R)``) observed through
a stationary filter of *any* stabilising gain ``L`` (predicted form ``x̂+ = A x̂ +
A L (y − C x̂)``), the innovation ``e = y − C x̂`` is a stationary process whose lagged
autocovariance is linear in ``(Q, R)``:

    ε+ = Ā ε + w − A L v,  Ā = A − A L C,  e = C ε + v,
    P = Ā P Āᵀ + Q + A L R Lᵀ Aᵀ,
    C_0 = C P Cᵀ + R,   C_j = C Ā^j P Cᵀ − C Ā^(j−1) A L R  (j ≥ 1).

With ``Q = Q_0 + Σ θ_i Q_i`` and ``R = R_0 + Σ θ_i R_i`` (a fixed part and the terms
identified), the stacked ``C_0 … C_(N−1)`` are an affine function of θ, and the
sample autocovariance of the innovations gives θ by least squares with θ ≥ 0
(:func:`scipy.optimize.nnls`). Several systems (e.g. one per gear) that share θ are
stacked into one least-squares problem (:func:`als_solve`). Standard errors are the
delete-one jackknife over blocks of the innovation sequences (each block a
contiguous stretch of one system's innovations, :class:`InnovationBlock`).

Each system's equations are whitened by its prior innovation covariance's diagonal
(so that sensors of different magnitude weigh alike) and weighted by the square root
of its number of innovations.

Pure functions over arrays; the vehicle's innovations are formed in
:mod:`clutchcal.calibration.noise`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
from scipy.optimize import nnls


@dataclass(frozen=True)
class AlsSystem:
    """One stationary system of the ALS problem.

    Attributes
    ----------
    A : (n, n) transition over one step of the innovation sequence
    C : (p, n) measurement matrix
    L : (n, p) the filter gain used (update form: ``x̂ = x̂⁻ + L e``)
    Q0, R0 : (n, n), (p, p) the fixed part of the noise (not identified)
    Qs, Rs : (k, n, n), (k, p, p) the noise of each identified term at θ_i = 1
    channels : which of the problem's measured channels the p rows are (default
        ``0 … p−1``), for :attr:`AlsResult.whiteness`
    """

    A: np.ndarray
    C: np.ndarray
    L: np.ndarray
    Q0: np.ndarray
    R0: np.ndarray
    Qs: np.ndarray
    Rs: np.ndarray
    channels: tuple[int, ...] | None = None


@dataclass(frozen=True)
class InnovationBlock:
    """A contiguous stretch of one system's innovations (n, p)."""

    system: int
    e: np.ndarray


@dataclass(frozen=True)
class AlsResult:
    """θ, its jackknife standard error, and how well the autocovariance is fitted.

    Attributes
    ----------
    theta : (k,) the identified terms (≥ 0)
    stderr : (k,) delete-one-block jackknife standard errors (nan with < 3 blocks)
    residual : relative RMS of the whitened autocovariance fit [-]
    n_innovations : innovations used; blocks : blocks used; lags : N
    condition : condition number of the (weighted) design matrix
    whiteness : channel -> RMS over lags 1 … N−1 of the autocorrelation the fitted
        model leaves unexplained in that channel's innovations [-] (sampling alone:
        about 1/√n); large where the channel's error is not white noise of the model
        (a periodic or slowly varying sensor error)
    """

    theta: np.ndarray
    stderr: np.ndarray
    residual: float
    n_innovations: int
    blocks: int
    lags: int
    condition: float
    whiteness: dict = None


def steady_gain(A: np.ndarray, C: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """The stationary Kalman gain (update form, (n, p)) of ``(A, C, Q, R)`` from the
    discrete algebraic Riccati equation (Q regularised by 1e-12 of its scale)."""
    n = A.shape[0]
    eps = 1e-12 * max(float(np.max(np.abs(np.diag(Q)))), 1e-30)
    P = sla.solve_discrete_are(A.T, C.T, Q + eps * np.eye(n), R)
    S = C @ P @ C.T + R
    return np.linalg.solve(S, C @ P).T


def autocovariance_model(A: np.ndarray, C: np.ndarray, L: np.ndarray, Q: np.ndarray,
                         R: np.ndarray, lags: int) -> np.ndarray:
    """(lags, p, p) the innovation autocovariance ``C_j = E[e_(k+j) e_kᵀ]`` of the
    filter of gain ``L`` on the system ``(A, C, Q, R)`` (module docstring)."""
    AL = A @ L
    Ab = A - AL @ C
    P = sla.solve_discrete_lyapunov(Ab, Q + AL @ R @ AL.T)
    p = C.shape[0]
    out = np.empty((lags, p, p))
    out[0] = C @ P @ C.T + R
    M = P @ C.T            # Ā^j P Cᵀ
    N = -AL @ R            # Ā^(j−1) (−A L R)
    for j in range(1, lags):
        M = Ab @ M
        out[j] = C @ (M + N)
        N = Ab @ N
    return out


def lagged_products(e: np.ndarray, lags: int) -> tuple[np.ndarray, np.ndarray]:
    """``Σ_k e_(k+j) e_kᵀ`` (lags, p, p) and the number of terms per lag (lags,)."""
    e = np.asarray(e, dtype=np.float64)
    n, p = e.shape
    S = np.zeros((lags, p, p))
    cnt = np.zeros(lags)
    for j in range(min(lags, n)):
        S[j] = e[j:].T @ e[:n - j]
        cnt[j] = n - j
    return S, cnt


def _design(sys: AlsSystem, lags: int) -> tuple[np.ndarray, np.ndarray]:
    """The affine map θ -> stacked autocovariances of one system: (rows, k), (rows,)."""
    base = autocovariance_model(sys.A, sys.C, sys.L, sys.Q0, sys.R0, lags).ravel()
    cols = [autocovariance_model(sys.A, sys.C, sys.L, q, r, lags).ravel()
            for q, r in zip(sys.Qs, sys.Rs)]
    return np.stack(cols, axis=1), base


def als_solve(systems: Sequence[AlsSystem], blocks: Sequence[InnovationBlock],
              lags: int, *, lag0_weight: float = 1.0) -> AlsResult:
    """θ ≥ 0 minimising the weighted misfit of every system's innovation
    autocovariance over lags ``0 … lags−1`` (module docstring), with jackknife
    standard errors over ``blocks``. ``lag0_weight`` multiplies the squared misfit
    of lag 0 (1: the method's identity weighting; ``lags``: lag 0, the innovation
    covariance a filter's NIS tests, weighs as much as all other lags together).

    Raises
    ------
    ValueError
        If no block has more than ``lags`` innovations.
    """
    blocks = [b for b in blocks if b.e.shape[0] > lags]
    if not blocks:
        raise ValueError(f"no innovation block longer than {lags} lags")
    k = systems[0].Qs.shape[0]
    parts = [(b.system, *lagged_products(b.e, lags)) for b in blocks]
    used = sorted({t for t, _, _ in parts})
    designs = {}
    for s in used:
        D, base = _design(systems[s], lags)
        p = systems[s].C.shape[0]
        # whitened by the system's sample innovation variances (all its blocks)
        c0 = sum(P[0] for t, P, _ in parts if t == s) / sum(
            c[0] for t, _, c in parts if t == s)
        d = 1.0 / np.sqrt(np.maximum(np.diag(c0), 1e-30))
        w = np.broadcast_to((d[:, None] * d[None, :])[None], (lags, p, p)).copy()
        w[0] *= np.sqrt(lag0_weight)
        w = w.ravel()
        designs[s] = (D * w[:, None], base * w, w)

    def solve(skip: int | None):
        S = {s: 0.0 for s in used}
        cnt = {s: 0.0 for s in used}
        for i, (t, P, c) in enumerate(parts):
            if i != skip:
                S[t] = S[t] + P
                cnt[t] = cnt[t] + c
        rows, rhs = [], []
        for s in used:
            if np.ndim(cnt[s]) == 0:
                continue
            D, base, w = designs[s]
            Chat = (S[s] / np.maximum(cnt[s], 1)[:, None, None]).ravel() * w
            wt = np.sqrt(cnt[s][0])
            rows.append(D * wt)
            rhs.append((Chat - base) * wt)
        M, r = np.vstack(rows), np.concatenate(rhs)
        scale = np.linalg.norm(M, axis=0)
        scale[scale == 0] = 1.0
        th, res = nnls(M / scale, r)
        return th / scale, res / max(float(np.linalg.norm(r)), 1e-300), M / scale

    theta, resid, Mn = solve(None)
    nb = len(parts)
    if nb >= 3:
        jk = np.array([solve(i)[0] for i in range(nb)])
        se = np.sqrt((nb - 1) / nb * np.sum((jk - jk.mean(0)) ** 2, axis=0))
    else:
        se = np.full(k, np.nan)
    sv = np.linalg.svd(Mn, compute_uv=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")
    n = int(sum(c[0] for _, _, c in parts))
    num: dict[int, float] = {}
    den: dict[int, float] = {}
    for s in used:
        sy = systems[s]
        S = sum(P for t, P, _ in parts if t == s)
        c = sum(c for t, _, c in parts if t == s)
        Ch = S / np.maximum(c, 1)[:, None, None]
        Cm = autocovariance_model(sy.A, sy.C, sy.L, sy.Q0 + np.tensordot(theta, sy.Qs, 1),
                                  sy.R0 + np.tensordot(theta, sy.Rs, 1), lags)
        chans = sy.channels if sy.channels is not None else range(sy.C.shape[0])
        for i, ch in enumerate(chans):
            r = (Ch[1:, i, i] - Cm[1:, i, i]) / max(Ch[0, i, i], 1e-300)
            num[ch] = num.get(ch, 0.0) + c[0] * float(np.sum(r ** 2))
            den[ch] = den.get(ch, 0.0) + c[0] * (lags - 1)
    white = {ch: float(np.sqrt(num[ch] / den[ch])) for ch in num if den[ch] > 0}
    return AlsResult(theta, se, float(resid), n, nb, lags, cond, white)
