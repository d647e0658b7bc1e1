"""Linear least squares with honest standard errors.

Residuals of fits over time series are autocorrelated (filtered signals, plant
dynamics), so the textbook ``σ² (XᵀX)⁻¹`` understates the uncertainty. The covariance
here is the heteroskedasticity-and-autocorrelation-consistent (HAC) one of Newey and
West (Bartlett kernel), summed over independent spans (no lag crosses a span's end):

    cov = (XᵀX)⁻¹ S (XᵀX)⁻¹,  S = Σ_spans Σ_|l|≤L (1 − |l|/(L+1)) Σ_t u_t u_{t−l}ᵀ,
    u_t = x_t e_t

The effective sample size of coefficient j is ``n · var_white_j / var_hac_j``.
Autocovariances are computed by FFT, so long logs cost O(n log n).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LinearFit:
    """Result of :func:`linear_fit`.

    Attributes
    ----------
    coef : (k,) coefficients
    cov : (k, k) HAC covariance of ``coef``
    stderr : (k,) sqrt of the diagonal of ``cov``
    residual_rms : RMS of the residuals
    r_squared : 1 − SS_res/SS_tot (about the mean of y; about 0 when the model has no
        intercept)
    n : samples
    n_effective : (k,) effective samples per coefficient
    """

    coef: np.ndarray
    cov: np.ndarray
    stderr: np.ndarray
    residual_rms: float
    r_squared: float
    n: int
    n_effective: np.ndarray


def parabola_vertex(left: float, mid: float, right: float, *, maximum: bool = False
                    ) -> float:
    """Where the parabola through three equally spaced values has its extremum, in
    steps from the middle one: ``0.5 (left − right) / (left − 2 mid + right)``; 0 where
    the three do not bend towards a minimum (``maximum``: a maximum). The one
    sub-sample refinement of a grid search (lags, delays)."""
    den = left - 2 * mid + right
    if (den < 0) if maximum else (den > 0):
        return 0.5 * (left - right) / den
    return 0.0


def _xcorr(a: np.ndarray, b: np.ndarray, maxlag: int) -> np.ndarray:
    """c[l] = Σ_t a[t] b[t − l] for l = 0..maxlag."""
    n = a.size
    nfft = 1 << int(np.ceil(np.log2(max(2 * n - 1, 2))))
    c = np.fft.irfft(np.fft.rfft(a, nfft) * np.conj(np.fft.rfft(b, nfft)), nfft)
    return c[:maxlag + 1]


def _hac_meat(u: np.ndarray, maxlag: int) -> np.ndarray:
    n, k = u.shape
    L = min(maxlag, n - 1)
    w = 1.0 - np.arange(L + 1) / (L + 1.0)
    s = np.zeros((k, k))
    # a span's columns are mostly zero when the model has one constant per span (e.g.
    # per-window intercepts): their products vanish, and skipping them keeps a fit over
    # w windows O(w) transforms instead of O(w²) per window
    live = np.flatnonzero(np.any(u != 0.0, axis=0))
    for a, i in enumerate(live):
        for j in live[a:]:
            cij = _xcorr(u[:, i], u[:, j], L)
            cji = _xcorr(u[:, j], u[:, i], L)
            s[i, j] = s[j, i] = cij[0] + np.dot(w[1:], cij[1:] + cji[1:])
    return s


def linear_fit(blocks: list[tuple[np.ndarray, np.ndarray]], *, hac_lags: int | list[int],
               intercept_column: int | None = None) -> LinearFit:
    """Solve ``y ≈ X b`` over several independent spans.

    Parameters
    ----------
    blocks
        ``(X_i, y_i)`` per span, ``X_i`` of shape (n_i, k).
    hac_lags
        Bartlett bandwidth L in samples (one for all spans, or one per span).
    intercept_column
        Index of a constant column, if any (R² is then about the mean of y).

    Returns
    -------
    LinearFit
    """
    X = np.concatenate([b[0] for b in blocks])
    y = np.concatenate([b[1] for b in blocks])
    n, k = X.shape
    xtx = X.T @ X
    xtx_inv = np.linalg.pinv(xtx)
    coef = xtx_inv @ (X.T @ y)
    lags = hac_lags if isinstance(hac_lags, list) else [hac_lags] * len(blocks)
    meat = np.zeros((k, k))
    resid_all = []
    for (Xi, yi), L in zip(blocks, lags):
        e = yi - Xi @ coef
        resid_all.append(e)
        meat += _hac_meat(Xi * e[:, None], int(L))
    e = np.concatenate(resid_all)
    cov = xtx_inv @ meat @ xtx_inv
    dof = max(n - k, 1)
    white = np.diag(xtx_inv) * float(e @ e) / dof
    var = np.maximum(np.diag(cov), 0.0) * n / dof
    cov = cov * n / dof
    ss_res = float(e @ e)
    ss_tot = float(((y - y.mean()) ** 2).sum() if intercept_column is not None else (y @ y))
    with np.errstate(divide="ignore", invalid="ignore"):
        n_eff = np.where(var > 0, n * white / var, float(n))
    # never claim more information than white noise would give
    var = np.maximum(var, white)
    return LinearFit(coef=coef, cov=cov, stderr=np.sqrt(var),
                     residual_rms=float(np.sqrt(ss_res / n)),
                     r_squared=1.0 - ss_res / ss_tot if ss_tot > 0 else float("nan"),
                     n=int(n), n_effective=np.minimum(n_eff, float(n)))
