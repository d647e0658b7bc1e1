"""How far to trust each estimator on a log, without ground truth.

A verdict per estimator and log — ``ok``, ``doubtful`` or ``not usable`` — from what
the log and the estimators say about themselves, never from a reference torque:

- **NIS per sensor** (:func:`nis_by_sensor`, the one definition): the Kalman filter's
  normalized innovation squared ``ν²/s`` averaged over the measurements it used, per
  measured speed; 1 for a model consistent with the log;
- **share gated**: wheel-speed measurements that failed the NIS gate
  (``[kalman] nis_gate``);
- **share on the fallback** (the forward estimate standing in where the estimate
  diverged) and **on the engine side alone** (no wheel speed used);
- **agreement of independent estimators**: the Kalman filter where it ran on the
  engine side alone against the forward observer (both are then the engine side's
  estimate: they must agree), and the wheel side (``reverse``) against the engine
  side (``forward``) where both run (locked, not degraded); as the RMS of the
  difference relative to the RMS of the engine-side estimate;
- **rates**: the raster and each needed signal's update rate
  (:func:`clutchcal.estimators.update_rates.rate_problems`);
- **parameter provenance**: a file, a calibration, or the built-in simulated car (on
  a log that is not the built-in simulation: doubtful).

Thresholds are the ``[health]`` table (:class:`clutchcal.params.Health`). Each reason
says what to fix. :func:`assess` returns the verdicts; :func:`health_dict` is the
``--metrics`` ``"health"`` object.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from clutchcal.estimators.update_rates import WHEEL_SIDE as _WHEEL_USERS
from clutchcal.evaluation.wheel_lag import slow_part as _slow
from clutchcal.evaluation.wheel_lag import wheel_lag
from clutchcal.signals import Log, log_dt

OK, DOUBTFUL, NOT_USABLE = "ok", "doubtful", "not usable"
_RANK = {OK: 0, DOUBTFUL: 1, NOT_USABLE: 2}
BUILTIN_VEHICLE = "the built-in simulated P2 car"
_ENGINE_SIDE = ("forward", "forward_feedforward")
_KALMAN = ("kalman", "smoother")


@dataclass(frozen=True)
class Verdict:
    """One estimator's health on one log.

    Attributes
    ----------
    verdict : ``"ok"``, ``"doubtful"`` or ``"not usable"``
    reasons : one line each, with what to fix (empty when ok)
    figures : what the verdict was computed from (NIS per sensor, shares in %, ...)
    """

    verdict: str = OK
    reasons: tuple[str, ...] = ()
    figures: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"verdict": self.verdict, "reasons": list(self.reasons), **self.figures}


def nis_by_sensor(innovations) -> dict[str, float]:
    """Sensor -> mean normalized innovation squared of the measurements used.

    ``innovations`` maps each measured speed to ``(ν/s, s)`` arrays (the Kalman
    filter's, :attr:`~clutchcal.estimators.kalman.filtering.KalmanResult.innovations`):
    ``NIS = (ν/s)² s = ν²/s``. Sensors without a measurement are left out."""
    out = {}
    for name, (w, s) in (innovations or {}).items():
        w, s = np.asarray(w, dtype=np.float64), np.asarray(s, dtype=np.float64)
        ok = np.isfinite(w) & np.isfinite(s)
        if ok.any():
            out[name] = float(np.mean(w[ok] ** 2 * s[ok]))
    return out


#: What is said of C_i where no calibration and no idle-charging window gave one (the
#: estimators then use the placeholder 1: not a fitted value, not to be scored).
CI_NOT_LEARNT = "C_i not learnt (no idle-charging window)"


def ci_learnt(source: str) -> bool:
    """Whether a C_i source (``Estimates.torque_constant_source``) is a value learnt
    or given, not the placeholder of
    :func:`clutchcal.estimators.paper.chain.initial_torque_constant` ("none
    available ...")."""
    return not str(source).startswith("none available")


def params_origin(params, log: Log, calibration=None) -> str:
    """Where the parameters came from: ``"file <path>"``, with ``" + calibration"``,
    or ``"built-in simulated vehicle"``."""
    builtin = getattr(params, "source", "") == "built-in default"
    base = "built-in simulated vehicle" if builtin else f"file {params.source}"
    return base + (" + calibration" if calibration is not None else "")


def is_builtin_simulation(log: Log) -> bool:
    """Whether the log is the built-in simulator's own drive (in memory: its metadata
    names the scenario and holds the truth), for which the built-in vehicle is right."""
    return "scenario" in log.meta and "truth" in log.meta


#: Seconds of common samples below which two estimators are not compared.
MIN_AGREEMENT_TIME = 3.0


#: Inputs whose being constant over a whole drive says the map gives a stand-in, and
#: the estimators that read them (a P2 hybrid's inverter torque is never one value for
#: a whole drive; a conventional driveline mapped as a P2 has no motor torque at all).
CONSTANT_INPUTS = {"motor_torque": ("reverse", "combined", "combined_paper", "kalman",
                                    "smoother")}


def _constant_inputs(log: Log, names) -> dict[str, str]:
    """Estimator -> why it is doubtful, for each of :data:`CONSTANT_INPUTS` that holds
    one value over the whole log while the motor speed moves."""
    out: dict[str, str] = {}
    moving = "motor_speed" in log and np.nanstd(log["motor_speed"]) > 1.0
    for sig, users in CONSTANT_INPUTS.items():
        if sig not in log or not moving:
            continue
        x = log[sig][np.isfinite(log[sig])]
        if x.size and float(np.ptp(x)) == 0.0:
            for k in users:
                if k in names:
                    out.setdefault(k, f"{sig} is {float(x[0]):g} over the whole log while "
                                      "the motor turns: a stand-in of the map, not a "
                                      f"measurement? map the real {sig} (`clutchcal "
                                      "channels LOG`); a driveline without that machine "
                                      "is not the model these estimators assume")
    return out


def _rel_rms(a: np.ndarray, b: np.ndarray, where: np.ndarray, dt: float = 0.0,
             tau: float = 0.0) -> tuple[float, int]:
    """RMS of ``a − b`` over ``where``, relative to the RMS of ``b``; with ``tau`` > 0
    of their slow parts (:func:`_slow`): the level, not the noise."""
    w = where & np.isfinite(a) & np.isfinite(b)
    if dt > 0 and np.count_nonzero(w) * dt < MIN_AGREEMENT_TIME:
        return float("nan"), int(np.count_nonzero(w))
    if tau > 0 and dt > 0 and w.any():
        a, b = _slow(np.nan_to_num(a), w, dt, tau), _slow(np.nan_to_num(b), w, dt, tau)
    n = int(np.count_nonzero(w))
    if n < 10:
        return float("nan"), n
    d = float(np.sqrt(np.mean((a[w] - b[w]) ** 2)))
    ref = float(np.sqrt(np.mean(b[w] ** 2)))
    return (d / ref if ref > 1.0 else float("nan")), n


@dataclass(frozen=True)
class Rule:
    """One threshold ladder of the verdict: a figure, its ``[health]`` thresholds and
    what to fix.

    Attributes
    ----------
    figure : key of :attr:`Verdict.figures` the rule reads (a dict: one check per
        entry, e.g. per sensor); an estimator without it is not judged by the rule
    doubtful, unusable : ``[health]`` keys of the thresholds (None: no such level);
        the figure is doubtful above ``scale ×`` the first, not usable above the second
    says : what the figure means, formatted with ``v`` (the figure), ``name`` (the
        dict entry) and the estimator's other figures
    fix : what to do about it
    scale, unit : the figure is ``scale ×`` the key's unit, shown in ``unit``
    unusable_for : the estimators the figure can make not usable (None: all); for
        the others a figure above ``unusable`` is doubtful
    only : the estimators judged by the rule (None: every one with the figure)
    """

    figure: str
    doubtful: str | None
    unusable: str | None
    says: str
    fix: str
    scale: float = 100.0
    unit: str = " %"
    unusable_for: tuple[str, ...] | None = None
    only: tuple[str, ...] | None = None

    def level(self, v: float, h, estimator: str) -> tuple[str, float] | None:
        """(verdict, threshold crossed in the figure's unit), or None within bounds."""
        if self.unusable is not None and v > self.scale * getattr(h, self.unusable):
            top = NOT_USABLE if (self.unusable_for is None
                                 or estimator in self.unusable_for) else DOUBTFUL
            return top, self.scale * getattr(h, self.unusable)
        if self.doubtful is not None and v > self.scale * getattr(h, self.doubtful):
            return DOUBTFUL, self.scale * getattr(h, self.doubtful)
        return None


_WHEEL_FIX = ("check the wheel speed's unit and mapping (`clutchcal channels LOG`), the "
              "gear signal, gear ratios, r_w and J_v (--params)")
_WHEEL_SIDE = ("reverse", "combined", "combined_paper")

#: Every threshold ladder of the verdict, in the order its reasons are given
#: (docs/health.md lists the same). The figures are computed in :func:`assess`.
RULES: tuple[Rule, ...] = (
    Rule("torque_constant_vs_log_pct", "torque_constant_mismatch", None,
         "the calibration's C_i {calibration_torque_constant:.3f} is {v:.0f} % off this "
         "log's idle charging ({log_torque_constant:.3f})",
         "run `clutchcal calibrate` on logs of this vehicle and ECU state"),
    Rule("nis", "nis_doubtful", "nis_unusable",
         "{name}: mean NIS {v:.3g}, the model does not describe this sensor",
         "check {name}'s mapping, unit and scale (`clutchcal channels LOG`), its latency "
         "and period ([observer] wheel_speed_latency, wheel_speed_period), or run "
         "`clutchcal calibrate`", scale=1.0, unit=""),
    Rule("gated_pct", "gated_doubtful", "gated_unusable",
         "{v:.1f} % of the wheel-speed measurements failed the NIS gate",
         "map the wheel speed right (unit, which axle, latency), give the vehicle's "
         "--params (gear ratios, r_w, J_v)"),
    Rule("fallback_pct", "fallback_doubtful", "fallback_unusable",
         "on the forward fallback on {v:.1f} % of the log (diverged or beyond the "
         "clutch capacity)", "check --params and the signal mapping"),
    Rule("engine_side_pct", "engine_side_doubtful", None,
         "on the engine side alone on {v:.0f} % of the log: it is the forward observer "
         "there", "map the wheel speed and gear, check them with `clutchcal channels`",
         only=_KALMAN),
    Rule("wheel_side_out_of_bound_pct", "out_of_bound_doubtful", "out_of_bound_unusable",
         "the wheel-side estimate is beyond {torque_bound_nm:.0f} N m (no engine and "
         "motor drive that) on {v:.1f} % of the log, where the combination runs on the "
         "forward estimate", _WHEEL_FIX, unusable_for=("reverse",)),
    Rule("engine_side_disagreement_pct", "disagreement_doubtful", "disagreement_unusable",
         "on the engine side alone it differs from the forward observer by {v:.0f} % "
         "RMS ({engine_side_samples} samples): both are the engine side's estimate there",
         "the filter's engine model is off: check C_i, J_d, the engine torque's sign "
         "or scale"),
    Rule("wheel_lag_off_ms", "latency_tolerance", None,
         "in locked gear the wheel speed lags the motor speed by {wheel_lag_ms:.0f} ms, "
         "the estimators are told {wheel_latency_told_ms:.0f} ms: {v:.0f} ms off",
         "set [observer] wheel_speed_latency (`clutchcal calibrate` fits it) or check "
         "the wheel speed's time stamps and mapping", scale=1000.0, unit=" ms",
         only=_WHEEL_USERS),
    Rule("wheel_engine_disagreement_pct", "disagreement_doubtful", "disagreement_unusable",
         "the wheel side and the engine side disagree by {v:.0f} % RMS "
         "({wheel_engine_samples} samples)",
         "check C_i (`clutchcal calibrate`), the wheel speed's unit, latency and "
         "mapping, the motor torque's sign, gear ratios and J_v (--params)",
         unusable_for=_WHEEL_SIDE),
)


class _Acc:
    def __init__(self):
        self.level, self.reasons, self.figures = OK, [], {}

    def add(self, level: str, reason: str):
        if _RANK[level] > _RANK[self.level]:
            self.level = level
        self.reasons.append(f"{level}: {reason}")

    def judge(self, name: str, h) -> None:
        """Every :data:`RULES` ladder over this estimator's figures."""
        for rule in RULES:
            if rule.only is not None and name not in rule.only:
                continue
            v = self.figures.get(rule.figure)
            for entry, x in (v.items() if isinstance(v, dict) else ((None, v),)):
                if x is None or not np.isfinite(x):
                    continue
                hit = rule.level(x, h, name)
                if hit is not None:
                    fmt = {**self.figures, "v": x, "name": entry}
                    self.add(hit[0], f"{rule.says.format(**fmt)} (> {hit[1]:g}{rule.unit})"
                             f": {rule.fix.format(**fmt)}")

    def verdict(self) -> Verdict:
        return Verdict(self.level, tuple(self.reasons), dict(self.figures))


def assess(log: Log, estimates, params, *, calibration=None,
           window: np.ndarray | None = None) -> dict[str, Verdict]:
    """The verdict of every estimator in ``estimates`` on ``log`` (module docstring).

    The figures are computed here, each estimator's that apply to it; the thresholds
    are read from :data:`RULES` and ``params.health``. ``window`` is where estimates
    are compared (default: the metrics' window,
    :func:`clutchcal.evaluation.metrics.default_window`, which needs no reference).
    """
    from clutchcal.estimators.update_rates import STATIC, rate_problems
    from clutchcal.evaluation.metrics import default_window

    h = params.health
    names = [k for k in estimates.estimators]
    acc = {k: _Acc() for k in names}
    if window is None:
        window = default_window(log)[0]
    cols = estimates.columns
    # -- parameter provenance
    origin = params_origin(params, log, calibration)
    if origin.startswith("built-in") and not is_builtin_simulation(log):
        for k in names:
            if k != "nominal_raw":
                acc[k].add(DOUBTFUL, f"parameters of {BUILTIN_VEHICLE} (no --params, no "
                           "params.toml beside the log): give the vehicle's parameter "
                           "file with --params, then run `clutchcal calibrate`")
    # -- the log's gears against the parameter file's
    if "gear" in log:
        g = log["gear"]
        top = int(np.nanmax(g)) if np.isfinite(g).any() else 0
        gears = len(params.driveline.gear_ratios)
        if top > gears:
            for k in names:
                if k != "nominal_raw":
                    acc[k].add(DOUBTFUL, f"the log is in gear {top}, the parameter file "
                               f"has {gears} gears: another vehicle's parameters? give "
                               "this vehicle's file with --params")
    # -- an input that never changes while the vehicle drives: a map's constant
    for k, why in _constant_inputs(log, names).items():
        acc[k].add(DOUBTFUL, why)
    # -- rates
    for k, why in rate_problems(log, params, names).items():
        acc[k].add(NOT_USABLE, why)
    # -- the calibration's C_i against this log's own idle charging (eq. 25)
    c_cal = getattr(calibration, "torque_constant", None)
    if c_cal:
        fit = _log_torque_constant(log, params)
        if fit is not None:
            for k in names:
                if k not in STATIC or k == "nominal_scaled":
                    acc[k].figures.update({
                        "torque_constant_vs_log_pct": 100 * abs(c_cal / fit - 1.0),
                        "calibration_torque_constant": float(c_cal),
                        "log_torque_constant": fit})
    # -- the Kalman filter's own consistency
    km = dict(estimates.meta.get("kalman", {}) or {})
    if km:
        nis = nis_by_sensor(km.get("innovations"))
        meas = int(km.get("wheel_measurements", 0))
        gated = km.get("wheel_rejected", 0) / meas if meas else 0.0
        eng = km.get("engine_only")
        eng_share = float(np.mean(eng)) if eng is not None and np.size(eng) else 1.0
        for k in _KALMAN:
            if k in acc:
                fb = km.get("fallback", {}).get(k)
                fb_share = float(np.mean(fb)) if fb is not None and np.size(fb) else 0.0
                acc[k].figures.update({"nis": nis, "gated_pct": 100 * gated,
                                       "engine_side_pct": 100 * eng_share,
                                       "fallback_pct": 100 * fb_share})
    if "combined" in acc and "combined" in estimates.engine_side:
        # (a figure only, no rule for it: clutchcal's combination gives the wheel side no
        # weight where its innovation is within its own noise, 90 % of the paper drive)
        share = float(np.mean(estimates.engine_side["combined"]))
        acc["combined"].figures["engine_side_pct"] = 100 * share
    # -- the wheel side beyond any physical torque (|T_ec,r| > the bound)
    rev_col, bound = cols.get("reverse"), estimates.meta.get("torque_bound")
    if rev_col is not None and bound:
        with np.errstate(invalid="ignore"):
            out_share = float(np.mean(np.abs(rev_col) > bound))
        for k in _WHEEL_SIDE:
            if k in acc:
                acc[k].figures.update({"wheel_side_out_of_bound_pct": 100 * out_share,
                                       "torque_bound_nm": float(bound)})
    # -- the wheel speed's delay behind the motor speed in locked gear, against the
    # latency the estimators are told
    if any(k in acc for k in _WHEEL_USERS):
        lat = wheel_lag(log, params, calibration)
        if lat:
            for k in _WHEEL_USERS:
                if k in acc:
                    acc[k].figures.update(lat)
    # -- agreement of independent estimators
    dt = log_dt(log)
    fwd = cols.get("forward")
    if fwd is not None and km and km.get("engine_only") is not None:
        for k in _KALMAN:
            if k in cols and k in acc:
                r, n = _rel_rms(cols[k], fwd, window & km["engine_only"], dt)
                acc[k].figures.update({
                    "engine_side_disagreement_pct": 100 * r if np.isfinite(r) else None,
                    "engine_side_samples": n})
    rev = cols.get("reverse")
    if fwd is not None and rev is not None:
        # where the wheel side is valid (not degraded, not fallen back): the
        # combination's own noise weight does not choose the samples compared
        both = window.copy()
        unused = getattr(estimates, "meta", {}).get("combined_unused")
        if unused is not None:
            both &= ~np.asarray(unused)
        elif "combined" in estimates.engine_side:
            both &= ~estimates.engine_side["combined"]
        r, n = _rel_rms(rev, fwd, both, dt, h.agreement_time)
        if np.isfinite(r):
            for k in names:
                if k not in STATIC or k == "nominal_scaled":
                    acc[k].figures.update({"wheel_engine_disagreement_pct": 100 * r,
                                           "wheel_engine_samples": n})
    for k, a in acc.items():
        a.judge(k, h)
        if k in _KALMAN:
            _no_wheel_side(a, h)
    out = {k: a.verdict() for k, a in acc.items()}
    for k, v in out.items():
        v.figures["parameters"] = origin
    return out


def _no_wheel_side(a: _Acc, h) -> None:
    """A Kalman row with nothing of its own: on the engine side alone on more than
    ``[health] engine_side_unusable`` of the log, and what it had of the wheel side
    refuted its model (more than ``gated_doubtful`` gated), or it is more than
    ``disagreement_doubtful`` off the forward observer with no wheel speed to say
    which of the two is right: not usable, whatever its engine-side model does."""
    f = a.figures
    if f.get("engine_side_pct", 0.0) <= 100 * h.engine_side_unusable:
        return
    why = []
    if f.get("gated_pct", 0.0) > 100 * h.gated_doubtful:
        why.append(f"{f['gated_pct']:.0f} % of its wheel-speed measurements failed "
                   "the NIS gate")
    dis = f.get("engine_side_disagreement_pct")
    if dis is not None and dis > 100 * h.disagreement_doubtful:
        why.append(f"it differs from the forward observer by {dis:.0f} % RMS")
    if why:
        a.add(NOT_USABLE, f"on the engine side alone on {f['engine_side_pct']:.0f} % of "
              "the log and " + " and ".join(why) + ": no wheel speed backs its model, use "
              "the forward estimate; map the wheel speed, gear and clutch states "
              "(`clutchcal channels LOG`), give the vehicle's --params")


def _log_torque_constant(log: Log, params) -> float | None:
    """C_i from the log's own idle-charging windows (eq. 25), or None without them."""
    from clutchcal.estimators.paper.scaling import (
        batch_torque_constant,
        idle_charging_inputs,
    )

    try:
        inputs = idle_charging_inputs(log, params)
    except (KeyError, ValueError):
        return None
    fit = batch_torque_constant(inputs) if inputs is not None else None
    return None if fit is None else float(fit[0])


def health_dict(verdicts: dict[str, Verdict]) -> dict:
    """The ``--metrics`` ``"health"`` object: estimator -> verdict, reasons, figures."""
    return {k: v.to_dict() for k, v in verdicts.items()}


def stderr_lines(source: str, verdicts: dict[str, Verdict]) -> list[str]:
    """One line per estimator that is not ok, for stderr."""
    return [f"{source}: {k} is {v.verdict}: " + "; ".join(
        r.split(": ", 1)[1] for r in v.reasons if r.startswith(v.verdict))
        for k, v in verdicts.items() if v.verdict != OK]
