"""Exact discretization and fast simulation of the estimators' linear dynamics.

Every estimator of §3 is linear time-invariant between gain switches. This module
discretizes such systems exactly under a zero-order hold (ZOH) of the inputs
(:func:`zoh`, through :func:`scipy.signal.cont2discrete`) and runs them either with
:func:`scipy.signal.lfilter` (the fast path, state carried in ``zi``) or with a plain
per-sample loop over the same matrices (the reference path, for tests).

It also holds the two recurrences the fast path needs besides ``lfilter``:

- :func:`first_order_runs`: ``y[k+1] = a_k y[k] + (1 - a_k) u[k]`` with ``a_k``
  constant over runs (the combination of eq. 28 with its switched gain);
- :func:`affine_scan`: ``x[k+1] = a_k x[k] + b_k`` with ``a_k`` varying every sample
  (the torque-constant law of eq. 27), solved with cumulative sums in blocks.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import cont2discrete, lfilter, ss2tf


def zoh(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH discretization of ``x' = A x + B u``.

    Returns
    -------
    (Ad, Bd)
        ``x[k+1] = Ad x[k] + Bd u[k]`` for inputs held constant over ``[t_k, t_k+1)``.
    """
    a = np.atleast_2d(np.asarray(a, dtype=np.float64))
    b = np.asarray(b, dtype=np.float64).reshape(a.shape[0], -1)
    n, m = a.shape[0], b.shape[1]
    ad, bd, *_ = cont2discrete((a, b, np.zeros((1, n)), np.zeros((1, m))), dt, method="zoh")
    return ad, bd


def lowpass_pole(tau: float, dt: float) -> float:
    """ZOH pole ``exp(-dt/tau)`` of ``1/(tau s + 1)`` [-] (0 for ``tau = 0``)."""
    return float(np.exp(-dt / tau)) if tau > 0 else 0.0


def transfer_functions(ad: np.ndarray, bd: np.ndarray, c: np.ndarray
                       ) -> tuple[list[np.ndarray], np.ndarray]:
    """Numerators (one per input) and the common denominator of ``y = C x``.

    Coefficients are in powers of ``z^-1``, ``den[0] = 1``, as :func:`lfilter` takes
    them.
    """
    c = np.atleast_2d(c)
    nums = []
    den = None
    for j in range(bd.shape[1]):
        num, den = ss2tf(ad, bd[:, j:j + 1], c, np.zeros((1, 1)))
        nums.append(np.asarray(num[0], dtype=np.float64))
    return nums, np.asarray(den, dtype=np.float64)


def initial_zi(ad: np.ndarray, c: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """``zi`` for :func:`lfilter` (with ``den[0] = 1``) giving the free response of x0.

    The free response ``C Ad^k x0`` has the z-transform
    ``C (I - Ad z^-1)^-1 x0 = N(z^-1) / det(I - Ad z^-1)`` with ``deg N = n - 1``; in
    scipy's transposed direct form II the free response is ``zi(z^-1) / den``, so
    ``zi`` is ``N``. ``N`` is read off ``ss2tf(Ad, Ad x0, C, C x0)``.
    """
    x0 = np.asarray(x0, dtype=np.float64).reshape(-1, 1)
    c = np.atleast_2d(c)
    num, _ = ss2tf(ad, ad @ x0, c, c @ x0)
    return np.asarray(num[0][: ad.shape[0]], dtype=np.float64)


def simulate_ss_reference(ad: np.ndarray, bd: np.ndarray, c: np.ndarray, u: np.ndarray,
                          x0: np.ndarray) -> np.ndarray:
    """``y = c x`` of ``x[k+1] = ad x[k] + bd u[k]`` from ``x0``: a plain per-sample loop
    (the reference of the forward observer's lfilter path)."""
    x = np.asarray(x0, dtype=np.float64).ravel().tolist()
    a_ = ad.tolist()
    b_ = bd.tolist()
    c_ = np.atleast_2d(c)[0].tolist()
    n, m = len(x), bd.shape[1]
    cols = [u[j].tolist() for j in range(m)]
    y = [0.0] * u.shape[1]
    for k in range(u.shape[1]):
        y[k] = sum(c_[i] * x[i] for i in range(n))
        uk = [cols[j][k] for j in range(m)]
        x = [sum(a_[i][l] * x[l] for l in range(n)) + sum(b_[i][j] * uk[j] for j in range(m))
             for i in range(n)]
    return np.asarray(y)


def first_order_runs(a: np.ndarray, u: np.ndarray, y0: float,
                     starts: np.ndarray) -> np.ndarray:
    """``y[k+1] = a_k y[k] + (1 - a_k) u[k]``, ``y[0] = y0``, ``a`` constant on runs.

    Parameters
    ----------
    a : (n,) pole per sample, constant between the indices in ``starts``
    u : (n,) input
    y0 : initial output
    starts : sorted indices where a new run of constant ``a`` begins (``0`` first)

    The state is carried across runs through ``lfilter``'s ``zf``, so a change of
    pole changes only the dynamics, never the value (bumpless).
    """
    n = u.shape[0]
    y = np.empty(n)
    zi = np.array([float(y0)])
    bounds = list(starts) + [n]
    for s, e in zip(bounds[:-1], bounds[1:]):
        if e <= s:
            continue
        ak = float(a[s])
        y[s:e], zi = lfilter([0.0, 1.0 - ak], [1.0, -ak], u[s:e], zi=zi)
    return y


def first_order_runs_reference(a: np.ndarray, u: np.ndarray, y0: float) -> np.ndarray:
    """Reference path of :func:`first_order_runs`: a plain per-sample loop."""
    a_, u_ = a.tolist(), u.tolist()
    y = [0.0] * len(u_)
    yk = float(y0)
    for k in range(len(u_)):
        y[k] = yk
        yk = a_[k] * yk + (1.0 - a_[k]) * u_[k]
    return np.asarray(y)


def affine_scan(a: np.ndarray, b: np.ndarray, x0: float, *, block_log: float = 30.0
                ) -> np.ndarray:
    """``x[k+1] = a_k x[k] + b_k`` with ``0 < a_k <= 1``; returns ``x[0..n-1]``.

    Vectorized: with ``L_k = sum_{j<k} log a_j``, ``x[k] = e^{L_k} (x0 + sum_{j<k}
    b_j e^{-L_{j+1}})``. To keep ``e^{-L}`` bounded the samples are cut into blocks
    over which ``L`` falls by at most ``block_log``; blocks are chained by a short
    Python loop (one iteration per block, not per sample).
    """
    n = a.shape[0]
    if n == 0:
        return np.empty(0)
    la = np.log(a)
    lcum = np.concatenate(([0.0], np.cumsum(la)))          # L_0 .. L_n
    block = np.floor(-lcum[:-1] / block_log).astype(np.int64)
    cuts = np.flatnonzero(np.diff(block)) + 1
    bounds = np.concatenate(([0], cuts, [n]))
    x = np.empty(n)
    xs = float(x0)
    for s, e in zip(bounds[:-1], bounds[1:]):
        lrel = lcum[s:e + 1] - lcum[s]                     # 0 .. L over the block
        terms = b[s:e] * np.exp(-lrel[1:])
        acc = np.concatenate(([0.0], np.cumsum(terms)))
        xb = np.exp(lrel) * (xs + acc)                     # x[s] .. x[e]
        x[s:e] = xb[:-1]
        xs = float(xb[-1])
    return x


def affine_scan_reference(a: np.ndarray, b: np.ndarray, x0: float) -> np.ndarray:
    """Reference path of :func:`affine_scan`: a plain per-sample loop."""
    a_, b_ = a.tolist(), b.tolist()
    x = [0.0] * len(a_)
    xk = float(x0)
    for k in range(len(a_)):
        x[k] = xk
        xk = a_[k] * xk + b_[k]
    return np.asarray(x)


def run_starts(*keys: np.ndarray) -> np.ndarray:
    """Indices where any of ``keys`` changes value (``0`` first): run boundaries."""
    n = keys[0].shape[0]
    change = np.zeros(n, dtype=bool)
    change[0] = True
    for k in keys:
        change[1:] |= k[1:] != k[:-1]
    return np.flatnonzero(change)
