"""Combined estimation (§3.4): the Luenberger-like observer of eq. (28).

    dT̂_ec/dt = L_ff dT̂_ec,r/dt + L_fb (T̂_ec,f - T̂_ec)            (28)

With ``L_ff = 1`` this is a complementary filter: the reverse estimate's fast part plus
the forward estimate's slow part, crossover at ``L_fb`` [rad/s]; the reverse path's
offset (J_v error, unmodelled load) and the forward path's lag cancel. While the brake,
ABS or TCS is active the reverse balance misses the brake torque or the tyre slip, so
``L_ff = 0`` and ``L_fb = feedback_gain_degraded``: the estimate follows the forward one.

Bumpless transfer
-----------------
Eq. (28) feeds the reverse estimate's *rate* forward, so switching ``L_ff`` never makes
``T̂_ec`` jump: when the flags clear, the estimate continues from where the forward
path held it and takes the reverse path's increments from there on, not its level
(which may still carry the braking error). In discrete time the feedforward is the
running sum ``r[k] = Σ_{j<=k} L_ff[j] (T̂_ec,r[j] - T̂_ec,r[j-1])``, and
``w = T̂_ec - r`` obeys ``dw/dt = L_fb (T̂_ec,f - r - w)``, a first-order system with a
gain that switches; it is discretized exactly (ZOH) and its state is carried through
each switch, so only the dynamics change, never the value. The input is held over
``(t_{k-1}, t_k]`` — the sample just received — so ``T̂_ec[k]`` uses ``T̂_ec,f[k]``
and ``T̂_ec,r[k]`` (an ECU has both at step k): ``w[k] = a w[k-1] + (1 - a) (T̂_ec,f[k]
- r[k])``, ``a = exp(-L_fb dt)``. (Holding over ``[t_k, t_k+1)`` instead puts the
forward estimate one sample late in the output: 10 ms of lag on a path that changes
fast in a shift, which alone cost more than the reverse path's fast part gained.)

The estimate starts on the forward estimate at the start of each segment.

What the fast part is worth with production sensors (measured, simulated vehicle)
--------------------------------------------------------------------------------
The combination beats the forward observer where the reverse estimate's content above
``L_fb`` is closer to the truth than the forward one's; with the CAN wheel speed
(0.03125 km/h, every 20 ms, 20 ms old) that takes a reverse path with little lag (see
:mod:`.reverse`: the balance filter ``P^2``, 40 ms). Paper scenario, seeds 1-3: 15.6 N m,
32.5 % better than the scaled nominal torque against the forward observer's 16.6 N m,
27.9 %; proving ground 14.3 against 14.6 N m. With ``L_fb = 8`` rad/s the crossover sits
below the balance filter's 50 rad/s corner, so the quantization noise it leaves is not
passed at full gain; L_fb 4-16 rad/s changes the result by less than 0.3 N m.
"""

from __future__ import annotations

import numpy as np

from clutchcal.estimators import _kernels
from clutchcal.estimators._kernels import EMPTY, EMPTY_MASK, f64


def combination_gains(degraded: np.ndarray, feedforward_gain: float, feedback_gain: float,
                      feedback_gain_degraded: float) -> tuple[np.ndarray, np.ndarray]:
    """``(L_ff, L_fb)`` per sample: normal gains, or ``(0, degraded)`` where flagged."""
    lff = np.where(degraded, 0.0, feedforward_gain)
    lfb = np.where(degraded, feedback_gain_degraded, feedback_gain)
    return lff, lfb


def combined_estimate(forward: np.ndarray, reverse: np.ndarray, lff: np.ndarray,
                      lfb: np.ndarray, dt: float, *, reference: bool = False,
                      out: np.ndarray | None = None) -> np.ndarray:
    """T̂_ec of eq. (28) over one segment [N m].

    Parameters
    ----------
    forward : T̂_ec,f [N m]
    reverse : T̂_ec,r [N m]
    lff, lfb : L_ff [-], L_fb [1/s] per sample (:func:`combination_gains`)
    dt : sample interval [s]
    reference : per-sample reference loop
    out : (n,) array the fast path writes into, or None

    The fast path is one compiled pass (:func:`._kernels.switched_first_order`), the
    exact ZOH pole recomputed only where the gain switches.
    """
    if reference:
        return _combined_reference(forward, reverse, lff, lfb, dt)
    return _run(forward, reverse, f64(lff), f64(lfb), EMPTY_MASK, _NO_GAINS, dt, out)


def combined_estimate_switched(forward: np.ndarray, reverse: np.ndarray,
                               degraded: np.ndarray, feedforward_gain: float,
                               feedback_gain: float, feedback_gain_degraded: float,
                               dt: float, *, out: np.ndarray | None = None) -> np.ndarray:
    """:func:`combined_estimate` with the gains of :func:`combination_gains` switched by
    the mask ``degraded``, without forming the per-sample gain arrays."""
    gains = np.array([feedforward_gain, feedback_gain, 0.0, feedback_gain_degraded],
                     dtype=np.float64)
    return _run(forward, reverse, EMPTY, EMPTY,
                np.ascontiguousarray(degraded, dtype=np.bool_), gains, dt, out)


def _run(forward, reverse, lff, lfb, degraded, gains, dt, out):
    # T = w + r obeys T[k] = a T[k-1] + (1 - a) T_f[k] + a (r[k] - r[k-1]) (the w-form
    # of the module docstring with w = T - r substituted): no running sum of r, and
    # T[-1] = T_f[0] (r[0] = 0), so the segment starts on the forward estimate.
    return _kernels.switched_first_order(
        f64(forward), f64(reverse), lff, lfb, degraded, gains, float(dt),
        np.empty(reverse.shape[0]) if out is None else out)


_NO_GAINS = np.zeros(4)


def _combined_reference(forward, reverse, lff, lfb, dt):
    """Per-sample loop of eq. (28) in the w-form of the module docstring."""
    tf, tr, gf, gb = forward.tolist(), reverse.tolist(), lff.tolist(), lfb.tolist()
    out = [0.0] * len(tf)
    r = 0.0
    w = tf[0]
    for k in range(len(tf)):
        if k > 0:
            r += gf[k] * (tr[k] - tr[k - 1])   # feedforward of the reverse increment
        a = float(np.exp(-gb[k] * dt))
        w = a * w + (1.0 - a) * (tf[k] - r)    # feedback over (t_k-1, t_k], sample k held
        out[k] = w + r
    return np.asarray(out)
