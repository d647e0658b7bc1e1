"""Coverage of the estimators' ±2σ bands against a reference torque.

An estimator that carries a band (:attr:`clutchcal.estimators.run.Estimates.bands`,
e.g. ``kalman_std``) claims that the reference lies within ±2σ of its estimate on
about 95 % of the samples. :func:`band_coverage` measures that claim on the evaluation
window: the share of window samples with ``|reference − estimate| ≤ 2σ``, over the
whole window and per *regime* (:data:`REGIMES`, from the events of
:mod:`clutchcal.evaluation.events`). Nothing here changes a band: a band that covers
less than ~90 % is too narrow, and that is reported as it is.
"""

from __future__ import annotations

import numpy as np

from clutchcal.evaluation.events import detect_events
from clutchcal.signals import Log

#: Band width in σ whose coverage is measured.
K_SIGMA = 2.0
#: Regime -> the event kinds (:data:`.events.EVENT_KINDS`) whose spans make it;
#: ``cruise`` is the window outside every event of the other regimes and outside
#: launches, TCS and ABS.
REGIMES: dict[str, tuple[str, ...]] = {
    "engagement": ("engagement",),
    "shift": ("gear_shift",),
    "braking": ("braking",),
}
_NOT_CRUISE = ("engagement", "gear_shift", "braking", "launch", "tcs", "abs")


def regime_masks(log: Log, params=None) -> dict[str, np.ndarray]:
    """Regime -> (n,) bool: the samples of each regime (:data:`REGIMES`, ``cruise``)."""
    events = detect_events(log, kinds=_NOT_CRUISE, params=params)
    n = len(log)
    by_kind: dict[str, np.ndarray] = {}
    for ev in events:
        m = by_kind.setdefault(ev.kind, np.zeros(n, dtype=bool))
        m[ev.i_start:ev.i_stop] = True
    none = np.zeros(n, dtype=bool)
    out = {r: np.logical_or.reduce([by_kind.get(k, none) for k in kinds])
           for r, kinds in REGIMES.items()}
    busy = np.logical_or.reduce([by_kind.get(k, none) for k in _NOT_CRUISE])
    out["cruise"] = ~busy
    return out


def inside(reference: np.ndarray, estimate: np.ndarray, std: np.ndarray) -> np.ndarray:
    """(n,) bool: ``|reference − estimate| ≤ K_SIGMA σ`` (False where any is NaN)."""
    with np.errstate(invalid="ignore"):
        return np.abs(reference - estimate) <= K_SIGMA * std


def band_coverage(log: Log, estimates, window: np.ndarray, params=None, *,
                  regimes: dict[str, np.ndarray] | None = None
                  ) -> tuple[dict[str, float], dict[str, dict[str, float]], dict[str, int]]:
    """Coverage [%] of every band on ``window``, overall and per regime
    (``regimes``: :func:`regime_masks` of the log, when the caller has them).

    Returns
    -------
    coverage_pct : estimator -> % of window samples inside its ±2σ band
    by_regime : estimator -> regime -> % (regimes with no window sample left out)
    regime_samples : regime -> window samples in it
    """
    bands = getattr(estimates, "bands", {}) or {}
    ref = estimates.reference
    if ref is None or not bands:
        return {}, {}, {}
    w = window & np.isfinite(ref)
    if regimes is None:
        regimes = regime_masks(log, params)
    counts = {r: int(np.count_nonzero(w & m)) for r, m in regimes.items()}
    cov, by = {}, {}
    for name, std in bands.items():
        ok = inside(ref, estimates.columns[name], std)
        cov[name] = float(100.0 * np.mean(ok[w])) if w.any() else float("nan")
        by[name] = {r: float(100.0 * np.mean(ok[w & m])) for r, m in regimes.items()
                    if counts[r]}
    return cov, by, counts
