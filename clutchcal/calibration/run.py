"""One calibration run over a set of logs: the fits in order, and what they give.

:func:`calibrate` runs the torque-sensor inertia fit (§5.2), the torque-constant fit
(§3.3) with the replay of eq. (27), the identification of the drive shaft, vehicle
inertia, road load and wheel-speed timing (:mod:`clutchcal.calibration.identify`),
and, if asked, the observer-gain tuning on top of them all. A fit that cannot be made (no usable window) does not stop the others: it is
recorded with its reason, and its quantity keeps its default. Only when nothing at all
could be calibrated is it an error.

The J_s and C_i fits pool windows that each depend on one log only:
:func:`log_calibration_data` computes them (and the log's provenance record) where
the log is read, e.g. on the workers of a fleet, and :func:`calibrate` takes them as
``data=`` instead of the logs. The gain tuning needs the whole logs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from clutchcal.calibration.file import Calibration
from clutchcal.calibration.identify import Identification, identify
from clutchcal.calibration.result import FitResult
from clutchcal.calibration.sensor import (SensorWindows, fit_sensor_inertia, identify_keywords,
                                          sensor_windows)
from clutchcal.calibration.torque_constant import (IDLE, NEEDS, ScalingReplay,
                                                   fit_torque_constant, idle_spans,
                                                   log_idle_spans, offset_of,
                                                   replay_scaling_law)
from clutchcal.errors import CalibrationError
from clutchcal.params import Params
from clutchcal.signals import Log


@dataclass(frozen=True)
class CalibrationRun:
    """What :func:`calibrate` found.

    Attributes
    ----------
    sensor : the J_s fit, or None
    torque_constant : the C_i fit, or None
    scaling : eq. (27) replayed with the configured γ_s, or None
    gains : the observer-gain tuning (:class:`~clutchcal.calibration.gains.GainFit`),
        or None
    skipped : (what, why) for every fit that could not be made
    identification : drive shaft, J_v, road load, wheel-speed timing, noise, or None
    """

    sensor: FitResult | None
    torque_constant: FitResult | None
    scaling: ScalingReplay | None
    gains: Any | None
    skipped: tuple[tuple[str, str], ...]
    identification: Identification | None = None

    def calibration(self, provenance: dict[str, Any] | None = None) -> Calibration:
        """The :class:`Calibration` to write: successful fits only, with fit reports."""
        fits: dict[str, Any] = {}
        js = ci = None
        if self.sensor is not None:
            fits["sensor_inertia"] = self.sensor.report()
            if self.sensor.success:
                js = self.sensor
        if self.torque_constant is not None:
            fits["torque_constant"] = self.torque_constant.report()
            if self.torque_constant.success:
                ci = self.torque_constant
        if self.scaling is not None:
            fits["scaling_law"] = self.scaling.report()
        observer, observer_stderr = {}, {}
        if self.gains is not None:
            fits["observer"] = self.gains.report()
            if self.gains.success:
                observer = dict(self.gains.values)
                observer_stderr = {k: v for k, v in self.gains.stderr.items()}
                if "clutch_torque_true" in self.gains.reference:
                    from clutchcal.calibration.gains import TRUTH_NOTE

                    provenance = {**(provenance or {}), "gain_tuning": TRUTH_NOTE}
        for what, why in self.skipped:
            fits.setdefault(what, {"success": False, "message": why})
        ident = _identified(self.identification)
        if self.identification is not None:
            fits.update(self.identification.reports())
        for k, (v, e) in ident.get("observer", {}).items():
            observer.setdefault(k, v)          # a tuned value wins
            observer_stderr.setdefault(k, e)
        return Calibration(
            sensor_inertia=js.value if js else None,
            sensor_inertia_stderr=js.stderr if js else None,
            torque_constant=ci.value if ci else None,
            torque_constant_stderr=ci.stderr if ci else None,
            torque_offset=offset_of(ci)[0], torque_offset_stderr=offset_of(ci)[1],
            observer=observer, observer_stderr=observer_stderr,
            provenance=dict(provenance or {}), extra={"fit": fits} if fits else {},
            **_identified_tables(ident))

    def warnings(self) -> list[str]:
        """Fits a user should look at: values at a bound, fall-backs taken."""
        out = []
        for what, fit in (("sensor inertia J_s", self.sensor),
                          ("torque constant C_i", self.torque_constant)):
            if fit is not None and fit.success and fit.at_bound:
                out.append(f"{what} = {fit.value:.5g} is at its bound "
                           f"({fit.bounds[0]:g}..{fit.bounds[1]:g}): a bound, not a "
                           "fitted optimum")
        if self.gains is not None:
            out += self.gains.warnings()
        return out

    def summary(self) -> str:
        """A short table: what was calibrated, to what, and how well."""
        rows = [("quantity", "value", "stderr", "fit", "detail")]
        if self.sensor is not None:
            s = self.sensor
            rows.append(("sensor inertia J_s [kg m²]", f"{s.value:.5g}", f"{s.stderr:.2g}",
                         s.status,
                         f"R² {s.r_squared:.3f}, rms {s.residual_rms:.2f} N m, "
                         f"{len(s.windows)} windows, lag {s.extra.get('lag_s', 0) * 1e3:.1f} ms"))
        if self.torque_constant is not None:
            c = self.torque_constant
            rows.append(("torque constant C_i [-]", f"{c.value:.4f}", f"{c.stderr:.2g}",
                         c.status,
                         f"rms {c.residual_rms:.2f} N m, {len(c.windows)} windows, "
                         f"{c.extra.get('seconds', 0):.1f} s"))
            b, b_se = offset_of(c)
            rows.append(("engine torque offset b [N m]",
                         "-" if b is None else f"{b:+.3f}",
                         "" if b_se is None else f"{b_se:.2g}",
                         "ok" if b is not None else "not identifiable",
                         f"corr(C_i, b) {c.extra.get('scale_offset_correlation', float('nan')):+.4f}"
                         + ("" if b is not None else "; C_i through the origin, b = 0")))
        if self.scaling is not None:
            r = self.scaling
            settle = ("not settled" if r.settle_time_s != r.settle_time_s
                      else f"settles in {r.settle_time_s:.1f} s")
            rows.append(("eq. (27) replay, γ_s", f"{r.gamma:.3g}", "", "info",
                         f"C_i {r.initial:.2f} -> {r.final:.3f} in {r.seconds:.1f} s "
                         f"(τ {r.time_constant_s:.1f} s, {settle}; γ_s ≥ "
                         f"{r.gamma_to_settle:.2g} settles within 2 %)"))
        if self.gains is not None:
            rows.extend(self.gains.summary_rows())
        if self.identification is not None:
            rows.extend(self.identification.summary_rows())
        for what, why in self.skipped:
            rows.append((what, "-", "", "skipped", why))
        widths = [max(len(r[i]) for r in rows) for i in range(4)]
        lines = []
        for j, r in enumerate(rows):
            lines.append("  ".join(r[i].ljust(widths[i]) for i in range(4)) + "  " + r[4])
            if j == 0:
                lines.append("  ".join("-" * w for w in widths) + "  " + "-" * 6)
        return "\n".join(line.rstrip() for line in lines)


def _identified(ident: Identification | None) -> dict[str, dict[str, tuple[float, float]]]:
    return ident.values() if ident is not None else {}


def _identified_tables(ident: dict[str, dict[str, tuple[float, float]]]) -> dict[str, dict]:
    """The ``driveline``/``vehicle``/``kalman`` fields of :class:`Calibration` from
    :meth:`Identification.values`."""
    out: dict[str, dict] = {}
    for name in ("driveline", "vehicle", "kalman"):
        vals = ident.get(name, {})
        out[name] = {k: v for k, (v, _) in vals.items()}
        out[f"{name}_stderr"] = {k: e for k, (_, e) in vals.items()}
    return out


@dataclass(frozen=True)
class LogCalibrationData:
    """One log's part of a calibration: what the J_s and C_i fits need of it.

    Attributes
    ----------
    source : the log
    record : its provenance record (:func:`~clutchcal.calibration.provenance.input_record`)
    sensor : its clutch-open windows (:func:`~clutchcal.calibration.sensor.sensor_windows`),
        None without a flywheel sensor
    idle : its idle-charging windows and their origin
        (:func:`~clutchcal.calibration.torque_constant.log_idle_spans`), None when it
        lacks a signal of the C_i fit
    missing : those signals
    """

    source: str
    record: dict[str, Any]
    sensor: SensorWindows | None
    idle: tuple[list, str] | None
    missing: tuple[str, ...] = ()


def log_calibration_data(log: Log, params: Params) -> LogCalibrationData:
    """The per-log part of :func:`calibrate` (small: the fit windows, not the log)."""
    from clutchcal.calibration.provenance import input_record

    return LogCalibrationData(str(log.source), input_record(log),
                              sensor_windows(log, **identify_keywords(params)),
                              log_idle_spans(log, params),
                              tuple(n for n in NEEDS if n not in log))


def calibrate(logs: Sequence[Log], params: Params, *, tune_gains: bool = False,
              holdout: int = 0, reference: str = "auto",
              data: Sequence[LogCalibrationData] | None = None,
              identify_vehicle: bool = True, **gain_options: Any) -> CalibrationRun:
    """Calibrate J_s, C_i and (optionally) the observer gains from ``logs``.

    Parameters
    ----------
    logs
        One or more logs (fits pool the windows of all of them).
    params
        The vehicle model (J_d, J_m, the observer gains to start from, γ_s).
    tune_gains
        Also tune the observer gains (:func:`~clutchcal.calibration.gains.tune_gains`).
    holdout
        With ``tune_gains``: hold the last ``holdout`` logs out of the fit and report
        the RMS on them.
    reference
        The reference torque the gains are fitted to (see
        :func:`~clutchcal.calibration.gains.tune_gains`).
    data
        The logs' :func:`log_calibration_data`, computed elsewhere, for the J_s and
        C_i fits (``logs`` is then only used by the gain tuning and may be empty
        without it).
    identify_vehicle
        Identify the drive shaft, J_v, road load and wheel-speed timing
        (:func:`~clutchcal.calibration.identify.identify`); it needs ``logs``
        themselves (``data`` alone does not carry what it fits).
    gain_options
        Passed to :func:`~clutchcal.calibration.gains.tune_gains`.

    Raises
    ------
    CalibrationError
        If nothing could be calibrated, naming every reason.
    """
    if not logs and not data:
        raise CalibrationError("no logs to calibrate from")
    if tune_gains and not logs:
        raise CalibrationError("gain tuning needs the logs themselves, not their windows")
    if holdout and not tune_gains:
        raise CalibrationError("--holdout applies to gain tuning", hint="add --tune-gains")
    if tune_gains and holdout >= len(logs):
        raise CalibrationError(f"--holdout {holdout} leaves no log to fit ({len(logs)} "
                               "log(s) given)", hint="give more logs than held out")
    skipped: list[tuple[str, str]] = []
    sensor = ci = scaling = gains = None
    try:
        sensor = fit_sensor_inertia(logs, **identify_keywords(params),
                                    windows=None if data is None
                                    else [d.sensor for d in data])
    except CalibrationError as e:
        skipped.append(("sensor_inertia", e.what))
    try:
        spans = idle_spans(logs, params, **({} if data is None else {
            "per_log": [d.idle for d in data],
            "missing": [n for n in NEEDS if any(n in d.missing for d in data)]}))
        # once, for the fit and the replay
        ci = fit_torque_constant(logs, params, spans=spans, sensor_inertia=sensor.value
                                 if sensor is not None and sensor.success else None)
    except CalibrationError as e:
        skipped.append(("torque_constant", e.what))
    if ci is not None and ci.success and any(s.kind == IDLE for s in spans[0]):
        scaling = replay_scaling_law(logs, params, target=ci.value, spans=spans,
                                     offset=offset_of(ci)[0] or 0.0)
    ident = None
    if identify_vehicle and logs:
        ident = identify(logs, params, sensor_inertia=sensor.value
                         if sensor is not None and sensor.success else None,
                         torque_constant=ci.value if ci is not None and ci.success
                         else None)
    elif identify_vehicle:
        skipped.append(("vehicle identification", "needs the whole logs, not their "
                        "calibration windows"))
    if tune_gains:
        from clutchcal.calibration.gains import tune_gains as tune

        found = _identified(ident)
        partial = Calibration(
            sensor_inertia=sensor.value if sensor is not None and sensor.success else None,
            torque_constant=ci.value if ci is not None and ci.success else None,
            torque_offset=offset_of(ci)[0],
            observer={k: v for k, (v, _) in found.get("observer", {}).items()},
            **_identified_tables(found))
        try:
            gains = tune(logs, params, calibration=partial, holdout=holdout,
                         reference=reference, **gain_options)
        except CalibrationError as e:
            skipped.append(("observer", e.what))
    usable = [f for f in (sensor, ci, gains, ident) if f is not None and f.success]
    if not usable:
        reasons = "; ".join(why for _, why in skipped) or "no fit succeeded"
        if ident is not None:
            reasons += "; " + "; ".join(f"{w}: {y}" for w, y in ident.skipped)
        raise CalibrationError(f"nothing could be calibrated: {reasons}")
    return CalibrationRun(sensor, ci, scaling, gains, tuple(skipped), ident)
