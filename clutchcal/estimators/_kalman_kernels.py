"""Compiled kernels of the driveline Kalman filter and smoother (numba).

The filter of :mod:`clutchcal.estimators.kalman` is time varying: a measurement
updates it only where its signal has a new value (:mod:`.kalman_sensors`), the model
switches mode, and an inconsistent wheel speed is not used (NIS gate). These kernels
run that exact recursion with three economies that change no result beyond rounding:

- *lazy covariance*: between measurements the state is predicted every sample
  (``x = F x + G u``, 9×9) but the covariance only when it is needed, ``g`` steps at
  once with the cached ``F^g`` and ``Σ F^j Q F^jᵀ`` of the mode (``pow_f``, ``pow_q``);
- *sequential scalar updates*: the measurement noise is diagonal and each measurement
  selects one state, so an update is three rank-one corrections (no inverse);
- *covariance reuse*: the covariance before an update is a function of the previous
  covariance and of (mode, steps, measurement pattern). A small table of *slots*
  remembers, per such key, the prior covariance, its gains and posterior and which slot
  followed it; once the pattern repeats (a periodic bus schedule) and the prior agrees
  with the remembered one to ``tol`` (element-wise, relative to its σ's: 1e-10),
  every later update of that pattern reuses the gains without a matrix product.

The smoother is the modified Bryson–Frazier form of the RTS smoother, which needs
no covariance at all after the filter: backwards, ``λ̃_k = F_kᵀ λ_{k+1}`` and at an
update ``λ_i += ν/s − K·λ`` per scalar measurement (in reverse order); then the
smoothed states forwards, ``x̃_0 = x_0 + P_0 λ_0``, ``x̃_{k+1} = F_k x̃_k + G_k u_k +
Q_k λ_{k+1}``. Equal to the RTS smoother (tests/test_kalman.py holds both kernels to
the per-sample numpy reference of :mod:`.kalman`).

Compiled on first use (``cache=True``), as :mod:`._kernels`.
"""

from __future__ import annotations

import threading

import numpy as np

KERNELS = ("kf_filter", "kf_smoother")
_lock = threading.Lock()

NS = 9          # states
NSLOT = 16      # covariance slots


def __getattr__(name: str):
    from clutchcal.estimators._kernels import compile_lazily

    return compile_lazily(globals(), name, KERNELS, ("_propagate", "_close"), _lock)


def _propagate(P, Fg, Qg, tmp):
    """``P ← Fg P Fgᵀ + Qg`` in place (tmp: 9×9 scratch)."""
    for a in range(NS):
        for b in range(NS):
            s = 0.0
            for c in range(NS):
                s += Fg[a, c] * P[c, b]
            tmp[a, b] = s
    for a in range(NS):
        for b in range(a, NS):
            s = Qg[a, b]
            for c in range(NS):
                s += tmp[a, c] * Fg[b, c]
            P[a, b] = s
            P[b, a] = s


def _close(A, B, tol):
    """Element-wise ``|A−B| ≤ tol √(A_aa A_bb)`` (both symmetric PSD)."""
    for a in range(NS):
        for b in range(a, NS):
            sc = np.sqrt(abs(A[a, a] * A[b, b])) + 1e-300
            if abs(A[a, b] - B[a, b]) > tol * sc:
                return False
    return True


def _kf_filter(F, G, Q, R, hh, dd, pow_f, pow_q, mode, u, y, mask, meas_state, x0, P0,
               gate_ch, gate, tol, out, xout, ev_k, ev_gid, ev_w, cap, accepted):
    """Run the filter over one segment.

    Parameters
    ----------
    F, G, Q : (M, 9, 9), (M, 9, 3), (M, 9, 9) per mode; R : (M, 3) measurement
        variances; hh, dd : (M, 9), (M, 3) clutch torque output rows
    pow_f, pow_q : (M, L+1, 9, 9) ``F^g`` and ``Σ_{j<g} F^j Q F^jᵀ`` for g ≤ L
    mode : (n,) int64; u, y : (n, 3); mask : (n,) uint8, bit j: measurement j is new
    meas_state : (3,) the state each measurement observes
    gate_ch, gate : the channel gated on its NIS and the χ² gate (≤ 0: none)
    out : (n,) clutch torque; xout : (n, 9) states or (0, 9)
    ev_k, ev_gid, ev_w : per update event (capacity ≥ number of events): sample,
        gain group, ν/s per channel
    cap : initial capacity of the gain groups (grown as needed)
    accepted : (n,) uint8, 1 where the gated channel was measured and used

    Returns
    -------
    events, rejected, and the gain groups: K (G, 3, 9), s (G, 3), applied channels (G,)
    """
    n = mode.shape[0]
    L = pow_f.shape[1] - 1
    cap = max(cap, 16)
    g_k = np.empty((cap, 3, NS))
    g_s = np.empty((cap, 3))
    g_mask = np.empty(cap, dtype=np.uint8)
    full = xout.shape[0] == n
    x = x0.copy()
    xn = np.empty(NS)
    xp = np.empty(NS)
    FG = np.empty((F.shape[0], NS, NS + 3))      # [F | G], rows contiguous
    FG[:, :, :NS] = F
    FG[:, :, NS:] = G
    xu = np.zeros(NS + 3)
    xu[:NS] = x0
    P = P0.copy()
    tmp = np.empty((NS, NS))
    Pp = np.empty((NS, NS))
    Kt = np.empty((3, NS))
    st = np.empty(3)
    wt = np.empty(3)
    slot_key = np.full((NSLOT, 4), -1, dtype=np.int64)
    slot_pp = np.zeros((NSLOT, NS, NS))
    slot_post = np.zeros((NSLOT, NS, NS))
    slot_gid = np.full(NSLOT, -1, dtype=np.int64)
    slot_succ = np.full(NSLOT, -1, dtype=np.int64)
    victim = 0
    cur = -1            # slot whose posterior is the current covariance, else P
    pm = mode[0]        # mode of the pending prediction steps
    pg = 0              # pending steps
    nev = 0
    ngr = 0
    rej = 0
    for k in range(n):
        m = mode[k]
        if k > 0:
            mk = mode[k - 1]
            for c in range(3):
                xu[NS + c] = u[k - 1, c]
            for a in range(NS):
                s = 0.0
                for b in range(NS + 3):
                    s += FG[mk, a, b] * xu[b]
                xn[a] = s
            for a in range(NS):
                x[a] = xn[a]
                xu[a] = xn[a]
            if mk != pm:       # a mode change between updates: materialise
                if pg > 0:
                    if cur >= 0:
                        P[:, :] = slot_post[cur]
                        cur = -1
                    while pg > 0:
                        g = min(pg, L)
                        _propagate(P, pow_f[pm, g], pow_q[pm, g], tmp)
                        pg -= g
                pm = mk
            pg += 1
        mb = mask[k]
        if mb != 0:
            for a in range(NS):
                xp[a] = x[a]
            key0, key1, key2, key3 = pm, pg, m, mb
            prev = cur
            hit = -1
            if cur >= 0 and pg <= L:
                j = slot_succ[cur]
                if j >= 0 and slot_key[j, 0] == key0 and slot_key[j, 1] == key1 \
                        and slot_key[j, 2] == key2 and slot_key[j, 3] == key3:
                    hit = j
            done = False
            if hit >= 0:   # the remembered gains, unless the gate would reject
                gid = slot_gid[hit]
                ok = True
                for ch in range(3):
                    if (mb >> ch) & 1:
                        i = meas_state[ch]
                        nu = y[k, ch] - x[i]
                        s = g_s[gid, ch]
                        if ch == gate_ch and gate > 0 and nu * nu > gate * s:
                            ok = False
                            break
                        w = nu / s
                        wt[ch] = w
                        for a in range(NS):
                            x[a] += g_k[gid, ch, a] * nu
                if ok:
                    ev_k[nev] = k
                    ev_gid[nev] = gid
                    for ch in range(3):
                        ev_w[nev, ch] = wt[ch] if (mb >> ch) & 1 else 0.0
                    nev += 1
                    if (mb >> gate_ch) & 1:
                        accepted[k] = 1
                    cur = hit
                    pg = 0
                    pm = m
                    done = True
                else:
                    for a in range(NS):
                        x[a] = xp[a]
            if not done:
                if cur >= 0:
                    P[:, :] = slot_post[cur]
                while pg > 0:
                    g = min(pg, L)
                    _propagate(P, pow_f[pm, g], pow_q[pm, g], tmp)
                    pg -= g
                pm = m
                Pp[:, :] = P
                applied = 0
                for ch in range(3):
                    st[ch] = 0.0
                    wt[ch] = 0.0
                    if not (mb >> ch) & 1:
                        continue
                    i = meas_state[ch]
                    s = P[i, i] + R[m, ch]
                    nu = y[k, ch] - x[i]
                    if ch == gate_ch and gate > 0 and nu * nu > gate * s:
                        rej += 1
                        continue
                    for a in range(NS):
                        Kt[ch, a] = P[a, i] / s
                    for a in range(NS):
                        x[a] += Kt[ch, a] * nu
                    for a in range(NS):
                        tmp[0, a] = P[i, a]
                    for a in range(NS):
                        for b in range(a, NS):
                            v = P[a, b] - Kt[ch, a] * tmp[0, b]
                            P[a, b] = v
                            P[b, a] = v
                    st[ch] = s
                    wt[ch] = nu / s
                    applied |= 1 << ch
                if (applied >> gate_ch) & 1:
                    accepted[k] = 1
                # the slot of this key: converged (reuse its gains) or (re)written
                j = -1
                if applied == mb:
                    for q in range(NSLOT):
                        if slot_key[q, 0] == key0 and slot_key[q, 1] == key1 \
                                and slot_key[q, 2] == key2 and slot_key[q, 3] == key3:
                            j = q
                            break
                gid = -1
                link = True
                if j >= 0 and _close(slot_pp[j], Pp, tol):
                    gid = slot_gid[j]
                    cur = j
                else:
                    # a rewritten slot no longer follows from its old self
                    link = j != prev or j < 0
                    if ngr >= cap:     # grow the gain groups
                        cap *= 2
                        nk = np.empty((cap, 3, NS))
                        ns_ = np.empty((cap, 3))
                        nm = np.empty(cap, dtype=np.uint8)
                        nk[:ngr] = g_k[:ngr]
                        ns_[:ngr] = g_s[:ngr]
                        nm[:ngr] = g_mask[:ngr]
                        g_k, g_s, g_mask = nk, ns_, nm
                    gid = ngr
                    ngr += 1
                    for ch in range(3):
                        g_s[gid, ch] = st[ch]
                        for a in range(NS):
                            g_k[gid, ch, a] = Kt[ch, a] if (applied >> ch) & 1 else 0.0
                    g_mask[gid] = applied
                    if applied == mb:
                        if j < 0:
                            j = victim
                            victim = (victim + 1) % NSLOT
                        for q in range(NSLOT):      # links into j are stale now
                            if slot_succ[q] == j:
                                slot_succ[q] = -1
                        slot_key[j, 0], slot_key[j, 1] = key0, key1
                        slot_key[j, 2], slot_key[j, 3] = key2, key3
                        slot_pp[j] = Pp
                        slot_post[j] = P
                        slot_gid[j] = gid
                        slot_succ[j] = -1
                        cur = j
                    else:
                        cur = -1
                if cur >= 0 and prev >= 0 and link:
                    slot_succ[prev] = cur
                ev_k[nev] = k
                ev_gid[nev] = gid
                for ch in range(3):
                    ev_w[nev, ch] = wt[ch]
                nev += 1
                pg = 0
        if mb != 0:
            for a in range(NS):
                xu[a] = x[a]
        s = 0.0
        for a in range(NS):
            s += hh[m, a] * x[a]
        for c in range(3):
            s += dd[m, c] * u[k, c]
        out[k] = s
        if full:
            for a in range(NS):
                xout[k, a] = x[a]
    return nev, rej, g_k[:ngr], g_s[:ngr], g_mask[:ngr]


def _kf_smoother(F, G, Q, hh, dd, mode, u, x0, P0, meas_state, ev_k, ev_gid, ev_w,
                 g_k, g_mask, nev, lam, out):
    """The modified Bryson–Frazier smoother over :func:`kf_filter`'s events.

    ``lam`` (n, 9) scratch receives λ_k; ``out`` (n,) the smoothed clutch torque.
    """
    n = mode.shape[0]
    M = F.shape[0]
    Ft = np.empty((M, NS, NS))
    FQG = np.empty((M, NS, 2 * NS + 3))     # [F | Q | G], rows contiguous
    for i in range(M):
        Ft[i] = F[i].T
        FQG[i, :, :NS] = F[i]
        FQG[i, :, NS:2 * NS] = Q[i]
        FQG[i, :, 2 * NS:] = G[i]
    lt = np.zeros(NS)
    ln = np.empty(NS)
    e = nev - 1
    for k in range(n - 1, -1, -1):
        if k < n - 1:
            mk = mode[k]
            for a in range(NS):
                s = 0.0
                for b in range(NS):
                    s += Ft[mk, a, b] * lt[b]
                ln[a] = s
            for a in range(NS):
                lt[a] = ln[a]
        if e >= 0 and ev_k[e] == k:
            gid = ev_gid[e]
            am = g_mask[gid]
            for ch in range(2, -1, -1):
                if (am >> ch) & 1:
                    s = 0.0
                    for a in range(NS):
                        s += g_k[gid, ch, a] * lt[a]
                    lt[meas_state[ch]] += ev_w[e, ch] - s
            e -= 1
        for a in range(NS):
            lam[k, a] = lt[a]
    xs = np.empty(NS)
    xn = np.empty(NS)
    v = np.empty(2 * NS + 3)
    for a in range(NS):
        s = x0[a]
        for b in range(NS):
            s += P0[a, b] * lam[0, b]
        xs[a] = s
        v[a] = s
    for k in range(n):
        m = mode[k]
        s = 0.0
        for a in range(NS):
            s += hh[m, a] * xs[a]
        for c in range(3):
            s += dd[m, c] * u[k, c]
        out[k] = s
        if k == n - 1:
            break
        for b in range(NS):
            v[NS + b] = lam[k + 1, b]
        for c in range(3):
            v[2 * NS + c] = u[k, c]
        for a in range(NS):
            s = 0.0
            for b in range(2 * NS + 3):
                s += FQG[m, a, b] * v[b]
            xn[a] = s
        for a in range(NS):
            xs[a] = xn[a]
            v[a] = xn[a]
    return out
