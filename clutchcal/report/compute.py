"""What the report shows, computed (no plotting, no I/O).

:func:`analyse` runs the estimators and the metrics over each log, detects the driving
events (:mod:`clutchcal.evaluation.events`) and evaluates every estimator on each event: RMS error,
peak error and lag against the reference, on the same evaluation window as the overall
table. The result, a :class:`ReportData`, is what the tables, the figures and the HTML
page are made from.

Pooling over logs and events is exact: an RMS over several spans is
``sqrt(Σ n_i rms_i² / Σ n_i)``, the RMS of all their samples together.
"""

from __future__ import annotations

import math
from functools import cached_property
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.signal import correlate

from clutchcal.evaluation.events import EVENT_KINDS, Event, detect_events
from clutchcal.params import Params, default_params
from clutchcal.least_squares import parabola_vertex
from clutchcal.report import _api
from clutchcal.estimators.run import degraded_mask
from clutchcal.evaluation.metrics import default_window, evaluate, improvement, pool_rms
from clutchcal.evaluation.metrics import pool_metrics as _pool_metric_dicts
from clutchcal.report.style import short
from clutchcal.signals import Log

#: Largest lag searched by the cross-correlation [s].
MAX_LAG = 0.5
#: An event is evaluated when at least this share of it lies in the window.
MIN_WINDOW_SHARE = 0.2
#: On a log without a reference torque, the event figures compare the estimators with
#: the first of these that was run: the RTS smoother is the best reconstruction
#: (offline, both directions), then the Kalman filter, then the combined estimator.
PROXY_REFERENCES = ("smoother", "kalman", "combined")


@dataclass(frozen=True, eq=False)
class EventStats:
    """One event, evaluated.

    Attributes
    ----------
    event : the detected event
    samples : samples of the event inside the evaluation window
    rms_nm, peak_error_nm : estimator -> RMS and largest absolute error [N m]
        (empty when too little of the event is in the window)
    lag_s : estimator -> lag [s] of the estimate behind the reference, from the
        peak of their cross-correlation over the event (positive: the estimate is late)
    reference : None when compared with the log's measured (or simulated true)
        reference torque; else the estimator used as a stand-in on a log without one
        (see :data:`PROXY_REFERENCES`): the numbers are then deviations from it, not
        errors, and are kept out of every RMS table
    """

    event: Event
    samples: int
    rms_nm: dict[str, float]
    peak_error_nm: dict[str, float]
    lag_s: dict[str, float]
    reference: str | None = None

    @property
    def evaluated(self) -> bool:
        """Whether the event had enough samples in the window."""
        return bool(self.rms_nm)


@dataclass(frozen=True, eq=False)
class LogResult:
    """One log: its estimates, metrics, events and their statistics."""

    log: Log
    name: str
    estimates: Any
    metrics: Any
    window: np.ndarray
    window_description: str
    events: tuple[Event, ...]
    event_stats: tuple[EventStats, ...]
    notes: tuple[str, ...] = ()
    proxy_stats: tuple[EventStats, ...] = ()
    params: Params | None = None               # the vehicle the events and modes used
    degraded: np.ndarray | None = None         # where the combination left the wheel side out
    health: Any = None                         # estimator -> Verdict (evaluation.health)

    @cached_property
    def by_kind(self) -> dict[str, dict[str, Any]]:
        """This log's events pooled per kind (see :func:`pool_events`)."""
        return pool_events([self])

    @property
    def proxy(self) -> str | None:
        """The stand-in reference of the event figures on a log without a reference
        torque (None when the log has one)."""
        return self.proxy_stats[0].reference if self.proxy_stats else None

    @property
    def vehicle(self) -> Params:
        """The parameters the events, speeds and modes were computed with."""
        return default_params() if self.params is None else self.params

    @property
    def estimators(self) -> tuple[str, ...]:
        """Estimators evaluated on this log, in table order."""
        return tuple(self.metrics.rms_nm)


@dataclass(frozen=True, eq=False)
class ReportData:
    """Everything the report shows.

    Attributes
    ----------
    logs : per-log results, in the order given
    params : the parameters used
    calibration : the calibration used (or None)
    overall : the ``--metrics`` dictionary pooled over all logs
    by_kind : event kind -> pooled statistics (see :func:`pool_events`)
    notes : what was left out or assumed
    """

    logs: tuple[LogResult, ...]
    params: Params
    calibration: Any
    overall: dict[str, Any]
    by_kind: dict[str, dict[str, Any]]
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def estimators(self) -> tuple[str, ...]:
        """Estimators in table order (union over logs)."""
        out: list[str] = []
        for r in self.logs:
            out += [k for k in r.estimators if k not in out]
        return tuple(out)


# -- statistics ------------------------------------------------------------------------

def lag_seconds(estimate: np.ndarray, reference: np.ndarray, dt: float, *,
                max_lag: float = MAX_LAG) -> float:
    """Lag [s] of ``estimate`` behind ``reference`` (positive: estimate late).

    The peak of the cross-correlation of the two mean-removed signals within
    ``±max_lag``, refined by a parabola through the peak and its neighbours. NaN
    when either signal is flat or not finite.
    """
    x = np.asarray(estimate, dtype=np.float64)
    y = np.asarray(reference, dtype=np.float64)
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 8:
        return math.nan
    x = np.where(ok, x - x[ok].mean(), 0.0)
    y = np.where(ok, y - y[ok].mean(), 0.0)
    if np.std(x) < 1e-9 or np.std(y) < 1e-9:
        return math.nan
    n = x.size
    L = int(min(round(max_lag / dt), n - 2))
    if L < 1:
        return math.nan
    c = correlate(x, y, mode="full", method="fft")  # c[k + n - 1] = Σ x[i+k] y[i]
    mid = n - 1
    seg = c[mid - L: mid + L + 1]
    k = int(np.argmax(seg))
    lag = float(k - L)
    if 0 < k < seg.size - 1:
        lag += parabola_vertex(seg[k - 1], seg[k], seg[k + 1], maximum=True)
    return lag * dt


def event_stats(ev: Event, estimates, window: np.ndarray, dt: float,
                estimators: Sequence[str], *, proxy: str | None = None) -> EventStats:
    """RMS, peak error and lag of each estimator over one event, against the log's
    reference torque or (``proxy``) against that estimator's estimate."""
    ref = estimates.reference if proxy is None else estimates.columns[proxy]
    if ref is None:
        return EventStats(ev, 0, {}, {}, {}, proxy)
    sl = slice(ev.i_start, ev.i_stop)
    r = ref[sl]
    win = window[sl] & np.isfinite(r)
    n = int(win.sum())
    if n < 2 or n < MIN_WINDOW_SHARE * (ev.i_stop - ev.i_start):
        return EventStats(ev, n, {}, {}, {}, proxy)
    rms, peak, lag = {}, {}, {}
    for k in estimators:
        x = estimates.columns[k][sl]
        e = x[win] - r[win]
        e = e[np.isfinite(e)]
        if e.size == 0:
            continue
        rms[k] = float(np.sqrt(np.mean(e * e)))
        peak[k] = float(np.max(np.abs(e)))
        lag[k] = lag_seconds(x, np.where(win, r, np.nan), dt)
    return EventStats(ev, n, rms, peak, lag, proxy)


def pool_metrics(results: Sequence[LogResult]) -> dict[str, Any]:
    """The ``--metrics`` dictionary over all logs (identical to it for one log; see
    :func:`clutchcal.evaluation.metrics.pool_metrics`)."""
    return _pool_metric_dicts([r.metrics.to_dict() for r in results])


def pool_events(results: Sequence[LogResult]) -> dict[str, dict[str, Any]]:
    """Per event kind over all logs: count, samples, seconds, pooled RMS, %
    improvement, largest peak error and median lag of each estimator."""
    out: dict[str, dict[str, Any]] = {}
    for kind in EVENT_KINDS:
        stats = [s for r in results for s in r.event_stats if s.event.kind == kind]
        if not stats:
            continue
        ev = [s for s in stats if s.evaluated]
        names: list[str] = []
        for s in ev:
            names += [k for k in s.rms_nm if k not in names]
        rms = {k: pool_rms([(s.samples, s.rms_nm[k]) for s in ev if k in s.rms_nm])
               for k in names}
        peak = {k: max(s.peak_error_nm[k] for s in ev if k in s.peak_error_nm)
                for k in names}
        lag = {}
        for k in names:
            v = [s.lag_s[k] for s in ev if np.isfinite(s.lag_s.get(k, math.nan))]
            lag[k] = float(np.median(v)) if v else math.nan
        out[kind] = {"count": len(stats), "evaluated": len(ev),
                     "samples": int(sum(s.samples for s in ev)),
                     "seconds": float(sum(s.event.duration for s in stats)),
                     "rms_nm": rms, "improvement_pct": improvement(rms),
                     "peak_error_nm": peak, "lag_s": lag}
    return out


# -- the whole analysis ------------------------------------------------------------

def log_name(log: Log, i: int, n: int) -> str:
    """A short name for a log: its file name, or the simulated scenario."""
    src = str(log.source)
    if src.startswith("simulated:"):
        return src.removeprefix("simulated:").strip()
    from pathlib import Path

    name = Path(src).name or src
    return name if n == 1 else f"{i + 1}: {name}"


def analyse_log(log: Log, params: Params, calibration=None, *, name: str | None = None,
                kalman: bool | None = None) -> LogResult:
    """Estimates, metrics, events and event statistics of one log (``kalman``: see
    :func:`clutchcal.report._api.estimate`)."""
    est, notes = _api.estimate(log, params, calibration, kalman=kalman)
    window, desc = default_window(log, params.modes)
    if est.reference is None:
        # nothing to compare with: the figures still show the estimates
        from clutchcal.evaluation.metrics import Metrics

        met = Metrics("none", desc, 0, 0.0, {}, {}, log.source)
        notes = [*notes, f"{log.source}: no reference torque (clutch_torque_true or "
                 "flywheel_torque_raw): no RMS errors"]
    else:
        met = evaluate(log, est, window=window, description=desc)
    window = window & np.isfinite(est.reference) if est.reference is not None else window
    events = detect_events(log, params=params)
    names = tuple(met.rms_nm)
    dt = log.dt
    stats = tuple(event_stats(e, est, window, dt, names) for e in events)
    proxy_stats: tuple[EventStats, ...] = ()
    from clutchcal.evaluation.health import NOT_USABLE, assess

    health = assess(log, est, params, calibration=calibration)
    unusable = {k for k, v in health.items() if v.verdict == NOT_USABLE}
    if est.reference is None:
        # never a stand-in reference that its own health says is not usable
        proxy = next((k for k in PROXY_REFERENCES if k in est.columns
                      and k not in unusable), None)
        if proxy is not None:
            from clutchcal.report.style import ESTIMATOR_LABELS

            others = [k for k in ESTIMATOR_LABELS if k in est.columns and k != proxy]
            pwin = window & np.isfinite(est.columns[proxy])
            proxy_stats = tuple(event_stats(e, est, pwin, dt, others, proxy=proxy)
                                for e in events)
            notes = [*notes, f"{log.source}: event figures compare the estimators with "
                     f"the {short(proxy)} estimate (no measured reference): deviations, "
                     "not errors"]
    # where clutchcal's combination left the wheel side out (the degraded condition,
    # shifts, wheel slip, bounds and coarse gears, as it ran); not where its weight was
    # merely 0 because the wheel side brought only its noise (most of a quiet drive)
    side = getattr(est, "meta", {}).get("combined_unused")
    if side is None:
        side = getattr(est, "engine_side", {}).get("combined")
    degraded = (np.asarray(side, dtype=bool) if side is not None
                else degraded_mask(log, params) if "combined" in est.columns else None)
    for k in sorted(unusable, key=list(health).index):
        why = "; ".join(r.split(": ", 1)[1] for r in health[k].reasons
                        if r.startswith(NOT_USABLE))
        notes = [*notes, f"{log.source}: {k} is not usable on this log: {why}"]
    return LogResult(log, name or log_name(log, 0, 1), est, met, window, desc, events,
                     stats, tuple(notes) + tuple(est.notes), proxy_stats, params, degraded,
                     health)


def analyse(logs: Sequence[Log], params: Params, calibration=None, *,
            kalman: bool | None = None,
            progress: Callable[[str], None] | None = None) -> ReportData:
    """Analyse every log and pool the results (see the module docstring); a
    :class:`LogResult` among ``logs`` (from :func:`analyse_log` elsewhere) is taken
    as it is."""
    results = []
    for i, log in enumerate(logs):
        if isinstance(log, LogResult):  # analysed elsewhere (a fleet's workers)
            results.append(log)
            continue
        if progress:
            progress(f"estimating {i + 1}/{len(logs)}: {log.source}")
        results.append(analyse_log(log, params, calibration,
                                   name=log_name(log, i, len(logs)), kalman=kalman))
    notes = tuple(n for r in results for n in r.notes)
    return ReportData(tuple(results), params, calibration, pool_metrics(results),
                      pool_events(results), notes)


# -- the error distribution, streamed over the logs ------------------------------------

#: Estimators left out of the error figure's axis range (their errors are far larger).
WIDE_ERRORS = ("reverse", "nominal_raw")
#: Percentile of the absolute error that sets the error figure's axis range, and the
#: smallest range [N m].
AXIS_PERCENTILE = 99.0
MIN_AXIS_NM = 5.0
#: Bins of the error histograms over the axis range.
ERROR_BINS = 60


@dataclass(frozen=True)
class ErrorDistribution:
    """The error histograms of every estimator over all logs (the report's error
    figure), as counts: nothing per sample is kept.

    Attributes
    ----------
    bins : (ERROR_BINS + 1,) bin edges over ``[-limit, limit]`` [N m]
    limit : the axis range: the :data:`AXIS_PERCENTILE` percentile of the absolute
        error of the estimators not in :data:`WIDE_ERRORS`, at least
        :data:`MIN_AXIS_NM`
    counts : estimator -> (ERROR_BINS,) samples per bin, errors beyond the range in the
        edge bins; in the order the estimators first appear
    samples, sum, sum_sq, beyond : estimator -> finite errors, their sum, their sum of
        squares, and how many lie beyond ``±limit``
    """

    bins: np.ndarray
    limit: float
    counts: dict[str, np.ndarray]
    samples: dict[str, int]
    sum: dict[str, float]
    sum_sq: dict[str, float]
    beyond: dict[str, int]

    def rms(self, k: str) -> float:
        """RMS error of ``k`` over every finite sample [N m]."""
        return math.sqrt(self.sum_sq[k] / self.samples[k])

    def mean(self, k: str) -> float:
        """Mean error of ``k`` [N m]."""
        return self.sum[k] / self.samples[k]


#: Edges of the coarse histogram that locates a percentile of the absolute errors
#: (about 1 % wide from 1e-9 to 1e12; a last bin holds everything above).
_LOCATE = np.concatenate([[0.0], np.geomspace(1e-9, 1e12, 4800)])


def _percentile_stream(passes: Callable[[], Iterator[np.ndarray]], q: float) -> float | None:
    """The ``q`` percentile (linear interpolation between order statistics, as
    :func:`numpy.percentile`) of the values of every array ``passes()`` yields, in two
    passes with memory bounded by one array: the first counts them in :data:`_LOCATE`
    bins, the second sorts only the bins that hold the two order statistics. None
    without values."""
    counts = np.zeros(_LOCATE.size, dtype=np.int64)
    for a in passes():
        counts += np.bincount(np.searchsorted(_LOCATE, a, side="right") - 1,
                              minlength=_LOCATE.size)
    n = int(counts.sum())
    if n == 0:
        return None
    pos = (n - 1) * (q / 100.0)
    lo = int(math.floor(pos))
    hi = min(lo + 1, n - 1)
    cum = np.cumsum(counts)
    b_lo = int(np.searchsorted(cum, lo, side="right"))
    b_hi = int(np.searchsorted(cum, hi, side="right"))
    below = int(cum[b_lo - 1]) if b_lo else 0
    top = _LOCATE[b_hi + 1] if b_hi + 1 < _LOCATE.size else math.inf
    inside = np.sort(np.concatenate(
        [a[(a >= _LOCATE[b_lo]) & (a < top)] for a in passes()] or [np.zeros(0)]))
    x0, x1 = float(inside[lo - below]), float(inside[hi - below])
    t = pos - lo
    return x0 + (x1 - x0) * t if t < 0.5 else x1 - (x1 - x0) * (1 - t)


def error_distribution(results: Sequence[LogResult]) -> ErrorDistribution | None:
    """The :class:`ErrorDistribution` of ``results`` (estimate − reference over each
    log's evaluation window, all logs pooled), reading one log's errors at a time
    (:func:`clutchcal.report.spill.errors_of`: a spilled log's from its file). None
    when no log has a reference torque."""
    from clutchcal.report.spill import errors_of

    def each() -> Iterator[dict[str, np.ndarray]]:
        for r in results:
            if r.estimates.reference is not None:
                yield errors_of(r)

    keys: list[str] = []
    for e in each():
        keys += [k for k, v in e.items() if k not in keys and v.size]
    if not keys:
        return None

    def core() -> Iterator[np.ndarray]:
        for e in each():
            for k, v in e.items():
                if k not in WIDE_ERRORS:
                    yield np.abs(v[np.isfinite(v)])

    m = _percentile_stream(core, AXIS_PERCENTILE)
    m = max(50.0 if m is None else m, MIN_AXIS_NM)
    bins = np.linspace(-m, m, ERROR_BINS + 1)
    counts = {k: np.zeros(ERROR_BINS, dtype=np.int64) for k in keys}
    n, s, ss, out = ({k: 0 for k in keys}, {k: 0.0 for k in keys}, {k: 0.0 for k in keys},
                     {k: 0 for k in keys})
    for e in each():
        for k, v in e.items():
            v = v[np.isfinite(v)]
            if k not in counts or not v.size:
                continue
            counts[k] += np.histogram(np.clip(v, -m, m), bins=bins)[0]
            n[k] += v.size
            s[k] += float(np.sum(v))
            ss[k] += float(np.sum(v * v))
            out[k] += int(np.count_nonzero(np.abs(v) > m))
    return ErrorDistribution(bins, float(m), counts, n, s, ss, out)
