"""Whole-log jobs: read a log, run the estimators, evaluate them.

Each job takes one log (a path, read where the job runs, or a
:class:`~clutchcal.signals.Log`) and returns what the caller needs, so
:mod:`clutchcal.parallel` can run it on local processes or a dask cluster with only paths
going out and results coming back: :func:`estimate_log` returns a :class:`LogEstimate`
(the estimates as a frame, the metrics); :func:`estimate_to_file`, the job of
``clutchcal estimate``, writes the frame itself where the task says (on the worker)
and returns only a :class:`LogSummary`; :func:`read_logs` reads logs the same way for
the commands that need whole logs together. :func:`prepare_worker` loads what every
job needs once per worker.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING

from clutchcal.calibration.file import Calibration
from clutchcal.ingest import prepare_inputs
from clutchcal.parallel import Executor, item_cost, map_jobs
from clutchcal.params import Params
from clutchcal.signals import Log

if TYPE_CHECKING:
    import numpy as np
    import pandas as pd


@dataclass(frozen=True)
class LogEstimate:
    """What :func:`estimate_log` found for one log.

    Attributes
    ----------
    source : the log
    columns : ``time`` then one (n,) array per column of ``Estimates.to_dataframe``
      (write them with :func:`clutchcal.outputs.write_columns`; :attr:`frame` is the
      same as a DataFrame)
    metrics : RMS table against the log's reference, or None without one
    torque_constant, torque_constant_source : C_i used, and where it came from
    derivative : how the reverse path differentiated ("causal" or offline)
    notes : what the estimators said about this log
    left_out : estimator -> why it was not run (without ``only``)
    health : estimator -> its verdict (:func:`clutchcal.evaluation.health.assess`,
      as :func:`~clutchcal.evaluation.health.health_dict`)
    document : the log's ``--metrics`` object: the metrics' (or, without a
      reference, ``"reference": null`` and no ``rms_nm``) with ``"health"`` and
      ``"parameters"`` (where they came from)
    """

    source: str
    columns: dict[str, np.ndarray]
    metrics: object | None
    torque_constant: float
    torque_constant_source: str
    derivative: str
    notes: tuple[str, ...] = field(default_factory=tuple)
    left_out: dict[str, str] = field(default_factory=dict)
    health: dict = field(default_factory=dict)
    document: dict = field(default_factory=dict)

    @property
    def frame(self) -> pd.DataFrame:
        """:attr:`columns` as a DataFrame (``Estimates.to_dataframe``)."""
        import pandas as pd

        return pd.DataFrame(self.columns)


def params_of(item: str | Path | Log, params: Params | None) -> Params:
    """The parameters of one log: ``params`` (``--params``) when given, else the
    ``params.toml`` beside the log (the fleet layout, :mod:`clutchcal.campaign`), else
    the built-in default."""
    from clutchcal.campaign import params_for_log

    return params_for_log(None if isinstance(item, Log) else item, params)


def read_input(item: str | Path | Log, *, channel_map=None, dbc=(), params=None,
               rate: float | None = None) -> Log:
    """A log from a path (through the map) or as it is; errors name the file."""
    if isinstance(item, Log):
        return item
    from clutchcal.ingest import read_log_named

    return read_log_named(item, channel_map=channel_map, dbc=dbc,
                          params=params_of(item, params), rate=rate)


def estimate_log(item: str | Path | Log, *, params: Params,
                 calibration: Calibration | None = None, only: Sequence[str] | None = None,
                 offline: bool = False, channel_map=None, dbc=(),
                 rate: float | None = None, kalman: bool | None = None) -> LogEstimate:
    """Read one log, run the estimators, evaluate.

    Without ``only``: every estimator the log's signals allow
    (:func:`~clutchcal.estimators.available.run_available`, with ``kalman`` as there;
    the others are named in ``notes`` and ``left_out``); with ``only``: those
    (:func:`~clutchcal.estimators.run.run_estimators`; a missing signal is an error).
    """
    from clutchcal.estimators.available import run_requested
    from clutchcal.evaluation.metrics import evaluate

    params = params_of(item, params)
    log = read_input(item, channel_map=channel_map, dbc=dbc, params=params, rate=rate)
    est, notes = run_requested(log, params, calibration, only=only, kalman=kalman,
                               offline=offline)
    metrics = evaluate(log, est, params=params) if est.reference_name is not None else None
    health, document = _health_document(log, est, params, calibration, metrics)
    return LogEstimate(log.source, est.output_columns(), metrics, float(est.torque_constant),
                       str(est.torque_constant_source), str(est.derivative),
                       tuple(notes) + tuple(est.notes),
                       dict(est.meta.get("left_out", {})), health, document)


def _health_document(log: Log, est, params: Params, calibration, metrics):
    """The health verdicts of ``est`` and the log's ``--metrics`` object; warns (on
    the job's warnings) when the parameters are the built-in simulated vehicle's on a
    log that is not the built-in simulation."""
    import warnings

    from clutchcal.evaluation.health import (
        BUILTIN_VEHICLE,
        assess,
        health_dict,
        is_builtin_simulation,
        params_origin,
    )
    from clutchcal.evaluation.metrics import no_reference_dict

    origin = params_origin(params, log, calibration)
    if origin.startswith("built-in") and not is_builtin_simulation(log):
        from clutchcal.params import default_params

        d = default_params()
        warnings.warn(f"{log.source}: no --params and no params.toml beside the log: "
                      f"estimated with {BUILTIN_VEHICLE}'s parameters "
                      f"({d.vehicle.mass:.0f} kg, {len(d.driveline.gear_ratios)} gears), "
                      "not this vehicle's; give --params (health: doubtful)", stacklevel=2)
    health = health_dict(assess(log, est, params, calibration=calibration))
    doc = metrics.to_dict() if metrics is not None else no_reference_dict(log, est, params)
    doc["health"] = health
    doc["parameters"] = origin
    return health, doc


def estimate_logs(items: Sequence[str | Path | Log], *, params: Params,
                  calibration: Calibration | None = None, only: Sequence[str] | None = None,
                  offline: bool = False, channel_map=None, dbc=(), rate: float | None = None,
                  workers: int | None = None, scheduler: str | None = None
                  ) -> list[LogEstimate]:
    """:func:`estimate_log` over many logs, in input order (see :mod:`clutchcal.parallel`).

    The channel map and DBC files are parsed once here, not once per log.
    """
    cmap, dbc = prepare_inputs(channel_map, dbc)
    job = partial(estimate_log, params=params, calibration=calibration, only=only,
                  offline=offline, channel_map=cmap, dbc=dbc, rate=rate)
    return map_jobs(job, list(items), workers=workers, scheduler=scheduler,
                    prepare=prepare_worker)


def read_logs(items: Sequence[str | Path], *, channel_map=None, dbc=(), params=None,
              rate: float | None = None, workers: int | None = None,
              scheduler: str | None = None) -> list[Log]:
    """Read many logs, in parallel where asked (the logs themselves come back)."""
    cmap, dbc = prepare_inputs(channel_map, dbc)
    job = partial(read_input, channel_map=cmap, dbc=dbc, params=params, rate=rate)
    return map_jobs(job, list(items), workers=workers, scheduler=scheduler)


def read_logs_guarded(items: Sequence[str | Path], *, channel_map=None, dbc=(), params=None,
                      rate: float | None = None, workers: int | None = None,
                      scheduler: str | None = None) -> list:
    """:func:`read_logs`, each log's outcome (:class:`~clutchcal.parallel.Outcome`: the
    log, or its one-line error) instead of stopping at the first error."""
    cmap, dbc = prepare_inputs(channel_map, dbc)
    job = partial(read_input, channel_map=cmap, dbc=dbc, params=params, rate=rate)
    with Executor(workers=workers, scheduler=scheduler) as executor:
        return list(executor.imap(job, list(items)))


def calibration_data(item: str | Path | Log, *, params: Params, channel_map=None, dbc=(),
                     rate: float | None = None):
    """Read one log and compute its part of the J_s and C_i fits
    (:func:`~clutchcal.calibration.run.log_calibration_data`): the job of
    ``clutchcal calibrate`` on a fleet; only the windows come back."""
    from clutchcal.calibration.run import log_calibration_data

    params = params_of(item, params)
    log = read_input(item, channel_map=channel_map, dbc=dbc, params=params, rate=rate)
    return log_calibration_data(log, params)


def calibration_data_logs(items: Sequence[str | Path | Log], *, executor: Executor, params: Params,
                           channel_map=None, dbc=(), rate: float | None = None):
    """:func:`calibration_data` over ``items`` on ``executor``: an
    :class:`~clutchcal.parallel.Outcome` per log, in input order."""
    cmap, dbc = prepare_inputs(channel_map, dbc)
    job = partial(calibration_data, params=params, channel_map=cmap, dbc=dbc, rate=rate)
    return executor.imap(job, list(items), cost=[item_cost(i) for i in items])


def report_analysis(task: tuple[int, str | Path | Log], *, count: int, params: Params,
                    calibration: Calibration | None = None, kalman: bool | None = None,
                    channel_map=None, dbc=(), rate: float | None = None,
                    spill: str | None = None):
    """Read the log of ``task`` (its index among ``count`` logs, and the log) and
    analyse it for the report (:func:`clutchcal.report.compute.analyse_log`): the
    job of ``clutchcal report`` on a fleet. The result holds the log and its
    estimates (the report's figures draw them); with ``spill`` (a folder), they are
    written there and the result holds stand-ins that load them when drawn
    (:func:`clutchcal.report.spill.spill`): a few kB come back, whatever the log."""
    from clutchcal.report.compute import analyse_log, log_name

    i, item = task
    params = params_of(item, params)
    log = read_input(item, channel_map=channel_map, dbc=dbc, params=params, rate=rate)
    result = analyse_log(log, params, calibration, name=log_name(log, i, count),
                         kalman=kalman)
    if spill is None:
        return result
    from clutchcal.calibration.provenance import input_record
    from clutchcal.report.spill import spill as spill_result

    return spill_result(result, spill, i, record=input_record(log))


def report_analysis_logs(items: Sequence[str | Path | Log], *, executor: Executor, params: Params,
                          calibration: Calibration | None = None, kalman: bool | None = None,
                          channel_map=None, dbc=(), rate: float | None = None,
                          spill: str | None = None):
    """:func:`report_analysis` over ``items`` on ``executor``: an
    :class:`~clutchcal.parallel.Outcome` per log, in input order (``spill``: see there)."""
    cmap, dbc = prepare_inputs(channel_map, dbc)
    job = partial(report_analysis, count=len(items), params=params, calibration=calibration,
                  kalman=kalman, channel_map=cmap, dbc=dbc, rate=rate, spill=spill)
    # spilled results are small: the biggest logs may go first
    return executor.imap(job, list(enumerate(items)),
                      cost=None if spill is None else [item_cost(i) for i in items])


# -- the workers' start and the streaming estimate job --------------------------------

def _warm_up_log() -> Log:
    """Four seconds of every canonical signal, smooth and plausible: enough to run
    every estimator (and so load every compiled kernel) once."""
    import numpy as np

    t = np.arange(400) * 0.01
    wave, ones = np.sin(t), np.ones_like(t)
    we = np.where(t < 0.5, 0.0, 100.0) + wave
    sig = {"engine_speed": we, "motor_speed": 100 + wave, "input_shaft1_speed": 100 + wave,
           "input_shaft2_speed": 60 + wave, "wheel_speed": 10 + 0.1 * wave,
           "engine_torque_nominal": 50 + np.cos(t), "motor_torque": -20 + np.cos(t),
           "clutch_torque_nominal": 40 + np.cos(t), "gear": np.where(t < 1, 0.0, 2.0),
           "clutch1_engaged": (t > 1).astype(float), "clutch2_engaged": 0 * ones,
           "engine_clutch_state": np.where(t < 0.5, 0.0, np.where(t < 1, 1.0, 2.0)),
           "brake_active": (t > 3).astype(float), "abs_active": 0 * ones,
           "tcs_active": 0 * ones, "flywheel_torque_raw": 45 + np.cos(t),
           "clutch_torque_true": 45 + np.cos(t)}
    return Log(t, sig, source="warm-up")


_prepared = False


def prepare_worker() -> None:
    """Import the estimators and load their compiled kernels (numba) once in this
    process, by running them over a short synthetic log: the executor's ``prepare``, so
    that no log pays it (about 1.5 s per process otherwise)."""
    global _prepared
    if _prepared:
        return
    import warnings

    from clutchcal.estimators.run import run_estimators
    from clutchcal.evaluation.metrics import evaluate
    from clutchcal.params import load_params

    log = _warm_up_log()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        evaluate(log, run_estimators(log, load_params(None)))
    _prepared = True


@dataclass(frozen=True)
class LogTask:
    """One log of a run and where its job writes (``output``; None: nowhere)."""

    log: str | Log
    output: str | None = None
    log_column: bool = False     # prepend a ``log`` column naming the source
    progress: bool = False       # show the writing on stderr (in the user's process)

    def __str__(self) -> str:
        return str(self.log.source if isinstance(self.log, Log) else self.log)


@dataclass(frozen=True)
class LogSummary:
    """What :func:`estimate_to_file` returns: everything of a :class:`LogEstimate`
    but the frame, which it wrote to ``output``."""

    source: str
    output: str | None
    metrics: object | None
    torque_constant: float
    torque_constant_source: str
    derivative: str
    notes: tuple[str, ...] = ()
    columns: tuple[str, ...] = ()
    rows: int = 0
    health: dict = field(default_factory=dict)
    document: dict = field(default_factory=dict)


def estimate_to_file(task: LogTask, *, force: bool = False, **options) -> LogSummary:
    """:func:`estimate_log` on ``task.log`` (``options`` are its keywords), the frame
    written to ``task.output`` (CSV or Parquet, atomically; not over an existing file
    without ``force``) where the job runs."""
    from clutchcal.outputs import write_columns

    res = estimate_log(task.log, **options)
    if task.output is not None:
        write_columns(task.output, [(res.source, res.columns)], force=force,
                      label=task.log_column, progress=task.progress)
    names = (("log",) if task.log_column else ()) + tuple(map(str, res.columns))
    return LogSummary(res.source, task.output, res.metrics, res.torque_constant,
                      res.torque_constant_source, res.derivative, res.notes, names,
                      len(res.columns["time"]), res.health, res.document)


def output_names(items: Sequence[str | Path]) -> list[str]:
    """A file-name stem per log, unique within the run: the log's own stem, or, where
    two logs share one, its path below their common folder with ``/`` as ``__``."""
    import os

    paths = [Path(str(p)) for p in items]
    stems = [p.stem for p in paths]
    if len(set(stems)) == len(stems):
        return stems
    absolute = [os.path.abspath(p) for p in paths]
    root = os.path.commonpath([os.path.dirname(a) for a in absolute]) if paths else ""
    names = [str(Path(os.path.relpath(a, root)).with_suffix("")).replace(os.sep, "__")
             for a in absolute]
    if len(set(names)) != len(names):   # same stem and folder, other suffixes
        names = [os.path.relpath(a, root).replace(os.sep, "__") for a in absolute]
    return names


def estimate_tasks(tasks: Sequence[LogTask], *, executor: Executor, channel_map=None, dbc=(),
                   force: bool = False, **options):
    """:func:`estimate_to_file` over ``tasks`` on ``executor``: yields an
    :class:`~clutchcal.parallel.Outcome` of :class:`LogSummary` per log, in input order,
    as each finishes (see :meth:`~clutchcal.parallel.Executor.imap`). The channel map and
    DBC files are parsed once here, not once per log."""
    cmap, dbc = prepare_inputs(channel_map, dbc)
    job = partial(estimate_to_file, force=force, channel_map=cmap, dbc=dbc, **options)
    return executor.imap(job, tasks, cost=[item_cost(t) for t in tasks])


# -- a fleet's rows -----------------------------------------------------------------

def fleet_row(item: str | Path, *, params: Params | None = None, calibration=None,
              kalman: bool | None = None, channel_map=None, dbc=(),
              rate: float | None = None):
    """One log's :class:`~clutchcal.evaluation.fleet.FleetRow` (the job of ``report`` over a
    fleet): estimated with its vehicle's parameters and, where the fleet layout has
    one, its ``calibration.toml``; scored against the manifest's truth when the fleet
    has one. Only the row crosses back: no time series."""
    from clutchcal.calibration.file import load_calibration
    from clutchcal.campaign import (
        CALIBRATION_FILE,
        find_manifest,
        log_truth,
        read_manifest,
        vehicle_name,
    )
    from clutchcal.evaluation.fleet import FleetRow, fitted_values, kalman_nis

    p = Path(item)
    cal = calibration
    if cal is None and (p.parent / CALIBRATION_FILE).is_file():
        cal = load_calibration(p.parent / CALIBRATION_FILE)
    own = params_of(p, params)
    res = estimate_log(p, params=own, calibration=cal, channel_map=channel_map, dbc=dbc,
                       rate=rate, kalman=kalman)
    truth: dict = {}
    describe: dict = {"gears": len(own.driveline.gear_ratios), "mass": own.vehicle.mass}
    manifest = find_manifest(p)
    if manifest is not None:
        entry = log_truth(p, read_manifest(manifest), manifest.parent)
        if entry is not None:
            truth = dict(entry["truth"])
            describe = {"transmission": entry["transmission"], "gears": entry["gears"],
                        "rate": entry["rate"], "mass": entry["truth"]["mass"]}
    from clutchcal.evaluation.health import ci_learnt

    fitted = fitted_values(cal)
    if ci_learnt(res.torque_constant_source):      # not the placeholder C_i = 1
        fitted.setdefault("torque_constant", res.torque_constant)
    describe["torque_constant_source"] = res.torque_constant_source
    m = res.metrics
    health = {k: v["verdict"] for k, v in res.health.items()}
    if m is None:
        return FleetRow(str(item), vehicle_name(p), fitted=fitted, truth=truth,
                        describe=describe, error="no reference torque in the log",
                        health=health)
    return FleetRow(str(item), vehicle_name(p), m.samples, dict(m.rms_nm),
                    dict(m.improvement_pct), fitted, truth, describe, health=health,
                    coverage_pct=dict(m.coverage_pct),
                    rms_by_regime_nm={k: dict(v) for k, v in m.rms_by_regime_nm.items()},
                    nis=kalman_nis(res.health))
