"""The noise a speed signal carries beyond its quantization, from the log alone.

A production wheel speed is quantized on the bus, but what limits the reverse path
(eq. 21–25: ``J_v dω_w/dt``) is often the noise on top of the grid: sensor noise and
the tone ring's per-revolution error (tooth-spacing and run-out errors of the encoder
wheel, which repeat every revolution and so appear at harmonics of the wheel's
rotation). Two estimates, both over the
signal's updates (one per bus period) and both 0 on a noise-free quantized signal:

- :func:`white_noise_std`: what a local quadratic over a few updates cannot follow;
- :func:`per_revolution_std`: the part at the first harmonics of the shaft's own
  rotation (the angle integrated from the speed itself), which a short local fit
  follows where the updates are fast against the rotation.

:func:`noise_equivalent_quantum` combines them with the grid into the one figure the
reverse path's filter law and the combination's noise weight use.
"""

from __future__ import annotations

import numpy as np

#: Updates in the local quadratic fit of :func:`white_noise_std`.
WHITE_NOISE_WINDOW = 7
#: Below this many quantization steps :func:`white_noise_std` cannot tell noise from
#: the grid's own error (a grid crossed at every update, not independent of the slope,
#: leaves up to 0.19 q: measured, tests/test_signals.py) and gives 0.
WHITE_NOISE_FLOOR = 0.25


def _quadratic_smoothing(n: int) -> np.ndarray:
    """The centre-point weights of a least-squares quadratic over ``n = 2m + 1`` equally
    spaced samples (Savitzky-Golay, order 2, no derivative):
    ``(3 (3m² + 3m − 1) − 15 i²) / ((2m + 1)(4m² + 4m − 3))``, i = −m … m (closed
    form; ``scipy.signal.savgol_coeffs(n, 2)`` without importing scipy.signal, which
    ``estimate`` does not load)."""
    m = (n - 1) // 2
    i = np.arange(-m, m + 1, dtype=np.float64)
    return (3.0 * (3 * m * m + 3 * m - 1) - 15.0 * i * i) / ((2 * m + 1) * (4 * m * m + 4 * m - 3))


def white_noise_std(values: np.ndarray, step: float = 0.0) -> float:
    """σ of the noise a sampled signal carries beyond its quantization [its unit].

    ``values`` are the signal at its updates (one per bus period). Each is compared
    with a local quadratic fit over :data:`WHITE_NOISE_WINDOW` updates
    (Savitzky-Golay); the residuals' robust variance (1.4826 MAD, squared, divided by
    a white input's residual factor ``1 − c₀``, ``c₀`` the fit's centre coefficient)
    is what the fit cannot follow: quantization error, white noise and content faster
    than a quadratic over ``N`` updates (part of a tone ring's per-revolution error,
    :func:`per_revolution_std`). The quantization's ``q²/12`` (``step``,
    :func:`clutchcal.signals.quantization_step`) is taken off: a purely quantized
    signal gives 0, where the spread of its second differences would not (a quantum
    held over many updates is not white). The median makes a few fast transients (a
    shift's shaft oscillation) count for nothing. 0 with fewer than ``3 N`` finite
    values, and 0 below :data:`WHITE_NOISE_FLOOR` ``step``.
    """
    x = np.asarray(values, dtype=np.float64)
    x = x[np.isfinite(x)]
    n = WHITE_NOISE_WINDOW
    if x.size < 3 * n:
        return 0.0
    c = _quadratic_smoothing(n)
    resid = x[n // 2:-(n // 2)] - np.convolve(x, c, mode="valid")
    mad = float(np.median(np.abs(resid - np.median(resid))))
    v = (1.4826 * mad) ** 2 / (1.0 - c[n // 2]) - step * step / 12.0
    white = float(np.sqrt(v)) if v > 0 else 0.0
    return white if white > WHITE_NOISE_FLOOR * step else 0.0




#: Harmonics of the rotation that :func:`per_revolution_std` fits.
REVOLUTION_HARMONICS = 3
#: Length of one fit window of :func:`per_revolution_std` [s]; a window counts where
#: the shaft turns at least :data:`MIN_REVOLUTIONS` times in it.
REVOLUTION_WINDOW = 1.0
MIN_REVOLUTIONS = 2.0
#: At most this many windows (evenly spread over the log) enter the median.
MAX_WINDOWS = 400


def per_revolution_std(values: np.ndarray, period: float, step: float = 0.0) -> float:
    """σ of a speed's error at the first harmonics of its own rotation [its unit].

    ``values`` is the speed [rad/s] at its updates, one every ``period`` [s]. Over
    windows of :data:`REVOLUTION_WINDOW` in which the shaft turns at least
    :data:`MIN_REVOLUTIONS` times, the speed is fitted (least squares) with a quadratic
    in time plus ``cos hθ``, ``sin hθ`` for ``h`` = 1 … :data:`REVOLUTION_HARMONICS`
    below the update rate's Nyquist frequency, θ the angle integrated from the speed
    itself (a phase error of it over one window is a small part of a revolution);
    the window's per-revolution power is ``Σ (a_h² + b_h²) / 2``. The median over the
    windows is returned as a σ, or 0 below :data:`WHITE_NOISE_FLOOR` ``step`` (where
    the grid's own error would pass for it) or with no window.
    """
    x = np.asarray(values, dtype=np.float64)
    if period <= 0 or x.size < 8:
        return 0.0
    m = max(8, int(round(REVOLUTION_WINDOW / period)))
    nw = x.size // m
    if nw == 0:
        return 0.0
    xw = x[:nw * m].reshape(nw, m)
    ok = np.all(np.isfinite(xw), axis=1)
    theta = np.cumsum(np.where(np.isfinite(xw), xw, 0.0), axis=1) * period
    turns = np.abs(theta[:, -1] - theta[:, 0]) / (2 * np.pi)
    ok &= turns >= MIN_REVOLUTIONS
    if not ok.any():
        return 0.0
    tt = (np.arange(m) - 0.5 * (m - 1)) * period
    powers = []
    for i in np.flatnonzero(ok)[::max(1, int(ok.sum()) // MAX_WINDOWS)]:
        w = abs(float(np.mean(xw[i])))
        hs = [h for h in range(1, REVOLUTION_HARMONICS + 1)
              if h * w / (2 * np.pi) < 0.4 / period]
        if not hs:
            continue
        th = theta[i] - theta[i, 0]
        cols = [np.ones(m), tt, tt * tt]
        for h in hs:
            cols += [np.cos(h * th), np.sin(h * th)]
        a = np.column_stack(cols)
        coef, *_ = np.linalg.lstsq(a, xw[i], rcond=None)
        powers.append(0.5 * float(np.sum(coef[3:] ** 2)))
    if not powers:
        return 0.0
    s = float(np.sqrt(np.median(powers)))
    return s if s > WHITE_NOISE_FLOOR * step else 0.0


def noise_equivalent_quantum(values: np.ndarray, period: float, step: float) -> float:
    """The resolution a white quantizer would need to carry the noise of ``values``
    [its unit]: ``sqrt(q² + 12 (σ_w² + σ_r²))`` with ``q = step`` (the grid,
    :func:`clutchcal.signals.quantization_step`), ``σ_w`` :func:`white_noise_std` and
    ``σ_r`` :func:`per_revolution_std`, over the updates ``values`` (one every
    ``period`` [s]). The two noise parts overlap where the updates are slow against the
    rotation (the local fit then leaves part of the per-revolution error too), so the
    figure errs on the side of more noise. ``step`` where neither finds any."""
    white = white_noise_std(values, step)
    ring = per_revolution_std(values, period, step)
    return float(np.sqrt(step * step + 12.0 * (white * white + ring * ring)))
