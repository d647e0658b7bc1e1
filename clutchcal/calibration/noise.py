"""Measurement noise of the speed signals, from the held-free samples of a log.

Only a sensor's new values are measurements (a held sample repeats one), so the noise
is estimated on the update instants (:func:`~clutchcal.calibration.sensor_timing.
update_grid`): their third difference ``Δ³x`` removes a speed that changes smoothly
(up to a constant jerk) and multiplies white noise's variance by 20, so

    σ = 1.4826 · MAD(Δ³x) / √20

(the median absolute deviation ignores the few updates where the drive really jerks:
shifts, clutch engagements). A quantized signal measures no better than its step
allows: ``σ`` is at least ``q/√12``. The continuous-time intensity that a filter on a
raster of any rate should use is ``σ² P`` [(rad/s)² s], with ``P`` the update period
(an upsampled log repeats values; it does not add measurements).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from clutchcal.calibration.result import FitResult, Window
from clutchcal.calibration.sensor_timing import _resolution, fresh, update_grid
from clutchcal.errors import CalibrationError
from clutchcal.signals import Log

#: The speed signals whose noise is estimated.
SPEEDS = ("engine_speed", "motor_speed", "wheel_speed", "input_shaft1_speed",
          "input_shaft2_speed")
#: Variance gain of the third difference for white noise (1 + 9 + 9 + 1).
_GAIN3 = 20.0


def speed_noise(logs: Sequence[Log], names: Sequence[str] = SPEEDS) -> dict[str, FitResult]:
    """Noise standard deviation per update of each speed signal in ``names``.

    Returns
    -------
    dict name -> FitResult
        ``value`` σ [rad/s] (per bus update); ``extra``: ``period`` P [s],
        ``resolution`` q, ``intensity`` σ² P [(rad/s)² s], ``quantization_limited``.

    Raises
    ------
    CalibrationError
        If no log has any of the signals.
    """
    out = {}
    for name in names:
        d3s, deltas, windows, periods = [], [], [], []
        for lg in logs:
            if name not in lg or len(lg) < 20:
                continue
            x = lg[name]
            k, phase, _ = update_grid(lg, name)
            for a, b in lg.segments or ((0, len(lg)),):
                idx = np.arange(a, b)
                idx = idx[(idx - phase) % k == 0] if k > 1 else idx
                if idx.size < 8:
                    continue
                xu = x[idx]
                d3s.append(np.diff(xu, 3))
                f = fresh(x[a:b])
                f[0] = False
                deltas.append(np.abs(np.diff(x[a:b]))[f[1:]])
                windows.append(Window(lg.source, float(lg.time[a]), float(lg.time[b - 1]),
                                      int(idx.size)))
            periods.append(k * lg.dt)
        if not d3s:
            continue
        d3 = np.concatenate(d3s)
        mad = float(np.median(np.abs(d3 - np.median(d3))))
        sigma_mad = 1.4826 * mad / np.sqrt(_GAIN3)
        q = _resolution(np.concatenate(deltas)) if deltas else 0.0
        sigma = max(sigma_mad, q / np.sqrt(12.0))
        period = float(np.median(periods))
        n = d3.size
        out[name] = FitResult(
            name=f"{name}_noise", value=sigma, stderr=sigma / np.sqrt(2.0 * max(n, 1)),
            unit="rad/s", bounds=(0.0, float("inf")), success=bool(np.isfinite(sigma)),
            message=(f"σ = {sigma:.3g} rad/s per update every {period * 1e3:.3g} ms"
                     + (" (quantization-limited)" if sigma > sigma_mad else "")),
            nfev=1, residual_rms=sigma, r_squared=float("nan"), n_samples=int(n),
            n_effective=float(n), windows=tuple(windows), computed_from=(name,),
            extra={"period": period, "resolution": q, "intensity": sigma ** 2 * period,
                   "quantization_limited": int(sigma > sigma_mad)})
    if not out:
        raise CalibrationError("no speed signal in the logs: measurement noise not "
                               "estimated")
    return out
