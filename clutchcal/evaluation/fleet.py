"""Scoring estimators and calibrations over a fleet: per-log rows, pooled, median, worst.

A fleet run yields one small :class:`FleetRow` per log (its RMS table, what was fitted,
and, for a simulated fleet, the truth from the manifest); :func:`fleet_summary` turns
them into what a driveline engineer reads first: per estimator the pooled RMS (every
sample of every log weighs the same), the median and worst log, and on how many logs the
estimator is worse than the paper's forward observer. Nothing here holds a time series,
so a summary of 10,000 logs is small.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

#: The estimator every other is compared with, per log.
COMPARE_WITH = "forward"
#: Calibrated quantities scored against the manifest's truth: (calibration key, truth key).
#: The shaft stiffness is scored against the series stiffness of shaft and tyre where the
#: manifest has it (what the speeds see: the tyre's compliance is in series with the
#: shaft's), else against the shaft's own.
SCORED_FITS = (("torque_constant", "torque_constant"), ("torque_offset", "torque_offset"),
               ("sensor_inertia", "sensor_inertia"),
               ("equivalent_inertia", "equivalent_inertia"),
               ("shaft_stiffness", "series_stiffness"), ("shaft_damping", "shaft_damping"),
               ("wheel_speed_latency", "wheel_speed_delay_behind_motor"),
               ("wheel_speed_period", "wheel_speed_period"))
#: Truth keys tried in turn where the first is absent from a manifest (older fleets).
TRUTH_FALLBACK = {"series_stiffness": "shaft_stiffness",
                  "wheel_speed_delay_behind_motor": "wheel_speed_latency_behind_motor"}


def wheel_speed_delay_behind_motor(truth: Mapping[str, Any]) -> float | None:
    """The truth of ``calibrate``'s wheel-speed latency [s]: the wheel speed's delay
    behind the motor speed's, each one's bus latency plus its mean jitter and the wheel
    speed's half counting gate (the manifest's ``wheel_speed_delay``, which has both),
    less the motor speed's latency and half its jitter. None where the manifest lacks
    them (then :data:`TRUTH_FALLBACK`)."""
    bus = (truth.get("bus") or {}).get("motor_speed")
    d = truth.get("wheel_speed_delay")
    if not bus or d is None:
        return None
    return float(d) - float(bus["latency"]) - 0.5 * float(bus.get("jitter", 0.0))
#: Fitted quantities scored in absolute units rather than relative: key -> (unit, scale).
ABSOLUTE_FITS = {"torque_offset": ("N m", 1.0), "wheel_speed_latency": ("ms", 1e3),
                 "wheel_speed_period": ("ms", 1e3)}


@dataclass(frozen=True)
class FleetRow:
    """One log's result in a fleet run.

    Attributes
    ----------
    log : the log's path (as given)
    vehicle : the vehicle it belongs to (its folder, or the manifest's name)
    samples : samples in the RMS window
    rms_nm, improvement_pct : as in ``--metrics``
    fitted : calibrated values used for this log (``torque_constant``, ...)
    truth : the manifest's truth for its vehicle (empty for real logs)
    describe : a few words on the vehicle (transmission, gears, raster, mass)
    error : the one-line error of a log that could not be processed (then no figures)
    health : estimator -> verdict on this log (:mod:`clutchcal.evaluation.health`)
    coverage_pct : estimator -> share of window samples inside its ±2σ band [%]
    rms_by_regime_nm : estimator -> regime -> RMS [N m] (engagement, shift, braking,
        cruise; :attr:`clutchcal.evaluation.metrics.Metrics.rms_by_regime_nm`)
    nis : sensor -> the Kalman filter's mean NIS on this log (its health figures)
    """

    log: str
    vehicle: str
    samples: int = 0
    rms_nm: Mapping[str, float] = field(default_factory=dict)
    improvement_pct: Mapping[str, float] = field(default_factory=dict)
    fitted: Mapping[str, float] = field(default_factory=dict)
    truth: Mapping[str, float] = field(default_factory=dict)
    describe: Mapping[str, Any] = field(default_factory=dict)
    error: str | None = None
    health: Mapping[str, str] = field(default_factory=dict)
    coverage_pct: Mapping[str, float] = field(default_factory=dict)
    rms_by_regime_nm: Mapping[str, Mapping[str, float]] = field(default_factory=dict)
    nis: Mapping[str, float] = field(default_factory=dict)

    def _truth(self, tkey: str):
        t = (wheel_speed_delay_behind_motor(self.truth)
             if tkey == "wheel_speed_delay_behind_motor" else self.truth.get(tkey))
        return self.truth.get(TRUTH_FALLBACK[tkey]) if t is None and tkey in \
            TRUTH_FALLBACK else t

    def fit_errors_pct(self) -> dict[str, float]:
        """Error of each fitted quantity against the truth: relative [%], or absolute
        for :data:`ABSOLUTE_FITS` (``torque_offset_nm``, ``wheel_speed_latency_ms``, ...:
        their truth may be 0)."""
        out = {}
        for key, tkey in SCORED_FITS:
            v, t = self.fitted.get(key), self._truth(tkey)
            if v is None or t is None or not math.isfinite(v):
                continue
            if key in ABSOLUTE_FITS:
                unit, scale = ABSOLUTE_FITS[key]
                out[f"{key}_{unit.replace(' ', '').lower()}"] = scale * (v - t)
            elif t:
                out[key] = 100.0 * (v - t) / t
        return out


def _finite(x: Any) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)


def _median(xs: list[float]) -> float:
    s = sorted(xs)
    n = len(s)
    return s[n // 2] if n % 2 else 0.5 * (s[n // 2 - 1] + s[n // 2])


def estimators_of(rows: Sequence[FleetRow]) -> list[str]:
    """Every estimator that has a figure on some log, in first-seen order."""
    seen: dict[str, None] = {}
    for r in rows:
        for k in r.rms_nm:
            seen.setdefault(k, None)
    return list(seen)


def fleet_summary(rows: Sequence[FleetRow]) -> dict[str, Any]:
    """Pooled, median and worst RMS per estimator, and how often each loses to forward.

    Returns
    -------
    dict
        ``{"logs": n, "failed": [{"log", "error"}], "estimators": {name: {"pooled_rms_nm",
        "median_rms_nm", "worst_rms_nm", "worst_log", "logs", "median_ratio_to_forward",
        "worse_than_forward", "worse_than_forward_by_5pct"}}, "fits": {key: {"median_abs",
        "worst_abs", "worst_log", "logs"}}}``. The ratio to forward is per log
        (``rms / rms_forward``); "worse" counts logs where it exceeds 1 (and 1.05).
    """
    ok = [r for r in rows if r.error is None]
    out: dict[str, Any] = {"logs": len(rows),
                           "failed": [{"log": r.log, "error": r.error} for r in rows
                                      if r.error is not None],
                           "estimators": {}, "fits": {}}
    for name in estimators_of(ok):
        have = [r for r in ok if _finite(r.rms_nm.get(name))]
        if not have:
            continue
        vals = [float(r.rms_nm[name]) for r in have]
        weights = [max(r.samples, 0) for r in have]
        total = sum(weights)
        pooled = (math.sqrt(sum(w * v * v for w, v in zip(weights, vals)) / total)
                  if total else float("nan"))
        worst = max(range(len(vals)), key=vals.__getitem__)
        ratios = [float(r.rms_nm[name]) / float(r.rms_nm[COMPARE_WITH]) for r in have
                  if _finite(r.rms_nm.get(COMPARE_WITH)) and r.rms_nm[COMPARE_WITH] > 0]
        out["estimators"][name] = {
            "logs": len(have), "pooled_rms_nm": pooled, "median_rms_nm": _median(vals),
            "worst_rms_nm": vals[worst], "worst_log": have[worst].log,
            "median_ratio_to_forward": _median(ratios) if ratios else None,
            "worst_ratio_to_forward": max(ratios) if ratios else None,
            "worse_than_forward": sum(x > 1.0 for x in ratios),
            "worse_than_forward_by_5pct": sum(x > 1.05 for x in ratios),
        }
    regimes: dict[str, dict[str, list[tuple[float, float | None]]]] = {}
    for r in ok:
        fwd = r.rms_by_regime_nm.get(COMPARE_WITH, {})
        for name, by in r.rms_by_regime_nm.items():
            for regime, v in by.items():
                if _finite(v):
                    ref = fwd.get(regime)
                    regimes.setdefault(regime, {}).setdefault(name, []).append(
                        (float(v), float(v) / ref if _finite(ref) and ref > 0 else None))
    out["regimes"] = {
        regime: {name: {"logs": len(lst), "median_rms_nm": _median([v for v, _ in lst]),
                        "median_ratio_to_forward": _median(rs) if (rs := [
                            x for _, x in lst if x is not None]) else None}
                 for name, lst in by_name.items()}
        for regime, by_name in regimes.items()}
    cover: dict[str, list[float]] = {}
    for r in ok:
        for name, v in r.coverage_pct.items():
            if _finite(v):
                cover.setdefault(name, []).append(float(v))
    out["coverage"] = {name: {"logs": len(v), "median_pct": _median(v), "lowest_pct": min(v),
                              "logs_in_90_98": sum(90.0 <= x <= 98.0 for x in v)}
                       for name, v in cover.items()}
    errs: dict[str, list[tuple[float, str]]] = {}
    for r in ok:
        for k, v in r.fit_errors_pct().items():
            errs.setdefault(k, []).append((abs(v), r.log))
    for k, lst in errs.items():
        worst_v, worst_log = max(lst)
        out["fits"][k] = {"logs": len(lst), "median_abs": _median([v for v, _ in lst]),
                          "worst_abs": worst_v, "worst_log": worst_log}
    return out


def summary_table(summary: Mapping[str, Any]) -> str:
    """The summary as a text table (for the terminal and closing notes)."""
    head = (f"{'estimator':<22} {'logs':>5} {'pooled':>8} {'median':>8} {'worst':>8} "
            f"{'med/fwd':>8} {'>fwd':>5} {'>1.05fwd':>8}")
    lines = [head]
    for name, s in summary["estimators"].items():
        ratio = s["median_ratio_to_forward"]
        lines.append(f"{name:<22} {s['logs']:>5} {s['pooled_rms_nm']:>8.2f} "
                     f"{s['median_rms_nm']:>8.2f} {s['worst_rms_nm']:>8.2f} "
                     f"{'' if ratio is None else f'{ratio:.3f}':>8} "
                     f"{s['worse_than_forward']:>5} {s['worse_than_forward_by_5pct']:>8}")
    if summary["fits"]:
        lines.append("")
        lines.append(f"{'fit error':<28} {'logs':>5} {'median |err|':>12} {'worst |err|':>12}")
        for k, s in summary["fits"].items():
            unit = ("ms" if k.endswith("_ms") else "N m" if k.endswith("_nm") else "%")
            lines.append(f"{k:<28} {s['logs']:>5} {s['median_abs']:>10.2f} {unit:<1} "
                         f"{s['worst_abs']:>10.2f} {unit}")
    if summary.get("regimes"):
        lines.append("")
        lines.append("per regime: median RMS [N m] (median ratio to forward)")
        names = list(summary["estimators"])
        regs = list(summary["regimes"])
        lines.append(f"{'estimator':<22} " + " ".join(f"{g:>18}" for g in regs))
        for name in names:
            cells = []
            for g in regs:
                c = summary["regimes"][g].get(name)
                cells.append("" if c is None else f"{c['median_rms_nm']:.2f}" + (
                    "" if c["median_ratio_to_forward"] is None
                    else f" ({c['median_ratio_to_forward']:.2f})"))
            lines.append(f"{name:<22} " + " ".join(f"{c:>18}" for c in cells))
    if summary.get("coverage"):
        lines.append("")
        lines.append(f"{'±2σ coverage':<22} {'logs':>5} {'median %':>9} {'lowest %':>9} "
                     f"{'in 90–98':>9}")
        for name, c in summary["coverage"].items():
            lines.append(f"{name:<22} {c['logs']:>5} {c['median_pct']:>9.1f} "
                         f"{c['lowest_pct']:>9.1f} {c['logs_in_90_98']:>9}")
    if summary["failed"]:
        lines.append("")
        lines += [f"failed: {f['log']}: {f['error']}" for f in summary["failed"]]
    return "\n".join(lines)


def kalman_nis(health: Mapping[str, Any]) -> dict[str, float]:
    """Sensor -> the Kalman filter's mean NIS, from a log's health object (the
    ``--metrics`` ``"health"``; :func:`clutchcal.evaluation.health.nis_by_sensor`)."""
    nis = (health.get("kalman") or {}).get("nis") or {}
    return {k: float(v) for k, v in nis.items() if _finite(v)}


def fitted_values(calibration: Any) -> dict[str, float]:
    """What a calibration file fitted, by the names of :data:`SCORED_FITS`
    (``[sensor] inertia`` is ``sensor_inertia``; other keys keep their own names)."""
    if calibration is None:
        return {}
    out: dict[str, float] = {}
    for table, values in calibration.to_tables().items():
        if table in ("provenance", "fit") or not isinstance(values, Mapping):
            continue
        for key, v in values.items():
            if key.endswith("_stderr") or not _finite(v):
                continue
            out["sensor_inertia" if (table, key) == ("sensor", "inertia") else key] = float(v)
    return out


#: The fleet goals of the realistic-fleet evaluation (docs/results): fitted quantity ->
#: the tolerance on its error (``fit_errors_pct``'s units: % or absolute).
FIT_TOLERANCES = {"torque_constant": 2.0, "torque_offset_nm": 2.0, "sensor_inertia": 3.0,
                  "shaft_stiffness": 10.0, "equivalent_inertia": 3.0,
                  "wheel_speed_latency_ms": 2.0}
#: Mean NIS per sensor counted as consistent.
NIS_RANGE = (0.7, 1.5)


def fleet_goals(rows: Sequence[FleetRow]) -> list[dict[str, Any]]:
    """Every goal of the fleet evaluation, measured on ``rows``: one dict per goal with
    ``goal``, ``measured`` (words and figures), ``met`` (bool) and ``misses`` (the logs
    that miss it). Fits are counted per vehicle with and without a flywheel torque
    sensor (``truth["torque_sensor"]``); a fit the calibration refused (absent) counts as
    a miss, listed as ``refused``."""
    ok = [r for r in rows if r.error is None]
    out: list[dict[str, Any]] = []

    def ratios(name):
        return {r.log: r.rms_nm[name] / r.rms_nm[COMPARE_WITH] for r in ok
                if _finite(r.rms_nm.get(name)) and _finite(r.rms_nm.get(COMPARE_WITH))
                and r.rms_nm[COMPARE_WITH] > 0}

    k = ratios("kalman")
    if k:
        good = sum(v <= 0.85 for v in k.values())
        out.append({"goal": "Kalman <= 0.85 x forward on >= 90 % of logs",
                    "measured": f"{good}/{len(k)} (median {_median(list(k.values())):.3f})",
                    "met": good >= 0.9 * len(k),
                    "misses": sorted(f"{lg} {v:.3f}" for lg, v in k.items() if v > 0.85)})
        worst = max(k.values())
        out.append({"goal": "Kalman never above 1.05 x forward",
                    "measured": f"worst {worst:.3f}", "met": worst <= 1.05,
                    "misses": sorted(f"{lg} {v:.3f}" for lg, v in k.items() if v > 1.05)})
    sm = ratios("smoother")
    if sm:
        med = _median(list(sm.values()))
        out.append({"goal": "smoother <= 0.75 x forward at the median",
                    "measured": f"median {med:.3f}", "met": med <= 0.75, "misses": []})
    c = ratios("combined")
    if c:
        bad = {lg: v for lg, v in c.items() if v > 1.0}
        out.append({"goal": "combined no worse than forward on any log",
                    "measured": f"{len(c) - len(bad)}/{len(c)} (worst {max(c.values()):.3f})",
                    "met": not bad, "misses": sorted(f"{lg} {v:.4f}" for lg, v in bad.items())})
    for sensor in (True, False):
        group = [r for r in ok if bool(r.truth.get("torque_sensor")) is sensor]
        if not group:
            continue
        label = "with" if sensor else "without"
        for key, tol in FIT_TOLERANCES.items():
            if key == "sensor_inertia" and not sensor:
                continue            # J_s needs the flywheel sensor
            hits, misses = 0, []
            for r in group:
                e = r.fit_errors_pct().get(key)
                if e is None:
                    misses.append(f"{r.log} refused")
                elif abs(e) <= tol:
                    hits += 1
                else:
                    misses.append(f"{r.log} {e:+.2f}")
            out.append({"goal": f"{key} within {tol:g} on >= 90 % ({label} torque sensor)",
                        "measured": f"{hits}/{len(group)}", "met": hits >= 0.9 * len(group),
                        "misses": misses})
    nis = [(r.log, s, v) for r in ok for s, v in r.nis.items() if _finite(v)]
    if nis:
        logs = {lg for lg, _, _ in nis}
        bad = {lg for lg, _, v in nis if not NIS_RANGE[0] <= v <= NIS_RANGE[1]}
        out.append({"goal": f"mean NIS per sensor in {NIS_RANGE[0]}-{NIS_RANGE[1]} on "
                            ">= 90 % of logs",
                    "measured": f"{len(logs) - len(bad)}/{len(logs)}",
                    "met": len(logs) - len(bad) >= 0.9 * len(logs),
                    "misses": sorted(f"{lg} {s} {v:.3g}" for lg, s, v in nis
                                     if not NIS_RANGE[0] <= v <= NIS_RANGE[1])})
    for name in sorted({n for r in ok for n in r.coverage_pct}):
        cov = {r.log: r.coverage_pct[name] for r in ok if _finite(r.coverage_pct.get(name))}
        inside = sum(90.0 <= v <= 98.0 for v in cov.values())
        out.append({"goal": f"{name} ±2σ band covers 90-98 % of the window on every log",
                    "measured": f"{inside}/{len(cov)}", "met": inside == len(cov),
                    "misses": sorted(f"{lg} {v:.1f} %" for lg, v in cov.items()
                                     if not 90.0 <= v <= 98.0)})
    return out


def goals_table(goals: Sequence[Mapping[str, Any]]) -> str:
    """:func:`fleet_goals` as text: one line a goal, its misses indented below it."""
    lines = []
    for g in goals:
        lines.append(f"{'met ' if g['met'] else 'MISS'}  {g['goal']}: {g['measured']}")
        lines += [f"        {m}" for m in g["misses"][:12]]
        if len(g["misses"]) > 12:
            lines.append(f"        ... and {len(g['misses']) - 12} more")
    return "\n".join(lines)
