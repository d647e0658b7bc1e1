"""What the physics of a slipping clutch says about its torque, whatever estimated it.

While the engine clutch slips, its torque is dry (Coulomb) friction: it acts in the
direction of the slip, from the faster side to the slower one, so
``sign(T_ec) = sign(ω_e − ω_m)``, and it is at most the clutch's capacity, which the
transmission controller logs as ``clutch_torque_nominal`` (the clutch map's value for
the actuator's position; its error is the map's, ``[kalman] capacity_factor`` and
``capacity_margin``). No estimator of §3 knows this: on the built-in paper drive the
forward observer leaves these bounds on 31 of the 39 samples where they apply, the
Kalman filter on 23, the true torque on none (proving ground 33 / 23 / 0 of 42;
development fleet seed 1100, two vehicles: 29-42 / 14-22 / 0 of 54-55).

:func:`slip_bounds` is that constraint, sample by sample, and :func:`project` applies
it to an estimate: estimate projection onto the constraint set (D. Simon, "Kalman
filtering with state constraints: a survey of linear and nonlinear algorithms", IET
Control Theory & Applications 4(8), 2010): where the constraint holds for the truth,
the projected estimate is never farther from it than the unprojected one. The rows of
clutchcal's own (``combined``, ``kalman``, ``smoother``) are projected
(:func:`clutchcal.estimators.run.run_estimators`); the paper's rows are left as the
paper defines them.

The sign is only trusted where the logged slip exceeds ``[modes] slip_sign_speed``:
the two speeds arrive on the bus with different latencies, so near the lock point the
logged slip can have the other sign than the true one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from clutchcal.params import Params
from clutchcal.signals import CLUTCH_SLIPPING, Log

__all__ = ["SlipBounds", "slip_bounds", "log_slip_bounds", "project"]


@dataclass(frozen=True)
class SlipBounds:
    """The bounds of the clutch torque where they say something.

    Attributes
    ----------
    lower, upper : (n,) [N m] bounds (−inf / +inf where unconstrained)
    active : (n,) bool where either is finite (the clutch slips and its slip is beyond
        ``slip_sign_speed``)
    """

    lower: np.ndarray
    upper: np.ndarray
    active: np.ndarray


def slip_bounds(log: Log, params: Params, clutch_state: np.ndarray) -> SlipBounds | None:
    """The sign and capacity bounds of the clutch torque (module docstring).

    Parameters
    ----------
    log : the log (``engine_speed``, ``motor_speed``; ``clutch_torque_nominal`` if
        logged)
    params : ``[modes] slip_sign_speed`` [rad/s] (0: off) and ``[kalman]
        capacity_factor``, ``capacity_margin``
    clutch_state : (n,) the engine clutch state confirmed by the speeds
        (:func:`clutchcal.estimators.modes.log_clutch_state`)

    Returns
    -------
    SlipBounds or None
        None where the constraint is off or the log lacks either speed.
    """
    d = params.modes.slip_sign_speed
    if d <= 0 or "engine_speed" not in log or "motor_speed" not in log:
        return None
    slip = log["engine_speed"] - log["motor_speed"]
    n = slip.shape[0]
    with np.errstate(invalid="ignore"):
        active = (np.asarray(clutch_state) == CLUTCH_SLIPPING) & (np.abs(slip) > d)
        cap = np.full(n, np.inf)
        tu = params.kalman
        if "clutch_torque_nominal" in log and tu.capacity_factor > 0:
            c = np.abs(log["clutch_torque_nominal"]) * tu.capacity_factor + tu.capacity_margin
            cap = np.where(np.isfinite(c), c, np.inf)
        positive = slip > 0
    lower = np.where(active, np.where(positive, 0.0, -cap), -np.inf)
    upper = np.where(active, np.where(positive, cap, 0.0), np.inf)
    return SlipBounds(lower, upper, active)


def log_slip_bounds(log: Log, params: Params, clutch_state: np.ndarray | None = None
                    ) -> SlipBounds | None:
    """:func:`slip_bounds` with the clutch state of the log
    (:func:`clutchcal.estimators.modes.log_clutch_state`) where ``clutch_state`` is
    None; None where neither gives one or no sample is bounded."""
    from clutchcal.estimators.modes import log_clutch_state

    if clutch_state is None:
        clutch_state = log_clutch_state(log, params.modes)
    if clutch_state is None:
        return None
    b = slip_bounds(log, params, clutch_state)
    return b if b is not None and b.active.any() else None


def project(estimate: np.ndarray, bounds: SlipBounds | None) -> np.ndarray:
    """``estimate`` clipped into ``bounds`` (a new array; the same values where the
    bounds are inactive, NaN kept); ``estimate`` itself with no bounds."""
    if bounds is None or not bounds.active.any():
        return estimate
    with np.errstate(invalid="ignore"):
        return np.clip(estimate, bounds.lower, bounds.upper)
