"""Reverse-direction estimation (§3.2): the clutch torque from the driveline balance.

Eq. (21) solved with the transmission clutch that carries torque::

    T̂_ec,r = -T_m + J_m ω̇_m + J_e1 ω̇_c1 + T̂_o / (i_t1 i_f1)      (22) clutch 1 engaged
    T̂_ec,r = -T_m + J_m ω̇_m + J_e2 ω̇_c2 + T̂_o / (i_t2 i_f2)      (23) clutch 2 engaged
    T̂_o    = J_v ω̇_w + T_v                                          (24)
    T_ec,m = -T_m + J_m ω̇_m                                          (25) neutral

with the road load ``T_v`` of eq. (13) from the *nominal* parameters (grade from
``road_grade`` if logged, else 0). The equation is chosen per sample by
:func:`~clutchcal.estimators.modes.reverse_mode`.

One filter pass
---------------
The inertia terms are the derivative of one angular momentum referred to the motor
shaft, ``q``, built from sample increments so that it never jumps when the ratio or the
engaged shaft changes::

    Δq[k] = J_m Δω_m[k] + J_ec Δω_c[k] + J_v Δω_w[k] / (i_t i_f)[k]

(``Δ`` between samples k-1 and k, terms of the equation in force at k; ``J_ec Δω_c`` is
``J_e1 Δω_c1`` or ``J_e2 Δω_c2``, or ``J_e (i_t i_f) Δω_w`` without shaft speeds). Then

    T̂_ec,r[k] = P^n (Δq / dt + v) [k]

with ``v = -T_m + T_v / (i_t i_f)`` (``-T_m`` in neutral) *at the same sample* as the
backward difference, and ``P^n`` ``n = reverse_filter_order`` equal first-order stages
whose lags add up to ``τ_r = reverse_filter_time_constant``
(:func:`~clutchcal.estimators.derivative.balance_filter`): every term of the balance
goes through the one filter, so a fast motor torque step is not compared with a
lagging acceleration, and none is a sample late against another. ``offline=True``
uses the zero-phase pair of :mod:`.derivative` (``derivative_time_constant``) instead.

Why this filter (measured on the simulated vehicle, production sensors)
-----------------------------------------------------------------------
The wheel speed on CAN is quantized (0.03125 km/h on Hyundai/Kia) and updated every
20 ms; its ``M``-sample average (one bus period) turns the sample-and-hold staircase
into a ramp between updates, and the backward difference of that ramp carries the
quantization as a blue (high-frequency) noise: one step is ~0.026 rad/s / 20 ms of
wheel acceleration, ~7 N m at the clutch in first gear through ``J_v / (i_t i_f)``.
Against that noise the lag is what costs: with the zero-phase filter the reverse RMS
is half the causal first-order one. For a given lag, two critically damped stages
attenuate the noise above their corner as 1/ω² instead of 1/ω, so the same lag
buys more smoothing, or the same smoothing less lag: ``n = 2``, ``τ_r = 40 ms`` (two
bus periods, a corner of 50 rad/s, the quantization's half-sample-rate content at
157 rad/s down ~10x). Paper scenario, seeds 1-3 (RMS, N m): first order with the old
one-sample torque lag τ = 60 ms: reverse 25.8, combined 16.6 = forward; torque aligned,
first order τ = 40 ms: 18.7 / 15.7 (with the current-sample combination of
:mod:`.combined`); ``n = 2``, τ_r = 40 ms: 18.8 / 15.6 (32.5 % better than the scaled
nominal, forward 27.9 %); proving ground 101 / 14.3 against forward 14.6. τ_r 30-50 ms
and ``n`` 1-3 all beat the forward observer; 30 ms is one update too short for ``n = 2``.
The remaining errors are the ones §3.2 names: the offset from ``J_v`` (10 % high in the
nominal model) times the acceleration, and unmodelled loads (brakes, wind, grade, wheel
slip) — which the combination of eq. (28) removes.

Its lag per gear, from the vehicle's own numbers
------------------------------------------------
The figures above are the built-in car in its low gears. The noise one wheel-speed step
``q`` leaves at the clutch scales with ``J_v q / (i_t i_f)``: a heavier vehicle, a
coarser sensor or a top gear's small ratio make it many times larger. So ``τ_r`` is a
floor (``reverse_filter_time_constant``), and per gear the lag is lengthened until that
noise, ``J_v q sqrt(T / (6 τ³)) / (i_t i_f)`` for white quantization error at the update
period ``T`` through ``P^2``, is below ``[observer] reverse_torque_noise``
(:func:`filter_law`; ``q`` from ``wheel_speed_resolution`` or the log,
:func:`wheel_speed_quantum`). The stages' states carry through a gear change; only the
pole switches. In a gear that needs more than the floor, the lag eats the transient
content the wheel side is there for, so clutchcal's eq. (28) runs on the engine side
in it (:func:`.chain.wheel_estimate`; the ``reverse`` row itself keeps the longer lag). Measured
(README, "On more than the built-in vehicle", seed 1, clutchcal's combined RMS): the
rule against one τ_r in every gear, paper 15.58 -> 15.28 N m, heavy plant 14.66 ->
14.00, light 18.57 -> 17.66 (= forward), proving ground 14.27 -> 13.90, heavy 13.41 ->
12.57, light 16.84 -> 16.11; lengthening the lag instead and using every gear was
worse in every case but the paper scenario.

Vehicle acceleration from the input shaft (``shaft_acceleration = 1``, a deviation)
-------------------------------------------------------------------------------------
The TCU's input-shaft speeds are finer (0.5 rpm, i.e. ~10x the wheel speed's
resolution in low gears) and carry no 20 ms latency, so ``ω̇_c / (i_t i_f)`` in place of
``ω̇_w`` in the ``J_v`` term of eq. (24) looks attractive; with it the other inputs are
not delayed (only the slow road load still uses the wheel speed). It is *off* by
default, measured on the simulated vehicle: the input shaft sits on the transmission
side of the drive shafts' torsional compliance (eq. 12), whose mode (~4 Hz, transmission
and engine against the vehicle) makes the light side swing many times more than the
wheels; multiplied by ``J_v / (i_t i_f)^2`` that swing is +-150 N m at the clutch after
every launch and shift (reverse RMS 26 -> 82 N m on the paper scenario). The wheel speed
is on the heavy side and measures ``T_o`` through eq. (6) as the paper intends.
"""

from __future__ import annotations

import numpy as np

from clutchcal.estimators import _wheel_kernels
from clutchcal.estimators._kernels import EMPTY, f64
from clutchcal.estimators.derivative import (
    balance_filter,
    balance_filter_reference,
    derivative_plus_lowpass,
)
from clutchcal.estimators.modes import NEUTRAL, SHAFT1, SHAFT2
from clutchcal.estimators.road_load import coefficients, road_load
from clutchcal.estimators.speed_noise import noise_equivalent_quantum
from clutchcal.params import Params
from clutchcal.signals import quantization_step

__all__ = [
    "alignment",
    "balance_terms",
    "filter_law",
    "filter_time_constants",
    "reverse_torque",
    "reverse_torque_reference",
    "wheel_speed_quantum",
]


def wheel_speed_quantum(wheel_speed: np.ndarray, dt: float, params: Params, *,
                        update_samples: int | None = None) -> float:
    """The wheel speed's noise-equivalent resolution q [rad/s]: its quantization step
    with the noise it carries beyond it
    (:func:`clutchcal.estimators.speed_noise.noise_equivalent_quantum`).

    The grid ``q₀`` is ``[observer] wheel_speed_resolution``, or (0) estimated from the
    log's own steps: the changes over one bus period (``wheel_speed_period``, at least
    one sample, taken every period so that a held sample is not counted twice) give
    :func:`clutchcal.signals.quantization_step` (the one definition) on a quantized
    signal; otherwise (noise and no visible grid) ``q₀ = 0`` and only the noise counts.
    The noise on top of the grid (sensor noise, the tone ring's per-revolution error)
    is, through ``J_v d/dt``, the larger part of the wheel side's error on a production
    wheel speed: on development fleet seed 1100, 0.12–0.13 rad/s noise-equivalent
    against a 0.009–0.058 rad/s grid, where sizing by the grid alone let the tone
    ring's error through the combination as torque (combined 2.5 × forward on one
    vehicle). The built-in scenarios' noise-free wheel speed gives ``q₀`` unchanged.
    ``[observer] wheel_speed_noise`` ≥ 0 gives that noise instead of the log's.
    ``update_samples``: the log's own update period of the wheel speed [samples]
    (:func:`clutchcal.estimators.kalman.sensors.update_period` of its measurements,
    from the bus instants where the log has them); None: ``wheel_speed_period``. A
    period that is not the log's (a catalogue value) would take held samples for new
    ones and their staircase for noise.
    It sizes the reverse filter (:func:`filter_law`) and the combination's wheel-side
    noise (:func:`clutchcal.estimators.paper.combined.quantization_noise`). Returns 0
    when there are too few changes to tell.
    """
    obs = params.observer
    ww = np.asarray(wheel_speed, dtype=np.float64)
    if update_samples is not None:
        m = max(1, int(update_samples))
    else:
        m = max(1, int(round(obs.wheel_speed_period / dt))) if dt > 0 else 1
    x = ww[::m]
    x = x[np.isfinite(x)]
    if obs.wheel_speed_resolution > 0:
        q = float(obs.wheel_speed_resolution)
    else:
        d = np.diff(x)
        nz = np.abs(d[d != 0.0])
        if nz.size < 20:
            return 0.0
        q = quantization_step(nz)
    if obs.wheel_speed_noise >= 0:
        return float(np.sqrt(q * q + 12.0 * obs.wheel_speed_noise ** 2))
    return noise_equivalent_quantum(x, m * dt if dt > 0 else obs.wheel_speed_period, q)


def filter_law(params: Params, quantum: float) -> tuple[float, float]:
    """``(τ_min, c)`` of the reverse filter's lag per gear, ``τ_r(R) = max(τ_min, c
    R^(-2/3))`` [s], ``R = i_t i_f`` (``τ_min`` in neutral).

    The quantization of the wheel speed (step ``q``, one update every ``T``), as a
    white error of variance ``q²/12`` at the update rate, differentiated and filtered by
    ``P^2`` (two stages of ``τ/2``) leaves an acceleration noise of standard deviation
    ``q sqrt(T / (6 τ³))`` [rad/s²], i.e. ``J_v q sqrt(T / (6 τ³)) / R`` [N m] at the
    clutch. Keeping that below ``σ = [observer] reverse_torque_noise`` takes ``τ >=
    (T/6)^(1/3) (J_v q / (R σ))^(2/3)``. ``τ_min = reverse_filter_time_constant``. With
    ``σ = 0`` or ``q = 0``, ``c = 0`` (one τ_r in every gear).
    """
    obs = params.observer
    tau_min = float(obs.reverse_filter_time_constant)
    sigma = float(obs.reverse_torque_noise)
    period = float(obs.wheel_speed_period)
    if sigma <= 0 or quantum <= 0 or period <= 0:
        return tau_min, 0.0
    jv = params.vehicle.equivalent_inertia
    return tau_min, float((period / 6.0) ** (1 / 3) * (jv * quantum / sigma) ** (2 / 3))


def filter_time_constants(mode: np.ndarray, ratio: np.ndarray, law: tuple[float, float]
                          ) -> np.ndarray:
    """τ_r per sample [s] from :func:`filter_law` (``τ_min`` in neutral)."""
    tau_min, c = law
    r = np.where(np.asarray(mode) != NEUTRAL, np.asarray(ratio, dtype=np.float64), np.inf)
    with np.errstate(divide="ignore"):
        return np.maximum(tau_min, c * r ** (-2.0 / 3.0))


def alignment(dt: float, params: Params) -> tuple[int, int]:
    """``(M, D)``: wheel-speed averaging length and the delay of the other inputs [samples].

    ``M = round(wheel_speed_period / dt)`` (at least 1); ``D = round(wheel_speed_latency
    / dt + (M - 1) / 2)``: the wheel speed's age plus the averaging's group delay. A half
    sample (20 ms latency + 5 ms averaging at 100 Hz) is rounded *up*, by an explicit
    rule with a tolerance: Python's round-half-to-even would flip between 2 and 3 with
    the last bit of the logged sample interval.
    """
    obs = params.observer
    m = max(1, int(round(obs.wheel_speed_period / dt)))
    d = max(0, int(np.floor(obs.wheel_speed_latency / dt + (m - 1) / 2 + 0.5 + 1e-9)))
    return m, d


def balance_terms(motor_torque: np.ndarray, motor_speed: np.ndarray,
                  wheel_speed: np.ndarray, mode: np.ndarray, ratio: np.ndarray,
                  dt: float, params: Params, *, shaft1: np.ndarray | None = None,
                  shaft2: np.ndarray | None = None,
                  road_grade: np.ndarray | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """``(q, v)`` of the module docstring: momentum [N m s] and torque [N m].

    The wheel speed enters as its average over the last ``M`` samples (increments
    ``(ω_w[k] - ω_w[k-M]) / M``); every other input is delayed by ``D`` samples
    (:func:`alignment`), ``dt`` being the sample interval.
    """
    dl, veh = params.driveline, params.vehicle
    je1, je2 = dl.input_inertia
    m_avg, d = alignment(dt, params)
    shafts = shaft1 is not None and shaft2 is not None
    if not (shafts and params.observer.shaft_acceleration > 0.5):   # the wheel-speed form
        return _balance_compiled(motor_torque, motor_speed, wheel_speed, mode, ratio,
                                 params, m_avg, d, shaft1 if shafts else None,
                                 shaft2 if shafts else None, road_grade)
    # the shaft form (the vehicle acceleration from the engaged input shaft): nothing
    # is delayed, only the road load still takes the averaged wheel speed
    inv_r = np.where(mode != NEUTRAL, 1.0 / ratio, 0.0)
    n = motor_speed.shape[0]
    dq = np.zeros(n)
    if n > 1:
        dww = np.empty(n - 1)             # increments of the M-sample average, k = 1..n-1
        lag = wheel_speed[:-m_avg] if m_avg < n else np.empty(0)
        k0 = min(m_avg, n) - 1            # increments with k < M reach back before 0
        dww[:k0] = (wheel_speed[1:k0 + 1] - wheel_speed[0]) / m_avg
        dww[k0:] = (wheel_speed[m_avg:] - lag) / m_avg
        dq[1:] = dl.motor_inertia * np.diff(motor_speed)
        jv = veh.equivalent_inertia * inv_r[1:] ** 2
        dq[1:] += np.where(mode[1:] == SHAFT1, (je1 + jv) * np.diff(shaft1),
                           np.where(mode[1:] == SHAFT2, (je2 + jv) * np.diff(shaft2), 0.0))
    q = np.cumsum(dq)
    ww_avg = wheel_speed[0] + np.concatenate(([0.0], np.cumsum(dww))) if n > 1 else wheel_speed
    v = road_load(ww_avg, params.vehicle, road_grade) * inv_r - motor_torque
    return q, v


def _balance_compiled(motor_torque, motor_speed, wheel_speed, mode, ratio, params,
                      m_avg, d, shaft1, shaft2, road_grade, *, dt=1.0,
                      law=(0.0, 0.0), filter_order=0, out=None):
    """:func:`balance_terms` (wheel-speed form) in one compiled pass
    (:func:`._wheel_kernels.balance`): the delayed inputs are read ``d`` samples back, never
    copied. Returns ``(q, v)``, or with ``filter_order = n >= 1`` ``P^n (Δq / dt + v)``
    alone (into ``out``), the lag per gear by ``law`` (:func:`filter_law`)."""
    dl, veh = params.driveline, params.vehicle
    rl = coefficients(veh)
    je1, je2 = dl.input_inertia
    n = motor_speed.shape[0]
    dq = np.empty(n) if out is None else out
    v = np.empty(n if filter_order == 0 else 0)
    shafts = shaft1 is not None and shaft2 is not None
    _wheel_kernels.balance(
        f64(motor_torque), f64(motor_speed), f64(wheel_speed),
        np.ascontiguousarray(mode, dtype=np.int8), f64(ratio),
        f64(shaft1) if shafts else EMPTY, f64(shaft2) if shafts else EMPTY,
        EMPTY if road_grade is None else f64(road_grade), int(m_avg), int(d),
        float(dl.motor_inertia), float(je1), float(je2), float(veh.equivalent_inertia),
        rl["wheel_radius"], rl["roll_gain"], rl["roll_speed"], rl["drag_gain"],
        rl["weight"], float(dt), float(law[0]), float(law[1]), int(filter_order), dq, v)
    if filter_order:
        return dq
    return np.cumsum(dq, out=dq), v


def reverse_torque(motor_torque: np.ndarray, motor_speed: np.ndarray,
                   wheel_speed: np.ndarray, mode: np.ndarray, ratio: np.ndarray,
                   dt: float, params: Params, *, shaft1: np.ndarray | None = None,
                   shaft2: np.ndarray | None = None, road_grade: np.ndarray | None = None,
                   offline: bool = False, reference: bool = False,
                   quantum: float | None = None,
                   out: np.ndarray | None = None) -> np.ndarray:
    """T̂_ec,r of eq. (22)–(25) over one segment [N m].

    Parameters
    ----------
    motor_torque : T_m [N m]
    motor_speed : ω_m [rad/s]
    wheel_speed : ω_w [rad/s]
    mode : equation per sample (:func:`~clutchcal.estimators.modes.reverse_mode`)
    ratio : i_t i_f of the engaged gear (:func:`~clutchcal.estimators.modes.engaged_ratio`)
    dt : sample interval [s]
    params : nominal model (J_m, J_e1, J_e2, J_v, eq. 13 road load)
    shaft1, shaft2 : ω_c1, ω_c2 [rad/s], or None (then ``ω_c = i_t i_f ω_w``)
    road_grade : θ_road [rad], or None (0)
    offline : zero-phase derivative (non-causal)
    reference : the plain per-sample loop :func:`reverse_torque_reference` (no shared code
        with the fast path but :func:`alignment` and :func:`filter_law`)
    quantum : the wheel speed's resolution q [rad/s] (:func:`wheel_speed_quantum`; None:
        estimated from this segment)
    out : (n,) array the fast (compiled, causal) path writes into, or None

    The fast path is one compiled pass (:func:`._wheel_kernels.balance`), the filter ``P^n``
    run as ``n`` first-order stages like :func:`~.derivative.balance_filter_reference`,
    its lag per gear by :func:`filter_law`. The shaft form
    (``shaft_acceleration = 1``) keeps ``reverse_filter_time_constant`` in every gear.
    """
    obs = params.observer
    tau, order = obs.reverse_filter_time_constant, obs.reverse_filter_order
    m_avg, d = alignment(dt, params)
    if quantum is None:
        quantum = wheel_speed_quantum(wheel_speed, dt, params)
    law = filter_law(params, quantum)
    if reference and not offline:
        return reverse_torque_reference(motor_torque, motor_speed, wheel_speed, mode,
                                        ratio, dt, params, shaft1=shaft1, shaft2=shaft2,
                                        road_grade=road_grade, quantum=quantum)
    if offline:
        q, v = balance_terms(motor_torque, motor_speed, wheel_speed, mode, ratio, dt, params,
                             shaft1=shaft1, shaft2=shaft2, road_grade=road_grade)
        return derivative_plus_lowpass(q, v, dt, obs.derivative_time_constant, offline=True)
    shafts = shaft1 is not None and shaft2 is not None
    if not reference and not (shafts and obs.shaft_acceleration > 0.5):
        # balance and P^n (dq/dt + v) in one compiled pass
        n_st = max(1, int(round(order)))
        return _balance_compiled(motor_torque, motor_speed, wheel_speed, mode, ratio,
                                 params, m_avg, d, shaft1 if shafts else None,
                                 shaft2 if shafts else None, road_grade, dt=dt,
                                 law=law, filter_order=n_st, out=out)
    q, v = balance_terms(motor_torque, motor_speed, wheel_speed, mode, ratio, dt, params,
                         shaft1=shaft1, shaft2=shaft2, road_grade=road_grade)
    dq = np.zeros_like(q)
    dq[1:] = np.diff(q)
    if reference:
        return balance_filter_reference(dq, v, dt, tau, order)
    return balance_filter(dq, v, dt, tau, order, scratch=True)


def reverse_torque_reference(motor_torque, motor_speed, wheel_speed, mode, ratio, dt,
                             params, *, shaft1=None, shaft2=None, road_grade=None,
                             quantum=None):
    """Plain per-sample loop of eq. (22)–(25), independent of the compiled balance:
    the averaged wheel speed, the delayed inputs, the momentum increments and the road
    load (:func:`clutchcal.estimators.road_load.road_load`) computed sample by sample,
    then ``n`` filter stages with the per-gear lag of :func:`filter_law`; for tests of
    the fast path. The shaft form (``shaft_acceleration = 1``) is not covered."""
    dl, veh = params.driveline, params.vehicle
    m_avg, d = alignment(dt, params)
    if quantum is None:
        quantum = wheel_speed_quantum(wheel_speed, dt, params)
    raw_w = wheel_speed.tolist()
    n = len(raw_w)
    # the wheel speed averaged over the last M samples (the first one before the start)
    ww = [sum(raw_w[max(j, 0)] for j in range(k - m_avg + 1, k + 1)) / m_avg
          for k in range(n)]
    grade = None if road_grade is None else np.asarray(
        [road_grade[max(k - d, 0)] for k in range(n)])
    tv = road_load(np.asarray(ww), params.vehicle, grade).tolist()

    def late(x):
        return None if x is None else [x[max(k - d, 0)] for k in range(n)]

    tm, wm = late(motor_torque.tolist()), late(motor_speed.tolist())
    md, rt = late(mode.tolist()), late(ratio.tolist())
    s1 = late(shaft1.tolist()) if shaft1 is not None else None
    s2 = late(shaft2.tolist()) if shaft2 is not None else None
    dqs = [0.0] * n
    vs = [0.0] * n
    for k in range(n):
        m = md[k]
        if k > 0:
            dq = dl.motor_inertia * (wm[k] - wm[k - 1])
            if m != NEUTRAL:
                dq += veh.equivalent_inertia * (ww[k] - ww[k - 1]) / rt[k]
                je = dl.input_inertia[0] if m == SHAFT1 else dl.input_inertia[1]
                if s1 is not None:
                    sh = s1 if m == SHAFT1 else s2
                    dq += je * (sh[k] - sh[k - 1])
                else:
                    dq += je * rt[k] * (ww[k] - ww[k - 1])
            dqs[k] = dq
        vs[k] = -tm[k] + (tv[k] / rt[k] if m != NEUTRAL else 0.0)
    # the filter: n stages of tau/n on dq/dt + v, at rest on v[0], tau per gear
    taus = filter_time_constants(np.asarray(md), np.asarray(rt), filter_law(params, quantum))
    return balance_filter_reference(np.asarray(dqs), np.asarray(vs), dt, taus,
                                    params.observer.reverse_filter_order)
