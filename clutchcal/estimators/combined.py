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
each switch, so only the dynamics change, never the value.

The estimate starts on the forward estimate at the start of each segment.

What the fast part is worth with production sensors (measured, simulated vehicle)
--------------------------------------------------------------------------------
The combination beats the forward observer only where the reverse estimate's content
above ``L_fb`` is closer to the truth than the forward one's. With CAN wheel speeds
(0.03125 km/h steps every 20 ms, 20 ms old) it is not: above the crossover the reverse
path carries the quantization sawtooth (+-10 N m at the clutch in low gears), the 30 ms
alignment delay plus the 60 ms derivative filter, and ``J_v``'s 10 % error times the
high-passed acceleration; the forward observer's error above the crossover is the ECU
torque's transient lead, which is smaller. On the paper scenario (seeds 1-3) the
combination is 22 % better than the scaled nominal torque against the forward
observer's 24.5 %, on proving-ground 20 % against 26 %, for every crossover 3-15 rad/s
and derivative time constant 30-150 ms tried, with or without the shift degradation.
Taking the vehicle acceleration from the input shafts instead (``shaft_acceleration``,
see :mod:`.reverse`) is worse: the drive-shaft torsional mode. The defaults
(``L_fb = 8`` rad/s, ``τ = 60`` ms = three wheel-speed updates, shifts degraded) are the
physically placed ones: the crossover sits an octave below the derivative filter's
corner (1/τ ≈ 17 rad/s), so the sawtooth the filter leaves is not passed at full gain.
"""

from __future__ import annotations

import numpy as np

from clutchcal.estimators.lti import (first_order_runs, run_starts)


def combination_gains(degraded: np.ndarray, feedforward_gain: float, feedback_gain: float,
                      feedback_gain_degraded: float) -> tuple[np.ndarray, np.ndarray]:
    """``(L_ff, L_fb)`` per sample: normal gains, or ``(0, degraded)`` where flagged."""
    lff = np.where(degraded, 0.0, feedforward_gain)
    lfb = np.where(degraded, feedback_gain_degraded, feedback_gain)
    return lff, lfb


def combined_estimate(forward: np.ndarray, reverse: np.ndarray, lff: np.ndarray,
                      lfb: np.ndarray, dt: float, *, reference: bool = False) -> np.ndarray:
    """T̂_ec of eq. (28) over one segment [N m].

    Parameters
    ----------
    forward : T̂_ec,f [N m]
    reverse : T̂_ec,r [N m]
    lff, lfb : L_ff [-], L_fb [1/s] per sample (:func:`combination_gains`)
    dt : sample interval [s]
    reference : per-sample reference loop
    """
    if reference:
        return _combined_reference(forward, reverse, lff, lfb, dt)
    inc = np.empty(reverse.shape[0], dtype=np.float64)
    inc[0] = 0.0
    np.subtract(reverse[1:], reverse[:-1], out=inc[1:])
    inc *= lff
    r = np.cumsum(inc, out=inc)
    starts = run_starts(lfb)
    a = np.zeros(reverse.shape[0])          # read only at the run starts
    a[starts] = np.exp(-lfb[starts] * dt)
    u = np.subtract(forward, r)
    w = first_order_runs(a, u, forward[0], starts)
    w += r
    return w


def _combined_reference(forward, reverse, lff, lfb, dt):
    """Per-sample loop of eq. (28) in the w-form of the module docstring."""
    tf, tr, gf, gb = forward.tolist(), reverse.tolist(), lff.tolist(), lfb.tolist()
    out = [0.0] * len(tf)
    r = 0.0
    w = tf[0]
    for k in range(len(tf)):
        if k > 0:
            r += gf[k] * (tr[k] - tr[k - 1])   # feedforward of the reverse increment
        out[k] = w + r
        a = float(np.exp(-gb[k] * dt))
        w = a * w + (1.0 - a) * (tf[k] - r)    # feedback over [t_k, t_k+1), ZOH
    return np.asarray(out)
