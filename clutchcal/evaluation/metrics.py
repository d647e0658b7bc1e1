"""RMS errors of the estimators, in the layout of the paper's Tables 4 and 5.

Every row is evaluated against the same reference on the same window, and the window
is stated (``Metrics.window_description``):

- reference: ``clutch_torque_true`` (simulated logs), else the flywheel torque sensor
  compensated for its own inertia (§5.2), ``flywheel_torque_calibrated``
  ``= flywheel_torque_raw - J_s ω̇_e``;
- window (default): the engine running (ω_e > 500 rpm) and the engine clutch not open
  (it transmits torque: slipping or locked), leaving out the first second after each
  segment start (filters settling after a restart).

Improvement is relative to ``nominal_scaled``, as in Table 4.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from clutchcal.estimators.modes import DEFAULT_MODES, log_clutch_state
from clutchcal.params import RPM, Modes
from clutchcal.signals import CLUTCH_OPEN, Log, log_dt

#: Seconds left out after each segment start.
SETTLE_TIME = 1.0

#: Row labels of the RMS table, in the paper's wording (also the report's).
ROW_LABELS = {
    "nominal_raw": "From nominal engine torque (raw)",
    "nominal_scaled": "From nominal engine torque (scaled)",
    "forward": "Forward-direction (unknown input observer)",
    "forward_feedforward": "Forward-direction with map feedforward",
    "reverse": "Reverse-direction (wheel speed)",
    "combined": "Combined, clutchcal's (eq. 28 delay-matched, noise-weighted, gated)",
    "combined_paper": "Combined, the paper's eq. (28) (L_ff = 0 under brake/ABS/TCS)",
    "kalman": "Kalman filter",
    "smoother": "RTS smoother (offline)",
}
#: The baseline of "% improved" (Table 4).
BASELINE = "nominal_scaled"


def default_window(log: Log, modes: Modes = DEFAULT_MODES) -> tuple[np.ndarray, str]:
    """The evaluation window (boolean mask) and its description: engine running and
    engine clutch not open, by the ``[modes]`` thresholds ``modes`` (the parameter
    file's; :func:`clutchcal.estimators.modes.log_clutch_state`)."""
    n = len(log)
    mask = np.ones(n, dtype=bool)
    parts = []
    if "engine_speed" in log:
        mask &= log["engine_speed"] > modes.engine_running_speed
        parts.append(f"engine running (engine_speed > {modes.engine_running_speed / RPM:.0f} rpm)")
    st = log_clutch_state(log, modes)
    if st is not None:
        mask &= st != CLUTCH_OPEN
        parts.append("engine clutch not open (slipping or locked)")
    t = log.time
    for s, e in log.segments:
        if e > s:
            mask[s:e] &= t[s:e] >= t[s] + SETTLE_TIME
    parts.append(f"excluding the first {SETTLE_TIME:g} s after each segment start")
    return mask, ", ".join(parts)


def json_safe(o: Any) -> Any:
    """``o`` with NaN and infinities as None and numpy scalars as Python numbers, for
    JSON (which has no NaN)."""
    if isinstance(o, dict):
        return {k: json_safe(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [json_safe(v) for v in o]
    if hasattr(o, "item"):
        o = o.item()
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o


@dataclass(frozen=True)
class Metrics:
    """RMS errors of the estimators against a reference, over one stated window.

    Attributes
    ----------
    reference : name of the reference torque
    window_description : what the window is
    samples : samples in the window
    seconds : their duration [s]
    rms_nm : estimator -> RMS error [N m]
    improvement_pct : estimator -> % lower RMS than ``nominal_scaled``
    source : the log
    left_out : estimator -> why it did not run (absent from ``rms_nm``)
    engine_side_fraction : estimator -> fraction of the log it ran on the engine side
        alone (:attr:`clutchcal.estimators.run.Estimates.engine_side`)
    causality : estimator -> ``"causal"``, ``"calibrated on this log"``, ...
        (:attr:`clutchcal.estimators.run.Estimates.causality`)
    coverage_pct : estimator -> % of window samples inside its ±2σ band, for the
        estimators that carry one (:mod:`clutchcal.evaluation.coverage`)
    coverage_by_regime_pct : estimator -> regime -> the same per regime, and
        ``regime_samples`` the window samples of each regime
    rms_by_regime_nm : estimator -> regime -> RMS error [N m] on the window's samples of
        that regime (:func:`clutchcal.evaluation.coverage.regime_masks`: engagement,
        shift, braking, cruise; regimes with no window sample left out): the engagement
        is its own row, where every estimator does worst
    """

    reference: str
    window_description: str
    samples: int
    seconds: float
    rms_nm: dict[str, float]
    improvement_pct: dict[str, float]
    source: str = ""
    left_out: Mapping[str, str] = field(default_factory=dict)
    engine_side_fraction: dict[str, float] = field(default_factory=dict)
    causality: dict[str, str] = field(default_factory=dict)
    coverage_pct: dict[str, float] = field(default_factory=dict)
    coverage_by_regime_pct: dict[str, dict[str, float]] = field(default_factory=dict)
    regime_samples: dict[str, int] = field(default_factory=dict)
    rms_by_regime_nm: dict[str, dict[str, float]] = field(default_factory=dict)

    def to_dict(self) -> dict:
        """The ``--metrics`` JSON (docs/reference/conventions.md) (with ``left_out``,
        ``engine_side_fraction`` and ``causality`` beside its keys)."""
        out = {"reference": self.reference,
               "window": {"description": self.window_description, "samples": self.samples,
                          "seconds": self.seconds},
               "rms_nm": dict(self.rms_nm), "improvement_pct": dict(self.improvement_pct),
               "left_out": dict(self.left_out),
               "coverage_pct": dict(self.coverage_pct)}
        if self.coverage_by_regime_pct:
            out["coverage_by_regime_pct"] = {k: dict(v) for k, v in
                                             self.coverage_by_regime_pct.items()}
            out["regime_samples"] = dict(self.regime_samples)
        if self.rms_by_regime_nm:
            out["rms_by_regime_nm"] = {k: dict(v) for k, v in self.rms_by_regime_nm.items()}
            out["regime_samples"] = dict(self.regime_samples)
        if self.engine_side_fraction:
            out["engine_side_fraction"] = dict(self.engine_side_fraction)
        if self.causality:
            out["causality"] = dict(self.causality)
        return out

    def to_json(self) -> str:
        """:meth:`to_dict` as indented JSON (NaN as null)."""
        return json.dumps(json_safe(self.to_dict()), indent=2) + "\n"

    def table(self) -> str:
        """Text table in the layout of Tables 4–5: estimator, RMS [N m], % improved."""
        rows = [(f"{i}. {ROW_LABELS.get(k, k)}", f"{v:.2f}",
                 "-" if k == BASELINE else (f"{self.improvement_pct[k]:.1f}"
                                         if k in self.improvement_pct else ""))
                for i, (k, v) in enumerate(self.rms_nm.items(), 1)]
        w0 = max(len("Estimator"), *(len(r[0]) for r in rows))
        base = list(self.rms_nm).index(BASELINE) + 1 if BASELINE in self.rms_nm else None
        h2 = f"% improved rel. to {base}" if base else "% improved"
        lines = [f"RMS error against {self.reference}",
                 f"window: {self.window_description}; {self.samples} samples, "
                 f"{self.seconds:.1f} s",
                 f"{'Estimator':<{w0}}  {'RMS error (N.m)':>15}  {h2}"]
        lines += [f"{a:<{w0}}  {b:>15}  {c:>{len(h2)}}" for a, b, c in rows]
        return "\n".join(lines)


def improvement(rms: Mapping[str, float], base: str = BASELINE) -> dict[str, float]:
    """% lower RMS than ``base`` (the paper's Table 4), for every other row; empty when
    ``base`` has no finite RMS."""
    b = rms.get(base)
    if not b or not np.isfinite(b):
        return {}
    return {k: float(100.0 * (1.0 - v / b)) for k, v in rms.items() if k != base}


def evaluate(log: Log, estimates, *, window: np.ndarray | None = None,
             description: str | None = None, params=None) -> Metrics:
    """RMS of every estimate against the reference, on one window.

    Parameters
    ----------
    log : the log the estimates came from
    estimates : :class:`~clutchcal.estimators.run.Estimates`
    window : boolean mask of the samples to evaluate (default :func:`default_window`)
    description : what ``window`` is (required with a custom window)
    params : the parameter file's tables: its ``[modes]`` thresholds set the default
        window and the regimes of the band coverage (default: the built-in ones)

    Raises
    ------
    ClutchcalError
        If the estimates have no reference torque.
    """
    from clutchcal.errors import ClutchcalError

    if estimates.reference_name is None:
        raise ClutchcalError("no reference torque in the log", path=log.source,
                             hint="metrics need clutch_torque_true or flywheel_torque_raw")
    if window is None:
        window, desc = default_window(log, DEFAULT_MODES if params is None else params.modes)
    else:
        window = np.asarray(window, dtype=bool)
        desc = description or "custom window"
    ref = estimates.reference
    window = window & np.isfinite(ref)
    from clutchcal.evaluation.coverage import band_coverage, regime_masks

    masks = regime_masks(log, params)
    regimes = {r: window & m for r, m in masks.items()}
    rms, by_regime_rms = {}, {}
    for k in estimates.estimators:
        rms[k] = _rms(estimates.columns[k], ref, window)
        by_regime_rms[k] = {r: _rms(estimates.columns[k], ref, m)
                            for r, m in regimes.items() if m.any()}
    imp = improvement(rms)
    seconds = float(window.sum()) * log_dt(log)     # the gaps between segments excluded
    left_out = dict(getattr(estimates, "meta", {}).get("left_out", {}))
    side = getattr(estimates, "engine_side", {})
    frac = {k: float(np.mean(v)) if v.size else 0.0 for k, v in side.items() if k in rms}
    causality = {k: v for k, v in getattr(estimates, "causality", {}).items() if k in rms}
    cov, by_regime, counts = band_coverage(log, estimates, window, params, regimes=masks)
    counts = counts or {r: int(np.count_nonzero(m)) for r, m in regimes.items()}
    return Metrics(estimates.reference_name, desc, int(window.sum()),
                   seconds, rms, imp, log.source, left_out, frac, causality, cov,
                   by_regime, counts, by_regime_rms)


def _rms(estimate: np.ndarray, reference: np.ndarray, mask: np.ndarray) -> float:
    """RMS of ``estimate − reference`` on ``mask`` (NaN on an empty mask)."""
    err = estimate[mask] - reference[mask]
    return float(np.sqrt(np.mean(err * err))) if err.size else float("nan")


def no_reference_dict(log: Log, estimates, params=None) -> dict[str, Any]:
    """The ``--metrics`` object of a log without a reference torque: ``"reference":
    null``, the window that would be evaluated, no ``rms_nm``, and what was left out
    (``"health"`` is added by the caller)."""
    window, desc = default_window(log, DEFAULT_MODES if params is None else params.modes)
    return {"reference": None,
            "window": {"description": desc, "samples": int(window.sum()),
                       "seconds": float(window.sum()) * log_dt(log)},
            "left_out": dict(getattr(estimates, "meta", {}).get("left_out", {})),
            "coverage_pct": {}}


def pool_rms(parts) -> float:
    """RMS over spans given as ``(samples, rms)``: ``sqrt(Σ n_i rms_i² / Σ n_i)``, the
    RMS of all their samples together (NaN without samples)."""
    parts = [(n, v) for n, v in parts if n > 0 and np.isfinite(v)]
    tot = sum(n for n, _ in parts)
    return float(math.sqrt(sum(n * v * v for n, v in parts) / tot)) if tot else math.nan


def pool_metrics(dicts) -> dict[str, Any]:
    """Several logs' :meth:`Metrics.to_dict` pooled into one of the same keys (for one
    log, that log's). Logs without a reference torque (empty ``rms_nm``) have no errors
    and are pooled only when no log has one. ``left_out`` keeps the estimators that ran
    on no log, with their reasons."""
    dicts = list(dicts)
    with_ref = [d for d in dicts if d.get("rms_nm")] or dicts[:1]
    if len(with_ref) == 1:
        out = dict(with_ref[0])
    else:
        refs = sorted({d["reference"] for d in with_ref})
        names: list[str] = []
        for d in with_ref:
            names += [k for k in d["rms_nm"] if k not in names]
        rms = {k: pool_rms([(d["window"]["samples"], d["rms_nm"][k]) for d in with_ref
                            if k in d["rms_nm"]]) for k in names}
        descs = sorted({d["window"]["description"] for d in with_ref})
        out = {
            "reference": refs[0] if len(refs) == 1 else " / ".join(refs),
            "window": {"description": descs[0] if len(descs) == 1 else " / ".join(descs),
                       "samples": int(sum(d["window"]["samples"] for d in with_ref)),
                       "seconds": float(sum(d["window"]["seconds"] for d in with_ref))},
            "rms_nm": rms,
            "improvement_pct": improvement(rms),
            "coverage_pct": _pool_coverage(with_ref),
        }
    left: dict[str, list[str]] = {}
    for d in dicts:
        for k, why in d.get("left_out", {}).items():
            if k not in out.get("rms_nm", {}) and why not in left.setdefault(k, []):
                left[k].append(why)
    out["left_out"] = {k: "; ".join(v) for k, v in left.items()}
    if any("health" in d for d in dicts):
        out["health"] = pool_health([d.get("health", {}) for d in dicts])
    return out


def _pool_coverage(dicts) -> dict[str, float]:
    """Coverage pooled over logs: weighted by their window samples."""
    names: list[str] = []
    for d in dicts:
        names += [k for k in d.get("coverage_pct", {}) if k not in names]
    out = {}
    for k in names:
        parts = [(d["window"]["samples"], d["coverage_pct"][k]) for d in dicts
                 if d.get("coverage_pct", {}).get(k) is not None]
        tot = sum(n for n, _ in parts)
        out[k] = sum(n * v for n, v in parts) / tot if tot else float("nan")
    return out


def pool_health(healths) -> dict[str, Any]:
    """Several logs' ``"health"`` pooled: per estimator the worst verdict and how many
    logs had each (the reasons are in each log's own object)."""
    rank = {"ok": 0, "doubtful": 1, "not usable": 2}
    healths = list(healths)
    if len(healths) == 1:
        return healths[0]
    out: dict[str, Any] = {}
    for h in healths:
        for k, v in h.items():
            o = out.setdefault(k, {"verdict": "ok", "logs": {"ok": 0, "doubtful": 0,
                                                            "not usable": 0}})
            o["logs"][v["verdict"]] += 1
            if rank[v["verdict"]] > rank[o["verdict"]]:
                o["verdict"] = v["verdict"]
    return out


def metrics_document(per_log) -> dict[str, Any]:
    """The ``--metrics`` JSON (docs/reference/conventions.md) for one or several logs, one shape whatever
    their number: the top-level keys are the one log's figures or, for several, pooled
    over them (:func:`pool_metrics`); ``"logs"`` holds one such object per log, each
    with ``"log"`` (its source) first and ``"notes"`` (what was left out, fall-backs)
    last; the top-level ``"notes"`` are all of them, prefixed with their log.

    Parameters
    ----------
    per_log : ``(source, Metrics.to_dict(), notes)`` triples, in input order
    """
    per_log = [(str(src), d, list(notes)) for src, d, notes in per_log]
    out = pool_metrics([d for _, d, _ in per_log])
    out["notes"] = [f"{src}: {n}" for src, _, notes in per_log for n in notes]
    out["logs"] = [{"log": src, **d, "notes": notes} for src, d, notes in per_log]
    return json_safe(out)
