"""The road load ``T_v`` of eq. (13), at the wheel: one model for every estimator.

    T_v = r_w (K_rr m_v g cos θ s(v_x) + ½ ρ C_d A v_x |v_x| + m_v g sin θ)      (13)

with ``v_x = r_w ω_w`` and ``s(v) = clip(v / v_0, -1, 1)``: rolling resistance takes
the sign of the speed and fades linearly to zero below :data:`ROLLING_FADE_SPEED`
(static friction at standstill carries no rolling-resistance torque; a sign function
would put ``K_rr m g r_w`` ≈ 50 N m steps at the wheel into every stop). The reverse
path (:mod:`.reverse`, and its compiled balance :func:`._wheel_kernels.balance`, which
computes exactly this, from :func:`coefficients`) and the Kalman model use it; both
compute it at the wheel and divide by the ratio afterwards, so a gear change is not a
jump in the load.
"""

from __future__ import annotations

import numpy as np

from clutchcal.params import G, Vehicle

#: Speed [m/s] below which rolling resistance fades linearly to zero.
ROLLING_FADE_SPEED = 0.1


def coefficients(vehicle: Vehicle) -> dict[str, float]:
    """The constants of eq. (13) as the compiled balance takes them: ``roll_gain = K_rr
    m g`` [N], ``roll_speed = v_0`` [m/s], ``drag_gain = ρ C_d A / 2`` [kg/m],
    ``weight = m g`` [N], ``wheel_radius`` [m]."""
    return {"roll_gain": float(vehicle.rolling_resistance * vehicle.mass * G),
            "roll_speed": ROLLING_FADE_SPEED,
            "drag_gain": float(0.5 * vehicle.air_density * vehicle.drag_area),
            "weight": float(vehicle.mass * G),
            "wheel_radius": float(vehicle.wheel_radius)}


def road_load(wheel_speed: np.ndarray, vehicle: Vehicle,
              road_grade: np.ndarray | None = None, *,
              out: np.ndarray | None = None) -> np.ndarray:
    """T_v of eq. (13) at the wheel [N m] (module docstring), from the nominal vehicle.

    Parameters
    ----------
    wheel_speed : ω_w [rad/s]
    vehicle : ``[vehicle]`` of the parameter file (m_v, r_w, K_rr, C_d A, ρ)
    road_grade : θ [rad], or None (level road)
    out : (n,) array to write into, or None
    """
    c = coefficients(vehicle)
    ww = np.asarray(wheel_speed, dtype=np.float64)
    v = c["wheel_radius"] * ww
    roll = np.divide(v, ROLLING_FADE_SPEED)
    np.minimum(roll, 1.0, out=roll)
    np.maximum(roll, -1.0, out=roll)
    roll *= c["roll_gain"]
    force = np.abs(v)
    force *= v
    force *= c["drag_gain"]
    if road_grade is None:
        force += roll
    else:
        th = np.asarray(road_grade, dtype=np.float64)
        force += roll * np.cos(th) + c["weight"] * np.sin(th)
    if out is None:
        force *= c["wheel_radius"]
        return force
    np.multiply(force, c["wheel_radius"], out=out)
    return out
