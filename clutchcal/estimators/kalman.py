"""Driveline Kalman filter and Rauch–Tung–Striebel smoother of the engine clutch torque.

Beyond the paper: where eq. (28) blends two one-sided estimates with a fixed
complementary filter, this estimator fuses the engine side (engine speed, the scaled
nominal engine torque with an engine-torque error state), the motor side (motor speed
and torque) and the wheel side (wheel speed, eq. 13 road load with a disturbance state)
in one mode-switched linear model of eq. (1)–(13) (:mod:`.kalman_model`), and
reconstructs the clutch torque optimally for that model: causally (:func:`kalman_filter`)
and, offline, forward and backward in time (:func:`rts_smoother`).

Two implementations of the same filter:

- ``method="exact"``: the time-varying Kalman filter and RTS smoother, per sample
  (covariances propagated through every mode switch). Equal to filterpy's
  ``KalmanFilter`` and ``rts_smoother`` to rounding (tests/test_kalman.py); ~30 k
  samples/s.
- ``method="steady"`` (default): per mode the steady-state gains (``solve_discrete_are``),
  so the filter between switches is the LTI system ``x̂_k = (I−KH)F x̂_{k−1} +
  (I−KH)G u_{k−1} + K y_k``, run exactly in blocks of 32 samples with BLAS products
  (:mod:`.kalman_block`; the modal ``lfilter`` runner of :mod:`.kalman_lti` when every
  state is kept), the state carried across switches; the smoother's backward
  pass likewise with the steady-state smoother gain. It differs from the exact filter
  only while the covariance settles after a switch (a few tens of ms;
  ``transient_steps`` runs that stretch with the exact recursion instead; default 1:
  each run's first update takes the exact gain of the covariance predicted from the
  previous mode: a few 9×9 products per switch, no measurable cost; on the paper
  sample log it takes the smoother's RMS error from 14.5 N m with none to 8.1, the
  exact smoother's being 7.8).

The torque constant C_i (eq. 26) scales the nominal engine torque; ``None`` estimates it
from the log's neutral idle charging (eq. 25, :func:`.kalman_model.estimate_torque_constant`)
and falls back to 1.0 without such phases. Every log segment (between gaps) restarts the
filter.
"""

from __future__ import annotations

import functools

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
from threadpoolctl import threadpool_limits

from clutchcal.estimators import kalman_block, kalman_lti
from clutchcal.estimators.kalman_model import (
    N_STATE, STATES, KalmanTuning, Mode, ModelData, prepare)
from clutchcal.params import Params
from clutchcal.signals import Log

__all__ = ["kalman_filter", "rts_smoother", "kalman_estimate", "KalmanResult",
           "KalmanTuning", "filter_exact", "smoother_exact", "filter_steady",
           "smoother_steady", "steady_gains", "filter_steady_modal",
           "smoother_steady_modal", "STATES"]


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
    method : ``"steady"`` or ``"exact"``
    modes : number of distinct model modes; switches : number of mode switches
    noise : measurement σ used [rad/s]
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


# -- exact time-varying recursion (the reference) ----------------------------------

def filter_exact(md: ModelData):
    """Time-varying Kalman filter, per sample, in filterpy's order.

    Sample 0 is updated from the prior (x0, P0); for k ≥ 1 the prediction uses the mode
    of sample k−1 (``F x + G u_{k−1}``) and the update the mode of sample k. The update
    uses the Joseph form, as filterpy does.

    Returns
    -------
    xf, Pf : filtered states (n, 9) and covariances (n, 9, 9)
    """
    n = md.u.shape[0]
    xf = np.zeros((n, N_STATE))
    Pf = np.zeros((n, N_STATE, N_STATE))
    x, P = md.x0.copy(), md.P0.copy()
    eye = np.eye(N_STATE)
    for k in range(n):
        if k:
            mo = md.modes[md.mode[k - 1]]
            x = mo.F @ x + mo.G @ md.u[k - 1]
            P = mo.F @ P @ mo.F.T + mo.Q
        mo = md.modes[md.mode[k]]
        H = mo.H
        S = H @ P @ H.T + mo.R
        K = P @ H.T @ np.linalg.inv(S)
        x = x + K @ (md.y[k] - H @ x)
        IKH = eye - K @ H
        P = IKH @ P @ IKH.T + K @ mo.R @ K.T
        xf[k], Pf[k] = x, P
    return xf, Pf


def smoother_exact(md: ModelData, xf: np.ndarray, Pf: np.ndarray):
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
        Pp = mo.F @ Pf[k] @ mo.F.T + mo.Q
        J = Pf[k] @ mo.F.T @ np.linalg.inv(Pp)
        xs[k] = xf[k] + J @ (xs[k + 1] - (mo.F @ xf[k] + mo.G @ md.u[k]))
        Ps[k] = Pf[k] + J @ (Ps[k + 1] - Pp) @ J.T
    return xs, Ps


def clutch_output(md: ModelData, x: np.ndarray) -> np.ndarray:
    """The clutch torque [N m] of states ``x`` (n, 9): ``h x + d u`` of each mode."""
    out = np.empty(x.shape[0])
    for i, mo in enumerate(md.modes):
        sel = md.mode == i
        out[sel] = x[sel] @ mo.h + md.u[sel] @ mo.d
    return out


# -- steady-state gains -----------------------------------------------------------

@dataclass(frozen=True)
class SteadyGains:
    """Steady-state quantities of one mode (predicted covariance P, filtered Pf,
    Kalman gain K, smoother gain J) and the modal forms of the LTI recursions."""

    P: np.ndarray
    Pf: np.ndarray
    K: np.ndarray
    J: np.ndarray
    Phi: np.ndarray
    Gam_u: np.ndarray
    filt: kalman_lti.ModalForm
    smooth: kalman_lti.ModalForm


def dare(F: np.ndarray, H: np.ndarray, Q: np.ndarray, R: np.ndarray, *,
         tol: float = 1e-13, max_iter: int = 60) -> np.ndarray:
    """Steady-state predicted covariance of the filter DARE
    ``P = F P Fᵀ − F P Hᵀ (H P Hᵀ + R)⁻¹ H P Fᵀ + Q``.

    Structure-preserving doubling (quadratic convergence; a few ten 9×9 products),
    checked against :func:`scipy.linalg.solve_discrete_are` in the tests; falls back to
    it when the doubling does not converge.
    """
    n = F.shape[0]
    A = F.T.copy()
    Gk = H.T @ np.linalg.solve(R, H)
    Hk = Q.copy()
    eye = np.eye(n)
    for _ in range(max_iter):
        W = eye + Gk @ Hk
        WA = np.linalg.solve(W, A)
        WG = np.linalg.solve(W, Gk)
        Hn = Hk + A.T @ Hk @ WA
        Gk = Gk + A @ WG @ A.T
        A = A @ WA
        Hn = 0.5 * (Hn + Hn.T)
        Gk = 0.5 * (Gk + Gk.T)
        done = np.abs(Hn - Hk).max() <= tol * max(np.abs(Hn).max(), 1e-300)
        Hk = Hn
        if done:
            return Hk
    return sla.solve_discrete_are(F.T, H.T, Q, R)


def _key(mo: Mode) -> tuple:
    return (mo.F.tobytes(), mo.G.tobytes(), mo.H.tobytes(), mo.Q.tobytes(), mo.R.tobytes())


_GAINS: dict[tuple, SteadyGains] = {}


def steady_gains(mo: Mode) -> SteadyGains:
    """Steady-state Kalman and RTS gains of a mode (cached by the mode's matrices)."""
    key = _key(mo)
    g = _GAINS.get(key)
    if g is not None:
        return g
    F, H, Q, R = mo.F, mo.H, mo.Q, mo.R
    n = F.shape[0]
    # scale the states so that P is well conditioned for the solves
    d = np.sqrt(np.maximum(np.diag(Q), 1e-30))
    d = np.maximum(d, d.max() * 1e-9)
    Fs, Hs, Qs = F * (1 / d)[:, None] * d[None, :], H * d[None, :], Q / np.outer(d, d)
    Ps = dare(Fs, Hs, Qs, R)
    Ps = 0.5 * (Ps + Ps.T)
    S = Hs @ Ps @ Hs.T + R
    Ks = sla.solve(S, Hs @ Ps, assume_a="pos").T
    IKH = np.eye(n) - Ks @ Hs
    Pfs = IKH @ Ps @ IKH.T + Ks @ R @ Ks.T
    Js = sla.solve(Ps, Fs @ Pfs, assume_a="pos").T
    D, Di = np.diag(d), np.diag(1 / d)
    P, Pf = D @ Ps @ D, D @ Pfs @ D
    K = D @ Ks
    J = D @ Js @ Di
    Phi = (np.eye(n) - K @ H) @ F
    Gam_u = (np.eye(n) - K @ H) @ mo.G
    g = SteadyGains(P, Pf, K, J, Phi, Gam_u, kalman_lti.modal_form(Phi),
                    kalman_lti.modal_form(J))
    if len(_GAINS) > 512:
        _GAINS.clear()
    _GAINS[key] = g
    return g


def _runs(mode: np.ndarray, edges: np.ndarray | None = None) -> list[tuple[int, int]]:
    if edges is None:
        cut = np.flatnonzero(np.diff(mode) != 0) + 1
        edges = np.r_[0, cut, mode.size]
    return list(zip(edges[:-1].tolist(), edges[1:].tolist()))


def _md_runs(md: ModelData) -> list[tuple[int, int]]:
    """The runs of one mode (from :func:`.kalman_model.prepare`'s edges when present)."""
    return _runs(md.mode, md.meta.get("runs") if md.meta else None)


def filter_steady_modal(md: ModelData, *, full: bool = False, transient_steps: int = 1):
    """Mode-switched steady-state Kalman filter, exact LTI runs between switches.

    Parameters
    ----------
    full : return every filtered state (needed by the smoother)
    transient_steps : after each switch, run this many samples with the exact
        time-varying recursion (covariance from the previous mode's steady state)
        before going steady

    Returns
    -------
    y : (n,) clutch torque [N m]; X : (n, 9) states or None
    """
    n = md.u.shape[0]
    y = np.empty(n)
    X = np.empty((n, N_STATE)) if full else None
    x_prev = None
    P_prev = None
    eye = np.eye(N_STATE)
    for a, b in _md_runs(md):
        mo = md.modes[md.mode[a]]
        g = steady_gains(mo)
        # first sample: predict with the previous sample's mode, update with this one
        k = a
        if a == 0:
            x, P = md.x0.copy(), md.P0.copy()
        else:
            mp = md.modes[md.mode[a - 1]]
            x = mp.F @ x_prev + mp.G @ md.u[a - 1]
            P = mp.F @ P_prev @ mp.F.T + mp.Q
        steps = (transient_steps if a > 0 else max(transient_steps, 0))
        stop_tv = min(b, a + max(1, steps)) if steps > 0 else a + 1
        while k < stop_tv:
            if k > a:
                x = mo.F @ x + mo.G @ md.u[k - 1]
                P = mo.F @ P @ mo.F.T + mo.Q
            if steps > 0:
                S = mo.H @ P @ mo.H.T + mo.R
                K = P @ mo.H.T @ np.linalg.inv(S)
                IKH = eye - K @ mo.H
                P = IKH @ P @ IKH.T + K @ mo.R @ K.T
            else:
                K = g.K
                P = g.Pf
            x = x + K @ (md.y[k] - mo.H @ x)
            y[k] = mo.h @ x + mo.d @ md.u[k]
            if X is not None:
                X[k] = x
            k += 1
        if k < b:
            s = md.u[k - 1:b - 1] @ g.Gam_u.T + md.y[k:b] @ g.K.T
            yy, x, XX = kalman_lti.run(g.filt, s, x, out=mo.h, full=full)
            y[k:b] = yy + md.u[k:b] @ mo.d
            if X is not None:
                X[k:b] = XX
            P = g.Pf
        x_prev, P_prev = x, P
    return y, X


def smoother_steady_modal(md: ModelData, X: np.ndarray):
    """Steady-state RTS smoother over :func:`filter_steady`'s states.

    Within a run of one mode, ``x̃_k = J x̃_{k+1} + (I − J F) x̂_k − J G u_k`` is an LTI
    recursion backwards in time, run exactly like the filter.

    Returns
    -------
    (n,) smoothed clutch torque [N m]
    """
    n = X.shape[0]
    y = np.empty(n)
    xs_next = X[-1].copy()
    y[-1] = md.modes[md.mode[-1]].h @ xs_next + md.modes[md.mode[-1]].d @ md.u[-1]
    eye = np.eye(N_STATE)
    runs = _md_runs(md)
    for a, b in reversed(runs):
        mo = md.modes[md.mode[a]]
        g = steady_gains(mo)
        hi = b - 1 if b == n else b       # samples a..hi-1 get smoothed here
        if hi <= a:
            continue
        # backward index j = 0..L-1 <-> k = hi-1-j
        M_x = eye - g.J @ mo.F
        JG = g.J @ mo.G
        ks = np.arange(hi - 1, a - 1, -1)
        s = X[ks] @ M_x.T - md.u[ks] @ JG.T
        yy, xs_next, _ = kalman_lti.run(g.smooth, s, xs_next, out=mo.h)
        y[ks] = yy + md.u[ks] @ mo.d
    return y


# -- blocked fast path ---------------------------------------------------------------

_BLOCKS: dict[tuple, kalman_block.BlockForm] = {}


def block_form(mo: Mode, B: int = kalman_block.BLOCK) -> kalman_block.BlockForm:
    """Block maps of a mode's steady filter and smoother (cached)."""
    key = _key(mo) + (mo.h.tobytes(), mo.d.tobytes(), B)
    bf = _BLOCKS.get(key)
    if bf is None:
        g = steady_gains(mo)
        S = np.hstack([g.Gam_u, g.K])
        Mx = np.eye(N_STATE) - g.J @ mo.F
        bf = kalman_block.block_form(g.Phi, S, mo.h, mo.d, g.J, Mx, g.J @ mo.G, B)
        if len(_BLOCKS) > 96:        # ~1.3 MB each with the head maps (B = 32)
            _BLOCKS.clear()
        _BLOCKS[key] = bf
    return bf


@dataclass
class _Trace:
    """What the smoother needs of the filter: per run (a, b, head_end, nb), the
    per-sample filtered states of the head and tail, the block boundary states."""

    runs: list = field(default_factory=list)


def _channels(md: ModelData):
    """The six input channels by sample (u_{k−1}, y_k) and u by sample (3, n), as
    row-contiguous arrays (views of :func:`.kalman_model.prepare`'s buffers)."""
    n = md.u.shape[0]
    ub = md.meta.get("ubuf")
    if ub is None:
        ub = np.zeros((3, n + 1))
        ub[:, 1:] = md.u.T
    yt = md.y.T
    if not yt.flags.c_contiguous:
        yt = np.ascontiguousarray(yt)
    return [ub[0, :-1], ub[1, :-1], ub[2, :-1], yt[0], yt[1], yt[2]], ub[:, 1:]


def filter_steady(md: ModelData, *, full: bool = False, transient_steps: int = 1,
                  trace: _Trace | None = None, block: int = kalman_block.BLOCK,
                  out: np.ndarray | None = None):
    """Mode-switched steady-state Kalman filter, exact LTI runs between switches.

    Each run of one mode: the first sample (and ``transient_steps`` samples) per sample,
    the prediction from the previous mode; the rest of the head (fewer than ``block``
    samples) by one partial-block map; then blocks of ``block`` samples by
    :mod:`.kalman_block`. ``full=True`` returns every state (the modal runner,
    :func:`filter_steady_modal`); ``out`` receives the output when given.

    Returns
    -------
    y : (n,) clutch torque [N m]; X : (n, 9) states or None
    """
    if full:
        return filter_steady_modal(md, full=True, transient_steps=transient_steps)
    n = md.u.shape[0]
    y = np.empty(n) if out is None else out
    chans, u = _channels(md)
    x_prev = P_prev = None
    eye = np.eye(N_STATE)
    B = block
    for a, b in _md_runs(md):
        mo = md.modes[md.mode[a]]
        g = steady_gains(mo)
        tail = 1 if (b == n and trace is not None) else 0
        steps = max(1, transient_steps)
        head = min(b - a, steps)
        nb = (b - a - head - tail) // B
        if nb < 1:
            nb, head = 0, b - a - tail
        else:
            head = b - a - tail - nb * B
        Xh = np.empty((head, N_STATE))
        if a == 0:
            x, P = md.x0.copy(), md.P0.copy()
        else:
            mp = md.modes[md.mode[a - 1]]
            x = mp.F @ x_prev + mp.G @ md.u[a - 1]
            P = mp.F @ P_prev @ mp.F.T + mp.Q
        fast_head = transient_steps <= 1 and 1 < head <= B + 1
        if fast_head:   # the first sample here, the others by the partial-block map
            bf = block_form(mo, B)
            K = g.K
            if transient_steps == 1:   # its exact gain from the predicted covariance
                S = mo.H @ P @ mo.H.T + mo.R
                K = P @ mo.H.T @ np.linalg.inv(S)
            x = x + K @ (md.y[a] - mo.H @ x)
            r = head - 1
            sin = np.empty((r, 6))
            sin[:, :3] = md.u[a:a + r]
            sin[:, 3:] = md.y[a + 1:a + 1 + r]
            Xh[0] = x
            Xh[1:] = kalman_block.filter_head(bf, x, sin)
            x = Xh[-1].copy()
            P = g.Pf
        for i in range(0 if not fast_head else head, head):
            k = a + i
            if i:
                x = mo.F @ x + mo.G @ md.u[k - 1]
                if transient_steps > 0:
                    P = mo.F @ P @ mo.F.T + mo.Q
            if i < transient_steps:
                S = mo.H @ P @ mo.H.T + mo.R
                K = P @ mo.H.T @ np.linalg.inv(S)
                IKH = eye - K @ mo.H
                P = IKH @ P @ IKH.T + K @ mo.R @ K.T
            else:
                K = g.K
                P = g.Pf
            x = x + K @ (md.y[k] - mo.H @ x)
            Xh[i] = x
        if head:
            y[a:a + head] = Xh @ mo.h + md.u[a:a + head] @ mo.d
        Xb = None
        if nb:
            bf = block_form(mo, B)
            Xb = kalman_block.filter_blocks(bf, chans, a + head, nb, x, y, u)
            x = Xb[-1].copy()
            P = g.Pf
        xt = None
        if tail:
            k = b - 1
            K = g.K
            if head or nb:   # else x, P were predicted into this one-sample run above
                x = mo.F @ x + mo.G @ md.u[k - 1]
            elif transient_steps > 0:   # the run's first update: its exact gain
                K = P @ mo.H.T @ np.linalg.inv(mo.H @ P @ mo.H.T + mo.R)
            x = x + K @ (md.y[k] - mo.H @ x)
            y[k] = mo.h @ x + mo.d @ md.u[k]
            xt = x.copy()
            P = g.Pf
        if trace is not None:
            trace.runs.append((a, b, head, nb, Xh, Xb, xt))
        x_prev, P_prev = x, P
    return y, None


def smoother_steady(md: ModelData, trace: _Trace, *, block: int = kalman_block.BLOCK,
                    out: np.ndarray | None = None):
    """Steady-state RTS smoother over :func:`filter_steady`'s ``trace``.

    Within a run of one mode, ``x̃_k = J x̃_{k+1} + (I − J F) x̂_k − J G u_k`` is an LTI
    recursion backwards in time, run in blocks like the filter (two-sided block maps).

    Returns
    -------
    (n,) smoothed clutch torque [N m]
    """
    n = md.u.shape[0]
    ys = np.empty(n) if out is None else out
    chans, u = _channels(md)
    eye = np.eye(N_STATE)
    xs_next = None
    for a, b, head, nb, Xh, Xb, xt in reversed(trace.runs):
        mo = md.modes[md.mode[a]]
        g = steady_gains(mo)
        if xt is not None:            # the last sample: smoothed = filtered
            xs_next = xt
            ys[b - 1] = mo.h @ xt + mo.d @ md.u[b - 1]
            if head == 0 and nb == 0:  # a one-sample last run: nothing else to smooth
                continue
        Mx = eye - g.J @ mo.F
        JG = g.J @ mo.G
        k_end = a + head + nb * B_of(nb, block)   # first sample after the blocks
        v = g.J @ xs_next - JG @ md.u[k_end - 1]
        if nb:
            bf = block_form(mo, block)
            v = kalman_block.smoother_blocks(bf, chans, a + head, nb, Xb, v, ys, u)
        bf = block_form(mo, block) if head > 1 else None
        if bf is not None and head <= bf.B:
            e = Xh @ Mx.T
            e[:-1] -= md.u[a:a + head - 1] @ JG.T
            e[-1] += v
            XS = kalman_block.smoother_head(bf, e)
            ys[a:a + head] = XS @ mo.h + md.u[a:a + head] @ mo.d
            xs_next = XS[0]
            continue
        for i in range(head - 1, -1, -1):
            k = a + i
            xs = v + Mx @ Xh[i]
            if k > 0:
                v = g.J @ xs - JG @ md.u[k - 1]
            ys[k] = mo.h @ xs + mo.d @ md.u[k]
            xs_next = xs
        if head == 0:
            raise AssertionError("every run has a per-sample head")
    return ys


def B_of(nb: int, block: int) -> int:
    return block if nb else 0


# -- public API --------------------------------------------------------------------

def _one_blas_thread(fn):
    """Run ``fn`` with BLAS limited to one thread: the filter's matrices are tiny, and
    OpenBLAS's threads cost 2-3x the work itself on them (benchmarks/bench_kalman.py)."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with threadpool_limits(limits=1, user_api="blas"):
            return fn(*args, **kwargs)
    return wrapper


@_one_blas_thread
def kalman_estimate(log: Log, params: Params, *, torque_constant: float | None = None,
                    tuning: KalmanTuning | None = None, method: str = "steady",
                    smooth: bool = True, transient_steps: int = 1,
                    keep_states: bool = False) -> KalmanResult:
    """Run the driveline Kalman filter (and smoother) over every segment of a log.

    Parameters
    ----------
    log : needs engine, motor and wheel speed, nominal engine torque, motor torque;
        uses gear, DCT clutch, engine clutch state and brake/ABS/TCS flags if present
    params : the vehicle model
    torque_constant : C_i of eq. (26); None: estimated from the log (see module doc)
    tuning : noise model (:class:`KalmanTuning`)
    method : ``"steady"`` (fast) or ``"exact"`` (time-varying, per sample)
    smooth : also run the RTS smoother
    transient_steps : steady method only, see :func:`filter_steady`
    keep_states : return the filtered states
    """
    if method not in ("steady", "exact"):
        raise ValueError(f"method must be 'steady' or 'exact', got {method!r}")
    n = len(log)
    # one segment over the whole log: every sample is written below
    alloc = np.empty if log.segments == ((0, n),) else np.zeros
    yf = alloc(n)
    ys = alloc(n) if smooth else None
    states = np.zeros((n, N_STATE)) if keep_states else None
    nmodes = switches = 0
    from clutchcal.estimators.kalman_model import (change_starts, estimate_torque_constant,
                                                   noise_levels)
    tu = tuning or KalmanTuning()
    # change points of the discrete signals, shared by C_i and the mode runs
    cs = change_starts(log)
    ci = estimate_torque_constant(log, params, _starts=cs) if torque_constant is None \
        else float(torque_constant)
    noise = noise_levels(log, tu)
    for a, b in log.segments:
        if b - a < 2:
            yf[a:b] = 0.0
            if ys is not None:
                ys[a:b] = 0.0
            continue
        seg_cs = cs[np.searchsorted(cs, a, "right"):np.searchsorted(cs, b, "left")] - a
        md = prepare(log, params, torque_constant=ci, tuning=tu, segment=(a, b),
                     noise=noise, _starts=seg_cs)
        nmodes = max(nmodes, len(md.modes))
        switches += len(md.meta["runs"]) - 2
        if method == "exact":
            xf, Pf = filter_exact(md)
            yf[a:b] = clutch_output(md, xf)
            if smooth:
                xs, _ = smoother_exact(md, xf, Pf)
                ys[a:b] = clutch_output(md, xs)
            X = xf
        else:
            tr = _Trace() if smooth else None
            if keep_states:
                _, X = filter_steady_modal(md, full=True, transient_steps=transient_steps)
            # (written straight into the result's arrays)
            filter_steady(md, transient_steps=transient_steps, trace=tr, out=yf[a:b])
            if smooth:
                smoother_steady(md, tr, out=ys[a:b])
        if states is not None:
            states[a:b] = X
    return KalmanResult(log.time, yf, ys, states, ci, method, nmodes, switches, noise)


def kalman_filter(log: Log, params: Params, *, torque_constant: float | None = None,
                  tuning: KalmanTuning | None = None, method: str = "steady",
                  transient_steps: int = 1) -> np.ndarray:
    """Causal driveline Kalman filter estimate of the engine clutch torque [N m].

    ``torque_constant`` is C_i scaling the nominal engine torque (eq. 26); None
    estimates it from the log's neutral idle charging, else 1.0. See
    :func:`kalman_estimate` for the other arguments.
    """
    return kalman_estimate(log, params, torque_constant=torque_constant, tuning=tuning,
                           method=method, smooth=False,
                           transient_steps=transient_steps).clutch_torque


def rts_smoother(log: Log, params: Params, *, torque_constant: float | None = None,
                 tuning: KalmanTuning | None = None, method: str = "steady") -> np.ndarray:
    """Rauch–Tung–Striebel smoothed engine clutch torque [N m] (offline, non-causal).

    The smoother of :func:`kalman_filter`'s model; ``torque_constant`` as there.
    """
    return kalman_estimate(log, params, torque_constant=torque_constant, tuning=tuning,
                           method=method, smooth=True).clutch_torque_smoothed


