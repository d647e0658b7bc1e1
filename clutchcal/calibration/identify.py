"""Identification of the vehicle and its sensors from logs: one run, in order.

:func:`identify` runs, over the same logs,

1. the wheel-speed update period and resolution (:func:`~.sensor_timing.update_period`),
2. the wheel-speed latency behind the motor speed (:func:`~.sensor_timing.
   fit_wheel_speed_latency`),
3. the vehicle's equivalent inertia, rolling resistance and drag area
   (:func:`~.road_load.fit_road_load`, the wheel speed shifted by the latency of 2.),
4. the drive-shaft stiffness and damping of eq. (12) (:func:`~.shaft.fit_shaft`, with
   the wheel speed shifted by the latency of 2.),
5. the noise of the speed signals (:func:`~.noise.speed_noise`),
6. the Kalman filter's process and measurement noise by autocovariance least squares
   on its innovations (:func:`~.noise.kalman_noise`), with the vehicle as identified in
   1.–4.: ``[kalman]`` keys with standard errors; where ALS identifies the engine or
   motor speed's σ it replaces 5.'s (the wheel speed's is reported, not applied:
   :data:`~.noise.NOT_APPLIED`).

Where the logs have the flywheel torque sensor, 3. and 4. add the engine clutch's
torque it measures (less ``sensor_inertia`` J_s times ω̇_e; ``calibrate`` passes the
J_s it fitted on the same logs) to the motor's and use the spans with the engine clutch
closed as well (:func:`~.vehicle_inertia.drive_torque`).

Without the sensor (three vehicles in four on the fleet), everything comes from the
speeds and the motor torque alone, over the spans with the engine clutch open and a
gear locked (motor-only driving, regenerative braking without the friction brake,
coasting): the latency from the speeds (1.), J_v and road load from the motor torque
against the body's acceleration (``vehicle_speed``, the undriven wheels, where it is
logged; the grade a function of position), the shaft from the ringing of the motor
speed against the wheel speed with the motor torque as input (the tone ring's error a
nuisance per span). Every signal is read between its bus deliveries (the log's
delivery instants, :func:`~.sensor_timing.held_free`). J_v, k_o and b_o are then in
the units of the reported motor torque: its scale error is in them, and no speed can
separate it. What a drive does not excite is "not identifiable", with the reason
(no clutch-open window; too few ringing spans; a standard error above the limit).
Measured: ``python benchmarks/bench_identification.py --fleet 8 --seed 1100``.

A fit that cannot be made is recorded with its reason and the others go on; a fit made
but not determined by the logs is a result with ``success`` False and no value ("not
identifiable"). :class:`Identification` says which parameter-file key each result
sets: ``[driveline] shaft_stiffness, shaft_damping``, ``[vehicle] equivalent_inertia,
rolling_resistance, drag_area``, ``[observer] wheel_speed_period,
wheel_speed_latency``, each with ``*_stderr`` in the calibration file.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from clutchcal.calibration.noise import (
    KALMAN_KEYS,
    NOT_APPLIED,
    kalman_noise,
    speed_noise,
)
from clutchcal.calibration.result import FitResult, identifiable
from clutchcal.calibration.sensor_timing import fit_wheel_speed_latency, update_period
from clutchcal.calibration.shaft import fit_shaft
from clutchcal.calibration.vehicle_inertia import fit_road_load
from clutchcal.errors import CalibrationError
from clutchcal.params import Params
from clutchcal.signals import Log

#: Which calibration-file table and key each identified fit sets.
KEYS: dict[str, tuple[str, str]] = {
    "shaft_stiffness": ("driveline", "shaft_stiffness"),
    "shaft_damping": ("driveline", "shaft_damping"),
    "equivalent_inertia": ("vehicle", "equivalent_inertia"),
    "rolling_resistance": ("vehicle", "rolling_resistance"),
    "drag_area": ("vehicle", "drag_area"),
    "wheel_speed_period": ("observer", "wheel_speed_period"),
    "wheel_speed_latency": ("observer", "wheel_speed_latency"),
}


@dataclass(frozen=True)
class Identification:
    """What :func:`identify` found.

    Attributes
    ----------
    fits : fit name (a key of :data:`KEYS`) -> FitResult, for the fits that ran
    noise : speed signal -> FitResult of its noise σ per update
    skipped : (what, why) for the fits that could not run
    kalman_noise : ``[kalman]`` key -> FitResult of ALS (:func:`~.noise.kalman_noise`)
    """

    fits: dict[str, FitResult] = field(default_factory=dict)
    noise: dict[str, FitResult] = field(default_factory=dict)
    skipped: tuple[tuple[str, str], ...] = ()
    kalman_noise: dict[str, FitResult] = field(default_factory=dict)

    @property
    def success(self) -> bool:
        """Whether anything was identified."""
        return any(f.success for f in self.fits.values())

    def values(self) -> dict[str, dict[str, tuple[float, float]]]:
        """``{table: {key: (value, stderr)}}`` of the identified (successful) fits."""
        out: dict[str, dict[str, tuple[float, float]]] = {}
        for name, fit in self.fits.items():
            if fit.identifiable:
                table, key = KEYS[name]
                value = float(fit.value)
                if key == "wheel_speed_latency":
                    # the fit is the wheel speed's delay behind the motor speed, which
                    # may be negative (a wheel speed fresher than the motor speed); the
                    # reverse path can only delay its other inputs: 0 then (the fit
                    # report keeps the fitted value)
                    value = max(value, 0.0)
                out.setdefault(table, {})[key] = (value, float(fit.stderr))
        for name, fit in self.noise.items():     # the σ the Kalman filter applies
            if name in KALMAN_KEYS and fit.success and fit.value > 0:
                out.setdefault("kalman", {})[KALMAN_KEYS[name]] = (float(fit.value),
                                                                   float(fit.stderr))
        for key, fit in self.kalman_noise.items():     # ALS: identified terms only
            if fit.identifiable and key not in NOT_APPLIED:
                out.setdefault("kalman", {})[key] = (float(fit.value), float(fit.stderr))
        return out

    def reports(self) -> dict[str, Any]:
        """Fit reports for the calibration file's ``[fit.*]`` tables (a fit that did
        not identify its quantity has no ``value``)."""
        out: dict[str, Any] = {}
        for name, fit in self.fits.items():
            rep = fit.report()
            if not fit.success or not math.isfinite(fit.value):
                rep.pop("value", None)
                rep["identified"] = False
            elif not fit.identifiable:      # the fitted value kept, marked, not used
                rep["identified"] = False
                rep["not_identifiable"] = identifiable(name, fit.value, fit.stderr)[1]
            out[name] = rep
        if self.noise:
            out["speed_noise"] = {n: {"sigma": f.report()["value"],
                                      "sigma_stderr": f.report()["stderr"],
                                      "unit": f.unit,
                                      **{k: v for k, v in f.report().items()
                                         if k in ("period", "resolution", "intensity",
                                                  "quantization_limited", "samples")}}
                                  for n, f in self.noise.items()}
        if self.kalman_noise:
            out["kalman_noise"] = kalman_noise_report(self.kalman_noise)
        for what, why in self.skipped:
            out.setdefault(what, {"success": False, "identified": False, "message": why})
        return out

    def summary_rows(self) -> list[tuple[str, str, str, str, str]]:
        """Rows for :meth:`~clutchcal.calibration.run.CalibrationRun.summary`."""
        labels = {"shaft_stiffness": "shaft stiffness k_o [N m/rad]",
                  "shaft_damping": "shaft damping b_o [N m s/rad]",
                  "equivalent_inertia": "vehicle inertia J_v [kg m²]",
                  "rolling_resistance": "rolling resistance K_rr [-]",
                  "drag_area": "drag area C_d·A [m²]",
                  "wheel_speed_period": "wheel-speed period [s]",
                  "wheel_speed_latency": "wheel-speed latency [s]"}
        rows = []
        for name, fit in self.fits.items():
            if fit.success and not fit.identifiable:
                rows.append((labels[name], f"{fit.value:.5g}", f"{fit.stderr:.2g}",
                             "not identifiable", identifiable(name, fit.value,
                                                              fit.stderr)[1]
                             + "; not used (" + fit.message + ")"))
            elif fit.success:
                rows.append((labels[name], f"{fit.value:.5g}", f"{fit.stderr:.2g}", "ok",
                             fit.message))
            else:
                rows.append((labels[name], "-", "", "not identifiable", fit.message))
        for n, f in self.noise.items():
            rows.append((f"{n} noise σ [rad/s]", f"{f.value:.3g}", f"{f.stderr:.1g}",
                         "info", f.message))
        for k, f in self.kalman_noise.items():
            status = "not identifiable" if not f.identifiable else (
                "not applied" if k in NOT_APPLIED else
                "upper bound" if f.extra.get("upper_bound") else "ok")
            rows.append((f"[kalman] {k} [{f.unit}]", f"{f.value:.4g}" if f.success
                         else "-", f"{f.stderr:.2g}" if f.success else "", status,
                         f.message + ("" if f.identifiable or not f.success else
                                      "; prior kept")
                         + ("; " + NOT_APPLIED[k] if status == "not applied" else "")))
        for what, why in self.skipped:
            rows.append((labels.get(what, what), "-", "", "skipped", why))
        return rows


def identify(logs: Sequence[Log], params: Params, *,
             sensor_inertia: float | None = None,
             torque_constant: float | None = None) -> Identification:
    """Identify drive shaft, vehicle inertia, road load, wheel-speed timing and speed
    noise from ``logs`` (module docstring; ``sensor_inertia`` the flywheel torque
    sensor's J_s [kg m²], None to take the sensor's torque as the clutch's). Never
    raises for a fit that cannot be made; see :attr:`Identification.skipped`.
    ``torque_constant``: C_i for the Kalman noise identification (None: its own
    estimate from the logs)."""
    fits: dict[str, FitResult] = {}
    skipped: list[tuple[str, str]] = []
    try:
        fits["wheel_speed_period"] = update_period(logs, "wheel_speed")
    except CalibrationError as e:
        skipped.append(("wheel_speed_period", e.what))
    latency = 0.0
    try:
        lat = fit_wheel_speed_latency(logs, params)
        fits["wheel_speed_latency"] = lat
        if lat.success:
            latency = lat.value
    except CalibrationError as e:
        skipped.append(("wheel_speed_latency", e.what))
    try:
        jv, krr, cda = fit_road_load(logs, params, latency=latency,
                                     sensor_inertia=sensor_inertia)
        fits["equivalent_inertia"], fits["rolling_resistance"], fits["drag_area"] = \
            jv, krr, cda
    except CalibrationError as e:
        skipped += [(n, e.what) for n in ("equivalent_inertia", "rolling_resistance",
                                          "drag_area")]
    try:
        k, b = fit_shaft(logs, params, latency=latency, sensor_inertia=sensor_inertia)
        fits["shaft_stiffness"], fits["shaft_damping"] = k, b
    except CalibrationError as e:
        skipped += [("shaft_stiffness", e.what), ("shaft_damping", e.what)]
    noise: dict[str, FitResult] = {}
    try:
        noise = speed_noise(logs)
    except CalibrationError as e:
        skipped.append(("speed_noise", e.what))
    als: dict[str, FitResult] = {}
    try:
        als = kalman_noise(logs, identified_params(params, Identification(fits)),
                           torque_constant=torque_constant)
    except CalibrationError as e:
        skipped.append(("kalman_noise", e.what))
    return Identification(fits, noise, tuple(skipped), als)


def identified_params(params: Params, ident: Identification) -> Params:
    """``params`` with ``ident``'s identified driveline, vehicle and observer keys (as
    the calibration file applies them)."""
    from clutchcal.calibration.file import Calibration

    v = ident.values()
    return Calibration(observer={k: x for k, (x, _) in v.get("observer", {}).items()},
                       driveline={k: x for k, (x, _) in v.get("driveline", {}).items()},
                       vehicle={k: x for k, (x, _) in v.get("vehicle", {}).items()}
                       ).apply(params)


def kalman_noise_report(fits: dict[str, FitResult]) -> dict[str, Any]:
    """The ``[fit.kalman_noise]`` table: the method, then per key its value (where
    identified), standard error, prior and status."""
    from clutchcal.calibration.noise import NOT_IDENTIFIED

    any_fit = next(iter(fits.values()))
    out: dict[str, Any] = {
        "method": "autocovariance least squares (Odelson, Rajamani & Rawlings 2006; "
                  "Rajamani & Rawlings 2009) on a stationary filter's innovations, "
                  "spans of one gear coupled, engine clutch locked or open",
        "lags": int(any_fit.extra["lags"]), "step": float(any_fit.extra["step"]),
        "blocks": int(any_fit.extra["blocks"]),
        "innovations": int(any_fit.n_samples),
        "residual": float(any_fit.extra["residual"]),
        "condition": float(any_fit.extra["condition"]),
        "whiteness": {c: float(any_fit.extra[f"whiteness_{c}"]) for c in (
            "engine_speed", "motor_speed", "wheel_speed")
            if f"whiteness_{c}" in any_fit.extra}}
    for k, f in fits.items():
        row: dict[str, Any] = {"prior": float(f.extra["prior"]), "unit": f.unit}
        if f.success:
            row["value"] = float(f.value)
            if math.isfinite(f.stderr):
                row["stderr"] = float(f.stderr)
            if f.extra.get("upper_bound"):
                row["upper_bound"] = True
                row["message"] = f.message
        row["identified"] = bool(f.identifiable)
        if f.identifiable and k in NOT_APPLIED:
            row["applied"] = False
            row["not_applied"] = NOT_APPLIED[k]
        if not f.identifiable:
            row["not_identifiable"] = (identifiable(k, f.value, f.stderr)[1]
                                       if f.success else f.message)
        out[k] = row
    for k, why in NOT_IDENTIFIED.items():
        out[k] = {"identified": False, "not_identifiable": why}
    return out
