"""Exact discretization of the estimators' linear dynamics.

Every estimator of §3 is linear time-invariant between gain switches. This module
discretizes such systems exactly under a zero-order hold (ZOH) of the inputs
(:func:`zoh`), turns them into the transfer-function coefficients ``lfilter`` takes
(:func:`transfer_functions`, :func:`initial_zi`), and runs them with a plain
per-sample loop over the same matrices (:func:`simulate_ss_reference`, the reference
path, for tests). The fast paths run the same coefficients in the compiled kernels of
:mod:`._kernels`.

:func:`zoh` and :func:`ss2tf` are the computations of ``scipy.signal.cont2discrete``
(``method="zoh"``) and ``scipy.signal.ss2tf``, step for step (the tests hold them equal
to scipy's, bit for bit): importing ``scipy.signal`` costs a fresh process 0.8–1.7 s
(scipy 1.17 parses its docstrings at import), ten to a hundred times what a short log's
estimates take.
"""

from __future__ import annotations

import numpy as np


def zoh(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH discretization of ``x' = A x + B u``.

    Returns
    -------
    (Ad, Bd)
        ``x[k+1] = Ad x[k] + Bd u[k]`` for inputs held constant over ``[t_k, t_k+1)``.
    """
    a = np.atleast_2d(np.asarray(a, dtype=np.float64))
    b = np.asarray(b, dtype=np.float64).reshape(a.shape[0], -1)
    from scipy.linalg import expm

    n, m = a.shape[0], b.shape[1]
    em = np.vstack((np.hstack((a, b)), np.zeros((m, n + m))))
    ms = expm(dt * em)[:n, :]       # exp([[A, B], [0, 0]] dt) = [[Ad, Bd], [0, I]]
    return ms[:, :n], ms[:, n:]


def ss2tf(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray
          ) -> tuple[np.ndarray, np.ndarray]:
    """``(num, den)`` of ``C (zI - A)^-1 B + D`` for one input (``b``: (n, 1)).

    ``den = det(zI - A)`` and ``num = det(zI - A + B C) + (D - 1) den``, in descending
    powers, as :func:`scipy.signal.ss2tf` computes them; ``num`` is (outputs, n + 1).
    """
    a, b, c, d = (np.atleast_2d(np.asarray(x, dtype=np.float64)) for x in (a, b, c, d))
    den = np.poly(a)
    num = np.empty((d.shape[0], a.shape[0] + 1))
    for k in range(d.shape[0]):
        num[k] = np.poly(a - np.dot(b, np.atleast_2d(c[k, :]))) + (d[k] - 1) * den
    return num, den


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
    (the reference of the forward observer's compiled path)."""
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
