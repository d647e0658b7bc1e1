"""The estimators of the paper's §3, in batch over a :class:`~clutchcal.signals.Log`.

:func:`run_estimators` runs them all (or those named in ``only``) segment by segment —
every filter restarts at rest after a gap — and returns an :class:`Estimates`:

========================  =====================================================  ==========
column                    what                                                   equations
========================  =====================================================  ==========
``nominal_raw``           ``T'_e,n`` (C_i = 1)                                   (14), (26)
``nominal_scaled``        ``C_i T'_e,n`` with C_i calibrated beforehand          (14), (26)
``forward``               PI unknown input observer                              (15)–(16)
``forward_feedforward``   the same with the clutch-map feedforward               (17)–(20)
``reverse``               driveline balance from the wheel speed                 (21)–(25)
``combined``              Luenberger-like combination                            (28)
``torque_constant``       the C_i trajectory of the scaling law                  (26)–(27)
``kalman``, ``smoother``  from :mod:`clutchcal.estimators.kalman`, when present
reference                 ``clutch_torque_true`` or ``flywheel_torque_calibrated``
========================  =====================================================  ==========

The forward observers and the combination use the online C_i trajectory, which starts
from the same calibrated C_i as ``nominal_scaled`` (see :mod:`.nominal`): the paper's
Table 4 compares estimators that all had the nominal engine torque "calibrated
beforehand". The combination uses ``forward`` (eq. 15–16) as its slow path; see
:data:`COMBINATION_FORWARD`.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np
import pandas as pd

from clutchcal.errors import ClutchcalError, MissingSignalsError
from clutchcal.estimators import _buffers, modes
from clutchcal.estimators.combined import combination_gains, combined_estimate
from clutchcal.estimators.forward import (add_feedforward_correction,
                                          feedforward_correction,
                                          feedforward_increments, feedforward_signal,
                                          forward_observer)
from clutchcal.estimators.nominal import nominal_torque
from clutchcal.estimators.reverse import reverse_torque
from clutchcal.estimators.scaling import (batch_torque_constant, scaling_inputs,
                                          torque_constant_trajectory)
from clutchcal.params import Params
from clutchcal.signals import Log

__all__ = ["Estimates", "run_estimators", "degraded_mask", "ESTIMATORS", "REQUIRES", "COMBINATION_FORWARD"]

#: Estimator columns in table order.
ESTIMATORS = ("nominal_raw", "nominal_scaled", "forward", "forward_feedforward", "reverse",
              "combined")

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
    "torque_constant": ("engine_torque_nominal", "engine_speed", "motor_torque",
                        "motor_speed", "gear", "clutch1_engaged", "clutch2_engaged"),
})
#: Which forward estimate is the slow path of eq. (28). The plain observer: the map
#: feedforward helps only in the short slipping phases and brings the map's scale error
#: (20 % in the simulated vehicle) into every engagement, while the reverse path
#: already supplies the fast part.
COMBINATION_FORWARD = "forward"

_DEGRADING_FLAGS = ("brake_active", "abs_active", "tcs_active")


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

    @property
    def estimators(self) -> tuple[str, ...]:
        """Names of the estimate columns (not C_i, not the reference)."""
        return tuple(k for k in self.columns
                     if k not in ("torque_constant", self.reference_name))

    @property
    def reference(self) -> np.ndarray | None:
        """The reference torque [N m], if any."""
        return self.columns.get(self.reference_name) if self.reference_name else None

    def to_dataframe(self) -> pd.DataFrame:
        """``time`` then every column."""
        cols = {"time": self.time}
        cols.update(self.columns)
        return pd.DataFrame(cols)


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


def _segment_dt(t: np.ndarray) -> float:
    """Mean sample interval of a segment [s] (a log has one time base; ingest resamples)."""
    return float((t[-1] - t[0]) / (t.shape[0] - 1)) if t.shape[0] > 1 else 0.01


def _initial_torque_constant(calibration, batch) -> tuple[float, str]:
    if calibration is not None and getattr(calibration, "torque_constant", None):
        return float(calibration.torque_constant), "calibration file"
    if batch is not None:
        c, se, n = batch
        return c, f"batch least squares over this log's idle-charging windows ({n} samples, " \
                  f"stderr {se:.3g})"
    return 1.0, "none available (no calibration, no idle-charging window): C_i = 1"


#: Samples per chunk of the per-sample mode functions (cache-sized temporaries).
_CHUNK = 1 << 16


def _reverse_mode(log: Log) -> np.ndarray:
    """:func:`.modes.reverse_mode` over the whole log, computed in cache-sized chunks."""
    return _mode_and_degraded(log, None)[0]


def _degraded(log: Log, obs, mode: np.ndarray | None) -> np.ndarray:
    need_mode = mode is None and bool(obs.degrade_in_shifts)
    return _mode_and_degraded(log, obs, mode, need_mode=need_mode)[1]


def _mode_and_degraded(log: Log, obs, mode: np.ndarray | None = None, *,
                       need_mode: bool = True
                       ) -> tuple[np.ndarray | None, np.ndarray | None]:
    """``(mode, degraded)``: :func:`_reverse_mode` (computed when ``mode`` is None and
    ``need_mode``), and the degraded mask of :func:`degraded_mask` (None without
    ``obs``); one pass over the log in cache-sized chunks, the gear rounded to integers
    once per chunk (no log-sized temporaries)."""
    n = len(log)
    shifts = obs is not None and bool(obs.degrade_in_shifts)
    make_mode = mode is None and need_mode
    if make_mode or shifts:
        g, c1, c2 = log["gear"], log["clutch1_engaged"], log["clutch2_engaged"]
    if make_mode:
        mode = np.empty(n, dtype=np.int8)
    degraded = None
    flags = []
    if obs is not None:
        flags = [log[f] for f in _DEGRADING_FLAGS if f in log]
        degraded = np.zeros(n, dtype=bool)
        tmp = np.empty(min(n, _CHUNK), dtype=bool)
    for s in range(0, n, _CHUNK):
        sl = slice(s, min(s + _CHUNK, n))
        gi = modes._gear_int(g[sl]) if (shifts or make_mode) else None
        if make_mode:
            mode[sl] = modes.reverse_mode(gi, c1[sl], c2[sl])
        if degraded is None:
            continue
        d = degraded[sl]
        t = tmp[:d.shape[0]]
        for f in flags:
            np.greater(f[sl], 0.5, out=t)
            d |= t
        if shifts:
            d |= modes.shifting(mode[sl], gi, c1[sl], c2[sl])
    if degraded is not None:
        degraded = modes.hold(degraded, log.time, obs.degraded_hold)
    return mode, degraded


def degraded_mask(log: Log, params: Params) -> np.ndarray:
    """Where eq. (28) runs with the degraded gains (``L_ff = 0``, ``L_fb`` degraded).

    True where ``brake_active``, ``abs_active`` or ``tcs_active`` is set (flags the log
    lacks count as inactive), or, with ``[observer] degrade_in_shifts``, during a DCT
    shift (:func:`.modes.shifting`); extended by ``[observer] degraded_hold`` seconds
    after each time it clears (:func:`.modes.hold`). This is exactly the mask
    :func:`run_estimators` uses for the ``combined`` column. Needs ``gear``,
    ``clutch1_engaged`` and ``clutch2_engaged`` when shifts degrade.

    Returns
    -------
    (n,) bool
    """
    return _degraded(log, params.observer, None)


def run_estimators(log: Log, params: Params, *, calibration=None,
                   only: Iterable[str] | None = None, offline: bool = False,
                   reference: bool = False) -> Estimates:
    """Run the estimators of §3 over ``log``.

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
    from clutchcal.metrics import reference_torque

    if calibration is not None:
        params = calibration.apply(params)
    wanted = list(ESTIMATORS) if only is None else list(dict.fromkeys(only))
    unknown = [w for w in wanted if w not in ESTIMATORS + ("kalman", "smoother")]
    if unknown:
        raise ClutchcalError(f"unknown estimator {unknown[0]!r}",
                             hint=f"known: {', '.join(ESTIMATORS + ('kalman', 'smoother'))}")
    err = _missing_error(log, [w for w in wanted if w in REQUIRES])
    if err is not None:
        raise err
    notes: list[str] = []
    _buffers.begin()
    obs, dl = params.observer, params.driveline
    n = len(log)
    t = log.time
    get = log.get
    ten_raw = get("engine_torque_nominal")
    we, wm = get("engine_speed"), get("motor_speed")
    need_fwd = {"forward", "forward_feedforward", "combined"} & set(wanted)
    need_ci = need_fwd or "nominal_scaled" in wanted

    # -- states ----------------------------------------------------------------------
    state = None
    if we is not None and wm is not None:
        state = modes.clutch_state(we, wm, get("clutch_torque_nominal"),
                                   get("engine_clutch_state"))
    elif "engine_clutch_state" in log:
        state = np.rint(log["engine_clutch_state"]).astype(np.int8)

    # -- C_i: calibrated start, online law (26)-(27) ----------------------------------
    dt_log = _segment_dt(t)
    can_scale = need_ci and all(s in log for s in REQUIRES["torque_constant"]) \
        and state is not None
    batch = inputs = None
    if can_scale:
        mask = modes.idle_charging(log["gear"], log["clutch1_engaged"], log["clutch2_engaged"],
                                   state, we, ten_raw)
        inputs = scaling_inputs(mask, log.segments, ten_raw, we, log["motor_torque"], wm,
                                dt_log, params, time=t, reference=reference)
        batch = batch_torque_constant(inputs)
    elif need_ci:
        notes.append("C_i is not learnt: the log lacks the signals of eq. (25)")
    c0, c0_source = _initial_torque_constant(calibration, batch if can_scale else None)
    if c0_source.startswith("none"):
        notes.append(f"C_i: {c0_source}")
    if inputs is not None:
        ci = torque_constant_trajectory(inputs, n, dt_log, obs.scaling_gain, c0,
                                        reference=reference)
    else:
        ci = _buffers.empty(n)
        ci.fill(c0)

    cols: dict[str, np.ndarray] = {}
    if "nominal_raw" in wanted:   # C_i = 1: the log's own (read-only) array, not a copy
        cols["nominal_raw"] = ten_raw.view()
    if "nominal_scaled" in wanted:
        cols["nominal_scaled"] = nominal_torque(
            ten_raw, c0, out=_buffers.empty(n) if ten_raw.dtype == np.float64 else None)

    # -- per segment: forward, reverse, combined ----------------------------------------
    # Everything below runs segment by segment on segment-sized arrays (cache-sized in a
    # gappy log), writing straight into the output columns: the only log-sized arrays
    # are the outputs and the small integer/boolean modes.
    out = {k: _buffers.empty(n) for k in ("forward", "forward_feedforward", "reverse",
                                          "combined") if k in wanted}
    need_rev = {"reverse", "combined"} & set(wanted)
    st = None
    if "forward_feedforward" in wanted:
        st = state if state is not None else np.full(n, 1, dtype=np.int8)
        if state is None:
            notes.append("engine clutch state unknown: the map feedforward is used throughout")
    mode = None
    if need_rev:
        if "combined" in wanted:
            mode, degraded = _mode_and_degraded(log, obs)
        else:
            mode = _reverse_mode(log)
        s1, s2 = get("input_shaft1_speed"), get("input_shaft2_speed")
        grade = get("road_grade")
    if "combined" in wanted:
        missing = [f for f in _DEGRADING_FLAGS if f not in log]
        if missing:
            notes.append("combination: no " + ", ".join(missing)
                         + " in the log, taken as inactive")
    fkw = dict(engine_inertia=dl.engine_inertia, bandwidth=obs.forward_bandwidth,
               damping=obs.forward_damping)
    for s, e in log.segments:
        if e - s < 2:
            for v in out.values():
                v[s:e] = np.nan
            continue
        dt = _segment_dt(t[s:e])
        sl = slice(s, e)
        fwd = None
        if need_fwd:
            ten = np.multiply(ten_raw[sl], ci[sl])
            fwd = forward_observer(ten, we[sl], dt, reference=reference, **fkw)
            if "forward" in out:
                out["forward"][sl] = fwd
        if "forward_feedforward" in out and not (reference or fwd is None):
            # linear: the plain observer plus the feedforward's part, from increments
            d_ff = feedforward_increments(log["clutch_torque_nominal"][sl], st[sl])
            o = out["forward_feedforward"][sl]
            o[...] = fwd
            add_feedforward_correction(d_ff, dt, o, **fkw)
        elif "forward_feedforward" in out:
            g_ff = feedforward_signal(log["clutch_torque_nominal"][sl], st[sl])
            if reference or fwd is None:
                if fwd is None:
                    ten = np.multiply(ten_raw[sl], ci[sl])
                out["forward_feedforward"][sl] = forward_observer(
                    ten, we[sl], dt, feedforward=g_ff, reference=reference, **fkw)
            else:   # linear: the plain observer plus the feedforward's part
                np.add(fwd, feedforward_correction(g_ff, dt, **fkw),
                       out=out["forward_feedforward"][sl])
        if need_rev:
            ratio = modes.engaged_ratio(mode[sl], log["gear"][sl], log["wheel_speed"][sl],
                                        None if s1 is None else s1[sl],
                                        None if s2 is None else s2[sl],
                                        dl.gear_ratios, dl.final_drive)
            rev = reverse_torque(log["motor_torque"][sl], wm[sl], log["wheel_speed"][sl],
                                 mode[sl], ratio, dt, params,
                                 shaft1=None if s1 is None else s1[sl],
                                 shaft2=None if s2 is None else s2[sl],
                                 road_grade=None if grade is None else grade[sl],
                                 offline=offline, reference=reference)
            if "reverse" in out:
                out["reverse"][sl] = rev
        if "combined" in out:
            slow = fwd if COMBINATION_FORWARD == "forward" else out["forward_feedforward"][sl]
            lff, lfb = combination_gains(degraded[sl], obs.feedforward_gain,
                                         obs.feedback_gain, obs.feedback_gain_degraded)
            out["combined"][sl] = combined_estimate(slow, rev, lff, lfb, dt,
                                                    reference=reference)
    cols.update(out)
    cols = {k: cols[k] for k in ESTIMATORS if k in cols}
    _kalman_rows(log, params, wanted, only is not None, cols, notes, c0)
    if need_ci:
        cols["torque_constant"] = ci

    ref_name, ref = reference_torque(log, calibration, warn=False)
    if ref_name is not None:
        cols[ref_name] = ref
    for c in cols.values():
        c.setflags(write=False)
    return Estimates(
        time=t, columns=MappingProxyType(cols), reference_name=ref_name, source=log.source,
        params_source=params.source, torque_constant=c0, torque_constant_source=c0_source,
        derivative="zero-phase (offline, non-causal)" if offline else "causal",
        segments=log.segments, notes=tuple(notes),
        meta={"observer": params.to_dict()["observer"]})


def _kalman_rows(log, params, wanted, explicit, cols, notes, torque_constant) -> None:
    """Rows ``kalman`` and ``smoother`` from :mod:`clutchcal.estimators.kalman`.

    They get the same calibrated C_i as ``nominal_scaled`` and the forward observers
    (``torque_constant``), so every row of the table starts from the same engine torque
    calibration; filter and smoother come from one :func:`~.kalman.kalman_estimate` call
    when that function exists.
    """
    ask = [k for k in ("kalman", "smoother") if k in wanted or not explicit]
    if not ask:
        return
    try:
        from clutchcal.estimators import kalman
    except ImportError:
        if explicit:
            raise ClutchcalError("the kalman estimators are not available") from None
        return
    try:
        if hasattr(kalman, "kalman_estimate"):
            res = kalman.kalman_estimate(log, params, torque_constant=torque_constant,
                                         smooth="smoother" in ask)
            got = {"kalman": res.clutch_torque, "smoother": res.clutch_torque_smoothed}
        else:
            got = {name: getattr(kalman, fn)(log, params, torque_constant=torque_constant)
                   for name, fn in (("kalman", "kalman_filter"), ("smoother", "rts_smoother"))
                   if name in ask and hasattr(kalman, fn)}
        for name in ask:
            if got.get(name) is None:
                continue
            y = np.asarray(got[name], dtype=np.float64)
            if y.shape != (len(log),):
                raise ValueError(f"{name} has shape {y.shape}")
            cols[name] = y
    except ClutchcalError:
        if explicit:
            raise
        notes.append("kalman, smoother: not computed (missing signals)")
    except Exception as e:  # another module's bug must not stop the paper's rows
        if explicit:
            raise
        warnings.warn(f"kalman estimators failed and are left out: {e}", stacklevel=2)
