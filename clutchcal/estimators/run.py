"""The estimators of the paper's §3, in batch over a :class:`~clutchcal.signals.Log`.

:func:`run_estimators` runs them all (or those named in ``only``) and returns an
:class:`Estimates`. It reads top to bottom, one stage after the other, each taking
what the ones before produced:

1. the request (:func:`_requested`, :func:`_computed`): the rows asked for, checked
   against the log's signals and update rates, and the rows computed for them;
2. the log-level inputs (:func:`.chain.prepare_inputs`): the engine clutch state, the
   reverse-path equation per sample, the degraded-gain masks of eq. (28), the
   calibrated C_i and its trajectory under the law of eq. (26)–(27);
3. the engine side (:func:`.chain.engine_estimates`): the nominal torque (eq. 14, 26),
   the forward observer (eq. 15–16) and its map feedforward form (eq. 17–20);
4. the wheel side (:func:`.chain.wheel_estimate`): the reverse balance (eq. 21–25),
   where it leaves its bound or is too coarse;
5. the combination (:func:`.chain.combination`): eq. (28), clutchcal's and the paper's;
6. the Kalman rows (:func:`_kalman_rows`), with the same C_i and the forward row as
   their fallback;
7. the reference (:func:`.reference.reference_torque`);
8. the result (:func:`_result`): columns, notes, causality, where each row ran on the
   engine side alone.

Stages 3–5 run segment by segment: every filter restarts at rest after a gap. The
columns:

========================  =====================================================  ==========
column                    what                                                   equations
========================  =====================================================  ==========
``nominal_raw``           ``T'_e,n`` (C_i = 1)                                   (14), (26)
``nominal_scaled``        ``C_i T'_e,n`` with C_i calibrated beforehand          (14), (26)
``forward``               PI unknown input observer                              (15)–(16)
``forward_feedforward``   the same with the clutch-map feedforward               (17)–(20)
``reverse``               driveline balance from the wheel speed                 (21)–(25)
``combined``              clutchcal's combination: eq. (28)'s structure, the     (28)
                          innovation delay-matched to the wheel side, weighted by
                          its noise, gated; degraded also in DCT shifts, with an
                          unknown gear, wheel slip, where the wheel side leaves
                          its bound or is too coarse (:func:`.combined.fused_estimate`)
``combined_paper``        the paper's combination exactly: ``L_ff = 0`` under    (28)
                          brake, ABS or TCS only, no hold
``torque_constant``       the C_i trajectory of the scaling law                  (26)–(27)
``kalman``, ``smoother``  from :mod:`clutchcal.estimators.kalman.filtering`, when present
reference                 ``clutch_torque_true`` or ``flywheel_torque_calibrated``
========================  =====================================================  ==========

The forward observers and the combination use the online C_i trajectory, which starts
from the same calibrated C_i as ``nominal_scaled`` (see :mod:`.nominal`): the paper's
Table 4 compares estimators that all had the nominal engine torque "calibrated
beforehand". The combination uses ``forward`` (eq. 15–16) as its slow path; see
:data:`COMBINATION_FORWARD`.

Causality: every filter here is causal, but a C_i fitted on the same log's
idle-charging windows (no calibration file given) uses its later samples, so the rows
that use it are "calibrated on this log" (:attr:`Estimates.causality`), not causal.
:attr:`Estimates.engine_side` says, per estimator, where it ran on the engine side
alone (for the report's shading; its fraction is in the notes and
:meth:`Estimates.engine_side_fraction`).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import numpy as np

from clutchcal.errors import ClutchcalError, MissingSignalsError
from clutchcal.estimators import _buffers
from clutchcal.estimators.kalman import model as kalman_model
from clutchcal.estimators.paper import chain
from clutchcal.estimators.paper.scaling import SCALING_SIGNALS
from clutchcal.params import Params
from clutchcal.rows import ESTIMATORS as ROWS_ESTIMATORS
from clutchcal.signals import Log

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["Estimates", "run_estimators", "degraded_mask", "ESTIMATORS", "REQUIRES", "COMBINATION_FORWARD"]

#: Estimator columns in table order (defined in :mod:`clutchcal.rows`).
ESTIMATORS = ROWS_ESTIMATORS

_REVERSE = ("motor_torque", "motor_speed", "wheel_speed", "gear", "clutch1_engaged",
            "clutch2_engaged")
#: Canonical signals each estimator cannot run without.
REQUIRES: Mapping[str, tuple[str, ...]] = MappingProxyType({
    "nominal_raw": ("engine_torque_nominal",),
    "nominal_scaled": ("engine_torque_nominal",),
    "forward": ("engine_torque_nominal", "engine_speed"),
    "forward_feedforward": ("engine_torque_nominal", "engine_speed", "clutch_torque_nominal"),
    "reverse": _REVERSE,
    "combined": ("engine_torque_nominal", "engine_speed") + _REVERSE,
    "combined_paper": ("engine_torque_nominal", "engine_speed") + _REVERSE,
    "torque_constant": SCALING_SIGNALS,
    "kalman": kalman_model.REQUIRED_SIGNALS,
    "smoother": kalman_model.REQUIRED_SIGNALS,
})
#: Which forward estimate is the slow path of eq. (28). The plain observer: the map
#: feedforward helps only in the short slipping phases and brings the map's scale error
#: (20 % in the simulated vehicle) into every engagement, while the reverse path
#: already supplies the fast part.
COMBINATION_FORWARD = "forward"


def _rebuild_estimates(values: dict) -> Estimates:
    values = dict(values)
    for name in ("columns", "causality", "engine_side", "bands"):
        values[name] = MappingProxyType(values[name])
    return Estimates(**values)


@dataclass(frozen=True)
class Estimates:
    """Estimated clutch torques of one log, and what they were computed from.

    Attributes
    ----------
    time : (n,) [s]
    columns : name -> (n,) array: estimates [N m], ``torque_constant`` [-], the
        reference [N m] when the log has one
    reference_name : ``"clutch_torque_true"``, ``"flywheel_torque_calibrated"`` or None
    source : the log's source
    params_source : where the parameters came from
    torque_constant : the calibrated C_i used by ``nominal_scaled`` and as the scaling
        law's start
    torque_constant_source : how it was obtained
    derivative : ``"causal"`` or ``"zero-phase (offline, non-causal)"``
    segments : the log's segments (filters restart at each)
    notes : what was assumed or left out, one line each
    meta : ``observer`` (the gains used), ``wheel_speed_resolution`` (the q the reverse
        path was sized with [rad/s]), ``torque_bound`` [N m]; with ``combined``:
        ``combined_weight`` ((n,) the wheel side's weight K per sample,
        :func:`.combined.fused_estimate`) and ``combined_unused`` ((n,) bool, the
        degraded-or-fallen-back mask it was given)
    causality : estimator -> ``"causal"``, ``"calibrated on this log"`` (it uses a C_i
        fitted on this log's idle-charging windows) or ``"zero-phase (offline,
        non-causal)"``
    engine_side : estimator -> (n,) bool, True where it ran on the engine side alone
        (``forward``: everywhere; ``combined``: where degraded or fallen back, or
        where the wheel side's weight was 0;
        ``combined_paper``: under brake, ABS, TCS)
    bands : estimator -> (n,) σ of its estimate [N m], for the estimators that carry
        one (``kalman``, ``smoother``: :func:`.kalman.bands.clutch_torque_variance`);
        written as the column ``<estimator>_std`` beside the estimate
    """

    time: np.ndarray
    columns: Mapping[str, np.ndarray]
    reference_name: str | None
    source: str
    params_source: str
    torque_constant: float
    torque_constant_source: str
    derivative: str
    segments: tuple[tuple[int, int], ...]
    notes: tuple[str, ...] = ()
    meta: Mapping[str, Any] = field(default_factory=dict)
    causality: Mapping[str, str] = field(default_factory=dict)
    engine_side: Mapping[str, np.ndarray] = field(default_factory=dict)
    bands: Mapping[str, np.ndarray] = field(default_factory=dict)

    def engine_side_fraction(self) -> dict[str, float]:
        """Estimator -> fraction of the log's samples it ran on the engine side alone."""
        return {k: float(np.mean(v)) if v.size else 0.0 for k, v in self.engine_side.items()}

    def __reduce__(self):
        # read-only mapping views do not pickle: rebuild from plain dicts (for workers)
        import dataclasses

        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        for name in ("columns", "meta", "causality", "engine_side", "bands"):
            values[name] = dict(values[name])
        return (_rebuild_estimates, (values,))

    @property
    def estimators(self) -> tuple[str, ...]:
        """Names of the estimate columns (not C_i, not the reference)."""
        return tuple(k for k in self.columns
                     if k not in ("torque_constant", self.reference_name))

    @property
    def reference(self) -> np.ndarray | None:
        """The reference torque [N m], if any."""
        return self.columns.get(self.reference_name) if self.reference_name else None

    def output_columns(self) -> dict[str, np.ndarray]:
        """``time``, every column, each band as ``<estimator>_std`` after its
        estimate: the estimate file's columns."""
        cols = {"time": self.time}
        for k, v in self.columns.items():
            cols[k] = v
            if k in self.bands:
                cols[f"{k}_std"] = self.bands[k]
        return cols

    def to_dataframe(self) -> pd.DataFrame:
        """:meth:`output_columns` as a frame."""
        import pandas as pd

        return pd.DataFrame(self.output_columns())


def _missing_error(log: Log, wanted: Iterable[str]) -> MissingSignalsError | None:
    need: dict[str, list[str]] = {}
    for est in wanted:
        for s in REQUIRES.get(est, ()):
            if s not in log:
                need.setdefault(s, []).append(est)
    if not need:
        return None
    users = sorted({e for v in need.values() for e in v}, key=list(REQUIRES).index)
    return MissingSignalsError(list(need), needed_by=", ".join(users), path=log.source)


def degraded_mask(log: Log, params: Params) -> np.ndarray:
    """Where eq. (28) runs with the degraded gains (``L_ff = 0``, ``L_fb`` degraded).

    True where ``brake_active``, ``abs_active`` or ``tcs_active`` is set (flags the log
    lacks count as inactive), or, with ``[observer] degrade_in_shifts``, during a DCT
    shift (:func:`.modes.shifting`), with a clutch engaged and an unknown gear, or where
    the log shows wheel slip (:func:`.modes.wheel_slip`); extended by ``[observer]
    degraded_hold`` seconds after each time it clears (:func:`.modes.hold`). This is
    the part of the ``combined`` column's condition known before the reverse path
    runs; :attr:`Estimates.engine_side` ``["combined"]`` adds where the reverse estimate
    left its bound or its gear was too coarse. Needs ``gear``, ``clutch1_engaged`` and
    ``clutch2_engaged`` when shifts degrade.

    Returns
    -------
    (n,) bool
    """
    return chain.mode_and_degraded(log, params.observer, params)[1]


def run_estimators(log: Log, params: Params, *, calibration=None,
                   only: Iterable[str] | None = None, offline: bool = False,
                   reference: bool = False) -> Estimates:
    """Run the estimators of §3 over ``log``, stage by stage (module docstring).

    Parameters
    ----------
    log : the log (canonical signals)
    params : the nominal vehicle model and observer gains
    calibration : a :class:`~clutchcal.calibration.Calibration` or None; its
        ``torque_constant`` is the calibrated C_i, its ``sensor_inertia`` compensates a
        flywheel torque sensor, its observer gains override ``params``'
    only : estimator names to run (others are left out); None runs all and requires
        every signal they need
    offline : zero-phase derivatives in the reverse path (non-causal; labelled)
    reference : use the per-sample reference implementations (slow; for tests)

    Raises
    ------
    MissingSignalsError
        Listing the missing signals and the estimators that need them.
    """
    from clutchcal.estimators.reference import reference_torque

    if calibration is not None:
        params = calibration.apply(params)
    wanted = _requested(log, params, only)
    want = _computed(wanted, only is not None)
    _buffers.begin()
    inputs = chain.prepare_inputs(log, params, want, calibration, reference)
    engine = chain.engine_estimates(log, params, want, inputs, reference=reference)
    wheel = chain.wheel_estimate(log, params, want, inputs, offline=offline,
                                 reference=reference)
    combined = chain.combination(log, params, want, inputs, engine, wheel,
                                 reference=reference)
    kalman = _kalman_rows(log, params, wanted, only is not None, inputs, engine, calibration)
    ref_name, ref = reference_torque(log, calibration, warn=False)
    return _result(log, params, calibration, wanted, offline, inputs, engine, wheel,
                   combined, kalman, ref_name, ref)


def _requested(log: Log, params: Params, only: Iterable[str] | None) -> list[str]:
    """The rows asked for, in order, once each; raises for an unknown row, a missing
    signal, or (rows named in ``only``) a rate the log cannot support."""
    wanted = list(ESTIMATORS) if only is None else list(dict.fromkeys(only))
    unknown = [w for w in wanted if w not in ESTIMATORS + ("kalman", "smoother")]
    if unknown:
        raise ClutchcalError(f"unknown estimator {unknown[0]!r}",
                             hint=f"known: {', '.join(ESTIMATORS + ('kalman', 'smoother'))}")
    err = _missing_error(log, [w for w in wanted if w in REQUIRES])
    if err is not None:
        raise err
    if only is not None:     # asked for: a rate the log cannot support is an error
        from clutchcal.estimators.update_rates import rate_problems

        slow = rate_problems(log, params, wanted)
        if slow:
            name, why = next(iter(slow.items()))
            raise ClutchcalError(f"{name} cannot run on this log: {why}", path=log.source,
                                 hint="leave out --only to run what the log supports")
    return wanted


def _computed(wanted: list[str], explicit: bool) -> set[str]:
    """The rows the stages compute: those asked for, and ``forward`` when the Kalman
    rows run (their fallback and slow part: the forward row, computed as when asked
    for)."""
    want = set(wanted)
    if {"kalman", "smoother"} & want or not explicit:
        want.add("forward")
    return want


@dataclass(frozen=True)
class KalmanRows:
    """What :func:`_kalman_rows` adds: ``columns`` and ``bands`` (row -> (n,) [N m]),
    ``notes``, ``meta`` (the :attr:`Estimates.meta` entry ``kalman``, when they ran)."""

    columns: Mapping[str, np.ndarray] = field(default_factory=dict)
    bands: Mapping[str, np.ndarray] = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    meta: Mapping[str, Any] = field(default_factory=dict)


def _kalman_rows(log: Log, params: Params, wanted: list[str], explicit: bool,
                 inputs: chain.LogInputs, engine: chain.EngineEstimates,
                 calibration=None) -> KalmanRows:
    """Rows ``kalman`` and ``smoother`` from :mod:`clutchcal.estimators.kalman.filtering`.

    They get the same calibrated C_i as ``nominal_scaled`` and the forward observers
    (``inputs.torque_constant``, with its σ for the bands; none when there is no
    calibrated C_i: they fit their own), so every row of the table starts from the same
    engine torque calibration, and the ``forward`` row (eq. 15–16) as their fallback;
    filter and smoother come from one :func:`~.kalman.kalman_estimate` call. The meta
    entry is what the health verdict reads of the filter: innovations, gated counts,
    engine-side-alone and fallback masks.
    """
    ask = [k for k in ("kalman", "smoother") if k in wanted or not explicit]
    if not ask:
        return KalmanRows()
    from clutchcal.estimators.kalman import (
        filtering as kalman,  # (not imported when not asked for)
    )

    c0_source = inputs.torque_constant_source
    try:
        res = kalman.kalman_estimate(
            log, params,
            torque_constant=None if c0_source.startswith("none") else inputs.torque_constant,
            smooth="smoother" in ask, fallback=engine.forward,
            torque_constant_stderr=inputs.torque_constant_stderr,
            inertia_stderr={k: v for k, v in (getattr(calibration, "vehicle_stderr", None)
                                              or {}).items() if k == "equivalent_inertia"},
            torque_offset=inputs.torque_offset)
        notes = tuple(nt for nt in res.notes if nt.split(":")[0] in ask
                      or nt.startswith("kalman, smoother"))
        got = {"kalman": res.clutch_torque, "smoother": res.clutch_torque_smoothed}
        cols, bands = {}, {}
        for name in ask:
            if got[name] is not None:
                cols[name] = np.asarray(got[name], dtype=np.float64)
                if name in res.std:
                    bands[name] = res.std[name]
                    bands[name].setflags(write=False)
        meta = {"innovations": res.innovations,
                "wheel_rejected": res.wheel_rejected,
                "wheel_measurements": res.wheel_measurements,
                "engine_only": res.engine_only,
                "fallback": {k: v for k, v in res.fallback.items() if k in ask},
                "torque_constant_stderr": res.torque_constant_stderr,
                "look_ahead": res.look_ahead}
        return KalmanRows(cols, bands, notes, {"kalman": meta})
    except (ClutchcalError, np.linalg.LinAlgError) as e:
        # the errors that mean "cannot run on this log" (a signal it lacks, a model the
        # log's parameters make singular); anything else is a bug and propagates
        if explicit:
            raise
        why = e.what if isinstance(e, ClutchcalError) else f"numerical failure: {e}"
        return KalmanRows(notes=(f"kalman, smoother: left out, cannot run on this log ({why})",))


def _result(log: Log, params: Params, calibration, wanted: list[str], offline: bool,
            inputs: chain.LogInputs, engine: chain.EngineEstimates,
            wheel: chain.WheelEstimate, combined: chain.Combination, kalman: KalmanRows,
            ref_name: str | None, ref: np.ndarray | None) -> Estimates:
    """The :class:`Estimates`: the rows asked for in table order, then the Kalman rows,
    C_i, the reference; where each ran on the engine side alone; the notes of every
    stage in order, then the engine-side fractions, the fallback and the causality."""
    n = len(log)
    rows = {"nominal_raw": engine.nominal_raw, "nominal_scaled": engine.nominal_scaled,
            "forward": engine.forward if "forward" in wanted else None,
            "forward_feedforward": engine.forward_feedforward, "reverse": None,
            "combined": combined.combined, "combined_paper": combined.combined_paper}
    if "reverse" in wanted:
        rows["reverse"] = wheel.reverse
    cols = {k: rows[k] for k in ESTIMATORS if rows.get(k) is not None}
    cols.update(kalman.columns)
    held = _hold_to_slip_bounds(log, params, inputs, cols)
    if inputs.trajectory is not None:
        cols["torque_constant"] = inputs.trajectory
    if ref_name is not None:
        cols[ref_name] = ref
    for c in cols.values():
        c.setflags(write=False)
    notes = [*inputs.notes, *engine.notes, *combined.notes, *kalman.notes]
    if held:
        notes.append(f"{', '.join(held)}: held to the slipping clutch's sign and logged "
                     f"capacity on {100 * held[next(iter(held))]:.1f} % of the log "
                     "(clutchcal.estimators.engagement)")
    engine_side = _engine_side(cols, wheel, combined, inputs, n)
    notes += [f"{k}: {100 * float(np.mean(v)) if n else 0.0:.1f} % of the log on the "
              f"engine side alone{_WHY.get(k, '')}"
              for k, v in engine_side.items() if k in ("combined", "combined_paper")]
    if wheel.fallback is not None and wheel.fallback.any():
        notes.append(f"combined: the wheel side left its bound (|T_ec,r| > {wheel.bound:.0f} "
                     "N m) or was too coarse for its gear on "
                     f"{100 * float(np.mean(wheel.fallback)):.1f} % of the log: the forward "
                     "estimate stands in there")
    c0, c0_source = inputs.torque_constant, inputs.torque_constant_source
    calibrated_here = c0_source.startswith(chain.CALIBRATED_ON_LOG)
    causality = {k: _causality(k, offline, calibrated_here) for k in cols
                 if k not in ("torque_constant", ref_name)}
    ahead = kalman.meta.get("kalman", {}).get("look_ahead", 0.0)
    if "kalman" in causality and ahead > 0:
        causality["kalman"] = (f"fixed lag of {1000 * ahead:.0f} ms (the engine speed's "
                               "delay, found on this log)")
    if calibrated_here:
        notes.append("C_i " + chain.CALIBRATED_ON_LOG + " (its idle-charging windows, "
                     "later samples included): " + ", ".join(
                         k for k, v in causality.items() if v == chain.CALIBRATED_ON_LOG)
                     + " are calibrated on this log, not causal")
    notes.extend(getattr(calibration, "notes", ()))     # e.g. tuned on ground truth
    return Estimates(
        time=log.time, columns=MappingProxyType(cols), reference_name=ref_name, source=log.source,
        params_source=params.source, torque_constant=c0, torque_constant_source=c0_source,
        derivative="zero-phase (offline, non-causal)" if offline else "causal",
        segments=log.segments, notes=tuple(notes),
        meta={"observer": params.to_dict()["observer"],
              "wheel_speed_resolution": wheel.quantum, "torque_bound": wheel.bound,
              **_fusion_meta(combined, wheel), **kalman.meta},
        causality=MappingProxyType(causality),
        engine_side=MappingProxyType(engine_side), bands=MappingProxyType(dict(kalman.bands)))


#: clutchcal's own rows, held to a slipping clutch's physics (:mod:`.engagement`); the
#: paper's rows stay as §3 defines them.
ENGAGEMENT_PROJECTED = ("combined", "kalman", "smoother")


def _hold_to_slip_bounds(log: Log, params: Params, inputs: chain.LogInputs,
                       cols: dict[str, np.ndarray]) -> dict[str, float]:
    """Projects :data:`ENGAGEMENT_PROJECTED` rows of ``cols`` (in place of the dict's
    entries) onto :func:`.engagement.slip_bounds`; returns row -> share of the log
    where the bounds apply (empty when they never do)."""
    from clutchcal.estimators import engagement

    names = [k for k in ENGAGEMENT_PROJECTED if k in cols]
    bounds = engagement.log_slip_bounds(log, params, inputs.clutch_state) if names else None
    if bounds is None:
        return {}
    share = float(np.mean(bounds.active))
    for k in names:
        cols[k] = engagement.project(cols[k], bounds)
    return {k: share for k in names}


_WHY = {"combined": " (brake, ABS, TCS, shifts, unknown gear, wheel slip, reverse out of "
                    "bound or too coarse, the reverse filter settling after those, or an "
                    "innovation within the wheel side's own noise: clutchcal's condition)",
        "combined_paper": " (brake, ABS, TCS: the paper's condition)"}
#: Rows that use no C_i (so no fit on the log): nominal_raw, reverse.
_NO_CI = ("nominal_raw", "reverse")


def _causality(name: str, offline: bool, calibrated_here: bool) -> str:
    if offline and name in ("reverse", "combined", "combined_paper"):
        return "zero-phase (offline, non-causal)"
    if name in ("kalman", "smoother") and name == "smoother":
        return "smoother (non-causal)"
    if calibrated_here and name not in _NO_CI:
        return chain.CALIBRATED_ON_LOG
    return "causal"


def _fusion_meta(combined: chain.Combination, wheel: chain.WheelEstimate
                 ) -> dict[str, np.ndarray]:
    """``combined_weight`` (K of clutchcal's combination per sample) and
    ``combined_unused`` (the mask it was given: degraded or fallen back), read-only."""
    if combined.weight is None or wheel.unused is None:
        return {}
    w, m = combined.weight.view(), wheel.unused.copy()
    for a in (w, m):
        a.setflags(write=False)
    return {"combined_weight": w, "combined_unused": m}


def _engine_side(cols, wheel: chain.WheelEstimate, combined: chain.Combination,
                 inputs: chain.LogInputs, n: int) -> dict[str, np.ndarray]:
    """Where each estimator ran on the engine side alone (see :class:`Estimates`)."""
    out = {}
    for k in ("forward", "forward_feedforward"):
        if k in cols:
            out[k] = np.ones(n, dtype=bool)
    if "reverse" in cols:
        out["reverse"] = np.zeros(n, dtype=bool)
    if "combined" in cols and wheel.unused is not None:
        out["combined"] = wheel.unused.copy()
        if combined.weight is not None:         # the wheel side's weight 0
            out["combined"] |= combined.weight == 0.0
    if "combined_paper" in cols and inputs.degraded_paper is not None:
        out["combined_paper"] = inputs.degraded_paper.copy()
    for v in out.values():
        v.setflags(write=False)
    return out

