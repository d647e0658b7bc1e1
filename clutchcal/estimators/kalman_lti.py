"""Exact fast runs of a discrete LTI recursion ``z_k = M z_{k-1} + s_k``.

A constant-gain Kalman filter between mode switches (``x̂_k = (I − K H) F x̂_{k−1} +
…``) and a steady-state RTS smoother's backward pass are such recursions. We split
``M`` into a diagonalisable part and a nilpotent part (real Schur form sorted by
eigenvalue magnitude, then a Sylvester equation to decouple the two blocks):

    M = T diag(Λ, N) T⁻¹,   Λ diagonal (complex), N nilpotent (algebraic/reset rows)

Each diagonal mode is a first-order recursion run by ``scipy.signal.lfilter`` (compiled);
conjugate pairs are run once and doubled; the nilpotent block is a short exact FIR.
Nothing is approximated: the result equals the per-sample loop to rounding.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

_ZERO = 1e-3  # |λ| below this: the nilpotent block (checked exactly below)


@dataclass(frozen=True)
class ModalForm:
    """``M = Tr diag(lam…, N) Tl`` restricted to the modes that are run.

    Attributes
    ----------
    lam : (p,) complex eigenvalues run by lfilter (one of each conjugate pair)
    weight : (p,) 1 for real eigenvalues, 2 for the kept member of a pair
    is_real : (p,) bool
    Tl1 : (p, n) complex rows: ζ_i = Tl1[i] @ x
    Tr1 : (n, p) complex columns: x = Re(Tr1 @ (weight ζ)) + Tr2 @ ζ2
    N : (q, q) real nilpotent block; Tl2 (q, n), Tr2 (n, q) real
    fir : number of powers of N that are nonzero
    """

    lam: np.ndarray
    weight: np.ndarray
    is_real: np.ndarray
    Tl1: np.ndarray
    Tr1: np.ndarray
    N: np.ndarray
    Tl2: np.ndarray
    Tr2: np.ndarray
    fir: int


def modal_form(M: np.ndarray) -> ModalForm:
    """Decompose ``M`` (n×n real, stable) as described in the module docstring."""
    M = np.asarray(M, dtype=np.float64)
    n = M.shape[0]
    scale = max(1.0, float(np.abs(M).max()))
    T, U, n1 = sla.schur(M, output="real", sort=lambda re, im: np.hypot(re, im) > _ZERO)
    T11, T12, T22 = T[:n1, :n1], T[:n1, n1:], T[n1:, n1:]
    q = n - n1
    if q and n1:
        X = sla.solve_sylvester(T11, -T22, -T12)
    else:
        X = np.zeros((n1, q))
    # M = U Y diag(T11, T22) Y⁻¹ Uᵀ, Y = [[I, X], [0, I]]
    lam, V1 = np.linalg.eig(T11) if n1 else (np.zeros(0, complex), np.zeros((0, 0)))
    V1inv = np.linalg.inv(V1) if n1 else V1
    Ur1 = U[:, :n1] @ V1 if n1 else np.zeros((n, 0))            # x-part of diag modes
    Ur2 = U[:, :n1] @ X + U[:, n1:]                              # x-part of nilpotent
    Ul1 = V1inv @ (U[:, :n1].T - X @ U[:, n1:].T) if n1 else np.zeros((0, n))
    Ul2 = U[:, n1:].T
    keep = []
    for i, lv in enumerate(lam):
        if abs(lv.imag) <= 1e-13 * max(abs(lv), 1e-300):
            keep.append((i, 1.0, True))
        elif lv.imag > 0:
            keep.append((i, 2.0, False))
    idx = np.array([k[0] for k in keep], dtype=np.int64)
    lam_k = lam[idx] if idx.size else np.zeros(0, complex)
    real = np.array([k[2] for k in keep], dtype=bool)
    lam_k = np.where(real, lam_k.real + 0j, lam_k)
    # nilpotent powers
    fir = 0
    if q:
        P = np.eye(q)
        while fir <= q + 8:
            fir += 1
            P = P @ T22
            if np.abs(P).max() <= 1e-15 * scale:
                break
        else:  # pragma: no cover - a near-zero eigenvalue that is not nilpotent
            raise np.linalg.LinAlgError("nilpotent block does not vanish")
    return ModalForm(lam_k, np.array([k[1] for k in keep]), real, Ul1[idx],
                     Ur1[:, idx], T22.copy(), Ul2, Ur2, fir)


def run(mf: ModalForm, s: np.ndarray, x0: np.ndarray, *, out: np.ndarray | None = None,
        full: bool = False) -> tuple[np.ndarray | None, np.ndarray, np.ndarray | None]:
    """Run ``x_k = M x_{k−1} + s_k`` for k = 1..L (``s`` is (L, n), x_0 = ``x0``).

    Parameters
    ----------
    out : (n,) optional output row; its value ``out @ x_k`` is returned for k = 1..L
    full : also return every state x_1..x_L, (L, n)

    Returns
    -------
    y : (L,) or None; x_last : (n,) state x_L (x0 if L = 0); X : (L, n) or None
    """
    L = s.shape[0]
    n = x0.shape[0]
    if L == 0:
        return (np.zeros(0) if out is not None else None), x0.copy(), \
            (np.zeros((0, n)) if full else None)
    p = mf.lam.size
    y = np.zeros(L) if out is not None else None
    X = np.zeros((L, n)) if full else None
    x_last = np.zeros(n)
    if p:
        from scipy.signal import lfilter  # imported when used: 0.8-1.7 s in a fresh process

        sig = s @ mf.Tl1.T                       # (L, p) complex
        z0 = mf.Tl1 @ x0
        Z = np.empty((L, p), dtype=complex)
        for i in range(p):
            lv = mf.lam[i]
            if mf.is_real[i]:
                a = lv.real
                Z[:, i] = lfilter([1.0], [1.0, -a], sig[:, i].real, zi=[a * z0[i].real])[0]
            else:
                Z[:, i] = lfilter([1.0], [1.0, -lv], sig[:, i], zi=[lv * z0[i]])[0]
        Trw = mf.Tr1 * mf.weight[None, :]
        if y is not None:
            y += (Z @ (out @ Trw)).real
        if X is not None:
            X += (Z @ Trw.T).real
        x_last += (Trw @ Z[-1]).real
    q = mf.N.shape[0]
    if q:
        s2 = s @ mf.Tl2.T                        # (L, q)
        z2 = s2.copy()
        Pk = np.eye(q)
        term = s2
        for j in range(1, mf.fir):
            Pk = Pk @ mf.N
            z2[j:] += s2[:-j] @ Pk.T if j < L else 0.0
        # initial state: N^k z2_0 for k <= fir
        z20 = mf.Tl2 @ x0
        Pk = np.eye(q)
        for k in range(min(L, mf.fir)):
            Pk = Pk @ mf.N
            z2[k] += Pk @ z20
        del term
        if y is not None:
            y += z2 @ (out @ mf.Tr2)
        if X is not None:
            X += z2 @ mf.Tr2.T
        x_last += mf.Tr2 @ z2[-1]
    return y, x_last, X
