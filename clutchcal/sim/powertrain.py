"""Engine and motor characteristics of the simulated vehicle (eq. 7)."""

from __future__ import annotations

from bisect import bisect_right

from clutchcal.params import RPM
from clutchcal.sim.truth import TrueVehicle



class EngineMap:
    """Full-load torque curve and friction of the engine, eq. (7).

    The net torque is ``T_e = α T_ind,max(ω) - T_f(ω)``, with the indicated full-load
    torque ``T_ind,max = T_wot(ω) + T_f(ω)`` and friction ``T_f = c0 + c2 ω²``; ``α`` is
    the throttle (load) in [0, 1]. Written for scalars: the simulator calls it per step.
    """

    def __init__(self, truth: TrueVehicle):
        pts = truth.engine_max_torque_rpm
        self._w = [p[0] * RPM for p in pts]
        self._t = [p[1] for p in pts]
        self.c0, self.c2 = truth.engine_friction

    def wot(self, w: float) -> float:
        """Full-load net torque at speed ``w`` [rad/s] -> [N m] (linear in the table)."""
        xs, ys = self._w, self._t
        if w <= xs[0]:
            return ys[0]
        if w >= xs[-1]:
            return ys[-1]
        i = bisect_right(xs, w) - 1
        f = (w - xs[i]) / (xs[i + 1] - xs[i])
        return ys[i] + f * (ys[i + 1] - ys[i])

    def friction(self, w: float) -> float:
        """Friction torque magnitude at ``w`` [N m] (c0 + c2 ω²)."""
        return self.c0 + self.c2 * w * w

    def indicated_max(self, w: float) -> float:
        """Indicated torque at full load [N m]."""
        return self.wot(w) + self.friction(w)

    def load_for(self, torque: float, w: float) -> float:
        """The load α in [0, 1] that gives net ``torque`` at ``w`` in steady state."""
        a = (torque + self.friction(w)) / self.indicated_max(w)
        return 0.0 if a < 0.0 else (1.0 if a > 1.0 else a)


def motor_limit(truth: TrueVehicle, w: float) -> float:
    """Largest motor torque magnitude at speed ``w`` [N m]: torque, then power limited."""
    aw = abs(w)
    if aw * truth.motor_max_torque <= truth.motor_max_power:
        return truth.motor_max_torque
    return truth.motor_max_power / aw
