"""Driveline Kalman filter and Rauch–Tung–Striebel smoother of the engine clutch torque.

Beyond the paper: where eq. (28) blends two one-sided estimates with a fixed
complementary filter, this estimator fuses the engine side (engine speed, the scaled
nominal engine torque with an engine-torque error state), the motor side (motor speed
and torque) and the wheel side (wheel speed, eq. 13 road load with a disturbance state)
in one mode-switched linear model of eq. (1)–(13) (:mod:`.kalman_model`), and
reconstructs the clutch torque optimally for that model: causally (:func:`kalman_filter`)
and, offline, forward and backward in time (:func:`rts_smoother`).

What it assumes about the vehicle is in the parameter file: the driveline and vehicle
tables, ``[driveline] shaft_stiffness``/``shaft_damping`` (eq. 12), the wheel-speed
sensor's ``[observer] wheel_speed_latency``/``wheel_speed_period`` and the noise model
``[kalman]`` (:class:`clutchcal.params.Kalman`).

Raster-free: a measured speed updates the filter only at its new samples (a bus value;
held and interpolated samples are not measurements, :mod:`.kalman_sensors`), with the
noise of one measurement; the process noise scales with the step. The same drive logged
at 50 Hz or 1 kHz, or resampled, gives the same estimate to within its sampling.

Robust: a wheel-speed measurement whose normalized innovation squared exceeds
``[kalman] nis_gate`` (wheel slip, spin before a TCS flag, a model the wheel side does
not follow) is not used; where no wheel speed was used for two of its periods, or the
wheel is cut from the driveline (neutral, a shift) or de-weighted (brake, ABS, TCS),
the estimate runs on the engine side alone (``engine_only``, noted). With the engine
clutch locked and the wheel side coupled (not degraded), the clutch torque is the
engine side's algebraic value and the model cannot tell the engine torque error from
the wheel side's model errors (J_M, J_v, shaft, road load, grade): there the slow part
of the estimate, below ``1/(2π [kalman] locked_crossover_time)``, is the forward
observer's (eq. 15-16) and the fast part the model's (:func:`.kalman_guard.engine_side_slow`;
causal for the filter, zero phase for the smoother; noted). Where an estimate
leaves physical bounds (non-finite, beyond ``divergence_factor`` times the log's
engine plus motor torque, or, where the log has the clutch's nominal capacity, beyond
``capacity_factor`` times it plus ``capacity_margin``) the forward observer's estimate
stands in, and the note says how much of the log that was.

Two implementations of the same recursion:

- ``method="fast"`` (default): compiled kernels (:mod:`._kalman_kernels`), held
  samples jumped over (F^g, Σ F^j G), the covariance propagated lazily between
  measurements and reused once a periodic bus schedule has converged
  (:data:`REUSE_TOL` relative); the smoother in the modified Bryson–Frazier form,
  anchored to the filter's covariance at its updates;
- ``method="exact"``: the per-sample numpy reference, full predict (``F P Fᵀ + Q``
  every sample) and update (the engine and motor speeds jointly, then the gated wheel
  speed; Joseph form) and the classic RTS backward pass, as filterpy computes them
  (tests/estimators/test_kalman.py).

The torque constant C_i (eq. 26) scales the nominal engine torque; ``None`` estimates it
from the log's neutral idle charging (eq. 25, :func:`.modes.estimate_torque_constant`)
and falls back to 1.0 without such phases. Every log segment (between gaps) restarts the
filter.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np
from threadpoolctl import threadpool_limits

from clutchcal.estimators.kalman.bands import (
    clutch_torque_variance,
    inertia_variance,
    lag_variance,
    switch_variance,
)
from clutchcal.estimators.kalman.guard import (
    bounded,
    capacity_bound,
    engine_side_slow,
    locked_coupled,
)
from clutchcal.estimators.kalman.guard import torque_bound as _torque_bound
from clutchcal.estimators.kalman.model import (
    COUPLED,
    IWE,
    IWM,
    IWS,
    MEASUREMENTS,
    N_STATE,
    STATES,
    ModelData,
    measurement_masks,
    prepare,
)
from clutchcal.params import Kalman, Params
from clutchcal.signals import CLUTCH_OPEN, Log

__all__ = ["kalman_filter", "rts_smoother", "kalman_estimate", "KalmanResult",
           "Kalman", "filter_exact", "smoother_exact", "filter_fast",
           "smoother_fast", "clutch_output", "STATES"]

#: The state each measurement observes, and the channel gated on its NIS (wheel).
MEAS_STATE = np.array([IWE, IWM, IWS], dtype=np.int64)
GATED = 2
#: Relative agreement of two prior covariances for the fast path to reuse gains (0: no
#: reuse). Safe because the smoother is anchored to the filter's covariance at its
#: updates (the measurements behind this value are on docs/results/variations.md).
REUSE_TOL = 1e-8


@dataclass(frozen=True)
class KalmanResult:
    """What :func:`kalman_estimate` computed.

    Attributes
    ----------
    time : (n,) [s]
    clutch_torque : (n,) filtered (causal) clutch torque estimate [N m]
    clutch_torque_smoothed : (n,) RTS-smoothed estimate [N m], or None
    states : (n, 9) filtered states (:data:`STATES`), or None when not kept
    torque_constant : C_i used
    method : ``"fast"`` or ``"exact"``
    modes : number of distinct model modes; switches : number of mode switches
    noise : σ of one measurement used [rad/s]
    engine_only : (n,) bool, where the estimate ran on the engine side alone
    fallback : (n,) bool per estimate (``"kalman"``, ``"smoother"``): where it
        diverged and the forward estimate stands in
    wheel_rejected : wheel-speed measurements the NIS gate did not use, and
        ``wheel_measurements`` the new wheel-speed samples
    notes : one line per estimate on the above
    std : estimate (``"kalman"``, ``"smoother"``) -> (n,) σ of its clutch torque
        [N m], the band of :func:`.bands.clutch_torque_variance` (one variance per sample)
    innovations : measured speed (``"engine_speed"``, ``"motor_speed"``,
        ``"wheel_speed"``) -> ``(ν/s, s)``, two arrays over the measurements the filter
        used (ν the innovation [rad/s], s its predicted variance [rad²/s²]): the
        normalized innovation squared is ``(ν/s)² s``
        (:func:`clutchcal.evaluation.health.nis_by_sensor`); empty for ``"exact"``
    torque_constant_stderr : σ of C_i that the bands carry
    look_ahead : [s] how far ahead of t the filter's estimate at t reads the log (the
        engine signals aligned by their delay, ``[kalman] engine_delay_align``; 0:
        causal)
    """

    time: np.ndarray
    clutch_torque: np.ndarray
    clutch_torque_smoothed: np.ndarray | None
    states: np.ndarray | None
    torque_constant: float
    method: str
    modes: int
    switches: int
    noise: dict = field(default_factory=dict)
    engine_only: np.ndarray | None = None
    fallback: dict = field(default_factory=dict)
    wheel_rejected: int = 0
    wheel_measurements: int = 0
    notes: tuple = ()
    std: dict = field(default_factory=dict)
    innovations: dict = field(default_factory=dict)
    torque_constant_stderr: float = float("nan")
    look_ahead: float = 0.0


def _mask(md: ModelData) -> np.ndarray:
    if md.mask is None:
        return np.full(md.u.shape[0], 7, dtype=np.uint8)
    return md.mask


# -- per-sample reference (plain numpy) --------------------------------------------

def filter_exact(md: ModelData, *, gate: float = 0.0):
    """Time-varying Kalman filter, per sample, in filterpy's order.

    Sample 0 is updated from the prior (x0, P0); for k ≥ 1 the prediction uses the mode
    of sample k−1 (``F x + G u_{k−1}``, ``F P Fᵀ + Q``) and the update the mode of
    sample k, with the measurements new at k (``md.mask``): engine and motor speed
    jointly, then the wheel speed unless its NIS exceeds ``gate`` (> 0). Joseph form.

    Returns
    -------
    xf, Pf : filtered states (n, 9) and covariances (n, 9, 9); also Pp, the predicted
    covariances, and acc (n,) bool, where a wheel speed was used
    """
    n = md.u.shape[0]
    mask = _mask(md)
    xf = np.zeros((n, N_STATE))
    Pf = np.zeros((n, N_STATE, N_STATE))
    Pp = np.zeros((n, N_STATE, N_STATE))
    acc = np.zeros(n, dtype=bool)
    x, P = md.x0.copy(), md.P0.copy()
    eye = np.eye(N_STATE)

    def update(x, P, rows, R):
        H = mo.H[rows]
        S = H @ P @ H.T + R
        K = P @ H.T @ np.linalg.inv(S)
        x = x + K @ (md.y[k, rows] - H @ x)
        IKH = eye - K @ H
        return x, IKH @ P @ IKH.T + K @ R @ K.T

    for k in range(n):
        if k:
            mo = md.modes[md.mode[k - 1]]
            x = mo.F @ x + mo.G @ md.u[k - 1]
            P = mo.F @ P @ mo.F.T + mo.Q
        Pp[k] = P
        mo = md.modes[md.mode[k]]
        rows = [j for j in (0, 1) if (mask[k] >> j) & 1]
        if rows:
            x, P = update(x, P, rows, mo.R[np.ix_(rows, rows)])
        if (mask[k] >> GATED) & 1:
            s = mo.H[GATED] @ P @ mo.H[GATED] + mo.R[GATED, GATED]
            nu = md.y[k, GATED] - mo.H[GATED] @ x
            if not (gate > 0 and nu * nu > gate * s):
                x, P = update(x, P, [GATED], mo.R[GATED:, GATED:])
                acc[k] = True
        xf[k], Pf[k] = x, P
    return xf, Pf, Pp, acc


def smoother_exact(md: ModelData, xf: np.ndarray, Pf: np.ndarray, Pp: np.ndarray):
    """RTS smoother of :func:`filter_exact`'s output (filterpy's ``rts_smoother``
    with the known inputs added to the prediction).

    Returns
    -------
    xs, Ps : smoothed states and covariances
    """
    n = xf.shape[0]
    xs, Ps = xf.copy(), Pf.copy()
    for k in range(n - 2, -1, -1):
        mo = md.modes[md.mode[k]]
        J = Pf[k] @ mo.F.T @ np.linalg.inv(Pp[k + 1])
        xs[k] = xf[k] + J @ (xs[k + 1] - (mo.F @ xf[k] + mo.G @ md.u[k]))
        Ps[k] = Pf[k] + J @ (Ps[k + 1] - Pp[k + 1]) @ J.T
    return xs, Ps


def clutch_output(md: ModelData, x: np.ndarray) -> np.ndarray:
    """The clutch torque [N m] of states ``x`` (n, 9): ``h x + d u`` of each mode."""
    out = np.empty(x.shape[0])
    for i, mo in enumerate(md.modes):
        sel = md.mode == i
        out[sel] = x[sel] @ mo.h + md.u[sel] @ mo.d
    return out


# -- compiled fast path ------------------------------------------------------------

@dataclass
class _Run:
    """What the smoother needs of the fast filter, and its counts."""

    tables: dict
    yf: np.ndarray
    events: int
    groups: tuple
    accepted: np.ndarray
    rejected: int


def _stack(md: ModelData, L: int) -> dict:
    """The per-mode arrays of the kernels (:mod:`._kalman_kernels`), for g ≤ L:
    ``pow_f`` F^g, ``pow_q`` Σ_{j<g} F^j Q F^jᵀ, ``pow_g`` Σ_{j<g} F^j G, ``hpf``
    h F^g, ``hpg`` h pow_g, ``cq`` F^r pow_q[g] hᵀ (g + r ≤ L), and R, h, d."""
    M = len(md.modes)
    F = np.array([mo.F for mo in md.modes])
    G = np.array([mo.G for mo in md.modes])
    Q = np.array([mo.Q for mo in md.modes])
    h = np.ascontiguousarray([mo.h for mo in md.modes])
    pf = np.empty((M, L + 1, N_STATE, N_STATE))
    pq = np.empty((M, L + 1, N_STATE, N_STATE))
    pg = np.empty((M, L + 1, N_STATE, G.shape[2]))
    pf[:, 0], pq[:, 0], pg[:, 0] = np.eye(N_STATE), 0.0, 0.0
    Ft = F.transpose(0, 2, 1)
    for g in range(1, L + 1):
        pf[:, g] = F @ pf[:, g - 1]
        pq[:, g] = F @ pq[:, g - 1] @ Ft + Q
        pg[:, g] = pf[:, g - 1] @ G + pg[:, g - 1]
    hpf = np.einsum("ma,mgab->mgb", h, pf)
    hpg = np.einsum("ma,mgab->mgb", h, pg)
    qh = np.einsum("mgab,mb->mga", pq, h)                  # pow_q[g] hᵀ
    cq = np.ascontiguousarray(np.einsum("mrab,mgb->mgra", pf, qh))
    hqh = np.ascontiguousarray(np.einsum("ma,mga->mg", h, qh))   # h pow_q[g] hᵀ
    return {"hqh": hqh, "R": np.ascontiguousarray([np.diag(mo.R) for mo in md.modes]), "h": h,
            "d": np.ascontiguousarray([mo.d for mo in md.modes]), "pow_f": pf,
            "pow_q": pq, "pow_g": pg, "hpf": np.ascontiguousarray(hpf),
            "hpg": np.ascontiguousarray(hpg), "cq": cq}


def filter_fast(md: ModelData, *, gate: float = 0.0, out: np.ndarray | None = None,
                keep_states: bool = False, var_out: np.ndarray | None = None):
    """The compiled filter (:func:`._kalman_kernels.kf_filter`) over one segment.

    ``var_out`` (n,), if given, receives the filtered variance of the clutch torque
    ``h P_k hᵀ`` [N² m²] per sample (the model's own; see :func:`kalman_estimate` for
    what the published band adds).

    Returns
    -------
    y : (n,) clutch torque [N m]; X : (n, 9) states or None; trace for
    :func:`smoother_fast` (events, gain groups, :class:`_Run` last)
    """
    from clutchcal.estimators.kalman import _kernels as kk

    if md.P0.shape != (kk.NS, kk.NS):      # the kernels' fixed state count
        raise ValueError(f"the Kalman kernels take {kk.NS} states, not {md.P0.shape[0]}")
    n = md.u.shape[0]
    mask = _mask(md)
    per = max(md.meta.get("periods", {}).values(), default=1) if md.meta else 1
    L = int(min(32, max(4, 2 * per + 2)))
    T = _stack(md, L)
    mode = np.ascontiguousarray(md.mode, dtype=np.int64)
    u = np.ascontiguousarray(md.u)
    y = np.ascontiguousarray(md.y)
    yf = np.empty(n) if out is None else out
    X = np.empty((n, N_STATE)) if keep_states else np.empty((0, N_STATE))
    nev_cap = int(np.count_nonzero(mask))
    ev_k = np.empty(nev_cap, np.int64)
    ev_gid = np.empty(nev_cap, np.int64)
    ev_w = np.empty((nev_cap, 3))
    acc = np.zeros(n, np.uint8)
    nev, rej, g_k, g_s, g_m, g_pi, g_p = kk.kf_filter(
        T["R"], T["h"], T["d"], T["pow_f"], T["pow_q"], T["pow_g"], T["hpf"], T["hpg"],
        mode, u, y, mask, MEAS_STATE, md.x0, md.P0, GATED, float(gate), REUSE_TOL, yf, X,
        ev_k, ev_gid, ev_w, 4096, acc, T["hqh"],
        np.empty(0) if var_out is None else var_out)
    run = _Run(T, yf, nev, (g_k, g_s, g_m, g_pi, g_p), acc.view(bool), rej)
    return yf, (X if keep_states else None), (ev_k, ev_gid, ev_w, run)


def smoother_fast(md: ModelData, trace, *, out: np.ndarray | None = None) -> np.ndarray:
    """The compiled smoother (:func:`._kalman_smoother_kernels.kf_smoother`) of
    :func:`filter_fast`'s ``trace`` (its filtered torque unchanged since); returns the
    smoothed clutch torque (n,) [N m]."""
    from clutchcal.estimators.kalman import _smoother_kernels as kk

    ev_k, ev_gid, ev_w, run = trace
    T = run.tables
    g_k, g_s, g_m, g_pi, g_p = run.groups
    mode = np.ascontiguousarray(md.mode, dtype=np.int64)
    ys = np.empty(mode.shape[0]) if out is None else out
    kk.kf_smoother(T["pow_f"], T["pow_q"], T["h"], T["hpf"], T["cq"], mode, md.P0,
                   MEAS_STATE, ev_k, ev_gid, ev_w, g_k, g_s, g_m, g_pi, g_p, run.events,
                   run.yf, ys)
    return ys


# -- public API --------------------------------------------------------------------

def _engine_only(md: ModelData, accepted: np.ndarray) -> np.ndarray:
    """(n,) bool: no wheel speed used within two of its periods, or a mode whose wheel
    side is cut (neutral, shift) or de-weighted (brake, ABS, TCS)."""
    n = accepted.size
    per = md.meta.get("periods", {}).get("wheel_speed", 1) if md.meta else 1
    k = np.arange(n)
    last = np.where(accepted, k, -10**9)       # the last wheel speed used, up to k
    np.maximum.accumulate(last, out=last)
    k -= last
    stale = k > 2 * per
    cut = np.array([not (mo.key[2] == COUPLED and mo.key[3] == 0) for mo in md.modes])
    return np.logical_or(stale, cut[md.mode], out=stale)


def _frac(x: np.ndarray) -> str:
    return f"{100.0 * np.count_nonzero(x) / max(x.size, 1):.1f} %"


def _one_blas_thread(fn):
    """Run ``fn`` with BLAS limited to one thread: the model's matrices are tiny, and
    OpenBLAS's threads cost many times the work itself on them (expm of 18×18)."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with threadpool_limits(limits=1, user_api="blas"):
            return fn(*args, **kwargs)
    return wrapper


@_one_blas_thread
def kalman_estimate(log: Log, params: Params, *, torque_constant: float | None = None,
                    tuning: Kalman | None = None, method: str = "fast",
                    smooth: bool = True, keep_states: bool = False,
                    fallback: np.ndarray | None = None,
                    torque_constant_stderr: float | None = None,
                    inertia_stderr: dict | None = None,
                    torque_offset: float = 0.0) -> KalmanResult:
    """Run the driveline Kalman filter (and smoother) over every segment of a log.

    Parameters
    ----------
    log : needs engine, motor and wheel speed, nominal engine torque, motor torque;
        uses gear, DCT clutch, engine clutch state and brake/ABS/TCS flags if present
    params : the vehicle model (its ``kalman`` table is the noise model)
    torque_constant : C_i of eq. (26); None: estimated from the log (see module doc)
    tuning : overrides ``params.kalman``
    method : ``"fast"`` (compiled) or ``"exact"`` (per-sample numpy reference)
    smooth : also run the RTS smoother
    keep_states : return the filtered states
    fallback : (n,) the estimate that stands in where the filter or smoother
        diverges; None: the forward observer's, computed when needed
    torque_offset : b of the engine torque input ``C_i T'_e,n + b`` [N m] (a
        calibration's ``[engine] torque_offset``, with its ``torque_constant``)
    torque_constant_stderr : σ of ``torque_constant`` (a calibration's); None: the
        batch fit's when C_i is fitted here, else ``[health]
        uncalibrated_torque_constant_std``
    inertia_stderr : σ of the inertias the model uses, by parameter key (a
        calibration's: ``equivalent_inertia``; :func:`.bands.inertia_variance`); None: none

    The result's ``std`` is each estimate's band (:func:`.bands.clutch_torque_variance`).
    """
    if method not in ("fast", "exact"):
        raise ValueError(f"method must be 'fast' or 'exact', got {method!r}")
    from clutchcal.estimators.kalman.model import noise_levels
    from clutchcal.estimators.kalman.modes import change_starts, mode_signals
    n = len(log)
    yf = np.zeros(n)
    ys = np.zeros(n) if smooth else None
    states = np.zeros((n, N_STATE)) if keep_states else None
    eng = np.ones(n, dtype=bool)
    ecs = np.full(n, CLUTCH_OPEN, dtype=np.int64)
    lockc = np.zeros(n, dtype=bool)
    closed = np.zeros(n, dtype=bool)
    nmodes = switches = rejected = measured = 0
    vf = np.zeros(n)
    vs = np.zeros(n) if smooth else None
    innov: dict[str, list] = {name: [] for name in MEASUREMENTS}
    tu = tuning or params.kalman
    signals = mode_signals(log, params)
    cs = change_starts(log, extra=signals)
    ci, ci_se = _torque_constant(log, params, torque_constant, torque_constant_stderr)
    masks = measurement_masks(log)
    noise = noise_levels(log, tu, masks)
    ahead = 0.0
    for a, b in log.segments:
        if b - a < 2:
            continue
        seg_cs = cs[np.searchsorted(cs, a, "right"):np.searchsorted(cs, b, "left")] - a
        md = prepare(log, params, torque_constant=ci, tuning=tu, segment=(a, b),
                     noise=noise, masks=masks, signals=signals, _starts=seg_cs,
                     torque_offset=torque_offset)
        nmodes = max(nmodes, len(md.modes))
        switches += len(md.meta["runs"]) - 2
        ahead = max(ahead, max(md.meta.get("engine_shift", (0, 0))) * md.dt)
        measured += int(np.count_nonzero((md.mask >> GATED) & 1))
        if method == "exact":
            xf, Pf, Pp, acc = filter_exact(md, gate=tu.nis_gate)
            yf[a:b] = clutch_output(md, xf)
            if smooth:
                xs, _ = smoother_exact(md, xf, Pf, Pp)
                ys[a:b] = clutch_output(md, xs)
                del xs
            vf[a:b] = _output_variance(md, Pf)
            if smooth:
                vs[a:b] = _output_variance(md, smoother_exact(md, xf, Pf, Pp)[1])
            X = xf
            rejected += int(np.count_nonzero((md.mask >> GATED) & 1)) - int(acc.sum())
        else:
            _, X, trace = filter_fast(md, gate=tu.nis_gate, out=yf[a:b],
                                      keep_states=keep_states, var_out=vf[a:b])
            if smooth:
                smoother_fast(md, trace, out=ys[a:b])
                vs[a:b] = vf[a:b]     # P_smoothed ≤ P_filtered: the filter's, a bound
            _innovations(trace, innov)
            acc = trace[3].accepted
            rejected += trace[3].rejected
        eng[a:b] = _engine_only(md, acc)
        lockc[a:b], closed[a:b] = locked_coupled(md)
        ecs[a:b] = np.array([mo.key[0] for mo in md.modes], dtype=np.int64)[md.mode]
        if states is not None:
            states[a:b] = X
    # bounded: where an estimate leaves the physical range the forward one stands in;
    # then, locked and coupled, its slow part is the engine side's (from the bounded
    # estimate, so that a diverged sample does not spread), and bounded again
    bound = _torque_bound(log, ci, tu.divergence_factor, tu.divergence_margin)
    cap = capacity_bound(log, tu)
    if fallback is None:
        fallback = _forward(log, params, ci)
    fb, notes, std = {}, [], {}
    ivar = inertia_variance(log, params, inertia_stderr, ~eng, closed,
                            tu.wheel_lag(params.observer))
    lvar = lag_variance(log, ci * log["engine_torque_nominal"], closed,
                        tu.engine_torque_lag_std)
    for name, est, var in (("kalman", yf, vf), ("smoother", ys, vs)):
        if est is None:
            continue
        bad, over = bounded(est, fallback, bound, cap)
        blend = np.zeros(n)
        if tu.locked_crossover_time > 0:
            engine_side_slow(log, est, fallback, lockc, closed, tu.locked_crossover_time,
                              zero_phase=name == "smoother")
            blend = engine_side_slow(log, np.zeros(n), np.ones(n), lockc, closed,
                                     tu.locked_crossover_time,
                                     zero_phase=name == "smoother", weight=True)
            bad2, over2 = bounded(est, fallback, bound, cap)
            bad, over = bad | bad2, over | over2
        fb[name] = bad
        extra = switch_variance(log, est, ecs, params.modes.min_lock_time)
        if cap is not None and over.any():
            # beyond the capacity the forward estimate stands in, and all that is
            # known is the bound: the band spans it, ±(|T_fwd| + bound)
            extra = np.where(over, np.maximum(extra, (0.5 * (np.abs(est) + cap)) ** 2), extra)
        extra += lvar
        if ivar is not None:
            extra += ivar
        std[name] = np.sqrt(clutch_torque_variance(
            var, log["engine_torque_nominal"], closed, blend, bad,
            engine_error_std=tu.engine_error_std, torque_constant_stderr=ci_se,
            engine_error_fraction=tu.engine_torque_error_fraction, torque_constant=ci,
            inertia_var=extra))
        notes.append(f"{name}: engine side alone on {_frac(eng)} of the log (wheel speed "
                     f"unused or cut); below 1/(2π {tu.locked_crossover_time:g} s) the "
                     f"forward estimate's on {_frac(lockc)} (locked, coupled); "
                     f"{rejected} of {measured} wheel-speed measurements failed the NIS "
                     f"gate; forward estimate on {_frac(bad)} (diverged beyond "
                     f"{bound:.0f} N m, or beyond the clutch's capacity on {_frac(over)})")
    if ahead > 0:
        notes.append(f"kalman: the engine signals aligned by their delay behind the motor "
                     f"speed (found on this log, [kalman] engine_delay_align): its estimate "
                     f"at t uses what was logged up to t + {1000 * ahead:.0f} ms, a fixed "
                     "lag, not causal by that much")
    notes.append(f"kalman, smoother: ±2σ bands from the model's covariance, widened by "
                 f"the forward estimate's slow error where it stands in, by σ(C_i) = "
                 f"{ci_se:.3g}, by the engine torque report's "
                 f"{100 * tu.engine_torque_error_fraction:g} % (1σ) beyond C_i and "
                 f"its change over ±{1000 * tu.engine_torque_lag_std:g} ms, by the "
                 f"engine clutch's mode switches"
                 + (f" and by the calibrated inertias' errors ({', '.join(sorted(inertia_stderr))})"
                    if ivar is not None else "") + ("" if method == "exact" else
                                   "; the smoother's band is the filter's (an upper "
                                   "bound: the smoothed covariance is never larger)"))
    inn = {k: tuple(np.concatenate(v) if v else np.empty(0) for v in zip(*parts))
           if parts else (np.empty(0), np.empty(0)) for k, parts in innov.items()}
    return KalmanResult(log.time, yf, ys, states, ci, method, nmodes, switches, noise,
                        eng, fb, rejected, measured, tuple(notes), std, inn, ci_se, ahead)


def _torque_constant(log: Log, params: Params, given: float | None,
                     stderr: float | None) -> tuple[float, float]:
    """C_i and the σ the bands carry (see :func:`kalman_estimate`)."""
    unknown = params.health.uncalibrated_torque_constant_std
    if given is not None:
        se = stderr if stderr is not None and np.isfinite(stderr) else unknown
        return float(given), float(se)
    from clutchcal.estimators.paper.scaling import (
        batch_torque_constant,
        idle_charging_inputs,
    )

    inputs = idle_charging_inputs(log, params)
    fit = batch_torque_constant(inputs) if inputs is not None else None
    return (1.0, float(unknown)) if fit is None else (float(fit[0]), float(fit[1]))


def _output_variance(md: ModelData, P: np.ndarray) -> np.ndarray:
    """``h P_k hᵀ`` per sample [N² m²] (the exact path's covariances (n, 9, 9))."""
    out = np.empty(P.shape[0])
    for i, mo in enumerate(md.modes):
        sel = md.mode == i
        out[sel] = np.einsum("a,kab,b->k", mo.h, P[sel], mo.h)
    return out


def _innovations(trace, innov: dict) -> None:
    """Append one segment's ``(ν/s, s)`` per measured speed from the fast filter's
    events (the channels an event applied; gated measurements are not among them)."""
    ev_k, ev_gid, ev_w, run = trace
    ne = run.events
    gid = ev_gid[:ne]
    g_s, g_m = run.groups[1], run.groups[2]
    for ch, name in enumerate(MEASUREMENTS):
        used = ((g_m[gid] >> ch) & 1).astype(bool)
        innov[name].append((ev_w[:ne, ch][used].copy(), g_s[gid[used], ch].copy()))


def _forward(log: Log, params: Params, ci: float) -> np.ndarray:
    """The forward observer's estimate (eq. 15–16) started from C_i = ``ci``, as
    :func:`clutchcal.estimators.run.run_estimators` computes its ``forward`` row with a
    calibration holding that C_i (the fallback when the caller passes none)."""
    from types import SimpleNamespace

    from clutchcal.estimators.paper import chain

    want = {"forward"}
    inputs = chain.prepare_inputs(log, params, want, SimpleNamespace(torque_constant=ci),
                                  False)
    f = np.array(chain.engine_estimates(log, params, want, inputs).forward,
                 dtype=np.float64)
    return np.where(np.isfinite(f), f, 0.0)


def kalman_filter(log: Log, params: Params, *, torque_constant: float | None = None,
                  tuning: Kalman | None = None, method: str = "fast") -> np.ndarray:
    """Causal driveline Kalman filter estimate of the engine clutch torque [N m].

    ``torque_constant`` is C_i scaling the nominal engine torque (eq. 26); None
    estimates it from the log's neutral idle charging, else 1.0. See
    :func:`kalman_estimate` for the other arguments.
    """
    return kalman_estimate(log, params, torque_constant=torque_constant, tuning=tuning,
                           method=method, smooth=False).clutch_torque


def rts_smoother(log: Log, params: Params, *, torque_constant: float | None = None,
                 tuning: Kalman | None = None, method: str = "fast") -> np.ndarray:
    """Rauch–Tung–Striebel smoothed engine clutch torque [N m] (offline, non-causal).

    The smoother of :func:`kalman_filter`'s model; ``torque_constant`` as there.
    """
    return kalman_estimate(log, params, torque_constant=torque_constant, tuning=tuning,
                           method=method, smooth=True).clutch_torque_smoothed
