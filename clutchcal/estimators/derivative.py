"""Filtered derivatives: the accelerations of eq. (14), (21)–(25), as an ECU computes them.

The causal filtered derivative is ``D(s) = s / (tau s + 1)``; its companion low-pass is
``P(s) = 1 / (tau s + 1)``, and ``D = (1 - P) / tau``. Discretized exactly (ZOH) with
``a = exp(-dt/tau)``, one state ``x`` serves both::

    x[k+1] = a x[k] + (1 - a) w[k]          (x = P w, one sample of ZOH delay)
    D q [k] = (q[k] - x[k]) / tau            (for w = q)

:func:`derivative_plus_lowpass` returns ``D q + P v`` for two signals with *one* filter
pass, by filtering ``w = q - tau v``: ``(q - P(q - tau v)) / tau = D q + P v`` (inertia
torques through ``D``, torques through the matching ``P``, so every term has the same
phase). The C_i law's inputs are formed so (compiled in
:func:`clutchcal.estimators._kernels.scaling_inputs`, held to these functions by the
tests); the reverse path uses the balance filter ``P^n`` below.

Filters start at rest on their first sample (``x[0] = w[0]``: zero derivative,
low-pass equal to the input), at the start of every segment of a log.

``offline=True`` replaces the causal pair by a zero-phase one (``P`` run forwards and
backwards by :func:`scipy.signal.filtfilt`, derivative by central differences): no lag,
but non-causal, so an ECU cannot run it; outputs computed so are labelled as such.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from clutchcal.estimators.lti import lowpass_pole


def derivative_plus_lowpass(q: np.ndarray, v: np.ndarray | None, dt: float, tau: float,
                            *, offline: bool = False) -> np.ndarray:
    """``D q + P v`` [units of q per s], one filter pass (see module docstring).

    Parameters
    ----------
    q : (n,) signal to differentiate (e.g. an angular momentum [N m s])
    v : (n,) signal to low-pass alongside (e.g. a torque [N m]), or None
    dt : sample interval [s]
    tau : derivative_time_constant [s]
    offline : zero-phase (non-causal) instead of causal
    """
    if offline:
        return _zero_phase(q, v, dt, tau)
    if tau <= 0:
        d = np.empty_like(q)
        d[0] = 0.0
        d[1:] = np.diff(q) / dt
        return d if v is None else d + v
    from scipy.signal import lfilter  # (not on the estimate path: imported when used)

    a = lowpass_pole(tau, dt)
    w = q if v is None else q - tau * v
    x = lfilter([0.0, 1.0 - a], [1.0, -a], w, zi=[w[0]])[0]
    return (q - x) * (1.0 / tau)


def derivative_plus_lowpass_reference(q: np.ndarray, v: np.ndarray | None, dt: float,
                                      tau: float) -> np.ndarray:
    """Reference path of :func:`derivative_plus_lowpass` (causal): per-sample loop."""
    a = lowpass_pole(tau, dt)
    q_ = q.tolist()
    v_ = [0.0] * len(q_) if v is None else v.tolist()
    out = [0.0] * len(q_)
    xd = q_[0]             # state of P on q
    xv = v_[0]             # state of P on v
    for k in range(len(q_)):
        out[k] = (q_[k] - xd) / tau + xv
        xd = a * xd + (1.0 - a) * q_[k]
        xv = a * xv + (1.0 - a) * v_[k]
    return np.asarray(out)


def lowpass(v: np.ndarray, dt: float, tau: float, *, offline: bool = False) -> np.ndarray:
    """``P v``: the low-pass that matches :func:`derivative_plus_lowpass` in phase."""
    if tau <= 0:
        return np.array(v, dtype=np.float64)
    a = lowpass_pole(tau, dt)
    if offline:
        return _filtfilt(v, a)
    from scipy.signal import lfilter

    return lfilter([0.0, 1.0 - a], [1.0, -a], v, zi=[v[0]])[0]


def lowpass_reference(v: np.ndarray, dt: float, tau: float) -> np.ndarray:
    """Reference path of :func:`lowpass`: per-sample loop."""
    a = lowpass_pole(tau, dt)
    v_ = v.tolist()
    out = [0.0] * len(v_)
    x = v_[0]
    for k in range(len(v_)):
        out[k] = x
        x = a * x + (1.0 - a) * v_[k]
    return np.asarray(out)


def _filtfilt(x: np.ndarray, a: float) -> np.ndarray:
    if x.shape[0] < 8:
        return np.array(x, dtype=np.float64)
    from scipy.signal import filtfilt

    return filtfilt([1.0 - a], [1.0, -a], x, padtype="odd",
                    padlen=min(x.shape[0] - 1, 3 * max(1, int(round(1 / (1 - a))))))


def _zero_phase(q: np.ndarray, v: np.ndarray | None, dt: float, tau: float) -> np.ndarray:
    a = lowpass_pole(tau, dt)
    qs = _filtfilt(q, a) if tau > 0 else q
    d = np.gradient(qs, dt) if q.shape[0] > 1 else np.zeros_like(q)
    if v is None:
        return d
    return d + (_filtfilt(v, a) if tau > 0 else v)


# -- the reverse path's balance filter ------------------------------------------------

def balance_poles(dt: float, tau: float, order: int) -> tuple[float, np.ndarray, np.ndarray]:
    """``(a, b, den)`` of ``P^n``: ``n = order`` equal first-order stages of ``tau / n``.

    Each stage is ``x[k] = a x[k-1] + (1 - a) w[k]`` with ``a = exp(-n dt / tau)``
    (exact for an input held over ``(t_{k-1}, t_k]``, the sample just received);
    ``b = [(1 - a)^n]``, ``den = (1 - a z^-1)^n``, unit gain at DC.
    """
    n = max(1, int(round(order)))
    a = float(np.exp(-dt * n / tau)) if tau > 0 else 0.0
    den = np.ones(1)
    for _ in range(n):
        den = np.convolve(den, [1.0, -a])
    return a, np.array([(1.0 - a) ** n]), den


def balance_filter(dq: np.ndarray, v: np.ndarray, dt: float, tau: float, order: int = 2,
                   *, scratch: bool = False) -> np.ndarray:
    """``P^n (Δq / dt + v)``: the reverse path's causal balance filter [N m].

    ``dq`` are the momentum increments ``q[k] - q[k-1]`` (``dq[0] = 0``), ``v`` the
    torque terms at the *same* sample: the backward difference and the torques enter
    one filter, so no term of the balance is a sample late against another. ``P^n``
    (:func:`balance_poles`) is ``n`` critically damped stages whose lags add up to
    ``tau``; the filter starts at rest on ``v[0]``. ``tau = 0``: no filter.
    ``scratch=True`` lets the function overwrite ``dq``.
    """
    u = dq if scratch else np.array(dq, dtype=np.float64)
    u *= 1.0 / dt
    u += v
    if tau <= 0:
        return u
    b, den, zi1 = _balance_coefficients(float(dt), float(tau), int(round(order)))
    zi = zi1 * float(v[0])
    from scipy.signal import lfilter

    return lfilter(b, den, u, zi=zi)[0]


@lru_cache(maxsize=64)
def _balance_coefficients(dt: float, tau: float, order: int
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(b, den, zi)`` of :func:`balance_filter`, ``zi`` for a unit input at rest."""
    from scipy.signal import lfilter_zi

    _, b, den = balance_poles(dt, tau, order)
    return b, den, lfilter_zi(b, den)


def balance_filter_reference(dq: np.ndarray, v: np.ndarray, dt: float, tau: float,
                             order: int = 2) -> np.ndarray:
    """Reference path of :func:`balance_filter`: per-sample loop over the stages.

    ``tau`` may be an array (the lag per sample; the stages' states carry through a
    change, only the pole switches)."""
    n = max(1, int(round(order)))
    taus = np.broadcast_to(np.asarray(tau, dtype=np.float64), np.shape(v)).tolist()
    dq_, v_ = dq.tolist(), v.tolist()
    x = [v_[0]] * n               # every stage at rest on the first torque
    out = [0.0] * len(v_)
    for k in range(len(v_)):
        a = float(np.exp(-dt * n / taus[k])) if taus[k] > 0 else 0.0
        w = dq_[k] / dt + v_[k]
        for i in range(n):
            x[i] = a * x[i] + (1.0 - a) * w
            w = x[i]
        out[k] = w
    return np.asarray(out)
