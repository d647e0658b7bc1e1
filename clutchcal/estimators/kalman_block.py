"""Blocked exact runs of the steady-state Kalman filter and RTS smoother.

Between mode switches the steady-state filter is the LTI recursion

    x̂_k = Φ x̂_{k−1} + S s_k,   s_k = [u_{k−1}, y_k]  (6 input channels)

with the clutch torque ``h x̂_k + d u_k`` as output, and the steady-state RTS smoother
the anticausal recursion ``x̃_k = J x̃_{k+1} + M_x x̂_k − J G u_k``. Per-sample work in
Python is slow and per-mode ``lfilter`` calls (one per eigenvalue) cost a pass over the
data each. Instead the run is cut into blocks of ``B`` samples; within a block the output
is a linear map of the block's inputs (a Toeplitz matrix of Markov parameters, one per
channel) and of the state at the block's boundary. So a whole run costs one matrix
product per input channel over ``(n_blocks, B)`` views of the log's columns (no copies;
BLAS accumulates), plus a recursion over the block boundaries, which is short (``L/B``
steps) and run as a doubling scan. Nothing is approximated: the result equals the
per-sample recursion to rounding (tests/test_kalman.py).

The smoother's block map is two-sided: a block's smoothed outputs depend on its own
inputs, the filter state at its start and the smoother state after its end.

A run's head (the samples before its whole blocks, fewer than ``B``) is one product
with the leading part of a block-Toeplitz map of the per-sample states (filter: of
``Φ^j S``; smoother: of ``J^j``). Modes whose clutch-torque output is identically zero
(clutch open) compute the block boundaries only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg.blas import dgemm

N_CH = 6        # input channels: u_{k-1} (3), y_k (3)
BLOCK = 32      # samples per block


@dataclass(frozen=True)
class BlockForm:
    """Block maps of one mode (F-ordered for BLAS).

    Filter, per block with boundary state x̄ (filtered state before the block) and
    channel inputs X_c (B,):  outputs ``o = Of x̄ + Σ_c Wf_c[:B] X_c``, the filtered
    state at the block's last sample ``Ef x̄ + Σ_c Wf_c[B:] X_c``.

    Smoother, with ṽ the boundary after the block (``J x̃_next − J G u_last``):
    outputs ``Ax x̄ + At ṽ + Σ_c Ws_c[:B] X_c`` and the block's own boundary
    ``ṽ_b = Fx x̄ + Et ṽ + Σ_c Ws_c[B:] X_c``.
    """

    B: int
    Wf: tuple          # N_CH × (B+9, B) Fortran
    Of: np.ndarray     # (B, 9)
    Ef: np.ndarray     # (9, 9)
    Ws: tuple | None
    Ax: np.ndarray | None
    At: np.ndarray | None
    Fx: np.ndarray | None
    Et: np.ndarray | None
    d: np.ndarray      # (3,) direct term of the output on u_k
    # partial blocks (a run's head, up to B samples), per sample:
    Lf: np.ndarray | None = None   # (9B, 6B): filter states of positions 0..B-1 from
    #                                the inputs (block lower-triangular Toeplitz)
    Pp: np.ndarray | None = None   # (B, 9, 9): Φ^(j+1), the states from the boundary
    Ls: np.ndarray | None = None   # (9B, 9B): smoother states from their inputs
    #                                (block upper-triangular Toeplitz of J^(m-i))
    # output identically zero (h = 0, d = 0: clutch open): the state rows alone
    Wfx: tuple | None = None       # N_CH × (9, B) Fortran
    Wsx: tuple | None = None


def block_form(Phi, S, h, d, J=None, Mx=None, JG=None, B: int = BLOCK) -> BlockForm:
    """Build the block maps from the recursions themselves (so they are exact by
    construction): a symbolic input vector z = [x̄ (9), ṽ (9), X_0 (B), …, X_5 (B)]."""
    n = Phi.shape[0]
    nz = 2 * n + N_CH * B
    col = lambda c, j: 2 * n + c * B + j  # noqa: E731
    Xh = np.zeros((B, n, nz))
    x = np.zeros((n, nz))
    x[:, :n] = np.eye(n)
    for j in range(B):
        x = Phi @ x
        for c in range(N_CH):
            x[:, col(c, j)] += S[:, c]
        Xh[j] = x
    out = np.einsum("i,jiz->jz", h, Xh)       # (B, nz)
    for j in range(B - 1):                    # d u_j: u_j is channel u_{·-1} at j+1
        for c in range(3):
            out[j, col(c, j + 1)] += d[c]
    Of = out[:, :n].copy()
    Ef = Xh[B - 1][:, :n].copy()
    Wf = tuple(np.asfortranarray(np.vstack([out[:, col(c, 0):col(c, B)],
                                            Xh[B - 1][:, col(c, 0):col(c, B)]]))
               for c in range(N_CH))
    # head maps: position j's state = Φ^(j+1) x̄ + Σ_{i≤j} Φ^(j−i) S s_i
    Pp = np.empty((B, n, n))
    Mk = np.empty((B, n, S.shape[1]))
    P = np.eye(n)
    for j in range(B):
        Mk[j] = P @ S
        P = Phi @ P
        Pp[j] = P
    jj, ii = np.meshgrid(np.arange(B), np.arange(B), indexing="ij")
    low = jj >= ii
    Lf = np.where(low[:, :, None, None], Mk[np.where(low, jj - ii, 0)], 0.0)
    Lf = np.ascontiguousarray(Lf.transpose(0, 2, 1, 3).reshape(B * n, B * S.shape[1]))
    zero = not np.any(h) and not np.any(d)
    Wfx = tuple(np.asfortranarray(w[B:]) for w in Wf) if zero else None
    if J is None:
        return BlockForm(B, Wf, Of, Ef, None, None, None, None, None, np.asarray(d),
                         Lf, Pp, None, Wfx)
    Xt = np.zeros((B, n, nz))
    xt = np.zeros((n, nz))
    xt[:, n:2 * n] = np.eye(n)                # ṽ
    xt = xt + Mx @ Xh[B - 1]
    Xt[B - 1] = xt
    for j in range(B - 2, -1, -1):
        xt = J @ xt + Mx @ Xh[j]
        for c in range(3):
            xt[:, col(c, j + 1)] -= JG[:, c]
        Xt[j] = xt
    sout = np.einsum("i,jiz->jz", h, Xt)
    for j in range(B - 1):
        for c in range(3):
            sout[j, col(c, j + 1)] += d[c]
    vb = J @ Xt[0]
    for c in range(3):
        vb[:, col(c, 0)] -= JG[:, c]
    Ws = tuple(np.asfortranarray(np.vstack([sout[:, col(c, 0):col(c, B)],
                                            vb[:, col(c, 0):col(c, B)]]))
               for c in range(N_CH))
    Jk = np.empty((B, n, n))
    P = np.eye(n)
    for j in range(B):
        Jk[j] = P
        P = J @ P
    up = jj <= ii                             # rows i = jj, columns m = ii ≥ i
    Ls = np.where(up[:, :, None, None], Jk[np.where(up, ii - jj, 0)], 0.0)
    Ls = np.ascontiguousarray(Ls.transpose(0, 2, 1, 3).reshape(B * n, B * n))
    Wsx = tuple(np.asfortranarray(w[B:]) for w in Ws) if zero else None
    return BlockForm(B, Wf, Of, Ef, Ws, sout[:, :n].copy(), sout[:, n:2 * n].copy(),
                     vb[:, :n].copy(), vb[:, n:2 * n].copy(), np.asarray(d), Lf, Pp, Ls,
                     Wfx, Wsx)


def filter_head(bf: BlockForm, x1: np.ndarray, s: np.ndarray) -> np.ndarray:
    """States of the ``r = len(s)`` samples after ``x1`` (the LTI recursion with inputs
    ``s`` (r, 6)), (r, 9), by the partial-block map."""
    r = s.shape[0]
    X = (bf.Lf[:9 * r, :6 * r] @ s.ravel()).reshape(r, 9)
    X += bf.Pp[:r] @ x1
    return X


def smoother_head(bf: BlockForm, e: np.ndarray) -> np.ndarray:
    """``x̃_i = J x̃_{i+1} + e_i`` backwards from ``x̃_h = 0`` over ``h = len(e)``
    samples, (h, 9), by the partial-block map."""
    h = e.shape[0]
    return (bf.Ls[:9 * h, :9 * h] @ e.ravel()).reshape(h, 9)


_POW: dict[bytes, list] = {}


def _powers_t(E: np.ndarray) -> list:
    """``(E^(2^k))ᵀ`` for k = 0, 1, … (cached by E; extended on demand)."""
    key = E.tobytes()
    p = _POW.get(key)
    if p is None:
        if len(_POW) > 1024:
            _POW.clear()
        p = _POW[key] = [np.ascontiguousarray(E.T)]
    return p


def scan(E: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """Inclusive scan ``A_0 = Y_0, A_b = E A_{b−1} + Y_b`` (rows of Y) by doubling."""
    A = Y.copy()
    pw = _powers_t(E)
    tmp = np.empty_like(A)
    s, lvl = 1, 0
    nb = A.shape[0]
    while s < nb:
        if lvl == len(pw):
            pw.append(pw[-1] @ pw[-1])      # (Eᵀ)² = (E²)ᵀ
        t = tmp[:nb - s]
        np.matmul(A[:-s], pw[lvl], out=t)
        A[s:] += t
        s *= 2
        lvl += 1
    return A


def _gemm_sum(W: tuple, chans, a: int, nb: int, B: int) -> np.ndarray:
    """Σ_c chans[c][a : a+nb B] viewed (nb, B) times W_c^T → (nb, B+9) C-ordered."""
    RT = np.zeros((W[0].shape[0], nb), order="F")
    for c in range(N_CH):
        Xc = chans[c][a:a + nb * B].reshape(nb, B)
        RT = dgemm(1.0, W[c], Xc.T, beta=1.0, c=RT, overwrite_c=1)
    return RT.T


def filter_blocks(bf: BlockForm, chans, a: int, nb: int, x_prev: np.ndarray,
                  y_out: np.ndarray, u_next) -> tuple[np.ndarray, np.ndarray]:
    """Filter ``nb`` blocks starting at sample ``a``; writes the outputs into
    ``y_out[a : a+nb B]``.

    ``chans``: the six channel arrays indexed by sample (``chans[c][k]`` is s_k's c-th
    entry); ``u_next``: (3, n) u by sample (for d u at each block's last sample);
    ``x_prev``: the filtered state at sample a−1.

    Returns the boundary states (nb+1, 9): filtered state before each block and after
    the last.
    """
    B = bf.B
    last = slice(a + B - 1, a + nb * B, B)
    if bf.Wfx is not None:    # zero output: the boundary states only
        R = _gemm_sum(bf.Wfx, chans, a, nb, B)
        Y = R.copy()
        Y[0] += bf.Ef @ x_prev
        Xb = np.empty((nb + 1, 9))
        Xb[0] = x_prev
        Xb[1:] = scan(bf.Ef, Y)
        # (non-finite data: the full products, which give NaN where they do)
        if np.isfinite(Xb).all() and np.isfinite(u_next[:, last]).all():
            y_out[a:a + nb * B] = 0.0
            return Xb
    R = _gemm_sum(bf.Wf, chans, a, nb, B)
    Y = np.empty((nb, 9))
    Y[0] = bf.Ef @ x_prev + R[0, B:]
    Y[1:] = R[1:, B:]
    Xb = np.empty((nb + 1, 9))
    Xb[0] = x_prev
    Xb[1:] = scan(bf.Ef, Y)
    o = y_out[a:a + nb * B].reshape(nb, B)
    np.matmul(Xb[:nb], bf.Of.T, out=o)
    o += R[:, :B]
    o[:, B - 1] += bf.d @ u_next[:, last]
    return Xb


def smoother_blocks(bf: BlockForm, chans, a: int, nb: int, Xb: np.ndarray,
                    v_next: np.ndarray, y_out: np.ndarray, u_next) -> np.ndarray:
    """Smooth the ``nb`` blocks of :func:`filter_blocks` (boundaries ``Xb``) given
    ``v_next = J x̃_{a+nb B} − J G u_{a+nb B−1}``; writes the smoothed outputs into
    ``y_out``. Returns ṽ of the first block (``J x̃_a − J G u_{a−1}``)."""
    B = bf.B
    last = slice(a + B - 1, a + nb * B, B)
    if bf.Wsx is not None:    # zero output: the boundaries only (see filter_blocks)
        R = _gemm_sum(bf.Wsx, chans, a, nb, B)
        Yv = R + Xb[:nb] @ bf.Fx.T
        Yv[-1] += bf.Et @ v_next
        V = scan(bf.Et, Yv[::-1].copy())[::-1]
        if np.isfinite(V).all() and np.isfinite(u_next[:, last]).all():
            y_out[a:a + nb * B] = 0.0
            return V[0]
    R = _gemm_sum(bf.Ws, chans, a, nb, B)
    Yv = R[:, B:] + Xb[:nb] @ bf.Fx.T
    Yv[-1] += bf.Et @ v_next
    V = scan(bf.Et, Yv[::-1].copy())[::-1]      # ṽ_b, b = 0..nb-1
    Vn = np.empty((nb, 9))
    Vn[:-1] = V[1:]
    Vn[-1] = v_next
    o = y_out[a:a + nb * B].reshape(nb, B)
    np.matmul(Xb[:nb], bf.Ax.T, out=o)
    o += Vn @ bf.At.T
    o += R[:, :B]
    o[:, B - 1] += bf.d @ u_next[:, last]
    return V[0]
