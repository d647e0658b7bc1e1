"""Frozen result objects of the calibration fits.

In the spirit of lmfit's ``MinimizerResult``: every fit says what it found (value,
standard error, bounds), whether it worked (success, message, number of evaluations),
how well (residual RMS, R²) and from what (the windows of which logs). A result is
data; :meth:`FitResult.report` turns it into TOML-ready tables for the calibration file.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any


@dataclass(frozen=True)
class Window:
    """A span of one log used by a fit.

    Attributes
    ----------
    source : the log's source (path or description)
    start, stop : first and last time of the span [s]
    samples : samples of the span that entered the fit
    """

    source: str
    start: float
    stop: float
    samples: int

    def as_list(self) -> list:
        """``[start, stop]`` rounded to the millisecond, for reports."""
        return [round(float(self.start), 3), round(float(self.stop), 3)]


def _frozen(m: Mapping | None) -> Mapping:
    return MappingProxyType(dict(m or {}))


@dataclass(frozen=True)
class FitResult:
    """One fitted scalar (J_s or C_i).

    Attributes
    ----------
    name : what was fitted (``"sensor_inertia"``, ``"torque_constant"``)
    value : the estimate, in ``unit``
    stderr : its standard error, accounting for residual autocorrelation
    unit : unit of ``value``
    bounds : physical bounds the value must lie in
    success : whether the fit is usable (value finite and within bounds)
    message : one line about the fit (or why it failed)
    nfev : evaluations of the model (1 for a linear least-squares solve)
    residual_rms : RMS of the fit residuals [N m]
    r_squared : coefficient of determination of the fit [-]
    n_samples : samples used
    n_effective : effective number of independent samples for ``value``
        (``n_samples`` times the ratio of the white-noise to the autocorrelation-
        consistent variance)
    windows : the spans used
    computed_from : canonical signals and parameters used
    extra : further fitted or derived numbers (e.g. a sensor offset)
    """

    name: str
    value: float
    stderr: float
    unit: str
    bounds: tuple[float, float]
    success: bool
    message: str
    nfev: int
    residual_rms: float
    r_squared: float
    n_samples: int
    n_effective: float
    windows: tuple[Window, ...] = ()
    computed_from: tuple[str, ...] = ()
    extra: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "extra", _frozen(self.extra))

    @property
    def at_bound(self) -> bool:
        """Whether the value sits at one of its bounds (within 1e-6 of their span):
        a bound, not a fitted optimum."""
        lo, hi = self.bounds
        if not (math.isfinite(self.value) and math.isfinite(lo) and math.isfinite(hi)):
            return False
        tol = 1e-6 * max(hi - lo, abs(hi), abs(lo), 1e-300)
        return abs(self.value - lo) <= tol or abs(self.value - hi) <= tol

    @property
    def status(self) -> str:
        """``"ok"``, ``"at bound"`` or ``"FAILED"``, for tables."""
        return "FAILED" if not self.success else ("at bound" if self.at_bound else "ok")

    def report(self) -> dict[str, Any]:
        """TOML-ready table of the fit (deterministic, floats rounded sensibly)."""
        out: dict[str, Any] = {
            "value": _f(self.value), "stderr": _f(self.stderr), "unit": self.unit,
            "bounds": [_f(b) for b in self.bounds], "success": bool(self.success),
            "message": self.message, "nfev": int(self.nfev),
            "residual_rms": _f(self.residual_rms), "r_squared": _f(self.r_squared),
            "samples": int(self.n_samples), "effective_samples": _f(self.n_effective),
            "computed_from": list(self.computed_from),
        }
        out.update({k: _f(v) if isinstance(v, float) else v for k, v in self.extra.items()})
        out["windows"] = windows_report(self.windows)
        return out


def windows_report(windows: tuple[Window, ...]) -> list[dict[str, Any]]:
    """Windows grouped by source: ``[{source, spans = [[t0, t1], ...], samples}]``."""
    by_source: dict[str, list[Window]] = {}
    for w in windows:
        by_source.setdefault(w.source, []).append(w)
    return [{"source": s, "spans": [w.as_list() for w in ws],
             "samples": int(sum(w.samples for w in ws))} for s, ws in by_source.items()]


def _f(v: float) -> float:
    """A plain float with 10 significant digits (stable text across platforms)."""
    v = float(v)
    return float(f"{v:.10g}") if math.isfinite(v) else v
